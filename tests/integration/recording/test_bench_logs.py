"""`safeland bench logs`: the synthetic tlog it writes reads back as the flight it wrote."""

from __future__ import annotations

from pathlib import Path

import pytest

from safeland.analysis.telemetry_review import review_log
from safeland.bench.logs import write_synthetic_tlog
from safeland.recording.autopilot_log import read_autopilot_log


def test_synthetic_tlog_is_the_flight_written(tmp_path: Path) -> None:
    p = write_synthetic_tlog(tmp_path / "s.tlog", minutes=2.0)
    log = read_autopilot_log(p)
    assert log.duration_s == pytest.approx(120.0, abs=0.1)
    assert log.pose_t_s.size == 120 * 30 and log.height_source == "rangefinder"
    assert [m.mode for m in log.modes] == ["TAKEOFF", "MISSION", "LAND"]
    r = review_log(log)
    assert r.flight and len(r.touchdowns) == 1
    # the descent at 0.6 m/s from 30 m starts 60 s before the end: touchdown 50 s later
    assert r.touchdowns[0]["t_s"] == pytest.approx(110.0, abs=0.6)
    assert r.touchdowns[0]["source"] == "EXTENDED_SYS_STATE"
    (d,) = r.descents
    assert d["sink_mps_p50"] == pytest.approx(0.6, abs=0.01) and d["from_m"] == pytest.approx(
        30, abs=1
    )
    assert r.link_gaps == []  # 30 Hz telemetry, 1 Hz heartbeat: the station would never hold
