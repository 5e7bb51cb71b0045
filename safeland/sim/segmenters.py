"""The simulator's noisy truth model, which exercises the Bayesian filter.

`NoisySegmenter` adds what a real network gets wrong: soft scores, blurred class boundaries,
blobs confused with a similar class, false person blobs and missed people,
at the rates of `SimConfig`.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

import cv2
import numpy as np
import numpy.typing as npt

from safeland.core.classes import NUM_CLASSES, Cls
from safeland.core.config import SimConfig
from safeland.core.errors import SegmentationError
from safeland.core.segmenter import Segmentation
from safeland.segmentation.truth import one_hot_downsample
from safeland.sim import _noise_kernels

if TYPE_CHECKING:
    from safeland.core.camera import PinholeCamera
    from safeland.core.pipeline import Frame

__all__ = ["NoisySegmenter", "block_fractions"]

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


#: unsigned word of n ids
_WORDS = {1: np.uint8, 2: np.uint16, 4: np.uint32, 8: np.uint64}


@lru_cache(maxsize=8)
def _block_index(H: int, W: int, f: int) -> npt.NDArray[np.int32]:
    """Flat index of each pixel's f x f block in the (h, w) output."""
    h, w = H // f, W // f
    rows = (np.arange(h * f) // f)[:, None] * w
    cols = (np.arange(w * f) // f)[None, :]
    return np.ascontiguousarray((rows + cols).astype(np.int32))


def block_fractions(
    class_ids: npt.NDArray[np.uint8],
    factor: int,
    *,
    conservative_dynamic: bool = True,
    layout: str = "chw",
) -> npt.NDArray[np.float32]:
    """Class ids (H, W) -> class fractions (C, H//f, W//f); ids >= 20 count for nothing.

    One `bincount` over `class * h*w + block` ("chw", class-major) or `block * (C+1) + class`
    ("hwc", (H//f, W//f, C), for image filters).
    """
    ids = np.asarray(class_ids)
    if ids.ndim != 2:
        raise SegmentationError(f"truth: expected a (H, W) class-id image, got shape {ids.shape}")
    H, W = ids.shape
    h, w = H // factor, W // factor
    if h == 0 or w == 0:
        raise SegmentationError(f"truth: image {W}x{H} too small for 1/{factor}")
    ids = ids[: h * factor, : w * factor]
    if layout == "hwc":
        if conservative_dynamic:
            raise SegmentationError("block_fractions: the conservative rule needs layout 'chw'")
        cls = np.minimum(np.arange(256, dtype=np.int64), NUM_CLASSES)  # spill bin C
        key = _block_index(H, W, factor).astype(np.int64) * (NUM_CLASSES + 1)
        key += cls[ids]
        counts = np.bincount(key.ravel(), minlength=(NUM_CLASSES + 1) * h * w)
        hwc = counts.reshape(h, w, NUM_CLASSES + 1)[..., :NUM_CLASSES].astype(np.float32)
        hwc *= np.float32(1.0 / (factor * factor))
        return hwc
    # class-major fractions are the core truth segmenter's (compiled) job
    return one_hot_downsample(ids, factor, conservative_dynamic=conservative_dynamic)


def _label_people_ground(
    frac: npt.NDArray[np.float32], person: npt.NDArray[np.bool_], labels: npt.NDArray[np.intp]
) -> None:
    """Person pixels take the scene under them: the most common other class in a 5 x 5 box."""
    if not person.any():  # most frames: nothing to relabel
        return
    if min(frac.shape[1:]) >= 5:  # the window fits: the kernel, at the person pixels only
        _noise_kernels.label_people_ground(frac, int(Cls.PERSON), labels)
    else:  # a tiny image: OpenCV's own border rules
        others = np.ascontiguousarray(frac.transpose(1, 2, 0))
        others[..., Cls.PERSON] = 0.0
        ground = cv2.blur(others, (5, 5)).argmax(axis=-1)
        labels[person] = ground[person]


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
        self._tpl: tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]] | None = None
        #: per (h, w): `_blurred_constants` (None: blur all planes)
        self._constants: dict[tuple[int, int], npt.NDArray[np.float32] | None] = {}
        self._scratch = np.empty(0, dtype=np.float32)  # the scores and their blur, reused
        self._last_camera: tuple[PinholeCamera, PinholeCamera] | None = None  # full, resized

    def _templates(self) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        """Per-label score vectors (C, C) and the person detection vector (C,), rows sum to 1."""
        cfg, C = self.cfg, NUM_CLASSES
        other = cfg.noise_floor / (C - 2)
        T = np.full((C, C), other, dtype=np.float64)
        idx = np.arange(C)
        T[idx, idx] = cfg.noise_peak
        T[idx, self._partner] += 1.0 - cfg.noise_peak - cfg.noise_floor
        T /= T.sum(axis=1, keepdims=True)
        P = np.full(C, other, dtype=np.float64)
        P[Cls.PERSON] = cfg.noise_peak
        P /= P.sum()
        return T.astype(np.float32), P.astype(np.float32)

    def _labels(
        self, class_ids: npt.NDArray[np.uint8]
    ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.bool_]]:
        """The truth label of each output pixel (its block's most common class; a person's the
        ground under them) and where a person is."""
        f = self.downsample
        ids = np.asarray(class_ids)
        h, w = (ids.shape[0] // f, ids.shape[1] // f) if ids.ndim == 2 else (0, 0)
        if min(h, w) >= 5 and f & (f - 1) == 0 and ids.dtype == np.uint8:
            # straight from the ids: the same labels as below without the 20 fraction planes
            labels = np.empty((h, w), dtype=np.intp)
            person = np.empty((h, w), dtype=np.bool_)
            ids = np.ascontiguousarray(ids[: h * f, : w * f])
            per_word = min(f, 8)  # ids per machine word the kernel compares at once
            words = ids.view(_WORDS[per_word])
            rep = np.uint64(((1 << (8 * per_word)) - 1) // 255)  # 0x0101...
            _noise_kernels.block_labels(
                ids, words, f, f // per_word, rep, NUM_CLASSES, int(Cls.PERSON), labels, person
            )
            return labels, person
        # class-major from the compiled kernel (4x faster than the hwc bincount; same numbers)
        frac = block_fractions(ids, f, conservative_dynamic=False)
        person = frac[Cls.PERSON] > 0
        labels = np.empty(frac.shape[1:], dtype=np.intp)
        _noise_kernels.argmax_chw(frac, labels)  # frac.argmax(axis=0), 2.5x faster
        _label_people_ground(frac, person, labels)
        return labels, person

    def segment(self, frame: Frame) -> Segmentation:
        """A noisy softmax of the truth image."""
        if frame.truth_classes is None:
            raise SegmentationError("noisy: this frame carries no ground-truth segmentation")
        cfg, rng = self.cfg, self.rng
        if self._tpl is None:
            self._tpl = self._templates()
        T, P = self._tpl
        labels, person = self._labels(frame.truth_classes)
        h, w = labels.shape
        C = NUM_CLASSES
        # blob confusions: a region takes its confusion partner's label
        for _ in range(int(rng.poisson(cfg.noise_confusion_rate))):
            cy, cx = rng.integers(0, h), rng.integers(0, w)
            r = int(rng.integers(3, 12))
            yy, xx = np.ogrid[:h, :w]
            m = (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r
            labels = np.where(m, self._partner[labels], labels)
        # soft scores: the winner gets `peak`, most of the rest its partner, a floor the others;
        # blurred class boundaries (rows still sum to 1)
        scores, src_of, fill = self._blurred_scores(T, labels)
        # people: detected with the peak score unless missed in this frame; the scores are P
        # where shown[comp]
        if person.any():
            n_lab, comp = cv2.connectedComponents(person.view(np.uint8), connectivity=8)
            shown = np.asarray(rng.random(n_lab) >= cfg.noise_missed_person_rate)
            shown[0] = False
        else:
            n_lab, comp, shown = 1, np.zeros((h, w), dtype=np.int32), np.zeros(1, dtype=np.bool_)
        # false person blobs: one more label
        for _ in range(int(rng.poisson(cfg.noise_false_person_rate))):
            by, bx = int(rng.integers(0, h)), int(rng.integers(0, w))
            sz = int(rng.integers(1, 3))
            if shown.size == n_lab:
                shown = np.append(shown, True)
            comp[by : by + sz, bx : bx + sz] = n_lab
        out = np.empty((C, h, w), dtype=np.float32)
        _noise_kernels.scatter_planes(scores, src_of, fill, comp, shown, P, out)
        return Segmentation(out, self._resized(frame.camera, w, h))

    def _resized(self, camera: PinholeCamera, w: int, h: int) -> PinholeCamera:
        """`camera.resized(w, h)`, kept for the next frame of the same (immutable) camera."""
        last = self._last_camera
        if last is None or last[0] is not camera or last[1].width_px != w or last[1].height_px != h:
            last = self._last_camera = (camera, camera.resized(w, h))
        return last[1]

    def _blurred_scores(
        self, T: npt.NDArray[np.float32], labels: npt.NDArray[np.intp]
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.intp], npt.NDArray[np.float32]]:
        """`cv2.GaussianBlur(T[labels], (0, 0), noise_blur_px)` (h, w, C) as planes: (h, w, n)
        scores, the plane of each class among them (src_of, -1: none) and the value all over
        the classes not among them (fill, (C,)). The scores are scratch memory of this
        segmenter, good until its next call.

        A class's plane is one value all over where all labels in the frame score it the same
        (about half the planes); its blur is that value's blur (`_blurred_constants`). Only the
        others go through the filter, which gives each value the same sums whatever the plane
        count where `_blurred_constants` found so on this image size.
        """
        h, w = labels.shape
        C = NUM_CLASSES
        sigma = self.cfg.noise_blur_px
        src_of = np.empty(C, dtype=np.intp)
        blurred_constants = self._blurred_constants(h, w) if sigma > 0 else None
        if blurred_constants is None:  # every plane through the filter (or none blurred)
            src_of[:] = np.arange(C)
            table, fill = T, T[0]
        else:
            n = _noise_kernels.active_channels(T, labels, src_of)
            # the varying planes, then constant ones (unused) to a plane count that was checked
            cols = np.argsort(src_of < 0, kind="stable")[: _padded(n, w, C)]
            table = np.ascontiguousarray(T[:, cols])
            fill = blurred_constants[labels[0, 0]]  # every label present scores them alike
        n = table.shape[1]
        size = h * w * n
        if self._scratch.size < 2 * size:
            self._scratch = np.empty(2 * size, dtype=np.float32)
        scores: np.ndarray = self._scratch[:size].reshape(h, w, n)
        _noise_kernels.take_rows(table, labels, scores)  # T[labels], 2x faster
        if sigma > 0 and n > 0:
            blurred = self._scratch[size : 2 * size].reshape(h, w, n)
            scores = cv2.GaussianBlur(scores, (0, 0), sigma, dst=blurred).reshape(h, w, n)
        return scores, src_of, fill

    def _blurred_constants(self, h: int, w: int) -> npt.NDArray[np.float32] | None:
        """The blur of an image of one score all over, for each score of the templates (C, C),
        or None where blurring only some planes could differ from blurring all of them.

        OpenCV filters the (h, w, C) image as rows of w*C floats, each output from its own
        window by the same sums in SIMD lanes, save a tail of each row shorter than the lanes,
        which may take other arithmetic. With w a multiple of 8 and w times the plane count a
        multiple of 32 (`_padded`) there is no tail. That is checked once per image size on
        random scores: the blur of the first n planes (each padded count) equals those planes
        of the full blur, and a constant plane blurs to the value of the constant image's blur.
        """
        key = (h, w)
        if key not in self._constants:
            self._constants[key] = self._check_blurred_constants(h, w)
        return self._constants[key]

    def _check_blurred_constants(self, h: int, w: int) -> npt.NDArray[np.float32] | None:
        """`_blurred_constants`, computed and checked."""
        C, sigma = NUM_CLASSES, self.cfg.noise_blur_px
        T = self._templates()[0]
        values = np.unique(T)
        if w % 8 != 0 or values.size > C:
            return None
        const = np.empty((h, w, _padded(values.size, w, C)), dtype=np.float32)
        const[...] = np.resize(values, const.shape[-1])
        blurred = cv2.GaussianBlur(const, (0, 0), sigma).reshape(const.shape)
        if not np.array_equal(blurred, np.broadcast_to(blurred[:1, :1], blurred.shape)):
            return None
        g = blurred[0, 0, : values.size]
        x = np.random.default_rng(0).random((h, w, C), dtype=np.float32)
        x[..., C - values.size :] = values  # constant planes among random ones
        full = cv2.GaussianBlur(x, (0, 0), sigma).reshape(h, w, C)
        if not np.array_equal(full[..., C - values.size :], np.broadcast_to(g, (h, w, g.size))):
            return None
        for n in sorted({_padded(k, w, C) for k in range(1, C + 1)}):
            part = cv2.GaussianBlur(np.ascontiguousarray(x[..., :n]), (0, 0), sigma)
            if not np.array_equal(part.reshape(h, w, n), full[..., :n]):
                return None
        return np.ascontiguousarray(g[np.searchsorted(values, T)])


def _padded(n: int, w: int, limit: int) -> int:
    """n planes rounded up so that w * planes is a multiple of 32 (floats: no SIMD tail), at
    most `limit`."""
    step = 32 // math.gcd(w, 32)
    return min(-(-n // step) * step, limit)
