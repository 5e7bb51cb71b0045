"""The 2D operator map in a real (software-rendered) browser: the map image updates, the 3D view
starts off here and its toggle works; `?view=3d` turns it on."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from typing import Any

import cv2
import numpy as np
import pytest

from safeland.core.geometry import yaw_from_rot
from tests.browser.conftest import class_colour_pixels, open_page, wait_until
from webui.demo import DemoApp, build_demo
from webui.map_panel import MAP_ANCHOR_ID

pytestmark = pytest.mark.browser

MAP_IMG = f"div:has(> #{MAP_ANCHOR_ID}) + div img"


@pytest.fixture
def demo() -> Iterator[DemoApp]:
    """A demo on a free loopback port; always stopped."""
    app = build_demo(port=0, pin="")
    try:
        yield app
    finally:
        app.stop()


def map_pixels(page: Any) -> np.ndarray:
    """Screenshot of the 2D map image as (H, W, 3) RGB."""
    png = page.locator(MAP_IMG).first.screenshot()
    img = cv2.imdecode(np.frombuffer(png, dtype=np.uint8), cv2.IMREAD_COLOR)
    return np.asarray(img[:, :, ::-1])


def three_d_shown(page: Any) -> bool:
    """Whether the 3D view's container (viser's in-view div: the canvas's third ancestor) is in
    the window at its full size (hidden, it is a 16 px box left of the window)."""
    return bool(
        page.evaluate(
            "() => { const r = document.querySelector('canvas[data-engine]')"
            ".parentElement.parentElement.parentElement.getBoundingClientRect();"
            " return r.right > 0 && r.width > 100 && r.height > 100; }"
        )
    )


#: count the page's WebGL draw calls (three.js calls them through the prototype each time)
_COUNT_DRAWS_JS = """() => {
  if (window.__slDraws !== undefined) return;
  window.__slDraws = 0;
  for (const C of [WebGLRenderingContext, WebGL2RenderingContext]) {
    for (const f of ['drawArrays', 'drawElements', 'drawArraysInstanced',
                     'drawElementsInstanced', 'drawRangeElements']) {
      const o = C.prototype[f];
      if (!o) continue;
      C.prototype[f] = function (...a) { window.__slDraws++; return o.apply(this, a); };
    }
  }
}"""


def webgl_draws(page: Any, seconds: float) -> int:
    """WebGL draw calls the page makes in `seconds` (while the map keeps updating)."""
    page.evaluate(_COUNT_DRAWS_JS)
    n0 = int(page.evaluate("() => window.__slDraws"))
    time.sleep(seconds)
    return int(page.evaluate("() => window.__slDraws")) - n0


def dataset(page: Any, key: str) -> str:
    return str(page.evaluate(f"() => document.documentElement.dataset.{key} || ''"))


def three_d_box(page: Any) -> Any:
    return page.locator("xpath=//p[normalize-space()='3D view']/ancestor::div[1]/..//input").first


def test_map_updates_and_3d_toggle(demo: DemoApp, new_page: Any) -> None:
    page = new_page()
    open_page(page, demo.station.url)
    # the page read the renderer: headless chromium with --disable-gpu is SwiftShader
    wait_until(lambda: dataset(page, "slView") != "", 45, "the 3D view decision")
    renderer = dataset(page, "slRenderer")
    assert "swiftshader" in renderer.lower(), renderer
    assert dataset(page, "slView") == "2d"
    assert not three_d_shown(page)
    # hidden, the 3D view is not drawn at all (not drawn into a hidden canvas)
    time.sleep(1.0)
    assert webgl_draws(page, 3.0) == 0
    box = three_d_box(page)
    assert not box.is_checked()
    (cid,) = demo.station.server.get_clients()
    assert demo.station.panels.map2d.shows_3d(cid) is False

    # the map is an image (not WebGL), drawn large where the 3D view was, in class colours
    img = page.locator(MAP_IMG).first
    img.wait_for(state="visible")
    bb = img.bounding_box()
    assert bb is not None and bb["height"] > 500 and bb["x"] < 50
    wait_until(lambda: class_colour_pixels(map_pixels(page)) > 2000, 20, "the map's colours")
    # and it changes as the drone flies: new images arrive (new blob URLs) with new pixels
    src0, px0 = img.get_attribute("src"), map_pixels(page).astype(np.int16)
    wait_until(lambda: img.get_attribute("src") != src0, 10, "a new map image")
    wait_until(
        lambda: float(np.abs(map_pixels(page).astype(np.int16) - px0).mean()) > 0.5,
        15,
        "the map's pixels to change",
    )
    sent = demo.station.panels.map2d.sent
    wait_until(lambda: demo.station.panels.map2d.sent > sent + 5, 10, "the map to stream")

    # the toggle: the 3D view on (canvas shown, the map back in the panel), then off again
    box.click(no_wait_after=True)
    wait_until(lambda: three_d_shown(page), 10, "the 3D canvas to show")
    assert box.is_checked() and demo.station.panels.map2d.shows_3d(cid) is True
    assert webgl_draws(page, 3.0) > 0  # drawn again as the scene updates
    bb = img.bounding_box()
    assert bb is not None and bb["x"] > 700 and bb["height"] < 450  # in the side panel
    box.click(no_wait_after=True)
    wait_until(lambda: not three_d_shown(page), 10, "the 3D canvas to hide")
    assert demo.station.panels.map2d.shows_3d(cid) is False
    time.sleep(1.0)  # a frame in flight as it was hidden
    assert webgl_draws(page, 3.0) == 0


def test_view_3d_query_turns_the_3d_view_on(demo: DemoApp, new_page: Any) -> None:
    # a browser without the override first (loading a page beside a software-drawn 3D view is
    # slow on a busy machine), then one with it: the toggle is per client
    other = new_page()
    open_page(other, demo.station.url)
    wait_until(lambda: dataset(other, "slView") == "2d", 45, "the first page's decision")
    page = new_page()
    open_page(page, demo.station.url + "?view=3d")
    wait_until(lambda: dataset(page, "slView") == "3d", 45, "the 3D view to turn on")
    wait_until(lambda: three_d_shown(page), 10, "the 3D canvas")
    assert three_d_box(page).is_checked()
    assert not three_d_shown(other) and not three_d_box(other).is_checked()
    shown = sorted(demo.station.panels.map2d.shows_3d(c) for c in demo.station.server.get_clients())
    assert shown == [False, True]


def test_heading_up_from_the_page(demo: DemoApp, new_page: Any) -> None:
    page = new_page()
    open_page(page, demo.station.url)
    panel = demo.station.panels.map2d
    wait_until(lambda: panel.sent > 3, 30, "the first maps")
    assert panel.last_map is not None and panel.last_map.orientation == "north"
    # the page's "Map up" dropdown (a Mantine select): heading up is what gets drawn next
    page.locator(f'[id="{panel.orientation._impl.uuid}"]').first.click()
    page.get_by_role("option", name="heading", exact=True).click()
    wait_until(lambda: panel.up == "heading", 15, "the dropdown's value at the server")
    wait_until(
        lambda: panel.last_map is not None and panel.last_map.orientation == "heading",
        15,
        "a heading-up map",
    )
    sent = panel.sent
    wait_until(lambda: panel.sent > sent + 2, 15, "heading-up maps to stream")
    m = panel.last_map
    assert m is not None
    snap = demo.session.latest()
    assert snap is not None  # the drone turns slowly: its heading is near the map's up
    yaw = yaw_from_rot(np.asarray(snap.T_world_body)[:3, :3])
    assert abs(math.remainder(m.up_rad - yaw, math.tau)) < 0.5
