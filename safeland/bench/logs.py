"""`safeland bench logs`: read + review time of autopilot logs (targets: < 3 s, 20-minute < 10 s).

Logs: the shared 3 MB ArduPilot DataFlash and 1 MB ArduPilot tlog (`../shared/data/logs`, or
`SAFELAND_SHARED`), and a 20-minute PX4-like tlog this bench writes itself (HEARTBEAT 1 Hz,
LOCAL_POSITION_NED and ATTITUDE_QUATERNION 30 Hz, DISTANCE_SENSOR 20 Hz, GLOBAL_POSITION_INT
5 Hz, EXTENDED_SYS_STATE 2 Hz: climb, hover, descend, land), cached in the temp folder.
Figures are wall and CPU seconds (`time.process_time`), since a shared machine inflates wall time.
"""

from __future__ import annotations

import math
import os
import struct
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["TARGETS_S", "bench_logs", "write_synthetic_tlog"]

#: log -> target read + review time, seconds
TARGETS_S = {"dataflash_3mb": 3.0, "tlog_1mb": 3.0, "tlog_20min": 10.0}
_SHARED_LOGS = {"dataflash_3mb": "arducopter_log171.bin", "tlog_1mb": "ardupilot_vtol.tlog"}


def _shared_logs_dir() -> Path:
    env = os.environ.get("SAFELAND_SHARED")
    root = Path(env) if env else Path(__file__).resolve().parents[3] / "shared"
    return root / "data" / "logs"


def write_synthetic_tlog(path: Path, *, minutes: float = 20.0, t0_unix_s: float = 1.7e9) -> Path:
    """A PX4-like tlog of `minutes` of flight at typical stream rates (see the module doc)."""
    from pymavlink.dialects.v20 import common as mav2

    mav = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    dur = minutes * 60.0
    rates = {"hb": 1.0, "lpn": 30.0, "att": 30.0, "dist": 20.0, "gpi": 5.0, "ess": 2.0}
    # events ordered by time: (t, kind)
    events = sorted(
        (i / r, k) for k, r in rates.items() for i in range(int(dur * r))
    )  # ~105k frames for 20 minutes
    climb_s, land_s = 30.0, dur - 60.0

    def z_up(t: float) -> float:
        if t < climb_s:
            return 30.0 * t / climb_s
        if t < land_s:
            return 30.0
        return max(0.0, 30.0 - 0.6 * (t - land_s))

    tmp = path.with_suffix(".part")
    with open(tmp, "wb") as f:
        for t, k in events:
            h = z_up(t)
            x, y = 20.0 * math.sin(t / 60.0), 20.0 * math.cos(t / 60.0)
            if k == "hb":
                sub = 2 if t < climb_s else (4 if t < land_s else 6)  # takeoff, mission, land
                mode = (4 << 16) | (sub << 24)  # PX4 AUTO main mode
                base = 128 | 1 if t < dur - 5 else 1  # armed until 5 s before the end
                m = mav.heartbeat_encode(2, 12, base, mode, 4)
            elif k == "lpn":
                vz = -0.6 if t >= land_s and h > 0 else (1.0 if t < climb_s else 0.0)
                m = mav.local_position_ned_encode(int(t * 1000), y, x, -h, 0.0, 0.0, -vz)
            elif k == "att":
                m = mav.attitude_quaternion_encode(int(t * 1000), 1.0, 0.0, 0.0, 0.0, 0, 0, 0)
            elif k == "dist":
                d = max(h, 0.1)
                cm = int(d * 100)
                m = mav.distance_sensor_encode(int(t * 1000), 10, 4000, min(cm, 4000), 0, 0, 25, 0)
            elif k == "gpi":
                m = mav.global_position_int_encode(
                    int(t * 1000), 473977420, 85455940, int((500 + h) * 1000), int(h * 1000),
                    0, 0, 0, 0,
                )  # fmt: skip
            else:
                m = mav.extended_sys_state_encode(0, 2 if h > 0 else 1)  # in air / on ground
            f.write(struct.pack(">Q", int((t0_unix_s + t) * 1e6)) + m.pack(mav))
    tmp.replace(path)
    return path


def _timed_review(path: Path) -> dict[str, Any]:
    from safeland.analysis.telemetry_review import review_log, telemetry_report_html
    from safeland.recording.autopilot_log import read_autopilot_log

    w0, c0 = time.perf_counter(), time.process_time()
    log = read_autopilot_log(path)
    w1, c1 = time.perf_counter(), time.process_time()
    review = review_log(log)
    telemetry_report_html(review, log)
    w2, c2 = time.perf_counter(), time.process_time()
    return {
        "path": str(path),
        "mb": round(path.stat().st_size / 1e6, 2),
        "records": sum(log.counts.values()),
        "duration_s": round(log.duration_s, 1),
        "read_wall_s": round(w1 - w0, 3),
        "read_cpu_s": round(c1 - c0, 3),
        "review_wall_s": round(w2 - w1, 3),
        "total_wall_s": round(w2 - w0, 3),
        "total_cpu_s": round(c2 - c0, 3),
        "load_avg_1min": round(os.getloadavg()[0], 1),
        "touchdowns": len(review.touchdowns),
    }


def bench_logs() -> dict[str, Any]:
    """Read + review (+ HTML) time per log against its target."""
    out: dict[str, Any] = {}
    d = _shared_logs_dir()
    for key, name in _SHARED_LOGS.items():
        p = d / name
        if p.is_file():
            out[key] = _timed_review(p)
        else:
            out[key] = {"skipped": f"{p} not found"}
    synth = Path(tempfile.gettempdir()) / "safeland-bench-20min.tlog"
    if not synth.is_file():
        write_synthetic_tlog(synth)
    out["tlog_20min"] = _timed_review(synth)
    for key, fig in out.items():
        if "total_wall_s" in fig:
            fig["target_s"] = TARGETS_S[key]
            fig["within_target"] = fig["total_wall_s"] < TARGETS_S[key]
            # wall time on a shared machine includes other processes' time; CPU time does not
            fig["within_target_cpu"] = fig["total_cpu_s"] < TARGETS_S[key]
    return {"logs": out}
