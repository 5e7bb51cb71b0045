"""`safeland bench io`: reader throughput and `safeland process` speed on a simulator flight.

The flight: 60 s of the closed loop at 10 Hz, 640 x 480 JPEG, truth segmentation, recorded by the
`Recorder` (seed 1, 3 people, 50 m start, a 0.8 m/s descent so it lasts the full minute). It is
made once and cached in the temp folder (`SAFELAND_BENCH_FLIGHT` names another file to use).
Figures are wall and CPU seconds (`time.process_time`), since a shared machine inflates wall time.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["bench_flight", "bench_io"]

FLIGHT_S = 60.0


def bench_flight(path: Path | None = None) -> Path:
    """The cached 60 s, 10 Hz, 640 x 480 simulator flight (made on first use, ~1-2 min)."""
    from safeland.core.config import config_from_dict
    from safeland.recording.recorder import Recorder
    from safeland.sim.trial import ClosedLoop

    env = os.environ.get("SAFELAND_BENCH_FLIGHT")
    path = path or (Path(env) if env else Path(tempfile.gettempdir()) / "safeland-bench-60s.mcap")
    if path.is_file():
        return path
    cfg = config_from_dict(
        {"sim": {"altitude_m": 50.0, "perception_hz": 10.0, "max_v_speed_m_s": 0.8}}
    )
    tmp = path.with_suffix(".part")
    with Recorder(tmp) as rec:
        loop = ClosedLoop(cfg, seed=1, people=3, sink=rec)
        while not loop.done and loop.t_s < FLIGHT_S:
            loop.step()
    tmp.replace(path)
    return path


def _timed(fn: Any) -> tuple[Any, float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def bench_io() -> dict[str, Any]:
    """Reader MB/s (index pass, frames without / with JPEG decoding) and process figures."""
    from safeland.drive.offline import process_flight
    from safeland.recording.reader import open_flight

    path = bench_flight()
    size_mb = path.stat().st_size / 1e6

    def index() -> Any:
        return open_flight(path)

    flight, w_idx, c_idx = _timed(index)
    with flight:
        n, w_f, c_f = _timed(lambda: sum(1 for _ in flight.frames(images=False)))
        _, w_img, c_img = _timed(lambda: sum(1 for _ in flight.frames(images=True)))
        duration = flight.duration_s
    summary, w_p, c_p = _timed(lambda: process_flight(path, segmenter="truth", progress=False))
    out = Path(tempfile.mkdtemp()) / "out.mcap"
    summary_out, w_o, c_o = _timed(
        lambda: process_flight(path, segmenter="truth", progress=False, out=out)
    )
    t = summary["diagnostics"]["timings"]
    frames = max(summary["frames"], 1)
    stages = {k: round(v / frames, 3) for k, v in t["pipeline_stages_ms_total"].items()}
    return {
        "io": {
            "flight": str(path),
            "flight_mb": round(size_mb, 2),
            "duration_s": round(duration, 2),
            "frames": n,
            "reader": {
                "index_pass_mb_s": round(size_mb / w_idx, 1),
                "frames_pass_mb_s": round(size_mb / w_f, 1),
                "frames_with_jpeg_decode_mb_s": round(size_mb / w_img, 1),
                "jpeg_decode_ms_per_frame": round(1e3 * (w_img - w_f) / max(n, 1), 3),
                "index_pass_mb_per_cpu_s": round(size_mb / max(c_idx, 1e-9), 1),
                "frames_pass_mb_per_cpu_s": round(size_mb / max(c_f, 1e-9), 1),
                "frames_with_jpeg_mb_per_cpu_s": round(size_mb / max(c_img, 1e-9), 1),
                "jpeg_decode_cpu_ms_per_frame": round(1e3 * (c_img - c_f) / max(n, 1), 3),
                "cpu_s": {
                    "index": round(c_idx, 3),
                    "frames": round(c_f, 3),
                    "frames_with_jpeg": round(c_img, 3),
                },
            },
            "process_truth": {
                "wall_s": round(w_p, 3),
                "cpu_s": round(c_p, 3),
                "realtime_factor_wall": round(duration / w_p, 2),
                "realtime_factor_cpu": round(duration / c_p, 2),
                "index_s": t["index_s"],
                "decode_s": t["decode_s"],
                "pipeline_s": t["pipeline_s"],
                "pipeline_ms_per_frame": stages,
            },
            "process_truth_out": {
                "wall_s": round(w_o, 3),
                "cpu_s": round(c_o, 3),
                "realtime_factor_wall": round(duration / w_o, 2),
                "realtime_factor_cpu": round(duration / c_o, 2),
                "write_s": summary_out["diagnostics"]["timings"]["write_s"],
                "out_mb": round(out.stat().st_size / 1e6, 2),
            },
        }
    }
