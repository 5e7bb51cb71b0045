"""End to end over real UDP on 127.0.0.1: `safeland sim-vehicle` (PX4 / ArduPilot rules) and
`safeland live --headless --exit-when-landed` land in the simulator's world while a person walks
into the landing zone; the recording shows the intervention, the mode changes and every ACK.
The same through MAVProxy as a third-party router. The three landings fly at the same time."""

from __future__ import annotations

import json
import shutil
import sys
from collections.abc import Iterator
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


class Flight:
    """One landing (vehicle, optional router, ground station) started in the background."""

    def __init__(self, tmp: Path) -> None:
        self.procs = Procs(tmp)
        self.tmp = tmp
        self.live: Any = None
        self._result: tuple[list[dict[str, Any]], dict[str, Any]] | None = None

    def result(self) -> tuple[list[dict[str, Any]], dict[str, Any]]:
        """Wait for the ground station to exit; its recorded events and summary."""
        if self._result is None:
            rc = self.live.wait(timeout=120)
            for p in self.procs.procs:
                p.stop()  # the vehicle prints its people's log as it stops
            out = self.live.output()
            assert rc == 0, f"live exited {rc}:\n{out[-3000:]}\n--- others:\n{self.others()}"
            self._result = (
                read_events(self.tmp / "live.mcap"),
                json.loads((self.tmp / "live.json").read_text()),
            )
        return self._result

    def others(self) -> str:
        """The last output of the vehicle (its people's log) and the router."""
        return "\n".join(p.output()[-1500:] for p in self.procs.procs if p is not self.live)


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Flight]]:
    """The three landings run at once (each on its own ports), to keep the suite short."""
    out: dict[str, Flight] = {}
    try:
        for autopilot in ("px4", "ardupilot"):
            f = Flight(tmp_path_factory.mktemp(f"flight_{autopilot}"))
            port = free_udp_port()
            f.procs.start(_vehicle_args(f"udpin:127.0.0.1:{port}", autopilot, 1), "vehicle")
            f.live = f.procs.start(_live_args(f"udpout:127.0.0.1:{port}", autopilot, f.tmp), "live")
            out[autopilot] = f
        mavproxy = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
        if Path(mavproxy).is_file():
            f = Flight(tmp_path_factory.mktemp("flight_mavproxy"))
            a, b = free_udp_port(), free_udp_port()
            f.procs.start(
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
                cwd=f.tmp,
            )
            f.procs.start(_vehicle_args(f"udpout:127.0.0.1:{a}", "px4", 1), "vehicle")
            f.live = f.procs.start(_live_args(f"udpin:127.0.0.1:{b}", "auto", f.tmp), "live")
            out["mavproxy"] = f
        yield out
    finally:
        for f in out.values():
            f.procs.stop_all()


def _check_flight(flight: Flight, mode: str) -> None:
    events, summary = flight.result()
    kinds = [e["kind"] for e in events]
    # the tree intervened because a person was in the landing zone
    iv = [e for e in events if e["kind"] in INTERVENTIONS]
    assert iv, f"no intervention recorded; event kinds: {sorted(set(kinds))}\n{flight.others()}"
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
    assert stats["landed"] and summary["link"]["bad_crc"] == 0
    # an overloaded machine may starve a process past the 0.5 s telemetry limit: that is a real
    # link loss, handled as one; every loss must have been restored before the landing
    losses = [e for e in link if e["status"] == "lost"]
    restores = [e for e in link if e["status"] == "restored"]
    assert len(losses) == stats["link_losses"] == len(restores)


@pytest.mark.parametrize(("autopilot", "mode"), [("px4", "OFFBOARD"), ("ardupilot", "GUIDED")])
def test_lands_with_person_intruding(flights: dict[str, Flight], autopilot: str, mode: str) -> None:
    _check_flight(flights[autopilot], mode)
    assert flights[autopilot].result()[1]["link"]["autopilot"] == autopilot


def test_lands_through_mavproxy(flights: dict[str, Flight]) -> None:
    need("mavproxy" in flights, "mavproxy.py not installed (make install adds it)")
    _check_flight(flights["mavproxy"], "OFFBOARD")
    assert flights["mavproxy"].result()[1]["link"]["autopilot"] == "px4"
