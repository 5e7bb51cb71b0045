"""Typed campaign records: RESULTS.json read back, checked, and re-aggregated by the one function.

`data/truth_excerpt_results.json` holds 8 trials of the 200-trial truth campaign (`--seed 0`)
run before the records existed, with the aggregate the old code wrote for those 8 trials: seed
131 (the late intrusion), 24 (four false-positive interventions), a trial with an unobserved
missed intrusion, one with a latency above 0, pre-empted intrusions, guard-ring interventions.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest

from safeland.analysis.campaign import flagged_text
from safeland.analysis.results import (
    CampaignResults,
    TrialRecord,
    aggregate_trials,
    load_results,
)
from safeland.core.errors import InvalidInputError

EXCERPT = Path(__file__).parent / "data" / "truth_excerpt_results.json"
#: keys whose meaning the decided scoring changed (late intrusions count as landed) or added to
_DECIDED = {"success_rate", "successes"}


def _stored() -> dict[str, Any]:
    data: dict[str, Any] = json.loads(EXCERPT.read_text())
    return data


def test_excerpt_re_aggregates_to_the_figures_the_old_campaign_wrote() -> None:
    stored = _stored()
    res = load_results(EXCERPT)
    new = res.aggregate.to_json()
    old = stored["aggregate"]
    for key, value in old.items():
        if key in _DECIDED:
            continue
        if key in ("response_latency_s", "response_latency_entered_s"):
            assert {k: new[key][k] for k in value} == value, key
        else:
            assert new[key] == value, key
    # the old success rate is the strict one now; the decided one counts seed 131 as landed
    assert (new["successes_strict"], new["success_rate_strict"]) == (7, 0.875)
    assert (new["successes"], new["success_rate"]) == (8, 1.0)
    assert old["successes"] == 7


def test_trials_round_trip_unchanged() -> None:
    stored = _stored()
    res = load_results(EXCERPT)
    back = res.to_json()["trials"]
    assert back == stored["trials"]
    assert [list(t) for t in back] == [list(t) for t in stored["trials"]]  # key order too


def test_late_intrusions_and_false_positives_are_listed_by_seed() -> None:
    a = load_results(EXCERPT).aggregate
    late = a.late_intrusion_trials
    assert [(f.seed, f.count, f.t_s, f.outcome) for f in late] == [
        (131, 1, (30.5,), "late_intrusion")
    ]
    fps = {f.seed: f for f in a.false_positive_trials}
    assert sum(f.count for f in fps.values()) == a.false_positive_interventions == 6
    assert fps[24].count == 4 and len(fps[24].t_s) == 4
    assert flagged_text(late) == "seed 131 at 30.50 s"
    assert flagged_text(()) == "none"
    assert "seed 24: 4 at " in flagged_text(a.false_positive_trials)
    js = a.to_json()
    assert js["late_intrusion_trials"][0]["seed"] == 131
    assert {t["seed"] for t in js["false_positive_trials"]} == set(fps)


def test_pre_empted_intrusions_have_latency_zero() -> None:
    res = load_results(EXCERPT)
    pre = [it for t in res.trials for it in t.intrusions if it.preempted]
    assert pre and all(it.latency_s == 0.0 for it in pre)
    a = res.aggregate
    assert a.preempted_intrusions == len(pre) == 12
    assert a.response_latency_s.n - a.response_latency_entered_s.n == len(pre)


def _trial(seed: int, outcome: str, **kw: Any) -> TrialRecord:
    return TrialRecord(seed=seed, outcome=outcome, success=outcome == "landed", **kw)


def test_decided_scoring() -> None:
    trials = [
        _trial(0, "landed", time_to_land_s=40.0),
        _trial(1, "late_intrusion", late_intrusions=1, time_to_land_s=50.0),
        # an unsafe landing is a failure even if someone else also walked in late
        _trial(2, "unsafe", unsafe_landing=True, late_intrusions=1, time_to_land_s=45.0),
        _trial(3, "timeout"),
        # a late intrusion whose person was gone at touchdown: landed either way
        _trial(4, "landed", late_intrusions=1, time_to_land_s=60.0),
    ]
    a = aggregate_trials(trials)
    assert (a.successes, a.successes_strict, a.trials) == (3, 2, 5)
    assert a.success_rate == pytest.approx(0.6) and a.success_rate_strict == pytest.approx(0.4)
    assert a.unsafe_landings == 1 and a.timeouts == 1 and a.late_intrusions == 3
    assert [f.seed for f in a.late_intrusion_trials] == [1, 2, 4]
    # time to land of the trials that landed by the decided scoring
    assert a.time_to_land_s == (50.0, 59.0)
    assert not trials[2].succeeded and trials[1].succeeded and not trials[1].succeeded_strict


def _bad(tmp_path: Path, data: Any) -> str:
    p = tmp_path / "R.json"
    p.write_text(json.dumps(data))
    with pytest.raises(InvalidInputError) as info:
        load_results(p)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(str(p))
    return msg


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda t: t.pop("seed"), "trials[2]: missing 'seed'"),
        (lambda t: t.update(outcome=3), "trials[2].outcome: expected a string"),
        (lambda t: t.update(latencies_s=[0.1, "x"]), "trials[2].latencies_s[1]: expected a"),
        (lambda t: t.update(false_negatives=True), "trials[2].false_negatives: expected an int"),
        (lambda t: t.update(false_negatives=-1), "trials[2].false_negatives: expected a count"),
        (lambda t: t.update(interventions={}), "trials[2].interventions: expected a list"),
        (lambda t: t["interventions"].append(7), "trials[2].interventions[4]: expected an obj"),
        (lambda t: t["intrusions"][0].update(late="no"), "trials[2].intrusions[0].late: expected"),
        (lambda t: t.update(timings_ms={"total": None}), "trials[2].timings_ms.total: expected"),
        (lambda t: t.update(time_to_land_s="soon"), "trials[2].time_to_land_s: expected a"),
    ],
)
def test_a_bad_trial_is_one_line_naming_the_field(tmp_path: Path, edit: Any, expected: str) -> None:
    data = _stored()
    edit(data["trials"][2])
    assert expected in _bad(tmp_path, data)


def test_a_bad_file_is_one_line(tmp_path: Path) -> None:
    data = _stored()
    assert "no trials" in _bad(tmp_path, {"aggregate": {}, "trials": []})
    assert "'aggregate' must be an object" in _bad(tmp_path, {**data, "aggregate": [1]})
    assert "not a campaign RESULTS.json" in _bad(tmp_path, [data])
    assert "aggregate.workers: expected an integer" in _bad(
        tmp_path, {**data, "aggregate": {"workers": "two"}}
    )
    assert "trials[0]: expected an object" in _bad(tmp_path, {"trials": [[1]]})


def test_unknown_keys_are_kept_and_files_without_newer_keys_read() -> None:
    t = copy.deepcopy(_stored()["trials"][0])
    t["from_a_newer_trial"] = {"x": 1}
    t["intrusions"][0]["pre_empted"] = True
    rec = TrialRecord.from_json(t)
    assert rec.to_json() == t and rec.intrusions[0].preempted
    old = {"seed": 5, "outcome": "landed", "latencies_s": [0.3]}
    rec = TrialRecord.from_json(old)
    assert rec.success and rec.succeeded and rec.entered_latencies_s == (0.3,)
    res = CampaignResults.from_json({"trials": [old]})
    assert res.aggregate.response_latency_entered_s.n == 1 and res.aggregate.run.wall_s is None
