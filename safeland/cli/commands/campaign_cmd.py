"""`safeland campaign`: many seeded trials, local worker processes or Ray, one RESULTS.json."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

from safeland.core.errors import SafelandError

if TYPE_CHECKING:
    from safeland.analysis.results import CampaignAggregate, TrialRecord


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the `campaign` command."""
    p = sub.add_parser("campaign", help="run many simulated landings and aggregate them")
    p.add_argument("--trials", type=int, default=200, help="number of trials (default 200)")
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    p.add_argument(
        "--people",
        default="1-10",
        metavar="LO-HI",
        help="people per trial, a count or a range (default 1-10)",
    )
    p.add_argument(
        "--altitude",
        type=float,
        default=50.0,
        metavar="M",
        help="start altitude in metres (default 50)",
    )
    p.add_argument("--segmenter", choices=("truth", "noisy"), default="truth")
    p.add_argument(
        "--perception-hz",
        type=float,
        default=10.0,
        metavar="HZ",
        help="perception rate in simulated time (default 10)",
    )
    p.add_argument(
        "--scene", default="all", help="industrial, urban, rural, or all (in turn; default all)"
    )
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: CPUs)")
    p.add_argument("--executor", choices=("local", "ray"), default="local")
    p.add_argument(
        "--ray-address",
        default=None,
        help="join this Ray cluster (default: RAY_ADDRESS, else start a local one)",
    )
    p.add_argument("--config", metavar="FILE", help="TOML file over the defaults")
    p.add_argument("--out", required=True, metavar="RESULTS.json", help="where to write results")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def summary_text(a: CampaignAggregate) -> str:
    """The campaign's summary: both success rates, the counts, then late intrusions and
    false-positive interventions by seed."""
    from safeland.analysis.campaign import flagged_text

    lat = a.response_latency_s
    n_pre = a.response_latency_s.n - a.response_latency_entered_s.n
    load = "?" if a.run.load_avg_1m is None else a.run.load_avg_1m
    return (
        f"trials: {a.trials}  success: {a.successes}/{a.trials} ({a.success_rate:.1%})  "
        f"strict: {a.successes_strict}/{a.trials} ({a.success_rate_strict:.1%})  "
        f"unsafe landings: {a.unsafe_landings}  false negatives: {a.false_negatives}  "
        f"false-positive interventions: {a.false_positive_interventions}  "
        f"guard-ring interventions: {a.guard_interventions}  "
        f"late intrusions: {a.late_intrusions}  timeouts: {a.timeouts}\n"
        f"response latency: n={lat.n} ({n_pre} pre-empted at 0) p50={lat.p50} p95={lat.p95} "
        f"max={lat.max} s  time to land p50={a.time_to_land_s[0]} p95={a.time_to_land_s[1]} s  "
        f"wall: {a.run.wall_s or 0.0:.1f} s ({a.run.workers} workers, load {load})\n"
        f"late intrusions: {flagged_text(a.late_intrusion_trials)}\n"
        f"false-positive interventions: {flagged_text(a.false_positive_trials)}\n"
    )


def run(args: argparse.Namespace) -> int:
    """Plan, run, aggregate, write."""
    from safeland.cli.commands.sim_cmd import _writable, write_json
    from safeland.core.config import load_config
    from safeland.sim.campaign import parse_people, plan_trials, run_campaign
    from safeland.sim.world import SCENES

    out = _writable(args.out)
    cfg = load_config(args.config)
    people = parse_people(args.people)
    scenes = SCENES if args.scene == "all" else tuple(s.strip() for s in args.scene.split(","))
    if not (args.altitude > cfg.behavior.search_altitude_m):
        raise SafelandError(
            f"--altitude: must be above the search altitude ({cfg.behavior.search_altitude_m:g} m)"
        )
    if not (0.1 <= args.perception_hz <= cfg.sim.physics_hz):
        raise SafelandError(f"--perception-hz: must be in [0.1, {cfg.sim.physics_hz:g}]")
    specs = plan_trials(
        args.trials,
        seed=args.seed,
        people=people,
        scenes=scenes,
        segmenter=args.segmenter,
        perception_hz=args.perception_hz,
        altitude_m=args.altitude,
    )
    # each trial is appended here as it completes, so an interrupted campaign loses nothing
    partial = out.with_name(out.name + ".partial.jsonl")
    try:
        log = partial.open("w", encoding="utf-8")
    except OSError as err:
        raise SafelandError(f"{partial}: cannot write ({err.strerror or err})") from err

    def on_result(record: TrialRecord) -> None:
        log.write(json.dumps(record.to_json()) + "\n")
        log.flush()

    with log:
        res = run_campaign(
            specs,
            cfg,
            workers=args.workers,
            executor=args.executor,
            ray_address=args.ray_address,
            progress=not args.no_progress,
            on_result=on_result,
        )
    write_json(out, res.to_json())
    partial.unlink(missing_ok=True)
    a = res.aggregate
    sys.stdout.write(summary_text(a) + f"wrote {out}\n")
    if a.errors:
        raise SafelandError(f"campaign: {a.errors} trial(s) raised; see 'error' in {out}")
    return 0
