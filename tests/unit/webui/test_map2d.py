"""The 2D operator map renderer: placement, orientation, scale bar, class colours, encoding."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import cv2
import numpy as np
import pytest

from safeland.core.camera import PinholeCamera
from safeland.core.classes import PALETTE_RGB, UNKNOWN, Cls
from safeland.core.decision import Command, Phase
from safeland.core.geometry import T_body_cam_nadir, make_T, rot_from_euler
from safeland.core.spots import LandingSpot
from webui.map2d import (
    CANDIDATE_RGB,
    DRONE_RGB,
    SCALE_BAR_RGB,
    UNKNOWN_CELL_RGB,
    Map2DEncoder,
    encode_map2d,
    nice_scale_m,
    render_map2d,
    view_affine,
)
from webui.snapshot import Snapshot

CELL_M = 0.25
N = 400  # a 100 m map centred on the origin


def make_snapshot(
    *,
    drone_xy: tuple[float, float] = (0.0, 0.0),
    yaw_rad: float = 0.0,
    classes: np.ndarray | None = None,
    **kw: Any,
) -> Snapshot:
    """A snapshot with the drone at `drone_xy`, 30 m up, heading `yaw_rad` (ENU)."""
    T_world_body = make_T(rot_from_euler(0.0, 0.0, yaw_rad), (*drone_xy, 30.0))
    if classes is None:
        classes = np.full((N, N), UNKNOWN, dtype=np.uint8)
    fields: dict[str, Any] = dict(
        seq=1,
        mode="demo",
        wall_ns=0,
        t_s=0.0,
        stamp_ns=0,
        phase=Phase.SEARCH,
        tree_status=(),
        map_classes=classes,
        map_origin_xy_m=(-N * CELL_M / 2, -N * CELL_M / 2),
        map_cell_m=CELL_M,
        z_ground_m=0.0,
        candidates=(),
        selected=None,
        history=(),
        T_world_body=T_world_body,
        T_world_cam=T_world_body @ T_body_cam_nadir(),
        camera=PinholeCamera.from_hfov(640, 480, 70.0),
        image_rgb=None,
        seg_classes=None,
        trajectory_xyz_m=np.zeros((0, 3)),
        command=Command(),
        people_xy_m=None,
        events=(),
        log=(),
        interventions=(),
        latencies_ms=(),
        timings_ms={},
        rates_hz={},
        r_safe_m=3.0,
    )
    fields.update(kw)
    return Snapshot(**fields)


def cell_of(x_m: float, y_m: float) -> tuple[int, int]:
    """(row, col) of the map cell holding world point (x, y)."""
    o = -N * CELL_M / 2
    return int((y_m - o) // CELL_M), int((x_m - o) // CELL_M)


def blob_centre(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 0) -> tuple[float, float]:
    """(u, v) centroid of the pixels of colour `rgb`."""
    mask = np.abs(img.astype(np.int16) - np.array(rgb, dtype=np.int16)).max(axis=2) <= tol
    vs, us = np.nonzero(mask)
    assert len(us) > 0, f"no pixel of colour {rgb}"
    return float(us.mean()), float(vs.mean())


def test_the_drone_is_at_the_centre_wherever_it_flies() -> None:
    for xy, yaw in [((0.0, 0.0), 0.0), ((17.3, -8.2), 1.0), ((-30.0, 25.0), -2.5)]:
        for orientation in ("north", "heading"):
            m = render_map2d(make_snapshot(drone_xy=xy, yaw_rad=yaw), orientation=orientation)
            u, v = m.to_px(*xy)
            assert (u, v) == pytest.approx((239.5, 239.5), abs=1e-9)
            du, dv = blob_centre(m.rgb, DRONE_RGB)  # the drone's arrow, drawn around its position
            assert abs(du - 239.5) < 5 and abs(dv - 239.5) < 5


def diff_centre(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(u, v) centroid of the pixels where two renders differ."""
    vs, us = np.nonzero((a != b).any(axis=2))
    assert len(us) > 0, "the renders are identical"
    return float(us.mean()), float(vs.mean())


