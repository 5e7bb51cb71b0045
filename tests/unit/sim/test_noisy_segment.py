"""The noisy segmenter's fast scores equal the plain numpy + OpenCV computation bit for bit."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from safeland.core.camera import PinholeCamera
from safeland.core.classes import NUM_CLASSES, Cls
from safeland.core.config import SimConfig
from safeland.core.geometry import T_body_cam_nadir, make_T
from safeland.core.pipeline import Frame
from safeland.sim import _noise_kernels
from safeland.sim.render import render_classes
from safeland.sim.segmenters import NoisySegmenter
from safeland.sim.world import World


def _reference(seg: NoisySegmenter, frame: Frame) -> np.ndarray:
    """`NoisySegmenter.segment` as plain array code: the (h, w, C) scores `T[labels]`, the
    20-plane Gaussian blur, the person assignments, then the (C, h, w) copy."""
    assert frame.truth_classes is not None
    cfg, rng = seg.cfg, seg.rng
    T, P = seg._templates()
    labels, person = seg._labels(frame.truth_classes)
    h, w = labels.shape
    for _ in range(int(rng.poisson(cfg.noise_confusion_rate))):
        cy, cx = rng.integers(0, h), rng.integers(0, w)
        r = int(rng.integers(3, 12))
        yy, xx = np.ogrid[:h, :w]
        m = (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r
        labels = np.where(m, seg._partner[labels], labels)
    probs: np.ndarray = T[labels]
    if cfg.noise_blur_px > 0:
        probs = cv2.GaussianBlur(probs, (0, 0), cfg.noise_blur_px)
    if person.any():
        n_lab, comp = cv2.connectedComponents(person.astype(np.uint8), connectivity=8)
        keep = rng.random(n_lab) >= cfg.noise_missed_person_rate
        keep[0] = False
        seen = keep[np.asarray(comp, dtype=np.intp)]
        if seen.any():
            probs[seen] = P
    for _ in range(int(rng.poisson(cfg.noise_false_person_rate))):
        by, bx = int(rng.integers(0, h)), int(rng.integers(0, w))
        sz = int(rng.integers(1, 3))
        probs[by : by + sz, bx : bx + sz] = P
    return np.ascontiguousarray(probs.transpose(2, 0, 1))


def _synthetic(rng: np.random.Generator, H: int, W: int) -> np.ndarray:
    """A few class regions, people blobs, unlabelled ids."""
    classes = rng.choice(NUM_CLASSES, size=int(rng.integers(1, 8)), replace=False)
    coarse = rng.choice(classes, size=(H // 16 + 1, W // 16 + 1)).astype(np.uint8)
    ids = np.kron(coarse, np.ones((16, 16), np.uint8))[:H, :W].copy()
    for _ in range(int(rng.integers(0, 6))):
        y, x = int(rng.integers(0, H - 6)), int(rng.integers(0, W - 6))
        ids[y : y + int(rng.integers(2, 7)), x : x + int(rng.integers(2, 7))] = Cls.PERSON
    m = rng.random((H, W)) < 0.01
    ids[m] = 255
    return ids


def _frames() -> list[Frame]:
    rng = np.random.default_rng(11)
    T = make_T(np.eye(3), (0.0, 0.0, 30.0))
    cam = PinholeCamera.from_hfov(640, 480, 60.0)
    world = World.generate(2, "urban", size_m=150.0)
    frames = []
    for i in range(3):  # rendered: people on real ground
        people = rng.uniform(-8.0, 8.0, size=(4 + i, 2))
        Ti = make_T(np.eye(3), (2.0 * i, -1.0 * i, 25.0 + 5 * i))
        truth = render_classes(world, cam, Ti @ T_body_cam_nadir(), people)
        frames.append(Frame(0, cam, Ti, 30.0, truth_classes=truth))
    for H, W in ((480, 640), (128, 96), (100, 132), (64, 64)):  # w of 24, 33 (no fast blur), 16
        small = PinholeCamera.from_hfov(W, H, 60.0)
        for _ in range(3):
            frames.append(Frame(0, small, T, 30.0, truth_classes=_synthetic(rng, H, W)))
    one = np.full((480, 640), Cls.GRASS, np.uint8)  # one class: no plane through the blur
    frames.append(Frame(0, cam, T, 30.0, truth_classes=one))
    return frames


@pytest.mark.parametrize(
    "cfg",
    [
        SimConfig(),
        SimConfig(
            noise_confusion_rate=1.0, noise_false_person_rate=3.0, noise_missed_person_rate=0.5
        ),
        SimConfig(noise_blur_px=0.0),
        SimConfig(noise_blur_px=1.7, noise_peak=0.6, noise_floor=0.2),
    ],
)
def test_segment_equals_the_plain_computation(cfg: SimConfig) -> None:
    frames = _frames()
    for seed in (0, 1):
        fast, ref = NoisySegmenter(cfg, seed=seed), NoisySegmenter(cfg, seed=seed)
        for _ in range(2):  # twice over: reused scratch, cached blur constants
            for i, f in enumerate(frames):
                seg = fast.segment(f)
                got, want = seg.probs, _reference(ref, f)
                assert seg.camera == f.camera.resized(want.shape[2], want.shape[1]), i
                assert got.dtype == np.float32 and got.flags.c_contiguous, i
                assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), i
        assert fast.rng.bit_generator.state == ref.rng.bit_generator.state


def test_blurred_constants_are_checked_per_image_size() -> None:
    seg = NoisySegmenter()
    T, _ = seg._templates()
    g = seg._blurred_constants(120, 160)
    assert g is not None and g.shape == T.shape and g.dtype == np.float32
    assert np.allclose(g, T, rtol=1e-5)  # a constant image blurs to (about) itself
    assert seg._blurred_constants(25, 33) is None  # a SIMD tail: every plane through the blur
    # the property it relies on, for this OpenCV: a plane subset blurs as in the full image
    x = np.random.default_rng(3).random((40, 48, NUM_CLASSES), dtype=np.float32)
    full = cv2.GaussianBlur(x, (0, 0), 0.8)
    for n in (2, 5, 10, 13, 20):
        part = cv2.GaussianBlur(np.ascontiguousarray(x[..., :n]), (0, 0), 0.8)
        assert np.array_equal(part.reshape(40, 48, n), full[..., :n])


def test_kernels_equal_numpy() -> None:
    rng = np.random.default_rng(5)
    T, P = NoisySegmenter()._templates()
    for _ in range(20):
        h, w = int(rng.integers(1, 40)), int(rng.integers(1, 40))
        labels = rng.choice(rng.choice(NUM_CLASSES, 3), size=(h, w)).astype(np.intp)
        src_of = np.empty(NUM_CLASSES, np.intp)
        n = _noise_kernels.active_channels(T, labels, src_of)
        sub = T[np.unique(labels)]
        varying = (sub != sub[0]).any(axis=0)
        assert n == varying.sum()
        assert np.array_equal(src_of, np.where(varying, np.cumsum(varying) - 1, -1))
        src = rng.random((h, w, n + 2), dtype=np.float32)
        fill = rng.random(NUM_CLASSES, dtype=np.float32)
        comp = rng.integers(0, 4, size=(h, w)).astype(np.int32)
        shown = rng.random(4) < 0.5
        mark = shown[comp]
        out = np.empty((NUM_CLASSES, h, w), np.float32)
        _noise_kernels.scatter_planes(src, src_of, fill, comp, shown, P, out)
        want = np.broadcast_to(fill[:, None, None], out.shape).copy()
        want[varying] = src[..., :n].transpose(2, 0, 1)
        want[:, mark] = P[:, None]
        assert np.array_equal(out, want)


@pytest.mark.parametrize("factor", [8, 16])
def test_wide_blocks_label_as_the_fractions_path(factor: int) -> None:
    rng = np.random.default_rng(factor)
    seg = NoisySegmenter(downsample=factor)
    for _ in range(20):
        H, W = (int(v) for v in rng.integers(5 * factor, 12 * factor, size=2))
        ids = _synthetic(rng, H, W)
        ids[rng.random((H, W)) < 0.05] = rng.integers(0, NUM_CLASSES)
        labels, person = seg._labels(ids)
        frac = np.asarray(
            [ids[: H // factor * factor, : W // factor * factor] == k for k in range(NUM_CLASSES)]
        )
        frac = frac.reshape(NUM_CLASSES, H // factor, factor, W // factor, factor).sum(axis=(2, 4))
        assert np.array_equal(person, frac[Cls.PERSON] > 0)
        assert np.array_equal(labels[~person], frac.argmax(axis=0)[~person])
