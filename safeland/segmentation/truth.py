"""Ground-truth segmenter: the simulator's (or a recording's) class-id image as a softmax."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from safeland.core import _kernels
from safeland.core.classes import DYNAMIC_CLASSES, NUM_CLASSES
from safeland.core.errors import SegmentationError
from safeland.core.segmenter import Segmentation

if TYPE_CHECKING:
    from safeland.core.pipeline import Frame

__all__ = ["TruthSegmenter", "one_hot_downsample"]

#: dynamic classes, most important first (person wins a block it shares with a vehicle)
_DYNAMIC_PRIORITY = np.asarray(DYNAMIC_CLASSES, dtype=np.int64)
_NONE = np.zeros(0, dtype=np.int64)
#: unsigned word of 1, 2, 4 or 8 ids, as `block_fractions` compares them
_WORDS = {1: np.uint8, 2: np.uint16, 4: np.uint32, 8: np.uint64}


def one_hot_downsample(
    class_ids: npt.NDArray[np.uint8], factor: int, *, conservative_dynamic: bool = True
) -> npt.NDArray[np.float32]:
    """Class ids (H, W) -> class fractions (C, H//f, W//f) over f x f blocks.

    With `conservative_dynamic`, a block holding any pixel of a dynamic class (person first) is
    that class with probability 1, so a person a few pixels wide never vanishes at 1/f resolution.
    Ids outside 0..19 (e.g. 255 unlabelled) count for nothing.
    """
    ids = np.asarray(class_ids)
    if ids.ndim != 2:
        raise SegmentationError(f"truth: expected a (H, W) class-id image, got shape {ids.shape}")
    H, W = ids.shape
    h, w = H // factor, W // factor
    if h == 0 or w == 0:
        raise SegmentationError(f"truth: image {W}x{H} too small for 1/{factor}")
    probs = np.empty((NUM_CLASSES, h, w), dtype=np.float32)
    priority = _DYNAMIC_PRIORITY if conservative_dynamic else _NONE
    # the block grid's ids, read a machine word (the most ids, a power of two, that divides the
    # block width, at most 8) at a time by the kernel
    ids = np.ascontiguousarray(ids[: h * factor, : w * factor], dtype=np.uint8)
    per_word = math.gcd(factor, 8)
    words = ids.view(_WORDS[per_word])
    rep = np.uint64(((1 << (8 * per_word)) - 1) // 255)  # 0x0101...
    _kernels.block_fractions(ids, words, factor, factor // per_word, rep, priority, probs)
    return probs


class TruthSegmenter:
    """Perfect segmentation from `frame.truth_classes`, at 1/`downsample` resolution."""

    name = "truth"

    def __init__(self, *, downsample: int = 4, conservative_dynamic: bool = True) -> None:
        if downsample < 1:
            raise SegmentationError("truth: downsample must be >= 1")
        self.downsample = downsample
        self.conservative_dynamic = conservative_dynamic

    def segment(self, frame: Frame) -> Segmentation:
        """One-hot class fractions of the truth image."""
        if frame.truth_classes is None:
            raise SegmentationError("truth: this frame carries no ground-truth segmentation")
        probs = one_hot_downsample(
            frame.truth_classes, self.downsample, conservative_dynamic=self.conservative_dynamic
        )
        cam = frame.camera.resized(probs.shape[2], probs.shape[1])
        return Segmentation(probs, cam)