def spot_snapshot(yaw_rad: float) -> Snapshot:
    spot = LandingSpot(x_m=15.0, y_m=0.0, clearance_m=4.0, cls=int(Cls.GRASS))
    return make_snapshot(yaw_rad=yaw_rad, candidates=(spot,))


def test_north_up_puts_an_east_spot_right_of_the_centre() -> None:
    m = render_map2d(spot_snapshot(yaw_rad=math.radians(90.0)), orientation="north")
    u, v = m.to_px(15.0, 0.0)
    assert u == pytest.approx(239.5 + 15.0 * m.px_per_m) and v == pytest.approx(239.5)
    bare = render_map2d(replace(spot_snapshot(math.radians(90.0)), candidates=()))
    cu, cv = diff_centre(m.rgb, bare.rgb)  # the candidate's ring, in the pixels
    assert cu == pytest.approx(u, abs=2.0) and cv == pytest.approx(v, abs=2.0)
    # north up ignores the heading: north is up
    un, vn = m.to_px(0.0, 10.0)
    assert un == pytest.approx(239.5) and vn < 239.5


def test_heading_up_with_heading_east_puts_an_east_spot_at_the_top() -> None:
    m = render_map2d(spot_snapshot(yaw_rad=0.0), orientation="heading")  # heading east
    u, v = m.to_px(15.0, 0.0)
    assert u == pytest.approx(239.5) and v == pytest.approx(239.5 - 15.0 * m.px_per_m)
    bare = render_map2d(replace(spot_snapshot(0.0), candidates=()), orientation="heading")
    cu, cv = diff_centre(m.rgb, bare.rgb)
    assert (m.rgb == np.array(CANDIDATE_RGB, dtype=np.uint8)).all(axis=2)[int(v) - 24, int(u)]
    assert cu == pytest.approx(u, abs=2.0) and cv == pytest.approx(v, abs=2.0)
    un, _ = m.to_px(0.0, 10.0)  # north is then on the left
    assert un < 239.5 - 10.0 * m.px_per_m + 1e-6
    # the drone's arrow points up: its tip (the topmost drone pixel) is above the centre
    near = np.abs(m.rgb.astype(int) - np.array(DRONE_RGB)).max(axis=2) <= 40
    vs, us = np.nonzero(near)
    assert 239.5 - vs.min() > vs.max() - 239.5 + 2  # it reaches further up than down
    assert abs(float(us[vs.argmin()]) - 239.5) < 3


def test_heading_up_follows_any_heading() -> None:
    yaw = math.radians(30.0)
    m = render_map2d(make_snapshot(yaw_rad=yaw), orientation="heading")
    ahead = (20.0 * math.cos(yaw), 20.0 * math.sin(yaw))  # 20 m along the heading
    u, v = m.to_px(*ahead)
    assert u == pytest.approx(239.5, abs=1e-6) and v == pytest.approx(239.5 - 20 * m.px_per_m)


def test_view_affine_is_a_similarity_with_the_given_scale() -> None:
    A = view_affine((3.0, -4.0), 0.7, 8.0, 480)
    L = A[:, :2]
    assert np.allclose(L @ L.T, 64.0 * np.eye(2))
    assert np.linalg.det(L) < 0  # image v points down: a reflection of the world's xy


@pytest.mark.parametrize("window_m", [30.0, 60.0, 120.0])
def test_the_scale_bar_pixels_match_metres(window_m: float) -> None:
    m = render_map2d(make_snapshot(), window_m=window_m)
    assert m.px_per_m == pytest.approx(480 / window_m)
    assert m.scale_bar_px == round(m.scale_bar_m * m.px_per_m)
    u0, u1, v = m.scale_bar_uv
    row = (m.rgb[v] == np.array(SCALE_BAR_RGB, dtype=np.uint8)).all(axis=1)
    run = np.nonzero(row)[0]
    # the bar is one unbroken run of black pixels, exactly scale_bar_px long
    assert run.min() == u0 and run.max() == u1
    assert len(run) == u1 - u0 + 1 == m.scale_bar_px
    # and it spans that many metres of the map: a spot that many metres east of the drone
    du = m.to_px(m.scale_bar_m, 0.0)[0] - m.to_px(0.0, 0.0)[0]
    assert du == pytest.approx(m.scale_bar_px, abs=0.5)


