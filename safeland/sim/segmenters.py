"""Simulator segmenters: fast truth, and a noisy truth model that exercises the Bayesian filter.

`SimTruthSegmenter` gives exactly what `safeland.segmentation.truth.TruthSegmenter` gives (class
fractions over f x f blocks, a dynamic class wins its block) with a cached block index, so the
campaign is not segmentation-bound. `NoisySegmenter` adds what a real network gets wrong: soft
scores, blurred class boundaries, blobs confused with a similar class, false person blobs and
missed people, at the rates of `SimConfig`.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import cv2
import numpy as np
import numpy.typing as npt

from ..classes import DYNAMIC_CLASSES, NUM_CLASSES, Cls
from ..config import SimConfig
from ..errors import SegmentationError
from ..segmentation.base import Segmentation

if TYPE_CHECKING:
    from ..pipeline import Frame

__all__ = ["NoisySegmenter", "SimTruthSegmenter", "block_fractions"]

#: which class a network confuses each class with
CONFUSION_PARTNER: dict[int, int] = {
    Cls.ROAD: Cls.GRAVEL,
    Cls.DIRT: Cls.GRAVEL,
    Cls.GRAVEL: Cls.DIRT,
    Cls.ROCK: Cls.GRAVEL,
    Cls.GRASS: Cls.VEGETATION,
    Cls.VEGETATION: Cls.GRASS,
    Cls.TREE: Cls.VEGETATION,
    Cls.OBSTACLE: Cls.ROCK,
    Cls.ROOF: Cls.WALL,
    Cls.WALL: Cls.ROOF,
    Cls.WATER: Cls.ROAD,
    Cls.VEHICLE: Cls.OBSTACLE,
    Cls.TRAIN_TRACK: Cls.GRAVEL,
}


@lru_cache(maxsize=8)
def _block_index(H: int, W: int, f: int) -> npt.NDArray[np.int32]:
    """Flat index of each pixel's f x f block in the (h, w) output."""
    h, w = H // f, W // f
    rows = (np.arange(h * f) // f)[:, None] * w
    cols = (np.arange(w * f) // f)[None, :]
    return np.ascontiguousarray((rows + cols).astype(np.int32))


def block_fractions(
    class_ids: npt.NDArray[np.uint8], factor: int, *, conservative_dynamic: bool = True
) -> npt.NDArray[np.float32]:
    """Class ids (H, W) -> class fractions (C, H//f, W//f); ids >= 20 count for nothing.

    One `bincount` over `class * h*w + block`, so the output comes out class-major.
    """
    ids = np.asarray(class_ids)
    if ids.ndim != 2:
        raise SegmentationError(f"truth: expected a (H, W) class-id image, got shape {ids.shape}")
    H, W = ids.shape
    h, w = H // factor, W // factor
    if h == 0 or w == 0:
        raise SegmentationError(f"truth: image {W}x{H} too small for 1/{factor}")
    ids = ids[: h * factor, : w * factor]
    offset = np.arange(256, dtype=np.int64) * (h * w)
    offset[NUM_CLASSES:] = NUM_CLASSES * h * w  # invalid ids land in one spill bin
    key = offset[ids]
    key += _block_index(H, W, factor)
    counts = np.bincount(key.ravel(), minlength=(NUM_CLASSES + 1) * h * w)
    probs = counts[: NUM_CLASSES * h * w].reshape(NUM_CLASSES, h, w).astype(np.float32)
    probs *= np.float32(1.0 / (factor * factor))
    if conservative_dynamic:
        for c in reversed(DYNAMIC_CLASSES):  # person (first in the set) wins, applied last
            hit = probs[c] > 0
            if hit.any():
                probs[:, hit] = 0.0
                probs[c, hit] = 1.0
    return probs


class SimTruthSegmenter:
    """Perfect segmentation from `frame.truth_classes` at 1/`downsample`.

    The same output as `TruthSegmenter`, about three times faster (cached block index).
    """

    name = "truth"

    def __init__(self, *, downsample: int = 4) -> None:
        if downsample < 1:
            raise SegmentationError("truth: downsample must be >= 1")
        self.downsample = downsample

    def segment(self, frame: Frame) -> Segmentation:
        """One-hot class fractions of the truth image."""
        if frame.truth_classes is None:
            raise SegmentationError("truth: this frame carries no ground-truth segmentation")
        probs = block_fractions(frame.truth_classes, self.downsample)
        return Segmentation(probs, frame.camera.resized(probs.shape[2], probs.shape[1]))


class NoisySegmenter:
    """Truth with realistic errors (rates in `SimConfig`), seeded for reproducible trials.

    Args:
        config: the `[sim]` section (noise_* keys).
        seed: noise generator seed.
        downsample: output resolution is 1/downsample of the frame.
    """

    name = "noisy"

    def __init__(self, config: SimConfig | None = None, *, seed: int = 0, downsample: int = 4):
        self.cfg = config or SimConfig()
        self.rng = np.random.default_rng(seed)
        self.downsample = downsample
        self._partner = np.arange(NUM_CLASSES)
        for a, b in CONFUSION_PARTNER.items():
            self._partner[a] = b

    def segment(self, frame: Frame) -> Segmentation:
        """A noisy softmax of the truth image."""
        if frame.truth_classes is None:
            raise SegmentationError("noisy: this frame carries no ground-truth segmentation")
        cfg, rng = self.cfg, self.rng
        frac = block_fractions(frame.truth_classes, self.downsample, conservative_dynamic=False)
        C, h, w = frac.shape
        person = frac[Cls.PERSON] > 0
        labels = frac.argmax(axis=0)
        if person.any():
            # the scene under each person: the most common other class around it
            others = frac.copy()
            others[Cls.PERSON] = 0.0
            ground = cv2.blur(others.transpose(1, 2, 0), (5, 5)).argmax(axis=-1)
            labels = np.where(person, ground, labels)
        # blob confusions: a region takes its confusion partner's label
        n_conf = rng.poisson(cfg.noise_confusion_rate)
        for _ in range(int(n_conf)):
            cy, cx = rng.integers(0, h), rng.integers(0, w)
            r = int(rng.integers(3, 12))
            yy, xx = np.ogrid[:h, :w]
            m = (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r
            labels = np.where(m, self._partner[labels], labels)
        # soft scores: the winner gets `peak`, the rest goes to its partner but for a floor
        # shared by every other class
        peak = np.float32(cfg.noise_peak)
        other = np.float32(cfg.noise_floor / (C - 2))
        rest = np.float32(1.0 - cfg.noise_peak - cfg.noise_floor)
        probs = np.full((C, h, w), other, dtype=np.float32)
        rr, cc = np.indices((h, w))
        probs[labels, rr, cc] = peak
        probs[self._partner[labels], rr, cc] += rest
        if cfg.noise_blur_px > 0:
            blurred = cv2.GaussianBlur(probs.transpose(1, 2, 0), (0, 0), cfg.noise_blur_px)
            probs = np.ascontiguousarray(blurred.transpose(2, 0, 1))
        # people: detected with the peak score unless missed in this frame
        if person.any():
            n_lab, comp = cv2.connectedComponents(person.astype(np.uint8), connectivity=8)
            keep = np.asarray(rng.random(n_lab) >= cfg.noise_missed_person_rate)
            keep[0] = False
            seen = keep[comp]
            if seen.any():
                probs[:, seen] = other
                probs[Cls.PERSON, seen] = peak
        # false person blobs
        for _ in range(int(rng.poisson(cfg.noise_false_person_rate))):
            by, bx = int(rng.integers(0, h)), int(rng.integers(0, w))
            s = int(rng.integers(1, 3))
            probs[:, by : by + s, bx : bx + s] = other
            probs[Cls.PERSON, by : by + s, bx : bx + s] = peak
        probs /= probs.sum(axis=0, keepdims=True)
        return Segmentation(probs, frame.camera.resized(w, h))
