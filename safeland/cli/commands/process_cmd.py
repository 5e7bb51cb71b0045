"""`safeland process FLIGHT [--segmenter ...] [--config FILE] [--out OUT.mcap] [--json SUMMARY]`."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the `process` command."""
    p = sub.add_parser(
        "process",
        help="run the pipeline headless on a recorded flight (.mcap, rosbag2 folder, ROS 1 .bag)",
    )
    p.add_argument("flight", metavar="FLIGHT", help=".mcap file, rosbag2 folder or ROS 1 .bag")
    p.add_argument(
        "--segmenter",
        default="auto",
        choices=["auto", "truth", "model", "recorded"],
        help="auto: truth topic if present, else the model; recorded: our earlier segmentation",
    )
    p.add_argument("--config", metavar="FILE", help="TOML file over the defaults")
    p.add_argument("--out", metavar="OUT.mcap", help="write inputs plus our outputs to a recording")
    p.add_argument("--json", metavar="SUMMARY.json", help="write the summary as JSON")
    p.add_argument(
        "--topic",
        action="append",
        default=[],
        metavar="ROLE=/name",
        help="override a detected topic (roles: camera, camera_info, pose, agl, truth, ...)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    from safeland.cli.commands.process_video import add_video_args

    add_video_args(p)
    p.set_defaults(func=run)


ShowWarning = Callable[..., None]


def warning_printer(other: ShowWarning) -> ShowWarning:
    """A `warnings.showwarning` that prints a recording warning as one `safeland: warning:` line
    and hands any other kind (a ResourceWarning from an unrelated object) to `other`."""
    from safeland.core.errors import SafelandWarning

    def show(
        message: Any, category: Any, filename: str, lineno: int, file: Any = None, line: Any = None
    ) -> None:
        if isinstance(category, type) and issubclass(category, SafelandWarning):
            print(f"safeland: warning: {message}", file=sys.stderr)
        else:
            other(message, category, filename, lineno, file, line)

    return show


def parse_topics(items: list[str]) -> dict[str, str]:
    """`["pose=/x", ...]` -> `{"pose": "/x"}`; a malformed item is a one-line error."""
    from safeland.core.errors import SafelandError

    out: dict[str, str] = {}
    for item in items:
        role, sep, topic = item.partition("=")
        if not sep or not role or not topic:
            raise SafelandError(f"--topic {item!r}: expected ROLE=/topic")
        out[role.strip()] = topic.strip()
    return out


def run(args: argparse.Namespace) -> int:
    """Process the flight, print a short summary, write --json."""
    if getattr(args, "video", None):
        from safeland.cli.commands.process_video import run_video

        return run_video(args)
    from safeland.core.config import load_config
    from safeland.core.errors import SafelandError, SafelandWarning
    from safeland.drive.offline import process_flight

    cfg = load_config(args.config)
    topics = parse_topics(args.topic)
    with warnings.catch_warnings():
        # only our own recording warnings become `safeland: warning:` lines; a ResourceWarning
        # from an unrelated object collected meanwhile is not the user's business
        warnings.simplefilter("always", SafelandWarning)
        warnings.showwarning = warning_printer(warnings.showwarning)
        summary = process_flight(
            args.flight,
            segmenter=args.segmenter,
            config=cfg,
            out=args.out,
            topics=topics,
            progress=not args.no_progress,
        )
    diag = summary["diagnostics"]
    skipped = ", ".join(f"{k} {v}" for k, v in sorted(diag["skipped_by_reason"].items()))
    dropped = ", ".join(f"{k} {v}" for k, v in sorted(diag["dropped"].items()))
    print(
        f"{Path(args.flight).name}: {summary['frames']} frames"
        + (
            f", {summary['frames_skipped']} skipped ({skipped})"
            if summary["frames_skipped"]
            else ""
        )
        + f", {summary['duration_s']:.1f} s in {summary['wall_s']:.2f} s "
        f"({summary['realtime_factor']}x real time), segmenter {diag['segmenter']}, "
        f"behaviour {diag['behavior']}"
    )
    if dropped:
        print(f"  dropped inputs: {dropped}", file=sys.stderr)
    t = diag["timings"]
    print(
        f"  time: index {t['index_s']:.2f} s, decode {t['decode_s']:.2f} s, "
        f"pipeline {t['pipeline_s']:.2f} s, write {t['write_s']:.2f} s"
    )
    for p in summary["phases"]:
        print(f"  {p['t_s']:8.2f} s  {p['phase']}")
    for i in summary["interventions"]:
        print(f"  {i['t_s']:8.2f} s  {i['kind']}: {i['reason']}")
    cmp = summary["comparison"]
    if cmp is not None:
        print(
            f"  vs recorded decisions: {cmp['states_compared']} compared, "
            f"{cmp['phase_mismatches']} phase and {cmp['spot_mismatches']} spot differences"
        )
    if summary["frames"] == 0:
        raise SafelandError(f"{args.flight}: no usable frames ({skipped or 'none found'})")
    if args.json:
        try:
            Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")
        except OSError as err:
            raise SafelandError(f"{args.json}: cannot write ({err.strerror or err})") from err
    if args.out:
        print(f"  wrote {args.out}")
    return 0
