"""Label maps: a model trained on another label set (UAVid, LoveDA, ...) onto the 20 classes.

A TOML file, ``label_map.toml`` in the model folder or named with ``--label-map`` /
``segmentation.label_map``::

    # optional: the model's output channels by name, in order (an ONNX file carries no names;
    # a SegFormer folder's config.json id2label is used when this is absent)
    classes = ["building", "road", "tree", "low_vegetation", "moving_car", "static_car",
               "human", "clutter"]

    [map]            # every model class, by name or by channel index -> SafeLand class or "ignore"
    building = "roof"
    road = "road"
    low_vegetation = "grass"
    7 = "ignore"

The model's softmax over its K classes becomes a softmax over the 20 by summing the channels that
map to one class. An ignored channel says nothing about the pixel: its probability is spread
evenly over the 20 classes, so a pixel the model calls "clutter" is near uniform and the map's
evidence threshold leaves it UNKNOWN (never safe) instead of handing it to the runner-up class.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import tomllib

from safeland.core.classes import CLASS_NAMES, DEFAULT_SAFE_CLASSES, NUM_CLASSES
from safeland.core.errors import SegmentationError

__all__ = ["IGNORE_NAME", "LABEL_MAP_FILE", "LabelMap", "find_label_map", "load_label_map"]

#: File name of a label map inside a model folder.
LABEL_MAP_FILE = "label_map.toml"
#: The target that drops a model class.
IGNORE_NAME = "ignore"


@dataclass(frozen=True, slots=True)
class LabelMap:
    """Where each of a model's output channels goes.

    Attributes:
        path: the TOML file it came from.
        source_names: the model's classes in channel order ("3" where the model names none).
        targets: per channel, the SafeLand class id, or None for "ignore".
    """

    path: Path
    source_names: tuple[str, ...]
    targets: tuple[int | None, ...]

    @property
    def num_model_classes(self) -> int:
        """K, the model's output channels."""
        return len(self.targets)

    def matrix(self) -> npt.NDArray[np.float32]:
        """(20, K): column k is where channel k's probability goes (one-hot, or 1/20 each)."""
        m = np.zeros((NUM_CLASSES, len(self.targets)), dtype=np.float32)
        for k, t in enumerate(self.targets):
            if t is None:
                m[:, k] = 1.0 / NUM_CLASSES
            else:
                m[t, k] = 1.0
        return m

    def apply(self, probs: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """(K, h, w) softmax of the model -> (20, h, w) softmax over the SafeLand classes."""
        if probs.ndim != 3 or probs.shape[0] != len(self.targets):
            raise SegmentationError(
                f"{self.path}: maps {len(self.targets)} model classes, the model gave "
                f"{probs.shape[0] if probs.ndim == 3 else probs.shape} output channels"
            )
        k, h, w = probs.shape
        out = self.matrix() @ probs.reshape(k, h * w)
        return np.ascontiguousarray(out.reshape(NUM_CLASSES, h, w), dtype=np.float32)

    def describe(self) -> str:
        """One line: 'building -> roof, ..., clutter -> ignore'."""
        return ", ".join(
            f"{n} -> {CLASS_NAMES[t] if t is not None else IGNORE_NAME}"
            for n, t in zip(self.source_names, self.targets, strict=True)
        )


def find_label_map(model_path: str | Path, explicit: str | Path | None = None) -> Path | None:
    """The label map to use: `explicit` when given (it must exist), else the model folder's
    `label_map.toml` (the folder itself, or the folder holding an .onnx file), else None.

    Raises:
        SegmentationError: `explicit` names no file.
    """
    if explicit:
        p = Path(explicit)
        if not p.is_file():
            raise SegmentationError(f"{p}: no such label map")
        return p
    m = Path(model_path)
    folder = m if m.is_dir() else m.parent
    cand = folder / LABEL_MAP_FILE
    return cand if cand.is_file() else None


def _names_line(names: Sequence[str], limit: int = 8) -> str:
    shown = ", ".join(names[:limit])
    return shown + (", ..." if len(names) > limit else "")


def load_label_map(
    path: str | Path,
    *,
    num_channels: int,
    model_names: Sequence[str] | None = None,
    safe_classes: Sequence[int] = DEFAULT_SAFE_CLASSES,
) -> LabelMap:
    """Read and check a label map against a model with `num_channels` outputs.

    Args:
        path: the TOML file.
        num_channels: the model's output channels (K).
        model_names: the model's own class names in channel order, when it carries them.
        safe_classes: at least one of them must be reachable.

    Raises:
        SegmentationError: unreadable TOML, an unknown model class or SafeLand class, a class
            count that does not match the model, a channel mapped twice or not at all, or no
            model class that maps to a safe class. The message names the file.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as err:
        raise SegmentationError(f"{p}: cannot read label map ({err.strerror or err})") from err
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise SegmentationError(f"{p}: invalid TOML ({err})") from err
    extra = set(data) - {"classes", "map"}
    if extra:
        raise SegmentationError(
            f"{p}: unknown key {sorted(extra)[0]!r} (a label map has 'classes' and [map])"
        )
    table = data.get("map")
    if not isinstance(table, dict) or not table:
        raise SegmentationError(
            f'{p}: needs a [map] table: model class = "SafeLand class" or "{IGNORE_NAME}"'
        )
    names: list[str] | None = None
    if "classes" in data:
        listed = data["classes"]
        if not isinstance(listed, list) or not all(isinstance(v, str) for v in listed):
            raise SegmentationError(f"{p}: 'classes' must be a list of the model's class names")
        if len(listed) != num_channels:
            raise SegmentationError(
                f"{p}: lists {len(listed)} classes, the model has {num_channels} outputs"
            )
        names = list(listed)
    elif model_names is not None and len(model_names) == num_channels:
        names = [str(n) for n in model_names]
    if names is not None and len(set(names)) != len(names):
        raise SegmentationError(f"{p}: the model's class names repeat ({_names_line(names)})")
    if len(table) > num_channels:
        raise SegmentationError(
            f"{p}: maps {len(table)} classes, the model has {num_channels} outputs"
        )
    targets: list[int | None | str] = ["unmapped"] * num_channels
    for key, value in table.items():
        k = _channel(p, str(key), names, num_channels)
        if not isinstance(value, str):
            raise SegmentationError(
                f'{p}: {key} = {value!r}: expected a SafeLand class name or "{IGNORE_NAME}"'
            )
        if value == IGNORE_NAME:
            target: int | None = None
        elif value in CLASS_NAMES:
            target = CLASS_NAMES.index(value)
        else:
            raise SegmentationError(
                f"{p}: {key} = {value!r} is not a SafeLand class "
                f"({', '.join(CLASS_NAMES)}) or {IGNORE_NAME!r}"
            )
        if targets[k] != "unmapped":
            raise SegmentationError(f"{p}: model class {key!r} (channel {k}) is mapped twice")
        targets[k] = target
    missing = [k for k, t in enumerate(targets) if t == "unmapped"]
    if missing:
        which = ", ".join(names[k] if names else str(k) for k in missing[:8])
        raise SegmentationError(
            f"{p}: maps {num_channels - len(missing)} of the model's {num_channels} classes; "
            f'not mapped: {which} (map each, to "{IGNORE_NAME}" if unwanted)'
        )
    final: tuple[int | None, ...] = tuple(t if isinstance(t, int) else None for t in targets)
    if not any(t in safe_classes for t in final if t is not None):
        safe = " or ".join(CLASS_NAMES[c] for c in safe_classes)
        raise SegmentationError(
            f"{p}: no model class maps to {safe}: the pipeline could never find a landing spot"
        )
    source = tuple(names) if names else tuple(str(k) for k in range(num_channels))
    return LabelMap(p, source, final)


def _channel(p: Path, key: str, names: Sequence[str] | None, n: int) -> int:
    if names is not None and key in names:
        return list(names).index(key)
    if key.isdigit():
        k = int(key)
        if k >= n:
            raise SegmentationError(
                f"{p}: channel {k} does not exist: the model has {n} outputs (0..{n - 1})"
            )
        return k
    if names is None:
        raise SegmentationError(
            f"{p}: model class {key!r}: this model carries no class names; "
            "give them as classes = [...] or map channels by index"
        )
    raise SegmentationError(
        f"{p}: {key!r} is not one of the model's classes ({_names_line(list(names))})"
    )
