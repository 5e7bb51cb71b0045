"""Issue 21 item 1: after repeated wrong operator PINs an alert reaches every viewer's event log
and the run's recording.

The real demo (`build_demo`: session, closed loop, page, recorder into tmp_path) on loopback; an
attacker and a bystander are two websocket clients (no browser). The bystander never types a
PIN: what it reads is the page's shared "Event log" element as the server sends it. The gate is
the product's, built with a short back-off and `alert_every=3` so three guesses take well under
a second instead of the default's 1 s + 2 s waits.
"""

from __future__ import annotations

import functools
import html
import re
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from safeland.core.config import SafelandConfig, SimConfig
from safeland.recording import open_flight
from tests.integration.security.viser_client import PageClient
from webui.demo import DemoApp, build_demo
from webui.gate import OperatorGate

PIN = "8215-3390-7741"
ALERT_EVERY = 3
#: the alert line of the event log (events_html): its kind is in data-kind
_LOG_LINE = re.compile(r'<div class="sl-log" data-kind="([^"]*)"[^>]*>(.*?)</div>')


@contextmanager
def demo(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, config: SafelandConfig | None = None
) -> Iterator[DemoApp]:
    """The closed-loop demo recording to tmp_path/run.mcap, its gate alerting every 3rd PIN."""
    monkeypatch.setattr(
        "webui.demo.OperatorGate",
        functools.partial(
            OperatorGate, base_backoff_s=0.05, max_backoff_s=0.1, alert_every=ALERT_EVERY
        ),
    )
    app = build_demo(port=0, pin=PIN, record=tmp_path / "run.mcap", config=config)
    try:
        assert app.station.gate.alert_every == ALERT_EVERY  # the patched gate is the one used
        yield app
    finally:
        app.stop()


def event_log(client: PageClient) -> list[tuple[str, str]]:
    """(kind, text) of the lines in this client's "Event log" element, as last sent to it."""
    folders = [
        u
        for u, m in client.elements.items()
        if m["type"] == "GuiFolderMessage" and m["props"].get("label") == "Event log"
    ]
    boxes = [u for u, m in client.elements.items() if m.get("container_uuid") in folders]
    if not boxes:
        return []  # not sent yet
    (box,) = boxes
    content = ""
    for m in client.messages:  # the creation, then its updates, in the order received
        if m.get("uuid") != box:
            continue
        if m["type"] == "GuiHtmlMessage":
            content = str(m["props"].get("content", ""))
        elif m["type"] == "GuiUpdateMessage" and "content" in (m.get("updates") or {}):
            content = str(m["updates"]["content"])
    return [(k, html.unescape(t)) for k, t in _LOG_LINE.findall(content)]


def wait_until(cond: Callable[[], bool], timeout_s: float, what: str, *pump: PageClient) -> None:
    """Poll `cond` (reading the clients' sockets meanwhile) until true or the deadline."""
    t_end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > t_end:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        if pump:
            for c in pump:
                c.pump(0.05)
        else:
            time.sleep(0.05)


def failed_lines(app: DemoApp) -> list[Any]:
    return [x for x in app.session.operator_log if x.kind == "unlock_failed"]


def wrong_pin(app: DemoApp, attacker: PageClient, bystander: PageClient, guess: str) -> None:
    """One wrong PIN that the gate checks (re-sent if it came during the back-off)."""
    gate = app.station.gate
    box, unlock = attacker.find("Operator PIN"), attacker.find("Unlock")
    want = gate.failures_total + 1
    for _ in range(20):
        logged = len(failed_lines(app)) + 1
        attacker.send_update(box, {"value": guess})
        attacker.click(unlock)
        # each click is one UnlockEvent the session logs, checked or refused unchecked
        wait_until(
            lambda: len(failed_lines(app)) >= logged,  # noqa: B023  (called in this iteration)
            5.0,
            "the attempt",
            attacker,
            bystander,
        )
        if gate.failures_total >= want:
            assert gate.failures_total == want
            return
    pytest.fail("the gate never checked the guess")


def alert_lines(client: PageClient) -> list[str]:
    return [t for k, t in event_log(client) if k == "alert" or "ALERT" in t]


def attack_and_check(app: DemoApp, bystander: PageClient) -> str:
    """Three wrong PINs from another client: no alert on the bystander's page before the third,
    exactly one after. Returns the attacker's client id."""
    attacker = PageClient(app.station.port)
    try:
        for k, guess in enumerate(("1111", "2222"), start=1):
            wrong_pin(app, attacker, bystander, guess)
            # the bystander's log is up to date with this failure, and holds no alert yet
            wait_until(
                lambda: sum(": wrong PIN;" in t for _, t in event_log(bystander)) >= k,  # noqa: B023
                5.0,
                f"failure {k} in the bystander's event log",
                bystander,
                attacker,
            )
            assert not alert_lines(bystander), event_log(bystander)
        assert not [x for x in app.session.operator_log if x.kind == "alert"]
        wrong_pin(app, attacker, bystander, "3333")
        wait_until(
            lambda: bool(alert_lines(bystander)),
            5.0,
            "the alert in the bystander's event log",
            bystander,
            attacker,
        )
        bystander.pump(0.3)  # anything more that comes
        (line,) = alert_lines(bystander)
        assert "ALERT: 3 wrong operator PINs" in line and "127.0.0.1" in line, line
        # the bystander saw it without the PIN: it never unlocked, it has no operator controls
        assert not app.station.gate.unlocked_clients()
        assert "Abort" not in bystander.labels() and "Operator PIN" in bystander.labels()
        return str(failed_lines(app)[-1].data["client"])
    finally:
        attacker.close()


def check_recording(path: Path, attacker_id: str) -> None:
    """The closed recording holds exactly one "alert" event, naming the address and client."""
    with open_flight(path, require=()) as flight:
        alerts = [e for e in flight.recorded_events if e.get("kind") == "alert"]
    assert len(alerts) == 1, alerts
    (a,) = alerts
    assert a["reason"].startswith("ALERT: 3 wrong operator PINs"), a
    assert a["address"] == "127.0.0.1" and a["client"] == attacker_id, a


def test_alert_reaches_a_bystander_and_the_recording(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with demo(tmp_path, monkeypatch) as app:
        bystander = PageClient(app.station.port)
        try:
            # its event log is live (the flight's own lines come) before the attack starts
            wait_until(lambda: bool(event_log(bystander)), 10.0, "a first log line", bystander)
            assert not app.session.loop.done  # type: ignore[union-attr]
            attacker_id = attack_and_check(app, bystander)
        finally:
            bystander.close()
        assert [Path(p) for p in app.session.recordings] == [tmp_path / "run.mcap"]
    check_recording(tmp_path / "run.mcap", attacker_id)  # stopped: the recording is closed


def test_alert_reaches_a_bystander_after_the_flight_is_over(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No frame comes any more to carry the log to the page: the alert must still reach it."""
    config = SafelandConfig(sim=SimConfig(max_time_s=0.5))  # a timeout after 5 frames
    with demo(tmp_path, monkeypatch, config) as app:
        bystander = PageClient(app.station.port)
        try:
            wait_until(
                lambda: any("flight over" in t for _, t in event_log(bystander)),
                10.0,
                "the end of the flight on the page",
                bystander,
            )
            attacker_id = attack_and_check(app, bystander)
        finally:
            bystander.close()
    check_recording(tmp_path / "run.mcap", attacker_id)
