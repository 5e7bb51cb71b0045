"""End to end over real UDP on 127.0.0.1: `safeland sim-vehicle` (PX4 / ArduPilot rules) and
`safeland live --headless --exit-when-landed` land in the simulator's world while a person walks
into the landing zone; the recording shows the intervention, the mode changes and every ACK.
The same through MAVProxy as a third-party router."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import need

from .support import SAFELAND, Procs, free_udp_port, read_events

INTERVENTIONS = ("pause", "abort", "reroute")


def _vehicle_args(uri: str, autopilot: str, people: int) -> list[str]:
    return [
        *SAFELAND,
        "sim-vehicle",
        "--mavlink",
        uri,
        "--autopilot",
        autopilot,
        "--seed",
        "0",
        "--people",
        str(people),
        "--start-alt",
        "20",
    ]


def _live_args(uri: str, autopilot: str, tmp: Path) -> list[str]:
    return [
        *SAFELAND,
        "live",
        "--mavlink",
        uri,
        "--camera",
        "sim:",
        "--autopilot",
        autopilot,
        "--headless",
        "--exit-when-landed",
        "--record",
        str(tmp / "live.mcap"),
        "--json",
        str(tmp / "live.json"),
        "--max-s",
        "75",
    ]


def _fly(procs: Procs, live_args: list[str]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    live = procs.start(live_args, "live")
    rc = live.wait(timeout=90)
    out = live.output()
    assert rc == 0, f"live exited {rc}:\n{out[-3000:]}\n--- vehicle:\n" + "\n".join(
        p.output()[-1500:] for p in procs.procs if p is not live
    )
    tmp = procs.tmp
    return read_events(tmp / "live.mcap"), json.loads((tmp / "live.json").read_text())


def _check_flight(events: list[dict[str, Any]], summary: dict[str, Any], mode: str) -> None:
    kinds = [e["kind"] for e in events]
    # the tree intervened because a person was in the landing zone
    iv = [e for e in events if e["kind"] in INTERVENTIONS]
    assert iv, f"no intervention recorded; event kinds: {sorted(set(kinds))}"
    assert any("person" in e.get("reason", "") for e in iv if e["kind"] in ("pause", "abort"))
    # link events: the autopilot, the mode it was put in, accepted mode change and land
    link = [e for e in events if e["kind"] == "link"]
    statuses = [e["status"] for e in link]
    assert "autopilot" in statuses and "connected" in statuses
    modes = [e.get("mode") for e in link if e["status"] == "mode"]
    assert mode in modes
    acks = [e["ack"] for e in link if e["status"] in ("ack", "rejected", "no_ack")]
    assert any(a["label"] == "mode" and a["result"] == "ACCEPTED" for a in acks)
    assert any(a["label"] == "land" and a["result"] == "ACCEPTED" for a in acks)
    # every command sent is recorded
    sent = [e for e in events if e["kind"] == "command"]
    assert {e["what"] for e in sent} >= {"setpoint", "land"}
    assert "landed" in kinds or any(e.get("what") == "landed" for e in events)
    stats = summary["stats"]
    assert stats["landed"] and stats["link_losses"] == 0
    assert summary["link"]["bad_crc"] == 0


@pytest.mark.parametrize(("autopilot", "mode"), [("px4", "OFFBOARD"), ("ardupilot", "GUIDED")])
def test_lands_with_person_intruding(procs: Procs, autopilot: str, mode: str) -> None:
    port = free_udp_port()
    procs.start(_vehicle_args(f"udpin:127.0.0.1:{port}", autopilot, 1), "vehicle")
    events, summary = _fly(procs, _live_args(f"udpout:127.0.0.1:{port}", autopilot, procs.tmp))
    _check_flight(events, summary, mode)
    assert summary["link"]["autopilot"] == autopilot


def test_lands_through_mavproxy(procs: Procs) -> None:
    mavproxy = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
    need(Path(mavproxy).is_file(), "mavproxy.py not installed (make install adds it)")
    a, b = free_udp_port(), free_udp_port()
    procs.start(
        [
            sys.executable,
            mavproxy,
            f"--master=udpin:127.0.0.1:{a}",
            f"--out=udpout:127.0.0.1:{b}",
            "--daemon",
            "--non-interactive",
            "--streamrate=-1",
            "--no-state",
            "--default-modules=output",
        ],
        "mavproxy",
        cwd=procs.tmp,
    )
    procs.start(_vehicle_args(f"udpout:127.0.0.1:{a}", "px4", 1), "vehicle")
    events, summary = _fly(procs, _live_args(f"udpin:127.0.0.1:{b}", "auto", procs.tmp))
    _check_flight(events, summary, "OFFBOARD")
