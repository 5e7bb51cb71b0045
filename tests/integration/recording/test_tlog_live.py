"""The station's own tlog: `MavlinkLink` raw frames from the simulated vehicle over UDP loopback,
written by `TlogWriter`, read back by the tlog reader (pymavlink) and checked against the link."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from safeland.mavlink.link import MavlinkLink
from safeland.recording.autopilot_log import read_autopilot_log
from safeland.recording.sniff import sniff
from safeland.recording.tlog import TlogWriter
from tests.integration.mavlink.support import SAFELAND, Procs, free_udp_port


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_station_tlog_reads_back(tmp_path: Path, autopilot: str) -> None:
    port = free_udp_port()
    procs = Procs(tmp_path)
    out = tmp_path / "live.tlog"
    try:
        procs.start(
            [*SAFELAND, "sim-vehicle", "--mavlink", f"udpin:127.0.0.1:{port}",
             "--autopilot", autopilot, "--seed", "0", "--people", "0", "--start-alt", "20"],
            "vehicle",
        )  # fmt: skip
        writer = TlogWriter(out)
        link = MavlinkLink(f"udpout:127.0.0.1:{port}", autopilot=autopilot)
        link.add_raw_hook(writer.write)
        try:
            link.connect(20.0)
            time.sleep(3.0)
            # flushed while running: a crash now would leave the frames so far on disk
            assert out.stat().st_size > 0
            last = link.telemetry()
        finally:
            link.close()
            writer.close()
        state = link.state()
    finally:
        procs.stop_all()
    assert sniff(out).kind == "tlog"
    log = read_autopilot_log(out)
    assert log.format == "tlog" and log.autopilot == autopilot
    assert log.bad_packets == 0
    # everything the link received is in the file (its own counters exclude the GCS's traffic)
    assert sum(log.counts.values()) == writer.frames >= state.messages > 50
    assert log.has_position and log.modes and log.heartbeat_t_s.size >= 2
    assert last.T_world_body is not None
    # the last pose read back is the link's last pose (both ENU)
    np.testing.assert_allclose(log.xyz_m[-1], last.T_world_body[:3, 3], atol=0.05)
    assert log.start_unix_s is not None and abs(log.start_unix_s - time.time()) < 60
