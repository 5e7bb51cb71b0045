"""Campaigns end to end: zero unsafe landings and false negatives; Ray equals local; the CLI."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from safeland.analysis.results import CampaignResults, TrialRecord
from safeland.core.config import SafelandConfig
from safeland.sim.campaign import plan_trials, run_campaign, run_spec

#: smaller worlds and lower starts keep the suite fast; the method is the same
FAST = SafelandConfig().with_overrides({"sim.world_size_m": 150.0})
SAFELAND = [sys.executable, "-m", "safeland"]

_TIMING_KEYS = {"wall_s", "cpu_s", "timings_ms"}


def _strip(trial: dict) -> dict:
    return {k: v for k, v in trial.items() if k not in _TIMING_KEYS}


def test_campaign_of_ten_trials_is_safe() -> None:
    specs = plan_trials(10, seed=1, people=(1, 10), altitude_m=20.0)
    res = run_campaign(specs, FAST, workers=2, progress=False)
    agg = res.aggregate
    assert agg.trials == 10 and len(res.trials) == 10
    assert agg.errors == 0
    assert agg.unsafe_landings == 0
    assert agg.false_negatives == 0
    assert agg.success_rate >= 0.9
    assert agg.successes_strict <= agg.successes
    assert {t.scene for t in res.trials} == {"industrial", "urban", "rural"}
    assert [t.seed for t in res.trials] == [s.seed for s in specs]  # plan order
    # every trial had an intruder: interventions happened and latencies are bounded by a frame
    assert agg.interventions > 0
    lat = agg.response_latency_s
    if lat.n:
        assert lat.max is not None and lat.max <= 0.1 + 0.05 + 1e-6
    for t in res.trials:
        assert set(t.to_json()) >= {
            "seed",
            "scene",
            "people",
            "outcome",
            "time_to_land_s",
            "interventions",
            "latencies_s",
        }
    # what the campaign writes reads back to the same aggregate (the report's path)
    back = CampaignResults.from_json(json.loads(json.dumps(res.to_json())))
    assert back.to_json() == res.to_json()


def test_a_trial_that_raises_is_an_error_record() -> None:
    from safeland.sim.campaign import TrialSpec, run_spec

    rec = TrialRecord.from_json(run_spec(TrialSpec(seed=1, scene="moon", people=1)))
    assert rec.outcome == "error" and not rec.succeeded and rec.error
    assert "moon" in rec.error
    agg = CampaignResults.of([rec]).aggregate
    assert agg.errors == 1 and agg.successes == 0


@pytest.mark.timeout(600)
def test_ray_executor_gives_the_local_aggregate() -> None:
    ray = pytest.importorskip("ray")
    specs = plan_trials(2, seed=2, people=(1, 2), altitude_m=18.0)
    local = run_campaign(specs, FAST, workers=1, progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = run_campaign(specs, FAST, executor="ray", progress=False)
    finally:
        ray.shutdown()
    assert [_strip(t.to_json()) for t in remote.trials] == [
        _strip(t.to_json()) for t in local.trials
    ]
    skip = {
        "wall_s",
        "cpu_s",
        "executor",
        "workers",
        "load_avg_1m",
        "trial_wall_s_mean",
        "stage_ms_mean",
        "cpu_count",
    }
    a = {k: v for k, v in local.aggregate.to_json().items() if k not in skip}
    b = {k: v for k, v in remote.aggregate.to_json().items() if k not in skip}
    assert a == b


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*SAFELAND, *args], cwd=cwd, capture_output=True, text=True, timeout=240)


def test_cli_sim_and_campaign(tmp_path: Path) -> None:
    out = tmp_path / "trial.json"
    r = _cli(
        "sim", "--seed", "3", "--people", "2", "--altitude", "20", "--json", str(out), cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr
    assert "outcome:" in r.stdout
    trial = json.loads(out.read_text())
    assert (
        trial["seed"] == 3
        and trial["people"] == 2
        and trial["outcome"] in ("landed", "unsafe", "late_intrusion", "timeout")
    )
    res_path = tmp_path / "results.json"
    r = _cli(
        "campaign",
        "--trials",
        "2",
        "--seed",
        "4",
        "--people",
        "1-3",
        "--altitude",
        "20",
        "--workers",
        "1",
        "--no-progress",
        "--out",
        str(res_path),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    res = json.loads(res_path.read_text())
    agg = res["aggregate"]
    for key in (
        "trials",
        "success_rate",
        "unsafe_landings",
        "false_negatives",
        "false_positive_interventions",
        "response_latency_s",
        "time_to_land_s",
        "wall_s",
    ):
        assert key in agg
    assert set(agg["response_latency_s"]) >= {"n", "p50", "p95", "max"}
    assert set(agg["time_to_land_s"]) >= {"p50", "p95"}
    assert isinstance(agg["trials"], int) and 0.0 <= agg["success_rate"] <= 1.0
    assert len(res["trials"]) == 2
    # the decided scoring: both rates, late intrusions and false positives by seed
    assert 0.0 <= agg["success_rate_strict"] <= agg["success_rate"]
    assert isinstance(agg["late_intrusion_trials"], list)
    assert isinstance(agg["false_positive_trials"], list)
    lines = r.stdout.splitlines()
    assert f"success: {agg['successes']}/2" in lines[0]
    assert f"strict: {agg['successes_strict']}/2" in lines[0]
    assert lines[2].startswith("late intrusions: ")
    assert lines[3].startswith("false-positive interventions: ")
    # `safeland report RESULTS.json` gives the figures the campaign wrote (one aggregation)
    js = tmp_path / "report.json"
    r = _cli(
        "report", str(res_path), "--out", str(tmp_path / "r.html"), "--json", str(js), cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr
    figures = json.loads(js.read_text())
    assert {k: figures[k] for k in agg} == agg


@pytest.mark.parametrize(
    "args",
    [
        ("sim", "--people", "-1"),
        ("sim", "--altitude", "10"),
        ("sim", "--json", "/nonexistent/dir/x.json"),
        ("campaign", "--people", "5-2", "--out", "r.json"),
        ("campaign", "--trials", "0", "--out", "r.json"),
        ("campaign", "--out", "/nonexistent/dir/r.json"),
        ("campaign", "--scene", "moon", "--out", "r.json"),
    ],
)
def test_cli_bad_input_is_one_line(args: tuple[str, ...], tmp_path: Path) -> None:
    r = _cli(*args, cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("safeland: error:"), r.stderr
    assert not (tmp_path / "r.json").exists()


def test_cli_sim_record(tmp_path: Path) -> None:
    pytest.importorskip("safeland.recording.recorder")
    out = tmp_path / "trial.mcap"
    r = _cli(
        "sim",
        "--seed",
        "5",
        "--people",
        "1",
        "--altitude",
        "20",
        "--quiet",
        "--record",
        str(out),
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 10_000
    from mcap.reader import make_reader

    with out.open("rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert {"/sim/semantic", "/sim/people", "/safeland/state"} <= topics


def test_trial_result_counts_are_consistent() -> None:
    from safeland.sim.trial import run_trial

    r = run_trial(FAST, seed=11, scene="urban", people=4, altitude_m=20.0)
    intr = r.intrusions
    assert r.preempted_intrusions == sum(1 for it in intr if it["preempted"])
    assert len(r.latencies_s) == sum(1 for it in intr if it["latency_s"] is not None)
    assert len(r.latencies_entered_s) == sum(
        1 for it in intr if it["latency_s"] is not None and not it["preempted"]
    )
    assert r.late_intrusions == sum(1 for it in intr if it["late"])


def test_the_90_degree_camera_sees_the_walker_that_the_60_degree_one_landed_beside() -> None:
    """Seed 420 of the 1000-trial `--seed 0` campaign: a wanderer, last seen 11 m from the spot
    at 18 m up, walks in out of a 60-degree view and is 2.96 m from the spot at the commit. The
    simulator's 90-degree camera sees them in time to keep the zone clear."""
    spec = plan_trials(421, seed=0)[420]
    assert (spec.seed, spec.scene, spec.people) == (420, "industrial", 8)
    narrow = run_spec(
        spec, dataclasses.asdict(SafelandConfig().with_overrides({"sim.camera_hfov_deg": 60.0}))
    )
    wide = run_spec(spec, dataclasses.asdict(SafelandConfig()))
    assert narrow["outcome"] == "unsafe" and narrow["false_negatives_unobserved"] >= 1
    assert wide["outcome"] == "landed" and not wide["unsafe_landing"]
    assert wide["landing"]["people_in_zone"] == [] and wide["false_negatives"] == 0
