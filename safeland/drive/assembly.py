"""The one assembly: segmenter, map, spots and behaviour from a `SafelandConfig` and a source kind.

Every driver builds its pipeline here: the closed loop (`sim`, `campaign`, `demo`), the offline loop
(`process`, `replay`) and the live loop (`live`). One set of rules picks the segmenter:

- a `Segmenter` instance is used as it is (e.g. the demo's model, loaded once for all landings);
- a backend name (`truth`, `noisy`, `model`, `segformer`, `onnx`) is built by the one factory,
  `safeland.segmentation.factory.make_segmenter`, over the config's model path and threads;
  `truth` and `noisy` read the frame's simulator truth, so a source without truth is a one-line
  `SegmentationError` (the simulator registers `noisy` when `safeland.sim` is imported);
- `auto`: `truth` where the frames carry truth, else the model;
- `recorded`: no segmenter; the frames carry a recorded softmax (recordings that hold one only);
- `None`: the configured `segmentation.backend`, except that a truth-based one falls back to the
  model on a source without truth (said once through `log`).

The behaviour is always the landing tree (`safeland.behavior.tree.LandingTree`); the map and the
spot history are the pipeline's own (`LandingPipeline`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Literal, get_args

from safeland.behavior.tree import LandingTree
from safeland.core.config import SafelandConfig
from safeland.core.errors import SegmentationError
from safeland.core.pipeline import LandingPipeline
from safeland.core.segmenter import Segmenter
from safeland.segmentation.factory import BACKENDS, make_segmenter

__all__ = [
    "IMAGE_BACKENDS",
    "SEGMENTER_CHOICES",
    "SOURCES",
    "TRUTH_BACKENDS",
    "SourceKind",
    "build_pipeline",
    "build_segmenter",
    "landing_tree",
    "resolve_segmenter",
]

#: where the frames come from: the closed-loop simulator, a recorded flight, a live camera
SourceKind = Literal["sim", "recording", "live"]
SOURCES: tuple[str, ...] = get_args(SourceKind)
#: backends that read the frame's simulator truth classes, not its image
TRUTH_BACKENDS = ("truth", "noisy")
#: backends that read the camera image
IMAGE_BACKENDS = ("model", "segformer", "onnx")
#: what `segmenter=` accepts by name
SEGMENTER_CHOICES = ("auto", "recorded", *BACKENDS)


def resolve_segmenter(
    segmenter: str | None,
    config: SafelandConfig,
    *,
    source: SourceKind,
    has_truth: bool | None = None,
    has_recorded: bool = False,
    log: Callable[[str], None] | None = None,
) -> str:
    """The backend `build_pipeline` builds for `segmenter` (a name, "recorded", or None).

    Args:
        segmenter: a name of `SEGMENTER_CHOICES`, or None for the configured backend.
        config: the effective configuration (`segmentation.backend` when `segmenter` is None).
        source: where the frames come from.
        has_truth: the frames carry simulator truth (None: only the simulator's do).
        has_recorded: the frames carry a recorded segmentation (recordings only).
        log: told when a configured truth-based backend falls back to the model.

    Raises:
        SegmentationError: an unknown source or name, truth without truth frames, `recorded`
            without a recorded segmentation.
    """
    if source not in SOURCES:
        raise SegmentationError(f"source: one of {', '.join(SOURCES)}, got {source!r}")
    truth = source == "sim" if has_truth is None else bool(has_truth)
    if segmenter is None:
        name = config.segmentation.backend
        if name in TRUTH_BACKENDS and not truth:
            if log is not None:
                log(f"segmentation.backend {name!r} needs simulator truth; using the model")
            return "model"
        return name
    if segmenter not in SEGMENTER_CHOICES:
        raise SegmentationError(
            f"segmenter: one of {', '.join(SEGMENTER_CHOICES)}, got {segmenter!r}"
        )
    if segmenter == "auto":
        return "truth" if truth else "model"
    if segmenter == "recorded":
        if source != "recording" or not has_recorded:
            raise SegmentationError(
                f"segmenter 'recorded': the {source} frames carry no recorded segmentation "
                "(/safeland/segmentation) to reuse"
            )
        return segmenter
    if segmenter in TRUTH_BACKENDS and not truth:
        raise SegmentationError(
            f"segmenter {segmenter!r}: the {source} frames carry no simulator truth "
            "(/sim/semantic); use the model"
            + (" or recorded" if source == "recording" and has_recorded else "")
        )
    return segmenter


def build_segmenter(
    config: SafelandConfig,
    segmenter: str | Segmenter | None = None,
    *,
    source: SourceKind,
    seed: int = 0,
    has_truth: bool | None = None,
    has_recorded: bool = False,
    log: Callable[[str], None] | None = None,
) -> Segmenter | None:
    """The segmenter the rules above pick (None for `recorded`), built by the one factory.

    `seed` seeds the simulator's noisy segmenter (the closed loop passes its trial seed).

    Raises:
        SegmentationError: see `resolve_segmenter`; a model that cannot be loaded.
    """
    if segmenter is not None and not isinstance(segmenter, str):
        return segmenter
    name = resolve_segmenter(
        segmenter,
        config,
        source=source,
        has_truth=has_truth,
        has_recorded=has_recorded,
        log=log,
    )
    if name == "recorded":
        return None
    seg_cfg = replace(config.segmentation, backend=name)
    return make_segmenter(seg_cfg, seed=int(seed), sim=config.sim, downsample=4)


def build_pipeline(
    config: SafelandConfig,
    *,
    source: SourceKind,
    segmenter: str | Segmenter | None = None,
    seed: int = 0,
    has_truth: bool | None = None,
    has_recorded: bool = False,
    log: Callable[[str], None] | None = None,
) -> LandingPipeline:
    """The pipeline every driver runs: the picked segmenter, the map, the spots, the landing tree.

    Args:
        config: the effective configuration.
        source: "sim", "recording" or "live".
        segmenter: a `Segmenter`, a name of `SEGMENTER_CHOICES`, or None (the configured one).
        seed: the noisy segmenter's seed.
        has_truth: the frames carry simulator truth (None: only the simulator's do).
        has_recorded: the frames carry a recorded segmentation.
        log: told about a fallback to the model.

    Raises:
        SegmentationError: see `resolve_segmenter`; a model that cannot be loaded.
    """
    seg = build_segmenter(
        config,
        segmenter,
        source=source,
        seed=seed,
        has_truth=has_truth,
        has_recorded=has_recorded,
        log=log,
    )
    return LandingPipeline(config, segmenter=seg, behavior=LandingTree(config))


def landing_tree(pipeline: LandingPipeline) -> LandingTree:
    """The landing tree of a pipeline `build_pipeline` made (for operator commands, its state).

    Raises:
        TypeError: the pipeline's behaviour is not a landing tree.
    """
    tree = pipeline.behavior
    if not isinstance(tree, LandingTree):
        raise TypeError(f"pipeline behaviour is {type(tree).__name__}, not a LandingTree")
    return tree
