"""The page of `safeland live` in a real browser, over real MAVLink on 127.0.0.1: the simulated
vehicle (`safeland sim-vehicle`) and `safeland live` run as processes; the page shows the
phase, and an unlocked operator's Pause reaches the vehicle's tree (OPERATOR_HOLD)."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.browser.conftest import (
    PIN,
    map_colour_pixels,
    open_page,
    phase,
    unlock_with_pin,
    wait_until,
)
from tests.integration.mavlink.support import SAFELAND, Procs, free_udp_port

pytestmark = pytest.mark.browser


@pytest.fixture
def live(tmp_path: Path) -> Iterator[tuple[str, Procs]]:
    """sim-vehicle + live with its page on a free port; every process is stopped."""
    import os

    procs = Procs(tmp_path)
    port = free_udp_port()
    try:
        procs.start(
            [
                *SAFELAND,
                "sim-vehicle",
                "--mavlink",
                f"udpin:127.0.0.1:{port}",
                "--autopilot",
                "px4",
                "--seed",
                "0",
                "--people",
                "0",
                "--start-alt",
                "80",
            ],
            "vehicle",
        )
        os.environ["SAFELAND_OPERATOR_PIN"] = PIN
        try:
            p = procs.start(
                [
                    *SAFELAND,
                    "live",
                    "--mavlink",
                    f"udpout:127.0.0.1:{port}",
                    "--camera",
                    "sim:",
                    "--autopilot",
                    "px4",
                    "--port",
                    "0",
                    "--no-browser",
                    "--max-s",
                    "150",
                    "--record",
                    str(tmp_path / "live.mcap"),
                ],
                "live",
            )
        finally:
            os.environ.pop("SAFELAND_OPERATOR_PIN", None)
        url = ""
        t_end = time.monotonic() + 60
        while time.monotonic() < t_end and not url:
            m = re.search(r"page at (http://127\.0\.0\.1:\d+/)", p.output())
            url = m.group(1) if m else ""
            if p.wait(0.2) is not None:
                break
        if not url:
            pytest.fail(f"live did not serve its page:\n{p.output()[-2000:]}")
        yield url, procs
    finally:
        procs.stop_all()


def test_live_page_operator_pause(live: tuple[str, Procs], new_page: Any, tmp_path: Path) -> None:
    url, procs = live
    page = new_page()
    open_page(page, url)
    wait_until(lambda: phase(page) not in ("", "FAILSAFE_HOLD"), 60, "a flying phase")
    # the 2D operator map is there (software WebGL: no 3D view), streaming in class colours
    wait_until(lambda: map_colour_pixels(page) > 1000, 60, "the 2D map in class colours")
    assert page.evaluate("() => document.documentElement.dataset.slView") == "2d"
    unlock_with_pin(page, PIN)
    before = phase(page)
    page.locator("button:has-text('Pause')").click(timeout=60_000)

    def held() -> bool:
        return phase(page) == "OPERATOR_HOLD"

    t_end = time.monotonic() + 30
    while time.monotonic() < t_end and not held():
        time.sleep(0.2)
    if not held():
        lines = page.locator(".sl-log").all_inner_texts()
        pytest.fail(f"no OPERATOR_HOLD after Pause (phase {before} -> {phase(page)}); log: {lines}")
    # the tree's answer (it arrives on a telemetry tick) is in the page's event log
    t_end = time.monotonic() + 20
    lines: list[str] = []
    while time.monotonic() < t_end:
        lines = page.locator(".sl-log").all_inner_texts()
        if any("operator: " in t and "hold" in t for t in lines):
            break
        time.sleep(0.3)
    else:
        pytest.fail(
            f"the tree's answer to Pause is not in the event log: {lines}\n"
            f"live: {procs.procs[1].output()[-3000:]}"
        )
    page.locator("button:has-text('Resume')").click(timeout=60_000)
    wait_until(lambda: phase(page) != "OPERATOR_HOLD", 30, "the hold to end after Resume")
    assert PIN not in procs.procs[1].output(), "a PIN given by the operator is never printed"
    procs.procs[1].stop()  # SIGTERM: live closes its recording
    from tests.integration.mavlink.support import read_events

    ops = [
        e
        for e in read_events(tmp_path / "live.mcap")
        if e.get("kind") == "operator" and e.get("command") == "Pause" and "client" in e
    ]
    assert ops and ops[0]["accepted"] is True, "the operator's Pause is not in the recording"
