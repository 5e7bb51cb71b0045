"""`safeland report FLIGHT|RESULTS.json [--out report.html] [--json metrics.json]`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from safeland.core.errors import RecordingError, SafelandError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the `report` command."""
    p = sub.add_parser(
        "report",
        help="flight or campaign report: one self-contained HTML file, plus JSON metrics",
        description="FLIGHT (.mcap, rosbag2 folder, ROS 1 .bag with SafeLand outputs): response "
        "latency per intrusion, false positives / negatives, timeline, stage timings, map "
        "snapshots. RESULTS.json (from `safeland campaign`): success rate, latency "
        "distribution, time to land, beside the paper's figures.",
    )
    p.add_argument("input", metavar="FLIGHT|RESULTS.json")
    p.add_argument("--out", metavar="report.html", default="report.html", help="HTML output")
    p.add_argument("--json", metavar="metrics.json", help="also write the figures as JSON")
    p.add_argument("--config", metavar="FILE", help="TOML file over the defaults (r_safe_m)")
    p.add_argument(  # DIR: the fleet report over every flight under it (safeland.analysis.fleet)
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="DIR: read the flights on local processes (default) or on Ray",
    )
    p.add_argument("--ray-address", metavar="ADDR", help="DIR with --executor ray: join a cluster")
    p.add_argument("--workers", type=int, default=None, help="DIR: local worker processes")
    p.add_argument(
        "--autopilot-log",
        metavar="LOG",
        help="a ULog / DataFlash / tlog of the same flight: its modes, failsafes, land detection "
        "and messages on the recording's timeline (aligned by a shared clock, else by height)",
    )
    p.set_defaults(func=run)


def _write(path: Path, text: str) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    except OSError as err:
        raise SafelandError(f"{path}: cannot write ({err.strerror or err})") from err


#: suffixes of a single flight's file: a folder named so is not a fleet folder
_FLIGHT_SUFFIXES = frozenset({".mcap", ".bag", ".db3", ".ulg", ".bin", ".tlog"})


def _is_results(path: Path) -> bool:
    if path.is_dir():
        return False
    if path.suffix.lower() == ".json":
        return True
    with open(path, "rb") as f:
        head = f.read(64).lstrip()
    return head.startswith(b"{")


def _run_fleet(src: Path, out: Path, args: argparse.Namespace) -> int:
    """`safeland report DIR`: every flight under DIR through the library index, ranked."""
    from safeland.analysis.fleet import fleet_report, fleet_report_html

    r, changes = fleet_report(
        src, executor=args.executor, workers=args.workers, ray_address=args.ray_address
    )
    _write(out, fleet_report_html(r))
    if args.json:
        _write(Path(args.json), json.dumps(r.to_json(), indent=2) + "\n")
    print(
        f"{r.summary_line()} ({len(changes.read)} read now, {changes.unchanged} from the index); "
        f"report: {out}" + (f", json: {args.json}" if args.json else "")
    )
    sys.stdout.flush()
    return 0


def run(args: argparse.Namespace) -> int:
    """Write the report (and the JSON)."""
    from safeland.core.config import load_config

    cfg = load_config(args.config)
    src = Path(args.input)
    if not src.exists():
        raise RecordingError(f"{src}: no such file or folder")
    out = Path(args.out)
    if src.is_dir():
        from safeland.analysis.library import is_rosbag2_dir

        # a folder of flights gets the fleet report; one named like a flight file (x.mcap) is
        # a flight given wrongly, refused by the readers below in one line
        if not is_rosbag2_dir(src) and src.suffix.lower() not in _FLIGHT_SUFFIXES:
            return _run_fleet(src, out, args)
    from safeland.recording.sniff import sniff

    if sniff(src).is_log:  # PX4 ULog, ArduPilot DataFlash, MAVLink tlog: telemetry review
        from safeland.analysis.telemetry_review import review_log, telemetry_report_html
        from safeland.recording.autopilot_log import read_autopilot_log

        log = read_autopilot_log(src)
        for problem in log.problems:  # also in the report
            print(f"safeland: warning: {problem}", file=sys.stderr)
        review = review_log(log)
        _write(out, telemetry_report_html(review, log))
        figures = review.to_json()
        line = review.summary_line()
    elif _is_results(src):
        from safeland.analysis.campaign import campaign_metrics, campaign_report_html, load_results

        c = campaign_metrics(load_results(src))
        _write(out, campaign_report_html(src.name, c))
        figures = c.to_json()
        a = c.aggregate
        line = (
            f"campaign: {a.successes}/{a.trials} landed ({a.successes_strict}/{a.trials} strict), "
            f"{a.response_latency_s.n} latencies, {a.late_intrusions} late intrusion(s), "
            f"{a.false_positive_interventions} false-positive interventions"
        )
    else:
        from safeland.analysis.flight_report import flight_report_html
        from safeland.analysis.load import load_flight_streams
        from safeland.analysis.metrics import flight_metrics

        streams = load_flight_streams(src, config=cfg)
        for problem in streams.problems:  # also in the report
            print(f"safeland: warning: {problem}", file=sys.stderr)
        m = flight_metrics(streams, r_safe_m=cfg.spots.r_safe_m)
        html = flight_report_html(streams, m)
        figures = m.to_json()
        if args.autopilot_log:
            from safeland.analysis.align import align_log, autopilot_events, autopilot_section_html
            from safeland.recording.autopilot_log import read_autopilot_log

            ap = read_autopilot_log(args.autopilot_log)
            al = align_log(streams, ap)
            print(f"autopilot log {ap.path.name}: {al.line()}", file=sys.stderr)
            ev = autopilot_events(ap, al.offset_s)
            html = html.replace("</body>", autopilot_section_html(streams, ap, al, ev) + "</body>")
            figures["autopilot_log"] = {"path": str(ap.path), "format": ap.format,
                                        "alignment": al.to_json(), "events": ev}  # fmt: skip
        _write(out, html)
        lat = [i.latency_s for i in m.intrusions if i.latency_s is not None]
        line = (
            f"flight: {m.outcome}, {m.duration_s:.1f} s, {len(m.intrusions)} intrusion(s)"
            + (f" (max latency {max(lat):.2f} s)" if lat else "")
            + f", {len(m.false_positives)} false positive(s), "
            f"{len(m.false_negatives)} false negative(s)"
        )
    if args.json:
        _write(Path(args.json), json.dumps(figures, indent=2) + "\n")
    print(f"{line}; report: {out}" + (f", json: {args.json}" if args.json else ""))
    sys.stdout.flush()
    return 0
