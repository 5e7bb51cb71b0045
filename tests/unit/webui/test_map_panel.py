"""The 2D map panel on a real viser server (loopback, no browser): the image it sends, decoded.

North up against heading up, the scale bar against the map's cells, a truth person's pixel, and
that it renders only when what it shows changed and sends only when its pixels did. Also the
track map of a page without a semantic map (an autopilot log's review).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace

import cv2
import numpy as np
import pytest
import viser

from safeland.core.classes import UNKNOWN, Cls
from safeland.core.spots import LandingSpot
from tests.unit.webui.test_map2d import CELL_M, N, cell_of, make_snapshot
from webui.map2d import (
    CANDIDATE_RGB,
    DRONE_RGB,
    SCALE_BAR_RGB,
    TOUCHDOWN_RGB,
    Map2DBuffers,
    render_map2d,
    render_track2d,
)
from webui.map_panel import Map2DPanel


@pytest.fixture
def panel() -> Iterator[Map2DPanel]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        yield Map2DPanel(server)
    finally:
        server.stop()


def sent_rgb(panel: Map2DPanel) -> np.ndarray:
    """The image the panel last sent to the browsers, decoded from its bytes (RGB)."""
    data = panel.image._data
    assert data
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert bgr is not None and bgr.shape == (panel.size_px, panel.size_px, 3)
    return np.asarray(bgr[:, :, ::-1])


def near(img: np.ndarray, rgb: tuple[int, int, int], tol: int) -> np.ndarray:
    return np.abs(img.astype(np.int16) - np.array(rgb, dtype=np.int16)).max(axis=2) <= tol


def centroid(mask: np.ndarray) -> tuple[float, float]:
    vs, us = np.nonzero(mask)
    assert len(us) > 0
    return float(us.mean()), float(vs.mean())


def test_heading_up_rotates_what_is_sent(panel: Map2DPanel) -> None:
    # heading north-east (45 deg), a candidate spot 15 m east of the drone
    spot = LandingSpot(x_m=15.0, y_m=0.0, clearance_m=4.0, cls=int(Cls.GRASS))
    s = make_snapshot(yaw_rad=math.radians(45.0), candidates=(spot,))
    bare = replace(s, candidates=())

    def ring_centre() -> tuple[float, float]:
        """Where the spot's ring is in the image sent: the pixels it changes."""
        panel.draw(bare)
        without = sent_rgb(panel)
        panel.draw(s)
        with_ = sent_rgb(panel)
        ring = near(with_, CANDIDATE_RGB, 20) & ~near(without, CANDIDATE_RGB, 20)
        return centroid(ring)

    c = (panel.size_px - 1) / 2
    k = panel.size_px / panel.window_m
    # north up: the spot's white ring is centred 15 m right of the drone
    u, v = ring_centre()
    north = sent_rgb(panel)
    assert u == pytest.approx(c + 15 * k, abs=2) and v == pytest.approx(c, abs=2)
    panel.orientation.value = "heading"  # the page's dropdown: redraws the last snapshot
    assert panel.up == "heading"
    heading = sent_rgb(panel)
    assert np.abs(heading.astype(int) - north.astype(int)).mean() > 1.0
    # heading up: east is 45 deg right of up, so the spot is up and to the right
    u, v = ring_centre()
    d = 15 * k / math.sqrt(2)
    assert u == pytest.approx(c + d, abs=2) and v == pytest.approx(c - d, abs=2)
    # the drone's arrow points up in heading-up, to the upper right (north-east) in north-up
    for img, (du, dv) in ((heading, (0.0, -1.0)), (north, (0.7, -0.7))):
        mask = near(img, DRONE_RGB, 40)
        mask[: int(c) - 20], mask[int(c) + 21 :] = False, False
        vs, us = np.nonzero(mask)
        along = (us - c) * du + (vs - c) * dv
        assert along.max() > -along.min() + 2  # the tip reaches further ahead than the tail


def test_scale_bar_is_as_long_as_that_many_metres_of_cells(panel: Map2DPanel) -> None:
    # a strip of water exactly 10 m (40 cells) wide from x = 0 to 10 m east of the drone
    classes = np.full((N, N), UNKNOWN, dtype=np.uint8)
    r0, c0 = cell_of(0.0, -5.0)
    classes[r0 : r0 + 20, c0 : c0 + int(round(10.0 / CELL_M))] = Cls.WATER
    panel.draw(make_snapshot(classes=classes))
    img = sent_rgb(panel)
    m = panel.last_map
    assert m is not None and m.scale_bar_m == 10.0  # 60 m window at 480 px: a 10 m bar
    water = near(img, tuple(int(x) for x in m.rgb[int(m.to_px(5.0, -2.0)[1]), 300]), 6)
    row = water[int(round(m.to_px(5.0, -2.0)[1]))]
    strip_px = int(row.sum())
    u0, u1, v_bar = m.scale_bar_uv
    bar = near(img[v_bar : v_bar + 1], SCALE_BAR_RGB, 60)[0]
    bar_px = int(bar[u0 - 2 : u1 + 3].sum())
    # the bar and the 10 m of cells are the same length, in the decoded image
    assert abs(bar_px - strip_px) <= 2, (bar_px, strip_px)
    assert abs(bar_px - 10.0 * panel.size_px / panel.window_m) <= 2


