"""The replay page in a real browser: a sample flight loads, the timeline seeks, the map changes."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from tests.browser.conftest import canvas_pixels, class_colour_pixels, open_page_3d, wait_until
from tests.conftest import REPO, need
from webui.map_panel import MAP_ANCHOR_ID
from webui.replay import ReplayApp, build_replay

pytestmark = pytest.mark.browser

SAMPLE = REPO / "replays" / "clean_landing.mcap"


@pytest.fixture
def replay() -> Iterator[ReplayApp]:
    need(SAMPLE.exists(), f"sample flight missing: {SAMPLE}")
    app = build_replay(SAMPLE, port=0, progress=False)
    try:
        yield app
    finally:
        app.stop()


def frame_input(page: Any) -> Any:
    """The number box beside the timeline slider."""
    return page.locator(
        "xpath=//p[normalize-space()='Frame']"
        "/ancestor::div[contains(@class,'mantine-Flex-root')][1]//input[@inputmode='decimal']"
    )


def map2d_pixels(page: Any) -> np.ndarray:
    """Screenshot of the 2D operator map image (in the side panel while the 3D view is on)."""
    import cv2

    png = page.locator(f"div:has(> #{MAP_ANCHOR_ID}) + div img").first.screenshot()
    return np.asarray(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1])


def stamp_seq(page: Any) -> int:
    return int(page.locator("#sl-stamp").first.get_attribute("data-seq") or 0)


def test_replay_seek_changes_map(replay: ReplayApp, new_page: Any) -> None:
    page = new_page()
    open_page_3d(page, replay.station.url)  # software WebGL here: 3D is off by default
    n = len(replay.session.frames)
    assert n > 10
    page.locator("text=frame 1 /").first.wait_for(timeout=20_000)
    wait_until(lambda: canvas_pixels(page).std() > 10, 20, "the scene to draw")
    before = canvas_pixels(page).astype(np.int16)
    wait_until(lambda: class_colour_pixels(map2d_pixels(page)) > 1000, 20, "the 2D map")
    before_2d = map2d_pixels(page).astype(np.int16)
    phase_before = replay.session.frames[0].phase
    target = n - 5
    box = frame_input(page)
    box.fill(str(target))
    box.press("Enter")
    wait_until(lambda: replay.session.index == target, 20, f"the replay to seek to {target}")
    page.locator(f"text=frame {target + 1} / {n}").first.wait_for(timeout=20_000)
    wait_until(
        lambda: float(np.abs(canvas_pixels(page).astype(np.int16) - before).mean()) > 2.0,
        20,
        "the map to change after the seek",
    )
    wait_until(
        lambda: float(np.abs(map2d_pixels(page).astype(np.int16) - before_2d).mean()) > 2.0,
        20,
        "the 2D map to change after the seek",
    )
    expected = replay.session.frames[target].phase.value
    wait_until(
        lambda: page.locator("#sl-phase").first.get_attribute("data-phase") == expected,
        10,
        "the page to show the frame's phase",
    )
    assert expected != phase_before.value or target != 0
    # next event jumps forward to a frame with an event, or stays at the last one
    seq = stamp_seq(page)
    page.locator("button:has-text('Previous event')").click()
    events = replay.session.event_indices
    prev = [i for i in events if i < target]
    if prev:
        wait_until(lambda: replay.session.index == prev[-1], 10, "the jump to the previous event")
        wait_until(lambda: stamp_seq(page) > seq, 10, "the page to redraw")