def test_nice_scale_is_1_2_5() -> None:
    assert nice_scale_m(8.0, 120.0) == 10.0
    assert nice_scale_m(4.0, 120.0) == 20.0
    assert nice_scale_m(16.0, 120.0) == 5.0
    with pytest.raises(ValueError):
        nice_scale_m(0.0, 10.0)


def test_known_cells_have_their_class_colour_and_unknown_is_grey() -> None:
    classes = np.full((N, N), UNKNOWN, dtype=np.uint8)
    # a 4 m square of water 10 m north of the drone, a 4 m square of road 12 m west
    r, c = cell_of(-2.0, 8.0)
    classes[r : r + 16, c : c + 16] = Cls.WATER
    r, c = cell_of(-14.0, -2.0)
    classes[r : r + 16, c : c + 16] = Cls.ROAD
    for orientation, yaw in (("north", 0.0), ("heading", 1.2)):
        m = render_map2d(make_snapshot(classes=classes, yaw_rad=yaw), orientation=orientation)
        for (x, y), cls in (((0.0, 10.0), Cls.WATER), ((-12.0, 0.0), Cls.ROAD)):
            u, v = m.to_px(x, y)
            patch = m.rgb[
                int(round(v)) - 3 : int(round(v)) + 4, int(round(u)) - 3 : int(round(u)) + 4
            ]
            assert (patch == PALETTE_RGB[cls]).all(), (orientation, cls)
        u, v = m.to_px(10.0, -10.0)  # nothing there
        assert tuple(m.rgb[int(round(v)), int(round(u))]) == UNKNOWN_CELL_RGB


def test_truth_people_are_drawn_unlike_person_cells() -> None:
    classes = np.full((N, N), UNKNOWN, dtype=np.uint8)
    r, c = cell_of(-5.0, -5.0)
    classes[r : r + 4, c : c + 4] = Cls.PERSON  # a person cell at (-5, -5)
    s = make_snapshot(classes=classes, people_xy_m=np.array([[8.0, 8.0]]))
    m = render_map2d(s)
    u, v = (int(round(a)) for a in m.to_px(8.0, 8.0))
    # the truth person: white disc, black rim, red centre
    assert tuple(m.rgb[v, u]) == (255, 0, 0)
    assert tuple(m.rgb[v, u + 4]) == (255, 255, 255)
    assert int(m.rgb[v, u + 6].max()) <= 10  # black rim
    # not drawn without truth, or when hidden
    for snap, show in ((replace(s, people_xy_m=None), True), (s, False)):
        m2 = render_map2d(snap, show_people=show)
        assert tuple(m2.rgb[v, u + 4]) == UNKNOWN_CELL_RGB
    # the person cell stays a red square of the map
    pu, pv = (int(round(a)) for a in m.to_px(-4.5, -4.5))
    assert tuple(m.rgb[pv, pu]) == tuple(PALETTE_RGB[Cls.PERSON])


def test_selected_spot_has_a_disc_and_a_guard_ring() -> None:
    sel = LandingSpot(x_m=0.0, y_m=-12.0, clearance_m=5.0, cls=int(Cls.GRASS))
    s = make_snapshot(selected=sel)
    bare = render_map2d(s, guard_m=0.0)
    m = render_map2d(s, guard_m=6.0)
    u, v = m.to_px(0.0, -12.0)
    inside = m.rgb[int(v) - 8, int(u) + 8]  # within r_safe (3 m = 24 px): tinted yellow
    assert inside[2] < 200 and inside[0] > 220
    # the guard ring at r_safe + guard_m = 9 m: pixels differ from the bare map only there
    diff = np.abs(m.rgb.astype(int) - bare.rgb.astype(int)).max(axis=2) > 0
    vs, us = np.nonzero(diff)
    rad = np.hypot(us - u, vs - v) / m.px_per_m
    assert len(rad) > 50 and np.all(np.abs(rad - 9.0) < 0.4)


