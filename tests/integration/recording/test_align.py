"""`report FLIGHT --autopilot-log LOG`: a simulated flight (replays/abort_reroute.mcap) and a tlog
written from its own trajectory with a known offset and no shared clock: recovered within 0.1 s."""

from __future__ import annotations

import json
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from safeland.analysis.align import align_log, align_tracks
from safeland.analysis.load import load_flight_streams
from safeland.cli.main import main
from safeland.core.errors import SafelandError
from safeland.recording.autopilot_log import read_autopilot_log

REPLAY = Path(__file__).resolve().parents[3] / "replays" / "abort_reroute.mcap"


def _tlog_from_track(
    path: Path,
    t_s: np.ndarray,
    xyz_m: np.ndarray,
    *,
    start_at_s: float,
    unix0_s: float,
    custom_mode: Callable[[float], int] = lambda _t: 6 << 16,
) -> None:
    """A PX4-like tlog of the track from flight time `start_at_s` on, log t = 0 there; its
    HEARTBEATs (1 Hz, armed) carry `custom_mode(log t)` (default: OFFBOARD throughout)."""
    from pymavlink.dialects.v20 import common as mav2

    mav = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    grid = np.arange(start_at_s, t_s[-1], 1 / 30)
    out = b""
    for k, tf in enumerate(grid):
        x, y, z = (float(np.interp(tf, t_s, xyz_m[:, i])) for i in range(3))
        tl = tf - start_at_s
        stamp = struct.pack(">Q", int((unix0_s + tl) * 1e6))
        if k % 30 == 0:
            hb = mav.heartbeat_encode(2, 12, 129, custom_mode(tl), 4)
            out += stamp + hb.pack(mav)
        out += stamp + mav.local_position_ned_encode(int(tl * 1e3), y, x, -z, 0, 0, 0).pack(mav)
    path.write_bytes(out)


@pytest.fixture(scope="module")
def streams():  # type: ignore[no-untyped-def]
    return load_flight_streams(REPLAY, progress=False)


@pytest.mark.parametrize("offset_s", [3.37, 0.0, 11.9])
def test_offset_recovered_by_height(tmp_path: Path, streams, offset_s: float) -> None:  # type: ignore[no-untyped-def]
    t = (streams.track_ns - streams.start_ns) / 1e9
    p = tmp_path / "ap.tlog"
    _tlog_from_track(p, t, streams.track_xyz_m, start_at_s=offset_s, unix0_s=1.7e9)
    log = read_autopilot_log(p)
    al = align_log(streams, log)
    assert al.method == "height cross-correlation"  # the replay runs on sim time, not UNIX
    assert al.offset_s == pytest.approx(offset_s, abs=0.1)
    assert al.peak > 0.9 and al.sharpness > 0.05


def test_shared_clock_used_when_both_carry_unix_time() -> None:
    from safeland.analysis.streams import FlightStreams
    from safeland.recording.autopilot_log import AutopilotLog

    s = FlightStreams(
        name="x", start_ns=1_700_000_000_000_000_000, end_ns=1_700_000_060_000_000_000
    )
    log = AutopilotLog(path=Path("x.tlog"), format="tlog", format_name="t", duration_s=100.0)
    log.start_unix_s = 1_700_000_000.0 - 12.5
    al = align_log(s, log)
    assert al.method == "clock" and al.offset_s == pytest.approx(-12.5)


def test_flat_peak_refused() -> None:
    t = np.linspace(0, 60, 600)
    with pytest.raises(SafelandError, match="flat correlation peak"):
        align_tracks(t, np.full(600, 10.0), t, np.full(600, 10.0))


def test_report_with_autopilot_log(tmp_path: Path, streams, capsys) -> None:  # type: ignore[no-untyped-def]
    t = (streams.track_ns - streams.start_ns) / 1e9
    p = tmp_path / "ap.tlog"
    _tlog_from_track(p, t, streams.track_xyz_m, start_at_s=3.37, unix0_s=1.7e9)
    out, js = tmp_path / "r.html", tmp_path / "r.json"
    rc = main(
        ["report", str(REPLAY), "--autopilot-log", str(p), "--out", str(out), "--json", str(js)]
    )
    assert rc == 0
    d = json.loads(js.read_text())["autopilot_log"]
    assert d["alignment"]["offset_s"] == pytest.approx(3.37, abs=0.1)
    assert d["events"][0]["kind"] == "mode" and d["events"][0]["text"] == "OFFBOARD"
    assert "Autopilot log: ap.tlog" in out.read_text()
    assert "offset +3.3" in capsys.readouterr().err
