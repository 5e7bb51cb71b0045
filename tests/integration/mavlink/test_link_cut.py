"""The link cut mid-descent (a UDP relay between `safeland live` and `safeland sim-vehicle` that
drops everything both ways): the ground station declares the link lost within 1 s, the vehicle
holds within 1.5 s, and after reconnection the descent resumes only once the spot is re-validated.

The relay also taps what the vehicle sends (its own LOCAL_POSITION_NED) while it drops it: that is
the truth the hold time is measured on."""

from __future__ import annotations

import json
import math
import select
import socket
import threading
import time
from dataclasses import dataclass, field

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from .support import SAFELAND, Procs, free_udp_port, read_events, wait_for


@dataclass
class Relay:
    """GCS <-> relay <-> vehicle over UDP, cuttable both ways at once."""

    vehicle_port: int
    cut: bool = False
    #: (wall ns, altitude m, speed m/s) from the vehicle's LOCAL_POSITION_NED
    samples: list[tuple[int, float, float]] = field(default_factory=list)
    #: (wall ns, setpoint altitude m) of the GCS's SET_POSITION_TARGET_LOCAL_NED that got through
    setpoints: list[tuple[int, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self._gcs: tuple[str, int] | None = None
        self._from_vehicle = mav2.MAVLink(None)
        self._from_vehicle.robust_parsing = True
        self._from_gcs = mav2.MAVLink(None)
        self._from_gcs.robust_parsing = True

    def run(self, stop: threading.Event) -> None:
        try:
            while not stop.is_set():
                ready, _, _ = select.select([self.front, self.back], [], [], 0.02)
                for s in ready:
                    data, addr = s.recvfrom(65535)
                    now = time.time_ns()
                    if s is self.front:
                        self._gcs = addr
                        if not self.cut:
                            for m in self._from_gcs.parse_buffer(data) or []:
                                if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                                    self.setpoints.append((now, -m.z))
                            self.back.sendto(data, ("127.0.0.1", self.vehicle_port))
                    else:
                        for m in self._from_vehicle.parse_buffer(data) or []:
                            if m.get_type() == "LOCAL_POSITION_NED":
                                speed = math.sqrt(m.vx**2 + m.vy**2 + m.vz**2)
                                self.samples.append((now, -m.z, speed))
                        if not self.cut and self._gcs is not None:
                            self.front.sendto(data, self._gcs)
        finally:
            self.front.close()
            self.back.close()

    def last(self) -> tuple[int, float, float] | None:
        return self.samples[-1] if self.samples else None


def _descending_between(relay: Relay, lo_m: float, hi_m: float) -> bool:
    s = relay.samples[-5:]
    if len(s) < 5:
        return False
    dz = s[-1][1] - s[0][1]
    return lo_m < s[-1][1] < hi_m and dz < -0.1


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_link_cut_mid_descent_holds_and_resumes_after_revalidation(
    procs: Procs, autopilot: str
) -> None:
    vport = free_udp_port()
    procs.start(
        [
            *SAFELAND,
            "sim-vehicle",
            "--mavlink",
            f"udpin:127.0.0.1:{vport}",
            "--autopilot",
            autopilot,
            "--people",
            "0",
            "--start-alt",
            "16",
        ],
        "vehicle",
    )
    relay = Relay(vport)
    stop = threading.Event()
    t = threading.Thread(target=relay.run, args=(stop,), daemon=True)
    t.start()
    try:
        rec = procs.tmp / "live.mcap"
        live = procs.start(
            [
                *SAFELAND,
                "live",
                "--mavlink",
                f"udpout:127.0.0.1:{relay.port}",
                "--camera",
                "sim:",
                "--headless",
                "--exit-when-landed",
                "--record",
                str(rec),
                "--json",
                str(procs.tmp / "live.json"),
                "--max-s",
                "70",
            ],
            "live",
        )
        assert wait_for(lambda: _descending_between(relay, 6.0, 12.0), 60.0), live.output()
        t_cut = time.time_ns()
        alt_cut = relay.samples[-1][1]
        relay.cut = True
        time.sleep(3.0)
        t_restore = time.time_ns()
        relay.cut = False
        rc = live.wait(timeout=60)
        assert rc == 0, live.output()[-3000:]
    finally:
        stop.set()
        t.join(timeout=5)

    # the vehicle held: from some moment <= 1.5 s after the cut, it stayed still until restore
    during = [(ts, z, v) for ts, z, v in relay.samples if t_cut <= ts <= t_restore]
    assert during, "no vehicle telemetry tapped during the cut"
    t_hold = None
    for i, (ts, _z, _v) in enumerate(during):
        if all(v < 0.2 for _t, _zz, v in during[i:]):
            t_hold = ts
            break
    assert t_hold is not None, "the vehicle never came to a hold during the cut"
    hold_s = (t_hold - t_cut) / 1e9
    drop_m = alt_cut - min(z for _t, z, _v in during)
    # the ground station saw the loss within 1 s
    events = read_events(rec)
    link = [e for e in events if e["kind"] == "link"]
    lost = [e for e in link if e["status"] == "lost" and e["stamp_ns"] >= t_cut]
    restored = [e for e in link if e["status"] == "restored" and e["stamp_ns"] >= t_cut]
    resumed = [e for e in link if e["status"] == "resume" and e["stamp_ns"] >= t_cut]
    assert lost and restored and resumed, sorted({e["status"] for e in link})
    detect_s = (lost[0]["stamp_ns"] - t_cut) / 1e9
    t_resume = resumed[0]["stamp_ns"]
    assert lost[0]["stamp_ns"] < restored[0]["stamp_ns"] < t_resume
    print(
        f"\n{autopilot}: link loss detected after {detect_s:.3f} s, vehicle holding after "
        f"{hold_s:.3f} s, dropped {drop_m:.2f} m during the cut; resumed "
        f"{(t_resume - t_restore) / 1e9:.2f} s after reconnection"
    )
    assert detect_s <= 1.0
    assert hold_s <= 1.5
    assert drop_m < 2.0
    # between reconnection and re-validation no setpoint asked for a descent
    for ts, z_sp in relay.setpoints:
        if t_restore <= ts < t_resume:
            z_now = min(relay.samples, key=lambda s, ts=ts: abs(s[0] - ts))[1]
            assert z_sp >= z_now - 0.35, (ts, z_sp, z_now)
    summary = json.loads((procs.tmp / "live.json").read_text())
    assert summary["stats"]["landed"] and summary["stats"]["link_losses"] >= 1
    assert not summary["link"]["taken_over"]
