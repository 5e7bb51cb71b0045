"""`safeland export-rerun FLIGHT --out FILE.rrd`: the flight and our outputs on a Rerun timeline."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the `export-rerun` command."""
    p = sub.add_parser(
        "export-rerun",
        help="write a recorded flight and the pipeline's outputs to a Rerun .rrd file",
        description="Camera, segmentation, map, spots, drone path, phase, events and latencies "
        "on a Rerun timeline; open it with `rerun FILE.rrd`. Nothing is spawned.",
    )
    p.add_argument("flight", metavar="FLIGHT")
    p.add_argument("--out", metavar="FILE.rrd", required=True)
    p.add_argument("--config", metavar="FILE", help="TOML file over the defaults")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Export the flight."""
    from safeland.analysis.rerun_export import export_rerun
    from safeland.core.config import load_config

    counts = export_rerun(args.flight, args.out, config=load_config(args.config))
    if counts.get("problems"):
        print(
            f"safeland: warning: {counts['problems']} recording problem(s), logged to "
            "/recording/problems",
            file=sys.stderr,
        )
    print(
        f"export-rerun: {counts['frames']} frames, {counts['grids']} maps, "
        f"{counts['events']} events -> {args.out}"
    )
    return 0
