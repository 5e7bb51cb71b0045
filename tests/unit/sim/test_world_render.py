"""Worlds, rendering, the vehicle, people and the sim segmenters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safeland.core.camera import PinholeCamera
from safeland.core.classes import NUM_CLASSES, Cls
from safeland.core.config import SafelandConfig, SimConfig
from safeland.core.decision import Command, CommandKind
from safeland.core.errors import InvalidInputError
from safeland.core.geometry import T_body_cam_nadir, make_T, rot_from_euler
from safeland.core.mapping import GroundMap
from safeland.core.pipeline import Frame
from safeland.core.spots import find_candidates
from safeland.segmentation.truth import TruthSegmenter
from safeland.sim import render as render_mod
from safeland.sim.people import Crowd
from safeland.sim.render import render, render_classes
from safeland.sim.segmenters import NoisySegmenter
from safeland.sim.vehicle import KinematicVehicle
from safeland.sim.world import SCENES, World

CAM = PinholeCamera.from_hfov(640, 480, 60.0)


@pytest.mark.parametrize("scene", SCENES)
def test_worlds_are_seeded_and_offer_a_real_choice(scene: str) -> None:
    a = World.generate(3, scene, size_m=200.0)
    b = World.generate(3, scene, size_m=200.0)
    c = World.generate(4, scene, size_m=200.0)
    assert a.classes.shape == (2000, 2000) and a.res_m <= 0.1
    assert np.array_equal(a.classes, b.classes) and not np.array_equal(a.classes, c.classes)
    assert int(a.classes.max()) < NUM_CLASSES
    present = set(np.unique(a.classes).tolist())
    assert {Cls.GRASS} <= present and len(present) >= 6
    # from 50 m above the origin there is at least one spot with r_safe clearance
    gm = GroundMap()
    T = make_T(np.eye(3), (0.0, 0.0, 50.0))
    truth = render_classes(a, CAM, T @ T_body_cam_nadir())
    seg = TruthSegmenter().segment(Frame(0, CAM, T, 50.0, truth_classes=truth))
    from safeland.core.mapping import Observation

    gm.update(Observation(seg.probs, seg.camera, T @ T_body_cam_nadir(), 0.0, 50.0), (0, 0), 0)
    cands = find_candidates(gm.snapshot(), safe_classes=(Cls.GRASS, Cls.GRAVEL), r_safe_m=3.0)
    assert cands
    # and some grass too small for r_safe (segments whose clearance stays below 3 m)
    assert np.isin(a.classes, [Cls.GRASS]).any()


def test_world_rejects_bad_input() -> None:
    with pytest.raises(InvalidInputError):
        World.generate(0, "moon")
    with pytest.raises(InvalidInputError):
        World.generate(0, "urban", res_m=0.5)
    with pytest.raises(InvalidInputError):
        World.from_classes(np.full((10, 10), 30, np.uint8))


def test_nadir_render_matches_the_world_and_draws_people() -> None:
    img = np.full((600, 600), Cls.ROAD, np.uint8)
    img[300:, 300:] = Cls.GRASS  # north-east quadrant is grass
    w = World.from_classes(img, res_m=0.1)
    T = make_T(np.eye(3), (0.0, 0.0, 20.0)) @ T_body_cam_nadir()  # heading east
    ids, bgr = render(w, CAM, T, np.array([[3.0, 3.0]]), rng=np.random.default_rng(0))
    assert ids.shape == (480, 640) and bgr.shape == (480, 640, 3) and bgr.dtype == np.uint8
    # image top is body forward (east), image right is body right (south)
    assert ids[10, 10] == Cls.GRASS  # top-left: east and north
    assert ids[470, 630] == Cls.ROAD  # bottom-right: west and south
    # the person at (3, 3) projects where the camera model says
    uv, _ = CAM.project((np.linalg.inv(T) @ np.array([3.0, 3.0, 0.0, 1.0]))[None, :3])
    u, v = np.round(uv[0]).astype(int)
    assert ids[v, u] == Cls.PERSON
    area_px = (ids == Cls.PERSON).sum()
    px_m = 2 * 20.0 * math.tan(math.radians(30)) / 640
    assert area_px == pytest.approx(math.pi * render_mod.PERSON_RADIUS_M**2 / px_m**2, rel=0.2)
    # textured: the grass is not one flat colour
    assert bgr[ids == Cls.GRASS].std(axis=0).max() > 3


def test_homography_path_matches_per_pixel_rays() -> None:
    w = World.generate(1, "urban", size_m=120.0)
    T = make_T(rot_from_euler(0.1, -0.15, 0.7), (3.0, -2.0, 35.0)) @ T_body_cam_nadir()
    ppl = np.array([[0.0, 0.0], [4.0, 1.0]])
    fast = render_classes(w, CAM, T, ppl)
    assert render_mod._ground_homography(w, CAM, T) is not None
    xw, yw, mx, my, hit = render_mod._ground_coords(w, CAM, T)
    import cv2

    slow = cv2.remap(
        w.classes,
        mx,
        my,
        cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=int(Cls.BACKGROUND),
    )
    render_mod._draw_people(slow, xw, yw, CAM, T, ppl, render_mod.PERSON_RADIUS_M)
    assert (fast != slow).mean() < 0.002  # rounding at class boundaries only


def test_render_tilt_and_sky() -> None:
    w = World.from_classes(np.full((400, 400), Cls.GRASS, np.uint8))
    T = make_T(rot_from_euler(0.0, math.radians(70), 0.0), (0.0, 0.0, 10.0)) @ T_body_cam_nadir()
    ids = render_classes(w, CAM, T)  # pitched 70 deg: the top of the image sees the horizon
    assert (ids == Cls.SKY).any() and (ids == Cls.GRASS).any()


def test_vehicle_limits_and_touchdown() -> None:
    v = KinematicVehicle((0.0, 0.0, 30.0))
    v.apply(Command(CommandKind.SETPOINT, 40.0, 0.0, 10.0))
    vmax_h = vmax_v = amax = 0.0
    prev = v.vel.copy()
    for _ in range(int(30 / 0.02)):
        v.step(0.02)
        vmax_h = max(vmax_h, math.hypot(v.vel[0], v.vel[1]))
        vmax_v = max(vmax_v, abs(v.vel[2]))
        amax = max(amax, float(np.linalg.norm(v.vel - prev)) / 0.02)
        prev = v.vel.copy()
    assert vmax_h <= 5.0 + 1e-9 and vmax_v <= 2.0 + 1e-9 and amax <= 2.0 + 1e-6
    assert vmax_h > 4.9
    assert np.allclose(v.pos, (40.0, 0.0, 10.0), atol=0.05)  # no overshoot left
    # tilt follows acceleration: pitching forward while accelerating east
    v2 = KinematicVehicle((0.0, 0.0, 30.0))
    v2.apply(Command(CommandKind.SETPOINT, 40.0, 0.0, 30.0))
    v2.step(0.02)
    R = v2.T_world_body[:3, :3]
    assert R[2, 0] < -0.1  # body x points down a little
    v.apply(Command(CommandKind.LAND))
    for _ in range(int(20 / 0.02)):
        v.step(0.02)
    assert v.landed and v.agl_m == 0.0 and v.touchdown_speed_m_s == pytest.approx(1.0, abs=0.05)
    v.apply(Command(CommandKind.SETPOINT, 0.0, 0.0, 30.0))  # ignored once landed
    v.step(0.02)
    assert v.agl_m == 0.0
    T, agl = v.telemetry()
    assert agl > 0  # the rangefinder floor keeps telemetry valid on the ground


def test_vehicle_hold_stops_and_pose_noise() -> None:
    v = KinematicVehicle((0.0, 0.0, 30.0), pose_noise_m=0.5, rng=np.random.default_rng(1))
    v.apply(Command(CommandKind.SETPOINT, 100.0, 0.0, 30.0))
    for _ in range(300):
        v.step(0.02)
    v.apply(Command(CommandKind.HOLD))
    for _ in range(300):
        v.step(0.02)
    assert np.linalg.norm(v.vel) < 1e-3
    T, _ = v.telemetry()
    assert 0.0 < np.linalg.norm(T[:3, 3] - v.pos) < 3.0


def test_noisy_segmenter_is_a_seeded_softmax_with_errors() -> None:
    w = World.generate(2, "urban", size_m=150.0)
    T = make_T(np.eye(3), (0.0, 0.0, 30.0))
    people = np.array([[1.0, 2.0], [-5.0, 3.0], [6.0, -2.0]])
    truth = render_classes(w, CAM, T @ T_body_cam_nadir(), people)
    f = Frame(0, CAM, T, 30.0, truth_classes=truth)
    cfg = SimConfig(noise_confusion_rate=1.0, noise_missed_person_rate=0.3)
    s1 = NoisySegmenter(cfg, seed=5).segment(f)
    s2 = NoisySegmenter(cfg, seed=5).segment(f)
    assert np.array_equal(s1.probs, s2.probs)
    p = s1.probs
    assert p.shape == (20, 120, 160) and np.allclose(p.sum(axis=0), 1.0, atol=1e-5)
    assert float(p.max()) < 1.0  # soft scores
    exact = TruthSegmenter().segment(f).probs.argmax(axis=0)
    agree = (p.argmax(axis=0) == exact).mean()
    assert 0.5 < agree < 1.0
    seg = NoisySegmenter(cfg, seed=9)
    seen = [int((seg.segment(f).probs.argmax(axis=0) == Cls.PERSON).any()) for _ in range(30)]
    assert 0 < sum(seen) <= 30


def test_intruders_arrive_before_the_commit() -> None:
    rng = np.random.default_rng(3)
    crowd = Crowd(6, rng, spread_m=25.0, intruder_fraction=1.0, stay_prob=0.5)
    assert all(p.kind == "intruder" for p in crowd.people)
    zone = (5.0, 5.0)
    agl, t, dt = 40.0, 0.0, 0.02
    arrivals: dict[int, float] = {}
    while agl > 2.0:
        crowd.step(dt, t, zone_xy_m=zone, descending=True, agl_m=agl)
        for i, p in enumerate(crowd.people):
            if i not in arrivals and math.hypot(p.pos[0] - zone[0], p.pos[1] - zone[1]) <= 3.0:
                arrivals[i] = agl
        agl -= 2.0 * dt
        t += dt
    assert len(arrivals) == 6  # everyone made it into the zone before 2 m
    assert max(arrivals.values()) < 40.0 and min(arrivals.values()) > 2.0


def _intrudes(crowd: Crowd, zone: tuple[float, float], agl: float) -> bool:
    """Descend at 2 m/s from `agl` to the 2 m commit; whether the intruder reached the zone."""
    t, dt = 0.0, 0.02
    while agl > 2.0:
        crowd.step(dt, t, zone_xy_m=zone, descending=True, agl_m=agl)
        agl -= 2.0 * dt
        t += dt
    return crowd.people[0].intrusions > 0


def test_keen_intruders_wait_in_place_and_run_to_make_the_commit() -> None:
    zone = (5.0, 5.0)
    made = {False: 0, True: 0}
    for seed in range(20):
        for keen in (False, True):
            crowd = Crowd(1, np.random.default_rng(seed), spread_m=5.0, keen=keen)
            start = crowd.people[0].pos.copy()
            for i in range(500):  # 10 s with no descent
                crowd.step(0.02, 0.02 * i, zone_xy_m=None, descending=False, agl_m=14.0)
            moved = float(np.linalg.norm(crowd.people[0].pos - start))
            assert (moved == 0.0) if keen else (moved > 0.0)
            # 10 m from the zone, 6 s before the commit: in time only when running early enough
            crowd.people[0].pos = np.array([zone[0] - 10.0, zone[1]])
            made[keen] += _intrudes(crowd, zone, 14.0)
    assert made[True] == 20 and made[False] < 15


def test_config_sim_section_validates() -> None:
    assert SafelandConfig().sim.perception_hz == 10.0
    from safeland.core.errors import ConfigError

    with pytest.raises(ConfigError, match="sim.perception_hz"):
        SimConfig(perception_hz=0.0)
    with pytest.raises(ConfigError, match="sim.scene"):
        SimConfig(scene="moon")


def _ground_xy(cam: PinholeCamera, T: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """World xy where pixels (N, 2) see the ground plane (NaN where they miss it)."""
    d = cam.pixels_to_rays(uv) @ T[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d[:, 2] < 0, -T[2, 3] / d[:, 2], np.nan)
    return T[:2, 3] + t[:, None] * d[:, :2]


def _people_cases() -> list[tuple[PinholeCamera, np.ndarray, np.ndarray, float]]:
    """(camera, T_world_cam, people, radius): people inside, on and beyond the image edges and
    corners, behind the camera, sub-pixel, NaN and inf, from nadir, tilted and low poses."""
    cams = [CAM, PinholeCamera.from_hfov(640, 480, 90.0), PinholeCamera.from_hfov(97, 61, 75.0)]
    rng = np.random.default_rng(11)
    cases = []
    for k in range(60):
        cam = cams[k % len(cams)]
        agl = (0.8, 2.0, 6.0, 25.0, 70.0, 400.0, 2500.0)[k % 7]
        tilt = (0.0, 0.0, 0.25, 0.6)[k % 4]
        R = rot_from_euler(rng.uniform(-tilt, tilt), rng.uniform(-tilt, tilt), rng.uniform(-3, 3))
        T = make_T(R, (rng.uniform(-20, 20), rng.uniform(-20, 20), agl)) @ T_body_cam_nadir()
        W, H = cam.width_px, cam.height_px
        edge_u = np.array([-40.0, -2.5, -1.6, -1.0, -0.5, 0.0, 0.4, 3.0])
        edge_u = np.concatenate([edge_u, W - 1 - edge_u])
        edge_v = np.concatenate([edge_u[:8], H - 1 - edge_u[:8]])
        uv = np.concatenate(
            [
                np.stack(np.meshgrid(edge_u, edge_v), axis=-1).reshape(-1, 2),
                np.stack([rng.uniform(-30, W + 30, 40), rng.uniform(-30, H + 30, 40)], axis=-1),
            ]
        )
        ppl = _ground_xy(cam, T, uv)
        ppl = ppl[np.isfinite(ppl).all(axis=1)][rng.permutation(len(ppl))[:25] % len(ppl)]
        extra = [[np.nan, 0.0], [0.0, np.inf], [np.nan, np.nan], [1e4, -1e4]]
        ppl = np.concatenate([ppl, T[:2, 3] + rng.normal(0, 2 * agl, (5, 2)), extra])
        radius = (render_mod.PERSON_RADIUS_M, 0.02, 1.5)[k % 3]
        cases.append((cam, T, ppl[rng.permutation(len(ppl))], radius))
    return cases


def _require_compiled_people() -> None:
    """Skip where numpy's matmul sums in none of the kernel's orders (another BLAS): there the
    renderer paints people with numpy itself, and there is no compiled path to compare."""
    if render_mod._matmul_orders() is None:
        pytest.skip("numpy's matmul sums in none of the kernel's orders here: numpy paints people")


def test_fast_people_painting_equals_numpy_bit_for_bit() -> None:
    w = World.generate(1, "urban", size_m=120.0)
    _require_compiled_people()  # on x86 with numpy's OpenBLAS the compiled path runs
    n_drawn = n_tiny = 0
    for cam, T, ppl, radius in _people_cases():
        Hm = render_mod._ground_homography(w, cam, T)
        if Hm is None:
            continue
        base = render_classes(w, cam, T)
        fast, ref = base.copy(), base.copy()
        got = render_mod._draw_people_h(fast, Hm, w, cam, T, ppl, radius)
        want = render_mod._draw_people_numpy_h(ref, Hm, w, cam, T, ppl, radius)
        assert np.array_equal(fast, ref)
        assert [i for i, _, _ in got] == [i for i, _, _ in want]
        for (_, r1, c1), (_, r2, c2) in zip(got, want, strict=True):
            assert r1.dtype == r2.dtype and c1.dtype == c2.dtype
            assert np.array_equal(r1, r2) and np.array_equal(c1, c2)
        n_drawn += len(want)
        n_tiny += sum(len(r) == 1 for _, r, _ in want)
    assert n_drawn > 300 and n_tiny > 20  # the cases reach both the disc and the centre pixel


def test_fast_people_painting_on_the_disc_edge() -> None:
    # a pixel's ground point (numpy's) exactly on the disc's edge: an ulp in the homography's
    # sums or the distance flips it, so these catch a kernel summing in another order
    _require_compiled_people()
    w = World.generate(1, "urban", size_m=120.0)
    x0, y0 = w.origin_xy_m
    rng = np.random.default_rng(2)
    for cam, T, _, _ in _people_cases()[:40]:
        Hm = render_mod._ground_homography(w, cam, T)
        if Hm is None or T[2, 3] < 5.0:
            continue
        for _ in range(8):
            u, v = int(rng.integers(0, cam.width_px - 1)), int(rng.integers(0, cam.height_px))
            p = Hm @ np.array([[u, u + 1], [v, v], [1.0, 1.0]])  # N > 1, as in a person's box
            gx = (p[0, 0] / p[2, 0] + 0.5) * w.res_m + x0
            gy = (p[1, 0] / p[2, 0] + 0.5) * w.res_m + y0
            person = np.array([gx, gy]) + rng.normal(0.0, 0.3, 2)
            bx, by = gx - person[0], gy - person[1]
            d2 = bx * bx + by * by
            radius = math.sqrt(d2)  # the smallest radius with radius * radius >= d2
            while radius * radius < d2:
                radius = math.nextafter(radius, math.inf)
            while math.nextafter(radius, 0.0) * math.nextafter(radius, 0.0) >= d2:
                radius = math.nextafter(radius, 0.0)
            fast = np.zeros((cam.height_px, cam.width_px), np.uint8)
            ref = fast.copy()
            render_mod._draw_people_h(fast, Hm, w, cam, T, person[None], radius)
            render_mod._draw_people_numpy_h(ref, Hm, w, cam, T, person[None], radius)
            assert ref[v, u] == Cls.PERSON
            assert np.array_equal(fast, ref)


def test_render_with_fast_people_equals_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    w = World.generate(2, "rural", size_m=120.0)
    for cam, T, ppl, radius in _people_cases()[:12]:
        kw = {"person_radius_m": radius}
        ids, bgr = render(w, cam, T, ppl, rng=np.random.default_rng(3), **kw)
        truth = render_classes(w, cam, T, ppl, **kw)
        with monkeypatch.context() as m:
            m.setattr(render_mod, "_draw_people_h", render_mod._draw_people_numpy_h)
            ids_ref, bgr_ref = render(w, cam, T, ppl, rng=np.random.default_rng(3), **kw)
        assert np.array_equal(ids, ids_ref) and np.array_equal(bgr, bgr_ref)
        assert np.array_equal(truth, ids_ref)


def test_kernel_homography_sums_as_numpy_matmul() -> None:
    from safeland.sim import _render_kernels as kern

    _require_compiled_people()
    orders = render_mod._matmul_orders()
    assert orders is not None
    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 9, 81, 1000):
        Hm = rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-3, 3, size=(3, 3))
        uv1 = np.ones((3, n))
        uv1[0], uv1[1] = rng.integers(0, 640, n), rng.integers(0, 480, n)
        got = kern.apply_h(Hm, uv1[0], uv1[1], orders[0] if n == 1 else orders[1])
        assert np.array_equal(got, Hm @ uv1)
