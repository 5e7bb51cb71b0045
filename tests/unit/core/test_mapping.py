"""Ground map: registration, the fusion rules one by one, invariants, and the compiled map held to
the literal (eager) docs/method.md §4 reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeland.core.camera import PinholeCamera
from safeland.core.classes import DEFAULT_SAFE_CLASSES, NUM_CLASSES, UNKNOWN, Cls
from safeland.core.config import FusionConfig, MapConfig
from safeland.core.errors import InvalidInputError
from safeland.core.geometry import T_body_cam_nadir, ground_to_pixels, make_T
from safeland.core.mapping import (
    GroundMap,
    Observation,
    decay_unobserved,
    filtered_classes,
    fuse_observed,
)
from safeland.core.spots import check_zone

ALPHA = 0.1
C = NUM_CLASSES


def one_hot(cls: int, value: float = 1.0) -> np.ndarray:
    v = np.zeros(C, dtype=np.float32)
    v[cls] = value
    return v


def constant_obs(vec: np.ndarray, *, x=0.0, y=0.0, agl=10.0, w=32, h=24) -> Observation:
    cam = PinholeCamera.from_hfov(w, h, 60.0)
    probs = np.broadcast_to(np.asarray(vec, np.float32)[:, None, None], (C, h, w)).copy()
    T = make_T(np.eye(3), [x, y, agl]) @ T_body_cam_nadir()
    return Observation(probs, cam, T, 0.0, agl)


# -- the pure rules --------------------------------------------------------------------------


def test_person_likelihood_forced_to_one():
    prior = np.full(C, 1.0 / C, np.float32)
    L = np.full(C, 0.04, np.float32)
    L[Cls.PERSON] = 0.2  # argmax, but weak
    L[Cls.GRASS] = 0.19
    literal = fuse_observed(prior, L, alpha=ALPHA, person_rule="literal", prior_floor=0.0)
    Lf = L.copy()
    Lf[Cls.PERSON] = 1.0
    expected = ALPHA * prior + (1 - ALPHA) * Lf * prior / (Lf * prior).sum()
    np.testing.assert_allclose(literal, expected, rtol=1e-5)
    certain = fuse_observed(prior, L, alpha=ALPHA, prior_floor=0.0)
    np.testing.assert_allclose(
        certain, ALPHA * prior + (1 - ALPHA) * one_hot(Cls.PERSON), rtol=1e-5
    )
    off = fuse_observed(prior, L, alpha=ALPHA, person_rule="off", prior_floor=0.0)
    assert certain[Cls.PERSON] > literal[Cls.PERSON] > off[Cls.PERSON]
    # not the argmax: the rule does not fire
    L2 = L.copy()
    L2[Cls.GRASS] = 0.3
    np.testing.assert_allclose(
        fuse_observed(prior, L2, alpha=ALPHA, prior_floor=0.0),
        fuse_observed(prior, L2, alpha=ALPHA, person_rule="off", prior_floor=0.0),
    )


def test_normalisation_and_ema():
    prior = np.zeros(C, np.float32)
    prior[Cls.GRASS], prior[Cls.ROAD] = 0.6, 0.2
    L = np.zeros(C, np.float32)
    L[Cls.GRASS], L[Cls.ROAD] = 0.5, 0.5
    out = fuse_observed(prior, L, alpha=ALPHA, prior_floor=0.0)
    Q = prior / prior.sum()
    P = L * Q / (L * Q).sum()
    np.testing.assert_allclose(out, ALPHA * prior + (1 - ALPHA) * P, rtol=1e-6)
    assert out.sum() <= 1.0 + 1e-6


def test_unobserved_cell_reaches_zero_after_one_over_alpha_frames():
    M = one_hot(Cls.GRASS, 1.0)
    for i in range(10):
        M = decay_unobserved(M, alpha=ALPHA)
        if i < 9:
            assert M[Cls.GRASS] > 0
    assert M[Cls.GRASS] == 0.0


def test_unobserved_person_keeps_its_value():
    M = one_hot(Cls.PERSON, 0.9)
    M[Cls.GRASS] = 0.05
    for _ in range(30):
        M = decay_unobserved(M, alpha=ALPHA)
    assert M[Cls.PERSON] == pytest.approx(0.9)
    assert filtered_classes(M[None], threshold=0.25)[0] == Cls.PERSON


def test_residual_person_becomes_unknown_never_person():
    M = one_hot(Cls.GRASS, 0.95)
    M[Cls.PERSON] = 1e-4
    assert filtered_classes(M[None], threshold=0.25)[0] == Cls.GRASS
    for _ in range(12):
        M = decay_unobserved(M, alpha=ALPHA)
    assert filtered_classes(M[None], threshold=0.25)[0] == UNKNOWN


def test_observing_grass_over_a_person_lets_grass_win():
    M = one_hot(Cls.PERSON, 0.9)
    L = one_hot(Cls.GRASS, 0.9)
    L[Cls.ROAD] = 0.1
    frames = 0
    while filtered_classes(M[None], threshold=0.25)[0] != Cls.GRASS:
        M = fuse_observed(M, L, alpha=ALPHA)
        frames += 1
        assert frames < 5
    assert frames <= 3
    # a hard (one-hot) observation flips it in one frame
    M2 = fuse_observed(one_hot(Cls.PERSON, 0.9), one_hot(Cls.GRASS), alpha=ALPHA)
    assert filtered_classes(M2[None], threshold=0.25)[0] == Cls.GRASS


def test_a_person_walking_onto_confident_grass_is_seen_at_once():
    M = one_hot(Cls.GRASS, 0.99)
    L = one_hot(Cls.PERSON, 0.6)
    L[Cls.GRASS] = 0.4
    seen = fuse_observed(M, L, alpha=ALPHA)
    assert filtered_classes(seen[None], threshold=0.25)[0] == Cls.PERSON
    # the literal rule is outvoted by the confident prior: why "certain" is the default
    lit = fuse_observed(M, L, alpha=ALPHA, person_rule="literal")
    assert filtered_classes(lit[None], threshold=0.25)[0] == Cls.GRASS


softmaxes = st.lists(st.floats(0, 1, allow_nan=False), min_size=C, max_size=C).map(
    lambda v: np.asarray(v, np.float32)
)


@settings(max_examples=200, deadline=None)
@given(prior=softmaxes, L=softmaxes, alpha=st.floats(0.01, 1.0), floor=st.floats(0, 0.5))
def test_fusion_invariants(prior, L, alpha, floor):
    s = prior.sum()
    if s > 1:
        prior = prior / s
    out = fuse_observed(prior, L, alpha=alpha, prior_floor=floor)
    assert np.all(np.isfinite(out))
    assert np.all(out >= 0) and np.all(out <= 1)
    assert out.sum() <= 1.0 + 1e-5
    dec = decay_unobserved(out, alpha=alpha)
    assert np.all(dec >= 0) and dec[Cls.PERSON] == out[Cls.PERSON]


def test_all_zero_and_nan_softmax_give_no_nan():
    prior = one_hot(Cls.GRASS, 0.5)
    for L in (np.zeros(C, np.float32), np.full(C, np.nan, np.float32)):
        out = fuse_observed(prior, L, alpha=ALPHA)
        assert np.all(np.isfinite(out))
        np.testing.assert_allclose(out, ALPHA * prior, atol=1e-7)


# -- the map ---------------------------------------------------------------------------------


def small_map(size_m=20.0, cell_m=0.5):
    return GroundMap(MapConfig(size_m=size_m, cell_m=cell_m), FusionConfig(alpha=ALPHA))


def test_registration_shifts_by_exact_whole_cells_and_entering_cells_are_unknown():
    g = small_map()
    g.update(constant_obs(one_hot(Cls.GRASS), agl=30.0), (0.0, 0.0), 0)  # sees the whole map
    before = g.classes().copy()
    assert (before == Cls.GRASS).all()
    k = 3
    g.frame_index += 1
    shift = g.register(k * 0.5, -2 * 0.5)
    assert shift == (k, -2)
    after = g.classes()
    # content moved k columns left (east move) and 2 rows up (south move): exact, no blur
    np.testing.assert_array_equal(after[2:, :-k], before[:-2, k:])
    assert (after[:, -k:] == UNKNOWN).all() and (after[:2, :] == UNKNOWN).all()
    assert g.origin_ij == g.origin_for(1.5, -1.0)


def test_update_rejects_bad_softmax_shape():
    cam = PinholeCamera.from_hfov(32, 24, 60.0)
    T = make_T(np.eye(3), [0, 0, 10]) @ T_body_cam_nadir()
    with pytest.raises(InvalidInputError, match="softmax"):
        Observation(np.zeros((19, 24, 32), np.float32), cam, T, 0.0, 10.0)
    with pytest.raises(InvalidInputError, match="softmax"):
        Observation(np.zeros((C, 12, 16), np.float32), cam, T, 0.0, 10.0)
    with pytest.raises(InvalidInputError, match="agl"):
        Observation(np.zeros((C, 24, 32), np.float32), cam, T, 0.0, 0.0)


def test_cells_land_where_the_camera_saw_them():
    """A blob at a known pixel appears in the map at the ground point of that pixel."""
    cam = PinholeCamera.from_hfov(64, 48, 60.0)
    probs = np.zeros((C, 48, 64), np.float32)
    probs[Cls.GRASS] = 1.0
    probs[:, 5:9, 50:54] = 0.0
    probs[Cls.ROOF, 5:9, 50:54] = 1.0
    T = make_T(np.eye(3), [3.0, 2.0, 12.0]) @ T_body_cam_nadir()
    g = small_map(40.0, 0.25)
    g.update(Observation(probs, cam, T, 0.0, 12.0), (3.0, 2.0), 0)
    snap = g.snapshot()
    rows, cols = np.nonzero(snap.classes == Cls.ROOF)
    assert rows.size > 0
    xs = [snap.center_of(r, c) for r, c in zip(rows, cols)]
    pts = np.array([[x, y, 0.0] for x, y in xs])
    uv, front = ground_to_pixels(cam, np.linalg.inv(T), pts)
    assert front.all()
    assert np.all((np.rint(uv[:, 0]) >= 50) & (np.rint(uv[:, 0]) < 54))
    assert np.all((np.rint(uv[:, 1]) >= 5) & (np.rint(uv[:, 1]) < 9))


class EagerReference:
    """docs/method.md §4 written literally: a dense map in map coordinates, shifted by copying,
    every unobserved cell decayed every frame."""

    def __init__(self, n: int, dtype=np.float32):
        self.n = n
        self.dtype = dtype
        self.M = np.zeros((n, n, C), dtype)
        self.origin = None

    def step(self, origin, observed, L):
        if self.origin is not None:
            di, dj = origin[0] - self.origin[0], origin[1] - self.origin[1]
            new = np.zeros_like(self.M)
            n = self.n
            src_r = slice(max(dj, 0), min(n + dj, n))
            dst_r = slice(max(-dj, 0), min(n - dj, n))
            src_c = slice(max(di, 0), min(n + di, n))
            dst_c = slice(max(-di, 0), min(n - di, n))
            if abs(di) < n and abs(dj) < n:
                new[dst_r, dst_c] = self.M[src_r, src_c]
            self.M = new
        self.origin = origin
        obs = observed
        d = self.dtype
        self.M[~obs] = decay_unobserved(self.M[~obs], alpha=ALPHA, dtype=d)
        self.M[obs] = fuse_observed(
            self.M[obs], np.broadcast_to(L, (obs.sum(), C)), alpha=ALPHA, dtype=d
        )


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(
        st.tuples(
            st.integers(-4, 4),
            st.integers(-4, 4),
            st.floats(3.0, 12.0),
            softmaxes,
        ),
        min_size=1,
        max_size=14,
    )
)
def test_compiled_map_equals_the_eager_reference(steps):
    g = small_map(10.0, 0.5)
    ref = EagerReference(g.n, np.float64)  # the literal rule, exact but for float64 rounding
    ref32 = EagerReference(g.n)  # the same in float32: how far rounding alone moves it
    x = y = 0.0
    for t, (dx, dy, agl, L) in enumerate(steps):
        x += dx * 0.5
        y += dy * 0.5
        g.update(constant_obs(L, x=x, y=y, agl=agl), (x, y), t)
        snap = g.snapshot()
        ref.step(g.origin_ij, snap.observed, L)
        ref32.step(g.origin_ij, snap.observed, L)
        # the compiled map is float32 in another order (the lazy decay subtracts alpha * k once,
        # the reference alpha k times). Where a value sits just above alpha * k the decay
        # cancels most of it and the next update normalises what is left, so one float32
        # rounding grows a thousandfold: the literal rule itself in float32 (ref32) moves as
        # far there. The map must be as close to exact as that, within a factor 8; elsewhere
        # atol / rtol hold (a wrong rule is off by far more than either)
        rounding = np.abs(ref32.M - ref.M)
        err = np.abs(g.probabilities() - ref.M)
        tol = 2e-5 + 1e-4 * np.abs(ref.M) + 8.0 * rounding
        assert (err <= tol).all(), (t, np.argwhere(err > tol)[:3], err.max())
    expected = filtered_classes(ref.M, threshold=0.25)
    got = g.classes()
    # classes agree wherever the decision is not a floating-point tie
    srt = np.sort(ref.M, axis=-1)
    margin = np.minimum(srt[..., -1] - srt[..., -2], np.abs(srt[..., -1] - 0.25))
    clear = margin > 1e-4 + 16.0 * rounding.max(axis=-1)
    np.testing.assert_array_equal(got[clear], expected[clear])


def test_nothing_farther_than_max_range_m_from_below_the_camera_is_mapped():
    """`map.max_range_m` trims a high view to a disc; without it the whole footprint is mapped."""
    obs = constant_obs(one_hot(Cls.GRASS), x=0.3, y=-0.2, agl=40.0, w=64, h=48)  # 46 x 35 m

    def observed_radii(max_range_m: float) -> np.ndarray:
        g = GroundMap(MapConfig(size_m=60.0, cell_m=0.5, max_range_m=max_range_m), FusionConfig())
        g.update(obs, (0.3, -0.2), 0)
        snap = g.snapshot()
        rows, cols = np.nonzero(snap.observed)
        xy = np.array([snap.center_of(r, c) for r, c in zip(rows, cols)])
        assert (snap.classes[rows, cols] == Cls.GRASS).all()
        return np.hypot(xy[:, 0] - 0.3, xy[:, 1] + 0.2)

    full, trimmed = observed_radii(float("inf")), observed_radii(15.0)
    assert full.max() > 25.0  # the corners of the footprint
    assert trimmed.max() <= 15.0 + 0.5
    # inside the disc the same cells as without the limit
    assert (full <= 14.0).sum() == (trimmed <= 14.0).sum()


def test_footprint_mask_matches_a_reference_projection():
    g = small_map(40.0, 0.25)
    obs = constant_obs(one_hot(Cls.GRASS), x=1.3, y=-0.7, agl=9.0, w=64, h=48)
    g.update(obs, (1.3, -0.7), 0)
    snap = g.snapshot()
    rr, cc = np.meshgrid(np.arange(g.n), np.arange(g.n), indexing="ij")
    xs = snap.origin_xy_m[0] + (cc + 0.5) * snap.cell_m
    ys = snap.origin_xy_m[1] + (rr + 0.5) * snap.cell_m
    pts = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    uv, front = ground_to_pixels(obs.camera, np.linalg.inv(obs.T_world_cam), pts)
    u, v = np.rint(uv[:, 0]), np.rint(uv[:, 1])
    inside = front & (u >= 0) & (u < 64) & (v >= 0) & (v < 48)
    agree = (inside.reshape(g.n, g.n) == snap.observed).mean()
    assert snap.observed.sum() > 100
    assert agree > 0.999


def test_the_map_follows_how_long_someone_has_stood_on_a_cell():
    cam = PinholeCamera.from_hfov(64, 48, 60.0)

    def frame(px: int | None, x: float = 0.0) -> Observation:
        probs = np.zeros((C, 48, 64), np.float32)
        probs[Cls.GRASS] = 1.0
        if px is not None:  # a person 4 x 4 px at columns px..px+3
            probs[:, 22:26, px : px + 4] = 0.0
            probs[Cls.PERSON, 22:26, px : px + 4] = 1.0
        T = make_T(np.eye(3), [x, 0.0, 12.0]) @ T_body_cam_nadir()
        return Observation(probs, cam, T, 0.0, 12.0)

    def people(snap):
        rows, cols = np.nonzero(snap.classes == Cls.PERSON)
        return {(int(r), int(c)) for r, c in zip(rows, cols)}

    def followed(snap):
        return snap.still.as_dict() if snap.still is not None else {}

    g = small_map(40.0, 0.25)
    s = 1_000_000_000
    for k in range(6):  # stands still for 5 s
        g.update(frame(30), (0.0, 0.0), k * s)
        snap = g.snapshot()
    first = people(snap)
    assert first and followed(snap) == {c: 5.0 for c in first}
    g.update(frame(50), (0.0, 0.0), 6 * s)  # walks off (20 px east): the new cells are new
    snap = g.snapshot()
    moved = people(snap)
    assert moved and not moved & first
    # the new cells start at 0; the old ones, observed clear, are kept for the grace
    assert followed(snap) == {**{c: 5.0 for c in first}, **{c: 0.0 for c in moved}}
    g.update(frame(50), (0.0, 0.0), int(6.5 * s))
    g.update(frame(50), (0.0, 0.0), 8 * s)  # clear for 2 s: dropped
    snap = g.snapshot()
    assert followed(snap) == {c: 2.0 for c in moved}
    # out of view (the camera 14 m east), a standing person keeps the time last seen
    g.update(frame(None, x=14.0), (14.0, 0.0), 9 * s)
    snap = g.snapshot()
    kept = followed(snap)
    assert len(kept) == len(moved) and set(kept.values()) == {2.0}
    assert set(kept) == people(snap)


def test_a_missed_detection_does_not_clear_the_zone_for_a_spot_choice():
    # one missed frame turns the cells under someone standing on grass back to grass (the
    # posterior of one clear observation outvotes the person); the zone check still reports
    # them as recently there until they have been observed clear for the grace
    cam = PinholeCamera.from_hfov(64, 48, 60.0)

    def frame(person: bool) -> Observation:
        probs = np.zeros((C, 48, 64), np.float32)
        probs[Cls.GRASS] = 1.0
        if person:
            probs[:, 22:26, 30:34] = 0.0
            probs[Cls.PERSON, 22:26, 30:34] = 1.0
        return Observation(
            probs, cam, make_T(np.eye(3), [0.0, 0.0, 12.0]) @ T_body_cam_nadir(), 0.0, 12.0
        )

    g = small_map(40.0, 0.25)
    s = 1_000_000_000

    def zone(stamp_ns: int, person: bool):
        g.update(frame(person), (0.0, 0.0), stamp_ns)
        return check_zone(g.snapshot(), 0.0, 0.0, r_safe_m=3.0, safe_classes=DEFAULT_SAFE_CLASSES)

    for k in range(3):
        z = zone(k * s // 10, True)
    assert z.has_dynamic and z.had_dynamic
    z = zone(3 * s // 10, False)  # missed in this frame
    assert not z.has_dynamic and not z.has_unsafe  # the map shows grass there now
    assert z.had_dynamic
    z = zone(9 * s // 10, False)
    assert z.had_dynamic  # clear for 0.6 s: still within the grace
    z = zone(15 * s // 10, False)
    assert not z.had_dynamic  # clear for 1.2 s: gone