def test_a_person_pixel_is_drawn_where_the_person_is(panel: Map2DPanel) -> None:
    s = make_snapshot(drone_xy=(3.0, -4.0), people_xy_m=np.array([[11.0, 6.0]]))
    panel.draw(s)
    img = sent_rgb(panel)
    m = panel.last_map
    assert m is not None
    u, v = (int(round(a)) for a in m.to_px(11.0, 6.0))
    # red centre, white disc, black rim (JPEG or PNG: within a tolerance)
    assert near(img[v - 1 : v + 2, u - 1 : u + 2], (255, 0, 0), 70).any()
    assert near(img[v : v + 1, u + 4 : u + 5], (255, 255, 255), 40).all()
    assert int(img[v, u + 7].max()) < 90
    # the red blob of the image is there and nowhere else
    ru, rv = centroid(near(img, (255, 0, 0), 70))
    assert ru == pytest.approx(u, abs=1.5) and rv == pytest.approx(v, abs=1.5)
    # hidden (the page's "Show people"): gone from what is sent
    panel.show_people = False
    panel.draw(s)
    assert not near(sent_rgb(panel), (255, 0, 0), 70).any()


def test_renders_only_when_what_it_shows_changed(panel: Map2DPanel) -> None:
    classes = np.full((N, N), UNKNOWN, dtype=np.uint8)
    classes[150:170, 150:170] = Cls.ROAD  # something that moves in the image as the drone flies
    s = make_snapshot(classes=classes)
    panel.draw(s)
    assert (panel.rendered, panel.sent) == (1, 1)
    panel.draw(replace(s, seq=2, t_s=0.1, stamp_ns=100))  # a new frame, the same picture
    assert (panel.drawn, panel.rendered, panel.sent) == (2, 1, 1)
    # the drone moved 2 m: rendered and sent
    moved = make_snapshot(drone_xy=(2.0, 0.0), classes=classes)
    panel.draw(moved)
    assert (panel.rendered, panel.sent) == (2, 2)
    # something drawn changed but the pixels did not (a person far outside the window)
    panel.draw(replace(moved, people_xy_m=np.array([[500.0, 500.0]])))
    assert (panel.rendered, panel.sent) == (3, 2)
    # the map's content changed in place under the same array: the key sees it
    snap = make_snapshot(classes=classes)
    panel.draw(snap)
    sent = panel.sent
    classes[195:205, 195:205] = Cls.WATER
    panel.draw(snap)
    assert panel.sent == sent + 1


def test_renders_reuse_two_buffers(panel: Map2DPanel) -> None:
    b = Map2DBuffers(480)
    m = render_map2d(make_snapshot(), buffers=b)
    assert m.rgb is b.rgb
    same = render_map2d(make_snapshot())
    np.testing.assert_array_equal(m.rgb, same.rgb)
    with pytest.raises(ValueError):
        render_map2d(make_snapshot(), buffers=Map2DBuffers(256))
    seen = set()
    for i in range(4):
        panel.draw(make_snapshot(drone_xy=(float(i), 0.0)))
        assert panel.last_map is not None
        seen.add(id(panel.last_map.rgb))
    assert len(seen) == 2  # alternating between the same two arrays


def test_track_map_shows_the_whole_track_the_vehicle_and_touchdowns() -> None:
    # a 200 m east-west leg then 100 m north, red then blue, a touchdown at the end
    xy = np.concatenate(
        [
            np.c_[np.linspace(0, 200, 50), np.zeros(50)],
            np.c_[np.full(50, 200.0), np.linspace(0, 100, 50)],
        ]
    )
    cols = np.zeros((len(xy) - 1, 3), np.uint8)
    cols[:49] = (230, 0, 0)
    cols[49:] = (0, 0, 230)
    m = render_track2d(xy, cols, (100.0, 0.0), 0.0, touchdowns_xy_m=np.array([[200.0, 100.0]]))
    # the window holds the whole track: every track point is inside the image
    uv = np.array([m.to_px(*p) for p in xy])
    assert (uv >= 0).all() and (uv <= 479).all()
    u, v = (int(round(a)) for a in m.to_px(50.0, 0.0))
    assert near(m.rgb[v - 1 : v + 2, u - 1 : u + 2], (230, 0, 0), 40).any()
    u, v = (int(round(a)) for a in m.to_px(200.0, 60.0))
    assert near(m.rgb[v - 1 : v + 2, u - 1 : u + 2], (0, 0, 230), 40).any()
    u, v = (int(round(a)) for a in m.to_px(200.0, 100.0))
    assert near(m.rgb[v - 2 : v + 3, u - 2 : u + 3], TOUCHDOWN_RGB, 10).any()
    du, dv = centroid(near(m.rgb, DRONE_RGB, 10))
    vu, vv = m.to_px(100.0, 0.0)
    assert du == pytest.approx(vu, abs=5) and dv == pytest.approx(vv, abs=5)
    # heading up with the vehicle heading east: the east-west leg is vertical
    h = render_track2d(xy, cols, (100.0, 0.0), 0.0, orientation="heading")
    (u0, v0), (u1, v1) = h.to_px(0.0, 0.0), h.to_px(200.0, 0.0)
    assert abs(u1 - u0) < 1e-6 and v1 < v0
    # no position at all: a blank map with its scale bar, no error
    blank = render_track2d(np.zeros((0, 2)), None, None, float("nan"))
    assert blank.scale_bar_px > 0
