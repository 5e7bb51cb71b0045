"""`safeland sim`: one closed-loop landing trial in the simulator."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from safeland.core.errors import SafelandError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the `sim` command."""
    p = sub.add_parser("sim", help="run one simulated landing trial (closed loop)")
    p.add_argument("--seed", type=int, default=0, help="world / people / noise seed (default 0)")
    p.add_argument("--people", type=int, default=5, help="non-cooperative people (default 5)")
    p.add_argument(
        "--scene",
        choices=("industrial", "urban", "rural"),
        default=None,
        help="scene family (default: [sim] scene)",
    )
    p.add_argument("--segmenter", choices=("truth", "noisy"), default="truth")
    p.add_argument(
        "--altitude",
        type=float,
        default=None,
        metavar="M",
        help="start altitude in metres (default 50)",
    )
    p.add_argument(
        "--perception-hz",
        type=float,
        default=None,
        metavar="HZ",
        help="perception rate in simulated time (default 10)",
    )
    p.add_argument("--config", metavar="FILE", help="TOML file over the defaults")
    p.add_argument("--json", metavar="OUT", help="write the trial result as JSON")
    p.add_argument("--record", metavar="OUT.mcap", help="record the trial to MCAP")
    p.add_argument("--quiet", action="store_true", help="no event log on stdout")
    p.set_defaults(func=run)


def _writable(path: str) -> Path:
    p = Path(path)
    if not p.parent.exists():
        raise SafelandError(f"{p}: directory {p.parent} does not exist")
    return p


def write_json(path: Path, data: Any) -> None:
    """Write JSON next to the target and rename, so a failed write loses nothing."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        tmp.replace(path)
    except OSError as err:
        raise SafelandError(f"{path}: cannot write ({err.strerror or err})") from err


def run(args: argparse.Namespace) -> int:
    """Run the trial, print its events and a summary."""
    from safeland.core.config import load_config
    from safeland.sim.trial import ClosedLoop

    cfg = load_config(args.config)
    out_json = _writable(args.json) if args.json else None
    if args.people < 0 or args.people > 50:
        raise SafelandError(f"--people: must be in 0..50, got {args.people}")
    recorder_cm: Any = None
    if args.record:
        _writable(args.record)
        from safeland.recording.recorder import Recorder

        recorder_cm = Recorder(args.record)
    sink = recorder_cm.__enter__() if recorder_cm is not None else None
    ok = False
    try:
        loop = ClosedLoop(
            cfg,
            seed=args.seed,
            scene=args.scene,
            people=args.people,
            segmenter=args.segmenter,
            altitude_m=args.altitude,
            perception_hz=args.perception_hz,
            sink=sink,
            render_bgr=bool(args.record),
        )
        for tick in loop:
            if not args.quiet:
                for e in tick.events:
                    if e.kind == "descend":
                        continue
                    sys.stdout.write(
                        f"{e.stamp_ns / 1e9:8.2f} s  {tick.vehicle.agl_m:5.1f} m  "
                        f"{e.kind:<13} {e.reason}\n"
                    )
        loop.close()
        ok = True
    finally:
        if recorder_cm is not None:
            if ok:
                recorder_cm.__exit__(None, None, None)
            else:
                recorder_cm.__exit__(*sys.exc_info())
    res = loop.result
    assert res is not None
    lat = ", ".join(f"{v:.2f}" for v in res.latencies_s) or "-"
    sys.stdout.write(
        f"outcome: {res.outcome}  time to land: {res.time_to_land_s} s  scene: {res.scene}  "
        f"people: {res.people}  interventions: {len(res.interventions)}  "
        f"latencies: {lat} s  false negatives: {res.false_negatives}  "
        f"wall: {res.wall_s:.1f} s\n"
    )
    if out_json is not None:
        write_json(out_json, res.to_json())
    return 0
