"""The demo page in a real browser: loads, draws, changes phase; PIN-gated operator control."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import viser

from tests.browser.conftest import (
    ARTIFACTS,
    CAMERA_MESSAGE,
    PIN,
    canvas_pixels,
    class_colour_pixels,
    forge,
    open_page,
    open_page_3d,
    phase,
    pin_box,
    wait_until,
)
from webui.demo import DemoApp, build_demo

pytestmark = pytest.mark.browser

#: what the tree reports right after an operator abort
ABORT_PHASES = ("ABORT_CLIMB", "OPERATOR_HOLD")
#: phases in which an abort is still accepted (not yet committed to land)
FLYING = ("SEARCH", "APPROACH", "DESCEND", "PAUSED")


@pytest.fixture
def demo(tmp_path: Path) -> Iterator[DemoApp]:
    """A demo on a free loopback port, recording to tmp_path; always stopped."""
    try:
        import safeland.recording.recorder  # noqa: F401

        record: Path | None = tmp_path / "demo.mcap"
    except ImportError:
        record = None
    app = build_demo(port=0, pin=PIN, record=record)
    try:
        yield app
    finally:
        app.stop()


def recorded_events(path: Path) -> list[dict[str, Any]]:
    """JSON payloads of `/safeland/events` in a recording."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = []
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, _channel, _message, msg in reader.iter_decoded_messages(
            topics=["/safeland/events"]
        ):
            out.append(json.loads(msg.data))
    return out


def button(page: Any, label: str) -> Any:
    """A viser button by its label (a CSS query: role queries are slow on this busy page)."""
    return page.locator(f"button:has-text('{label}')")


def type_pin(page: Any, demo: DemoApp, pin: str) -> None:
    """Type into the PIN box and wait until the server holds the typed value (the box syncs
    its value asynchronously; Unlock reads the server's copy)."""
    pin_box(page).fill(pin)
    pin_box(page).press("Tab")
    wait_until(
        lambda: any(
            c.handles and getattr(c.handles[0], "value", None) == pin
            for c in list(demo.station._clients.values())
        ),
        15,
        "the typed PIN to reach the server",
    )


def unlock(page: Any, demo: DemoApp, pin: str = PIN) -> None:
    """Type the PIN and press Unlock; wait for the operator buttons."""
    type_pin(page, demo, pin)
    button(page, "Unlock").click()
    button(page, "Abort").wait_for(timeout=30_000)


def flying(page: Any) -> None:
    """Wait for a phase an operator command still changes; a flight that landed while the page
    came up (a loaded machine) is restarted with New landing (the page is unlocked)."""
    if phase(page) in ("LANDING", "LANDED"):
        button(page, "New landing").click()
    wait_until(lambda: phase(page) in FLYING, 60, "a flying phase")


def test_demo_page_draws_and_phase_changes(demo: DemoApp, new_page: Any) -> None:
    page = new_page()
    open_page_3d(page, demo.station.url)  # software WebGL here: 3D is off by default
    first = phase(page)
    seen = {first}
    wait_until(lambda: bool(seen.add(phase(page))) or len(seen) >= 2, 40, "a phase change")
    # the map is drawn in class colours on a canvas that is not blank
    wait_until(lambda: class_colour_pixels(canvas_pixels(page)) > 500, 20, "the map on canvas")
    rgb = canvas_pixels(page)
    assert rgb.std() > 10, "3D canvas looks blank"
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 50
    ARTIFACTS.mkdir(exist_ok=True)
    close = page.locator("button.mantine-Notification-closeButton")
    if close.count():  # chromium's "software WebGL" notice covers the scene
        close.first.click()
        time.sleep(1.0)  # its fade-out
    page.screenshot(path=str(ARTIFACTS / "demo.png"))
    # the stamp the page shows is the session's latest (the page keeps up)
    seq = int(page.locator("#sl-stamp").get_attribute("data-seq") or 0)
    latest = demo.session.latest()
    assert latest is not None and latest.seq - seq < 30


