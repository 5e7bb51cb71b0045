"""`safeland process LOG --video VIDEO [--camera-info FILE] [--sync trigger|offset=S|auto]`.

The options and the handler of `process` on a video plus a telemetry log; `process_cmd` adds
them and hands over when `--video` is given.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

__all__ = ["add_video_args", "run_video"]


def add_video_args(p: argparse.ArgumentParser) -> None:
    """`--video`, `--camera-info`, `--sync` on the `process` parser."""
    p.add_argument(
        "--video",
        metavar="VIDEO",
        help="run on this video's frames; FLIGHT is then the log with the pose and AGL "
        "(.ulg, .bin, .tlog, or a .mcap / rosbag2 without camera)",
    )
    p.add_argument(
        "--camera-info",
        metavar="FILE",
        help="ROS camera_info YAML or OpenCV calibration (YAML / XML); default: configured camera",
    )
    p.add_argument(
        "--sync",
        metavar="trigger|offset=S|auto",
        help="put the video on the log's clock: camera triggers in the log (the default when "
        "there are any), offset=S (the first frame S s after the log's start) or auto "
        "(image motion against the log; the default otherwise)",
    )


def run_video(args: argparse.Namespace) -> int:
    """Run, print the summary lines, write --json."""
    from safeland.cli.commands.process_cmd import warning_printer
    from safeland.core.config import load_config
    from safeland.core.errors import SafelandError, SafelandWarning
    from safeland.drive.video_run import process_video

    if args.topic:
        raise SafelandError("--topic: not with --video (the log's pose and AGL are found by type)")
    if args.segmenter == "recorded":
        raise SafelandError("--segmenter recorded: a video has no recorded segmentation")
    cfg = load_config(args.config)

    def say(line: str) -> None:
        print(f"  {line}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.simplefilter("always", SafelandWarning)
        warnings.showwarning = warning_printer(warnings.showwarning)
        s = process_video(
            args.flight,
            args.video,
            camera_info=args.camera_info,
            sync=args.sync,
            segmenter=args.segmenter,
            config=cfg,
            out=args.out,
            progress=not args.no_progress,
            log=say,
        )
    diag = s["diagnostics"]
    skipped = ", ".join(f"{k} {v}" for k, v in sorted(diag["skipped_by_reason"].items()))
    sync = s["sync"]
    print(
        f"{Path(args.video).name} + {Path(args.flight).name}: {s['frames']} frames"
        + (f", {s['frames_skipped']} outside the log ({skipped})" if s["frames_skipped"] else "")
        + f", {s['duration_s']:.1f} s in {s['wall_s']:.2f} s, sync {sync['method']} offset "
        f"{sync['offset_s']:+.3f} s"
        + (f" (sharpness {sync['sharpness']:.3f})" if sync["sharpness"] is not None else "")
        + f", segmenter {diag['segmenter']}"
    )
    for p in s["phases"]:
        print(f"  {p['t_s']:8.2f} s  {p['phase']}")
    for i in s["interventions"]:
        print(f"  {i['t_s']:8.2f} s  {i['kind']}: {i['reason']}")
    if args.json:
        try:
            Path(args.json).write_text(json.dumps(s, indent=2) + "\n")
        except OSError as err:
            raise SafelandError(f"{args.json}: cannot write ({err.strerror or err})") from err
    if args.out:
        print(f"  wrote {args.out}")
    return 0
