"""`replay FLIGHT --autopilot-log LOG` in a real browser: the simulated flight and its tlog 3.37 s
in (OFFBOARD, then LAND from log t = 12 s); seeking the timeline moves the autopilot's mode."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.browser.conftest import ARTIFACTS, open_page, wait_until
from tests.browser.test_replay_page import frame_input
from tests.integration.recording.test_align import REPLAY
from tests.integration.webui.test_replay_autopilot import LAND_AT_LOG_S, OFFSET_S, write_test_tlog
from webui.replay import ReplayApp, build_replay

pytestmark = pytest.mark.browser


@pytest.fixture
def replay(tmp_path: Path) -> Iterator[ReplayApp]:
    from webui.autopilot_panel import AutopilotView

    view = AutopilotView.load(REPLAY, write_test_tlog(tmp_path / "ap.tlog"))
    app = build_replay(REPLAY, port=0, progress=False, autopilot=view)
    try:
        yield app
    finally:
        app.stop()


def _mode(page: Any) -> tuple[str | None, str | None]:
    el = page.locator("#sl-autopilot").first
    return el.get_attribute("data-t"), el.get_attribute("data-mode")


def test_seek_shows_the_autopilot_mode_of_that_time(replay: ReplayApp, new_page: Any) -> None:
    page = new_page()
    open_page(page, replay.station.url)
    page.locator("#sl-autopilot").first.wait_for(timeout=20_000)
    page.locator("#sl-autopilot-timeline svg").first.wait_for(timeout=20_000)
    ts = np.array([f.t_s for f in replay.session.frames])
    box = frame_input(page)
    land_at = OFFSET_S + LAND_AT_LOG_S
    for want_t, want_mode in ((9.0, "OFFBOARD"), (land_at + 2.0, "LAND"), (1.0, "")):
        i = int(np.argmin(np.abs(ts - want_t)))
        box.fill(str(i))
        box.press("Enter")
        want = (f"{ts[i]:.2f}", want_mode)
        wait_until(lambda w=want: _mode(page) == w, 20, f"the page to show {want}")  # type: ignore[misc]
    assert page.locator("#sl-autopilot-events").first.inner_text().count("offboard_exit") == 1
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "replay_autopilot.png"), full_page=True)