def test_unlock_abort_recorded(demo: DemoApp, new_page: Any) -> None:
    page = new_page()
    open_page(page, demo.station.url)
    assert button(page, "Abort").count() == 0
    type_pin(page, demo, "0000")
    button(page, "Unlock").click()
    wait_until(
        lambda: any(line.kind == "unlock_failed" for line in demo.session.operator_log),
        10,
        "the wrong PIN to be logged",
    )
    assert button(page, "Abort").count() == 0
    # the wrong PIN made this address wait (the gate's back-off, 1 s after a first failure):
    # an attempt before that is refused, as it would be for an attacker
    time.sleep(demo.station.gate.base_backoff_s + 0.3)
    unlock(page, demo)
    flying(page)
    button(page, "Abort").click()
    t_end = time.monotonic() + 30
    while time.monotonic() < t_end and phase(page) not in ABORT_PHASES:
        time.sleep(0.2)
    if phase(page) not in ABORT_PHASES:
        snap = demo.session.latest()
        log = [line.text for line in snap.log[-8:]] if snap else []
        pytest.fail(f"no abort phase on the page (phase {phase(page)}); log: {log}")
    ops = [line for line in demo.session.operator_log if line.kind == "operator"]
    assert ops and ops[-1].data["command"] == "Abort"
    assert ops[-1].data["client"] in demo.station.gate.unlocked_clients()
    recs = demo.session.recordings
    demo.stop()  # closes the recording
    if not recs or recs[0] is None:
        pytest.skip("recorder not available: cannot check the recording")
    events = recorded_events(Path(recs[0]))
    op = [e for e in events if e.get("kind") == "operator" and e.get("command") == "Abort"]
    assert op, f"no operator Abort in the recording; events: {events[-5:]}"
    assert op[0]["client"] == str(ops[-1].data["client"])


def test_click_map_selects_spot(demo: DemoApp, new_page: Any) -> None:
    page = new_page()
    open_page_3d(page, demo.station.url)  # the pick is a click in the 3D view
    unlock(page, demo)

    def pick() -> bool:
        """Pick a point; False when the flight ended before the pick arrived (a loaded machine:
        the 90-degree simulated camera lands the demo in about 40 s of flight)."""
        flying(page)
        seen = len(demo.session.operator_log)
        button(page, "Pick spot on map").click()
        button(page, "Click the map…").wait_for(timeout=10_000)
        box = page.locator("canvas[data-engine]").first.bounding_box()
        assert box is not None
        # the initial view looks at the start area; the lower middle of the canvas is ground
        page.mouse.click(box["x"] + box["width"] * 0.4, box["y"] + box["height"] * 0.65)
        t_end = time.monotonic() + 10
        while True:
            new = demo.session.operator_log[seen:]
            if any(ln.kind == "operator" and ln.data.get("command") == "SelectSpot" for ln in new):
                return True
            if any(ln.kind == "ignored" and "the flight is over" in ln.text for ln in new):
                return False
            if time.monotonic() > t_end:
                ops = [f"{line.kind}: {line.text}" for line in demo.session.operator_log[-4:]]
                pytest.fail(f"no SelectSpot command (phase {phase(page)}); operator log: {ops}")
            time.sleep(0.1)

    assert any(pick() for _ in range(3)), "every pick came after the flight had landed"

    # the tree answers the override: accepted or rejected with a reason
    def answered() -> bool:
        snap = demo.session.latest()
        return snap is not None and any(
            line.kind in ("override", "override_rejected")
            or (line.kind == "operator" and line.text.startswith("operator:"))
            for line in snap.log
        )

    wait_until(answered, 10, "the tree's answer to the override")


def test_locked_client_sees_no_controls_and_forgery_is_refused(
    demo: DemoApp, new_page: Any
) -> None:
    operator = new_page()
    open_page(operator, demo.station.url)
    unlock(operator, demo)
    viewer = new_page()
    open_page(viewer, demo.station.url)
    assert pin_box(viewer).count() == 1
    for name in ("Abort", "Pause", "Resume", "Pick spot on map", "Clear override"):
        assert button(viewer, name).count() == 0
    wait_until(lambda: phase(viewer) in FLYING, 20, "a flying phase")
    # the viewer forges: the operator's Abort button by uuid, and a map click (SelectSpot)
    op_id = next(iter(demo.station.gate.unlocked_clients()))
    controls = demo.station._clients[op_id]
    abort_uuid = next(h for h in controls.handles if getattr(h, "label", "") == "Abort")._impl.uuid
    n_before = len(demo.session.operator_log)
    sent = forge(
        viewer,
        viser.__version__,
        [
            CAMERA_MESSAGE,
            {"type": "GuiUpdateMessage", "uuid": abort_uuid, "updates": {"value": True}},
            {
                "type": "ScenePointerMessage",
                "event_type": "click",
                "ray_origin": [0.0, 0.0, 60.0],
                "ray_direction": [0.0, 0.0, -1.0],
                "screen_pos": [[0.5, 0.5]],
                "modifier": None,
            },
        ],
    )
    assert sent
    wait_until(
        lambda: any(line.kind == "refused" for line in demo.session.operator_log[n_before:]),
        10,
        "the forged command to be refused",
    )
    new = demo.session.operator_log[n_before:]
    assert not [line for line in new if line.kind == "operator"], new
    refused = [line for line in new if line.kind == "refused"]
    assert refused[0].data["command"] == "SelectSpot"
    assert refused[0].data["client"] not in demo.station.gate.unlocked_clients()
    time.sleep(0.5)
    assert phase(viewer) not in ABORT_PHASES or phase(operator) in ABORT_PHASES
    assert not any(line.kind == "abort" and "operator" in line.text for line in new)
