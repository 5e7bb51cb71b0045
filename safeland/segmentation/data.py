"""Labelled aerial folders: `NAME/images/*.jpg` with `NAME/labels/*.png`; dataset from NAME."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from safeland.core.errors import SegmentationError
from safeland.segmentation.labels import dataset_of, map_labels

__all__ = ["LabelledImage", "find_pairs", "find_sequences", "load_pair"]


@dataclass(frozen=True, slots=True)
class LabelledImage:
    """One image with unified labels.

    Attributes:
        name: "<sequence>/<stem>".
        image: BGR uint8 (H, W, 3).
        labels: unified class ids (H, W) uint8, 255 = ignore.
    """

    name: str
    image: npt.NDArray[np.uint8]
    labels: npt.NDArray[np.uint8]


def _check_has_labels(seq: Path) -> None:
    if (seq / "images").is_dir() and not (seq / "labels").is_dir():
        raise SegmentationError(f"{seq}: has images/ but no labels/ folder (labels/NAME.png)")


def find_sequences(root: str | Path) -> list[Path]:
    """`root` itself when it holds `images/`, else its sub-folders that do (sorted).

    Raises:
        SegmentationError: no such folder, no labelled sequence in it, or a sequence with
            images but no labels folder.
    """
    r = Path(root)
    if not r.is_dir():
        raise SegmentationError(f"{r}: no such folder")
    _check_has_labels(r)
    if (r / "images").is_dir():
        return [r]
    subs = sorted(p for p in r.iterdir() if p.is_dir())
    for p in subs:
        _check_has_labels(p)
    seqs = [p for p in subs if (p / "images").is_dir() and (p / "labels").is_dir()]
    if not seqs:
        raise SegmentationError(
            f"{r}: no labelled sequence (expected */images/*.jpg, */labels/*.png)"
        )
    return seqs


def find_pairs(seq: Path) -> list[tuple[Path, Path]]:
    """(image, label) paths of one sequence, matched by stem.

    Raises:
        SegmentationError: an image without its label (scores over a silently smaller set would
            mislead), or a sequence without any image.
    """
    pairs = []
    for img in sorted((seq / "images").iterdir()):
        if img.suffix.lower() not in (".jpg", ".jpeg", ".png"):
            continue
        lab = seq / "labels" / (img.stem + ".png")
        if not lab.is_file():
            raise SegmentationError(f"{img}: no label (expected {lab})")
        pairs.append((img, lab))
    if not pairs:
        raise SegmentationError(f"{seq / 'images'}: no image (.jpg, .jpeg, .png)")
    return pairs


def load_pair(image_path: Path, label_path: Path, dataset: str | None = None) -> LabelledImage:
    """Read one pair and map its labels onto the unified classes (same size as the image).

    Raises:
        SegmentationError: a file that does not decode, a label image that is not single-channel
            or not the image's size.
    """
    ds = dataset or dataset_of(image_path.parent.parent.name)
    img = _decode(image_path, cv2.IMREAD_COLOR, "image")
    lab = _decode(label_path, cv2.IMREAD_UNCHANGED, "label image")
    if lab.ndim != 2:
        raise SegmentationError(f"{label_path}: label image must be single-channel class indices")
    if lab.shape != img.shape[:2]:
        raise SegmentationError(
            f"{label_path}: labels are {lab.shape[1]}x{lab.shape[0]}, "
            f"the image is {img.shape[1]}x{img.shape[0]}"
        )
    if lab.dtype != np.uint8:
        raise SegmentationError(f"{label_path}: label image must be 8-bit class indices")
    ids = map_labels(np.asarray(lab, dtype=np.uint8), ds)
    name = f"{image_path.parent.parent.name}/{image_path.stem}"
    return LabelledImage(name, np.asarray(img, dtype=np.uint8), ids)


def _decode(path: Path, flags: int, what: str) -> npt.NDArray[np.generic]:
    """Decode from the file's bytes (cv2.imread logs to stderr and half-decodes a cut JPEG)."""
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as err:
        raise SegmentationError(f"{path}: cannot read {what} ({err.strerror or err})") from err
    out = cv2.imdecode(data, flags) if data.size else None
    if out is None:
        raise SegmentationError(f"{path}: {what} does not decode (not a JPEG / PNG, or cut short)")
    return np.asarray(out)


def iter_folder(root: str | Path) -> Iterator[LabelledImage]:
    """Every labelled image under an aerial folder, sequence by sequence."""
    for seq in find_sequences(root):
        ds = dataset_of(seq.name)
        for img, lab in find_pairs(seq):
            yield load_pair(img, lab, ds)
