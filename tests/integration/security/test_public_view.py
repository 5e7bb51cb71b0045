"""What a viewer without the PIN receives from a page reachable from a network (--public-view),
read off the websocket by a scripted client (no browser) while the real demo flies."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from safeland.core.errors import ConfigError
from tests.integration.security.viser_client import PageClient
from webui.demo import DemoApp, build_demo
from webui.network import NetworkPolicy, default_policy, set_default_policy

PIN = "8215-3390-7741"
#: what carries the flight: camera and map images, plots, the event log
SECRET_GUI = ("GuiImageMessage", "GuiUplotMessage", "GuiPlotlyMessage")


@contextmanager
def demo(public_view: str, *, behind_proxy: bool = True) -> Iterator[DemoApp]:
    """The closed-loop demo on loopback, as if behind the TLS proxy (reachable from a network)."""
    before = default_policy()
    set_default_policy(NetworkPolicy(behind_proxy=behind_proxy, public_view=public_view))
    app = build_demo(port=0, pin=PIN)
    try:
        yield app
    finally:
        app.stop()
        set_default_policy(before)


def _watch(app: DemoApp, seconds: float) -> PageClient:
    """A client that reads the page for `seconds` once the flight has produced frames."""
    client = PageClient(app.station.port)
    client.pump(seconds)
    deadline = time.monotonic() + 60.0  # a loaded machine: wait for a few drawn frames
    while app.station.draw_count < 5 and time.monotonic() < deadline:
        client.pump(0.5)
    assert app.station.draw_count >= 5, "the demo drew nothing: nothing to leak"
    client.pump(0.5)
    return client


def _scene(messages: list[dict[str, Any]]) -> list[str]:
    """Scene nodes and their updates (positions, trajectory, people, the 3D map)."""
    return [str(m["type"]) for m in messages if "name" in m]


def _html(messages: list[dict[str, Any]]) -> str:
    parts = []
    for m in messages:
        props = m.get("props") or {}
        parts.append(str(props.get("content", "")))
        parts.append(str((m.get("updates") or {}).get("content", "")))
    return "".join(parts)


def _phase_seen(messages: list[dict[str, Any]]) -> bool:
    return 'data-phase="' in _html(messages) and any(
        f'data-phase="{p}"' in _html(messages) for p in ("SEARCH", "APPROACH", "DESCEND")
    )


def test_status_view_sends_the_phase_and_nothing_of_the_flight() -> None:
    with demo("status") as app:
        viewer = _watch(app, 3.0)
        msgs = list(viewer.messages)
        types = {str(m["type"]) for m in msgs}
        assert not _scene(msgs), sorted(set(_scene(msgs)))[:10]
        assert not types & set(SECRET_GUI), types & set(SECRET_GUI)
        assert "sl-log" not in _html(msgs)  # no event log
        assert _phase_seen(msgs)  # the phase panel does come
        # every update it gets is for an element it was sent (none for the hidden camera/map)
        updates = [m for m in msgs if m["type"] == "GuiUpdateMessage"]
        assert updates and all(str(u["uuid"]) in viewer.elements for u in updates)
        labels = viewer.labels()
        assert "Operator PIN" in labels and "Unlock" in labels
        small = viewer.bytes_received
        # an operator on the same page, once unlocked, gets all of it, caught up to now
        viewer.send_update(viewer.find("Operator PIN"), {"value": PIN})
        viewer.click(viewer.find("Unlock"))
        viewer.pump(2.0)
        after = viewer.messages[len(msgs) :]  # what came once unlocked
        assert len(app.station.gate.unlocked_clients()) == 1
        assert _scene(after), "no scene after unlocking"
        assert any(m["type"] == "GuiImageMessage" for m in after)  # camera and map
        assert "sl-log" in _html(after)
        assert viewer.bytes_received - small > 5 * small
        viewer.close()


def test_none_view_sends_only_the_pin_box() -> None:
    with demo("none") as app:
        viewer = _watch(app, 2.0)
        msgs = viewer.messages
        assert not _scene(msgs)
        assert not _phase_seen(msgs) and "sl-phase" not in _html(msgs)
        assert {str(m["type"]) for m in msgs} & set(SECRET_GUI) == set()
        folders = [m["props"].get("label") for m in msgs if m["type"] == "GuiFolderMessage"]
        assert folders == ["Operator"], folders  # the folder of the PIN box, no other panel
        assert "Operator PIN" in viewer.labels()
        viewer.close()


def test_full_view_and_loopback_send_everything() -> None:
    for kw in ({"public_view": "full"}, {"public_view": "none", "behind_proxy": False}):
        with demo(**kw) as app:  # type: ignore[arg-type]
            viewer = _watch(app, 2.5)
            msgs = viewer.messages
            assert _scene(msgs), kw
            assert any(m["type"] == "GuiImageMessage" for m in msgs), kw
            assert _phase_seen(msgs) and "sl-log" in _html(msgs), kw
            viewer.close()


def test_public_view_choice_is_checked() -> None:
    with pytest.raises(ConfigError, match="--public-view: one of full, status, none"):
        NetworkPolicy(public_view="camera")
    assert NetworkPolicy().public_view == "status"  # the default on a network


def test_public_view_option_of_demo_and_replay() -> None:
    from safeland.cli.commands.demo_cmd import _network
    from safeland.cli.main import build_parser

    before = default_policy()
    try:
        for argv, want in (
            (["demo", "--behind-proxy"], "status"),
            (["demo", "--public-view", "none"], "none"),
            (["replay", "x.mcap", "--public-view", "full"], "full"),
        ):
            _network(build_parser().parse_args(argv))
            assert default_policy().public_view == want, argv
    finally:
        set_default_policy(before)
    proc = subprocess.run(
        [sys.executable, "-m", "safeland", "demo", "--public-view", "camera", "--no-browser"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "--public-view" in proc.stderr, proc.stderr