def test_footprint_and_track_are_drawn() -> None:
    traj = np.array([[-20.0, -20.0, 30.0], [-10.0, -15.0, 30.0], [0.0, 0.0, 30.0]])
    m = render_map2d(make_snapshot(trajectory_xyz_m=traj))
    u, v = m.to_px(-15.0, -17.5)  # on the track
    assert (
        m.rgb[int(round(v)), int(round(u)), 2] > 150
        and m.rgb[int(round(v)), int(round(u)), 0] < 100
    )
    # a nadir 70 deg camera at 30 m sees +-21 m across its width: the footprint edge is dark
    cam = PinholeCamera.from_hfov(640, 480, 70.0)
    half_w = 30.0 * math.tan(math.radians(35.0))
    half_h = half_w * cam.height_px / cam.width_px
    # heading east, image top forward: the image's long side runs north-south
    u, v = m.to_px(half_h, 0.0)
    assert np.any(
        m.rgb[int(round(v)) - 1 : int(round(v)) + 2, int(round(u)) - 2 : int(round(u)) + 3].max(
            axis=2
        )
        < 120
    )
    del half_w


def test_encoding_picks_the_smaller_and_round_trips() -> None:
    classes = np.full((N, N), Cls.GRASS, dtype=np.uint8)
    m = render_map2d(make_snapshot(classes=classes))
    fmt, data = encode_map2d(m.rgb)
    assert fmt in ("jpeg", "png")
    other = cv2.imencode(".jpg" if fmt == "png" else ".png", m.rgb[:, :, ::-1])[1]
    assert len(data) <= len(other)
    back = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    assert back.shape == m.rgb.shape
    assert np.abs(back.astype(int) - m.rgb.astype(int)).mean() < 4


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError):
        render_map2d(make_snapshot(), orientation="south")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        render_map2d(make_snapshot(), window_m=0.0)


def test_render_is_fast() -> None:
    rng = np.random.default_rng(0)
    classes = rng.integers(0, 20, size=(N, N), dtype=np.uint8)
    spots = tuple(
        LandingSpot(x_m=float(x), y_m=float(y), clearance_m=4.0, cls=int(Cls.GRASS))
        for x, y in rng.uniform(-25, 25, size=(5, 2))
    )
    s = make_snapshot(
        classes=classes,
        candidates=spots,
        selected=spots[0],
        people_xy_m=rng.uniform(-25, 25, size=(5, 2)),
        trajectory_xyz_m=np.cumsum(rng.normal(size=(600, 3)), axis=0),
    )
    render_map2d(s)
    t0 = time.perf_counter()
    for _ in range(20):
        render_map2d(s, orientation="heading", guard_m=6.0)
    per_frame_ms = (time.perf_counter() - t0) / 20 * 1e3
    assert per_frame_ms < 25.0  # generous on a shared 2-core machine; ~2-4 ms alone


def test_the_stream_encoder_retries_png_only_now_and_then() -> None:
    flat = render_map2d(make_snapshot(classes=np.full((N, N), Cls.GRASS, dtype=np.uint8))).rgb
    rng = np.random.default_rng(1)
    busy = render_map2d(make_snapshot(classes=rng.integers(0, 20, (N, N), dtype=np.uint8))).rgb
    assert encode_map2d(busy)[0] == "jpeg"  # noise: the JPEG is smaller
    enc = Map2DEncoder(recheck_every=3)
    first = encode_map2d(flat)[0]
    assert first == "png"  # flat class colour: the PNG is smaller
    assert enc.encode(flat)[0] == first  # frame 0: both tried
    assert enc.encode(busy)[0] == first  # frames 1, 2: the last winner, not re-tried
    assert enc.encode(busy)[0] == first
    assert enc.encode(busy)[0] == "jpeg"  # frame 3: both tried again
    fmt, data = enc.encode(busy)
    back = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert fmt == "jpeg" and back.shape == busy.shape
    with pytest.raises(ValueError):
        Map2DEncoder(recheck_every=0)
