"""Time the 2D operator map (render + encode) on real demo snapshots, without a browser.

    .venv/bin/python -m tools.time_map2d --seconds 15 [--png OUT.png] [--json OUT.json]

A demo runs in this process for `--seconds`; every new snapshot is kept, then each is rendered
north up and heading up and encoded as the page does (`Map2DEncoder`: JPEG, or PNG while
smaller) once the demo has stopped. Wall and thread CPU times are reported (the machine may be
shared).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from webui.demo import build_demo, demo_choices
from webui.map2d import ORIENTATIONS, Map2DEncoder, render_map2d
from webui.session import DemoSettings
from webui.snapshot import Snapshot


def collect(seconds: float, settings: DemoSettings) -> list[Snapshot]:
    """New snapshots of a running demo for `seconds` (after a 2 s warm-up)."""
    app = build_demo(port=0, pin="", settings=settings)
    snaps: list[Snapshot] = []
    try:
        time.sleep(2.0)
        seq = -1
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            s = app.session.wait_new(seq, 0.5)
            if s is not None and s.seq != seq:
                snaps.append(s)
                seq = s.seq
    finally:
        app.stop()
    return snaps


def time_snapshots(snaps: list[Snapshot], *, size_px: int, guard_m: float) -> dict[str, Any]:
    """Render and encode times (ms) and encoded sizes over `snaps`."""
    render_ms: list[float] = []
    encode_ms: list[float] = []
    render_cpu_ms: list[float] = []
    encode_cpu_ms: list[float] = []
    nbytes: list[int] = []
    formats: dict[str, int] = {}
    encoder = Map2DEncoder()
    for s in snaps:
        for o in ORIENTATIONS:
            c0, t0 = time.thread_time(), time.perf_counter()
            m = render_map2d(s, orientation=o, size_px=size_px, guard_m=guard_m)
            c1, t1 = time.thread_time(), time.perf_counter()
            fmt, data = encoder.encode(m.rgb)
            c2, t2 = time.thread_time(), time.perf_counter()
            render_ms.append(1e3 * (t1 - t0))
            encode_ms.append(1e3 * (t2 - t1))
            render_cpu_ms.append(1e3 * (c1 - c0))
            encode_cpu_ms.append(1e3 * (c2 - c1))
            nbytes.append(len(data))
            formats[fmt] = formats.get(fmt, 0) + 1

    def pct(v: list[float], q: float) -> float:
        return float(np.percentile(v, q)) if v else float("nan")

    return {
        "frames": len(snaps),
        "renders": len(render_ms),
        "size_px": size_px,
        "render_ms_p50": pct(render_ms, 50),
        "render_ms_p95": pct(render_ms, 95),
        "encode_ms_p50": pct(encode_ms, 50),
        "encode_ms_p95": pct(encode_ms, 95),
        # CPU time of this thread: the cost itself, without the waits of a loaded machine
        "render_cpu_ms_p50": pct(render_cpu_ms, 50),
        "render_cpu_ms_p95": pct(render_cpu_ms, 95),
        "encode_cpu_ms_p50": pct(encode_cpu_ms, 50),
        "encode_cpu_ms_p95": pct(encode_cpu_ms, 95),
        "loadavg": list(os.getloadavg()),
        "kbytes_p50": pct([b / 1e3 for b in nbytes], 50),
        "formats": formats,
    }


def main(argv: list[str] | None = None) -> int:
    """Command line of the timing."""
    ap = argparse.ArgumentParser(prog="python -m tools.time_map2d", description=__doc__)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--size", type=int, default=480)
    ap.add_argument("--guard-m", type=float, default=6.0)
    ap.add_argument("--people", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--png", metavar="OUT.png", help="write the last frame's map (north up)")
    ap.add_argument("--json", metavar="OUT.json")
    args = ap.parse_args(argv)
    settings = DemoSettings(
        seed=args.seed, scene=demo_choices()["scene"][0], people=args.people, segmenter="truth"
    )
    snaps = collect(args.seconds, settings)
    out = time_snapshots(snaps, size_px=args.size, guard_m=args.guard_m)
    text = json.dumps(out, indent=1)
    print(text)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text, encoding="utf-8")
    if args.png and snaps:
        Path(args.png).parent.mkdir(parents=True, exist_ok=True)
        for o in ORIENTATIONS:
            m = render_map2d(snaps[-1], orientation=o, size_px=args.size, guard_m=args.guard_m)
            p = Path(args.png)
            cv2.imwrite(str(p.with_name(f"{p.stem}_{o}{p.suffix}")), m.rgb[:, :, ::-1])
    return 0


if __name__ == "__main__":
    sys.exit(main())
