"""`GroundMap._classify` reads only the box of cells fused since they were last cleared; it must
give, bit for bit, what the whole-map kernel gives, through re-centring in every direction."""

from __future__ import annotations

import numpy as np
import pytest

from safeland.core import _kernels
from safeland.core.camera import PinholeCamera
from safeland.core.classes import NUM_CLASSES, UNKNOWN, Cls
from safeland.core.config import FusionConfig, MapConfig
from safeland.core.geometry import T_body_cam_nadir, make_T
from safeland.core.mapping import GroundMap, Observation


def whole_map(g: GroundMap) -> tuple[np.ndarray, np.ndarray]:
    """The classification over the whole map (the kernel `_classify` ran before the box)."""
    i0, j0 = g.origin_ij or (0, 0)
    out_cls = np.empty((g.n, g.n), dtype=np.uint8)
    out_obs = np.empty((g.n, g.n), dtype=bool)
    idx = np.arange(g.n)
    _kernels.classify_unroll(
        g._best,
        g._best_cls,
        g._person,
        g._last_obs,
        g._observed,
        (j0 + idx) % g.n,
        (i0 + idx) % g.n,
        g.frame_index,
        g.fusion_cfg.alpha,
        g.map_cfg.evidence_threshold,
        out_cls,
        out_obs,
    )
    return out_cls, out_obs


def random_obs(rng: np.random.Generator, x: float, y: float, agl: float) -> Observation:
    w, h = 24, 18
    cam = PinholeCamera.from_hfov(w, h, 60.0)
    logits = rng.normal(size=(NUM_CLASSES, h, w)).astype(np.float32) * 3.0
    logits[Cls.PERSON] += rng.choice([-4.0, 4.0], size=(h, w)).astype(np.float32)
    p = np.exp(logits - logits.max(axis=0))
    probs = (p / p.sum(axis=0)).astype(np.float32)
    yaw = rng.uniform(-np.pi, np.pi)
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0, 0, 1]])
    T = make_T(R, [x, y, agl]) @ T_body_cam_nadir()
    return Observation(probs, cam, T, 0.0, agl)


@pytest.mark.parametrize(
    ("seed", "alpha", "threshold"),
    [(0, 0.1, 0.25), (1, 1.0, 0.25), (2, 0.3, 0.05), (3, 0.02, 1e-6), (4, 0.1, 1.0)],
)
def test_snapshot_equals_whole_map_kernel_through_re_centring(seed, alpha, threshold):
    rng = np.random.default_rng(seed)
    g = GroundMap(
        MapConfig(size_m=12.0, cell_m=0.5, evidence_threshold=threshold), FusionConfig(alpha=alpha)
    )
    x = y = 0.0
    covered = []
    for t in range(160):
        kind = rng.integers(0, 10)
        if kind == 0:  # a jump past the whole map: every cell leaves, all enter cleared
            x += rng.choice([-1.0, 1.0]) * rng.uniform(12.0, 30.0)
        elif kind == 1:
            y += rng.choice([-1.0, 1.0]) * rng.uniform(6.0, 14.0)
        else:
            x += rng.uniform(-1.5, 1.5)
            y += rng.uniform(-1.5, 1.5)
        agl = rng.uniform(2.0, 14.0)
        g.update(random_obs(rng, x + rng.uniform(-3, 3), y + rng.uniform(-3, 3), agl), (x, y), t)
        want_cls, want_obs = whole_map(g)
        snap = g.snapshot()
        assert snap.classes.tobytes() == want_cls.tobytes(), t
        assert snap.observed.tobytes() == want_obs.tobytes(), t
        assert np.array_equal(g.classes(), want_cls), t
        if g._evidence is not None:
            i_lo, i_hi, j_lo, j_hi = g._evidence
            covered.append((i_hi - i_lo) * (j_hi - j_lo) / g.n**2)
    assert min(covered) < 1.0  # the box did leave cells out


def test_snapshot_before_any_update_is_unknown():
    g = GroundMap(MapConfig(size_m=12.0, cell_m=0.5), FusionConfig())
    snap = g.snapshot()
    assert (snap.classes == UNKNOWN).all() and not snap.observed.any()
    want_cls, want_obs = whole_map(g)
    assert np.array_equal(snap.classes, want_cls) and np.array_equal(snap.observed, want_obs)
