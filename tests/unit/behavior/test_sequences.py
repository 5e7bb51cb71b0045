"""The three sequences of docs/method.md §6, closed loop on hand-made worlds."""

from __future__ import annotations

import math

import numpy as np

from safeland.core.config import SafelandConfig
from safeland.core.decision import CommandKind, Phase

from .scenes import F1, F2, descending_below, events_of, make_loop, run_until

#: the paper's tree exactly: no guard ring around the zone
PAPER = SafelandConfig().with_overrides({"behavior.guard_m": 0.0})


def test_spot_found_approach_descend_land() -> None:
    loop = make_loop(people=0, altitude_m=20.0)
    ticks = list(loop)
    phases = [t.decision.phase for t in ticks]
    order = []
    for p in phases:
        if not order or order[-1] is not p:
            order.append(p)
    # F1 is only half in view at the start: search along the heading, then the sequence
    assert order == [Phase.SEARCH, Phase.APPROACH, Phase.DESCEND, Phase.LANDING, Phase.LANDED]
    kinds = [e.kind for t in ticks for e in t.events]
    assert [k for k in kinds if k in ("spot_selected", "descend", "landing", "landed")] == [
        "spot_selected",
        "descend",
        "landing",
        "landed",
    ]
    res = loop.result
    assert res is not None and res.outcome == "landed" and res.success
    assert res.interventions == []
    assert math.hypot(res.landing["x_m"] - F1[0], res.landing["y_m"] - F1[1]) < 1.0
    # the tree's status node by node is in every decision
    for t in ticks[:5] + ticks[-5:]:
        names = [n for n, _ in t.decision.tree_status]
        assert names[0] == "SafeLand" and "Monitor zone" in names and "Search" in names
        assert {s for _, s in t.decision.tree_status} <= {
            "SUCCESS",
            "FAILURE",
            "RUNNING",
            "INVALID",
        }
    # the commit happens at the landing altitude, not below it by more than one telemetry step
    landing = events_of(ticks, "landing")[0]
    assert 1.8 <= landing.data["agl_m"] <= 2.0


def test_person_at_10m_aborts_climbs_to_15m_and_reroutes_from_history() -> None:
    loop = make_loop(people=1)
    run_until(loop, descending_below(10.0))
    spot = loop.tree.state.spot
    assert spot is not None and math.hypot(spot.x_m - F1[0], spot.y_m - F1[1]) < 1.0
    loop.crowd.people[0].pos = np.array([spot.x_m + 0.5, spot.y_m])  # walks in under the drone
    t_in = loop.t_s
    after = []
    while not loop.done and loop.t_s < 120:
        after.append(loop.step())
        if events_of(after, "reroute"):
            break
    aborts = events_of(after, "abort")
    assert aborts and aborts[0].data["source"] == "pipeline"
    assert "person" in aborts[0].reason
    assert aborts[0].stamp_ns / 1e9 - t_in <= 0.1 + 1e-6  # the next frame
    # climbed back to the search altitude before rerouting
    climb = [t for t in after if t.decision.phase is Phase.ABORT_CLIMB]
    assert climb and max(t.vehicle.agl_m for t in after) >= 14.5
    reroute = events_of(after, "reroute")[0]
    assert reroute.data["source"] == "history"  # F2 is out of view at 15 m above F1
    assert (
        math.hypot(reroute.data["spot"]["x_m"] - F2[0], reroute.data["spot"]["y_m"] - F2[1]) < 1.0
    )
    res = loop.run()
    assert res.outcome == "landed"
    assert math.hypot(res.landing["x_m"] - F2[0], res.landing["y_m"] - F2[1]) < 1.0
    assert res.false_negatives == 0 and not res.unsafe_landing
    assert len(res.latencies_s) == 1 and res.latencies_s[0] <= 0.1 + 1e-6


def test_person_at_4m_pauses_and_resumes_when_the_zone_clears() -> None:
    loop = make_loop(fields=[(10.0, 0.0, 16.0)], people=1, altitude_m=20.0)
    run_until(loop, descending_below(4.0))
    spot = loop.tree.state.spot
    assert spot is not None
    loop.crowd.people[0].pos = np.array([spot.x_m + 0.4, spot.y_m])  # inside the view
    t_in = loop.t_s
    tick = run_until(loop, lambda t: t.decision.phase is Phase.PAUSED, max_s=loop.t_s + 1)
    assert tick.t_s - t_in <= 0.1 + 1e-6
    assert tick.decision.command.kind is CommandKind.HOLD
    agl_paused = tick.vehicle.agl_m
    run_until(loop, lambda t: t.t_s >= t_in + 1.2)
    agl_stopped = loop.vehicle.agl_m
    # brakes from 2 m/s at 2 m/s^2 (1 m), then holds
    assert agl_paused - 1.1 <= agl_stopped <= agl_paused
    run_until(loop, lambda t: t.t_s >= t_in + 2.0)
    assert loop.last is not None and loop.last.phase is Phase.PAUSED
    assert abs(loop.vehicle.agl_m - agl_stopped) < 0.05
    loop.crowd.people[0].pos = np.array([spot.x_m + 30.0, spot.y_m])  # walks away
    t_out = loop.t_s
    tick = run_until(loop, lambda t: any(e.kind == "resume" for e in t.events), max_s=t_out + 1)
    assert tick.t_s - t_out <= 0.3 + 1e-6
    res = loop.run()
    assert res.outcome == "landed"
    assert [iv["kind"] for iv in res.interventions] == ["pause"]
    assert res.interventions[0]["cause"] == "person"


def test_person_staying_at_4m_aborts_after_5s() -> None:
    # the paper's rule (guard ring off): the new spot is in the same field, r_safe from the person;
    # with the default guard it must keep r_safe + guard_m, which test_guard.py covers
    loop = make_loop(fields=[(10.0, 0.0, 16.0)], people=1, altitude_m=20.0, config=PAPER)
    run_until(loop, descending_below(4.0))
    spot = loop.tree.state.spot
    assert spot is not None
    loop.crowd.people[0].pos = np.array([spot.x_m - 1.0, spot.y_m])
    ticks = []
    while loop.t_s < 200 and not events_of(ticks, "abort"):
        ticks.append(loop.step())
    pause = events_of(ticks, "pause")[0]
    abort = events_of(ticks, "abort")[0]
    assert "5 s" in abort.reason
    assert 5.0 <= (abort.stamp_ns - pause.stamp_ns) / 1e9 <= 5.0 + 0.1 + 1e-6
    tick = run_until(loop, lambda t: t.vehicle.agl_m >= 14.5, max_s=loop.t_s + 15)
    assert tick.decision.phase in (Phase.ABORT_CLIMB, Phase.APPROACH)
    res = loop.run()
    # the person stays on the old spot; the new spot keeps r_safe from them
    assert res.outcome == "landed" and not res.unsafe_landing
    assert math.hypot(res.landing["x_m"] - (spot.x_m - 1.0), res.landing["y_m"] - spot.y_m) > 3.0


def test_committed_below_2m_makes_no_more_decisions() -> None:
    loop = make_loop(people=1, altitude_m=20.0)
    tick = run_until(loop, lambda t: t.decision.phase is Phase.LANDING)
    assert tick.decision.command.kind is CommandKind.LAND
    spot = loop.tree.state.spot
    assert spot is not None
    loop.crowd.people[0].pos = np.array([spot.x_m + 0.5, spot.y_m])  # too late: committed
    rest = list(loop)
    kinds = {e.kind for t in rest for e in t.events}
    assert not kinds & {"pause", "abort", "reroute"}
    assert all(
        t.decision.command.kind is CommandKind.LAND
        for t in rest
        if t.decision.phase is Phase.LANDING
    )
    res = loop.result
    assert res is not None
    assert res.outcome == "late_intrusion" and not res.unsafe_landing and res.late_intrusions == 1
    assert res.false_negatives == 0


def test_a_reroute_that_finds_no_spot_starts_a_new_search_spiral_where_it_is() -> None:
    loop = make_loop(fields=[(10.0, 0.0, 10.0)], people=1)
    run_until(loop, descending_below(10.0))
    spot = loop.tree.state.spot
    assert spot is not None
    # an earlier long search had grown the spiral to 80 m legs (its record on the tree's
    # blackboard; `state` is a read-only view)
    search = loop.tree.blackboard.search
    search.leg_m, search.legs = 80.0, 5
    assert loop.tree.state.leg_m == 80.0
    loop.crowd.people[0].pos = np.array([spot.x_m, spot.y_m])  # stands on the only spot
    tick = run_until(
        loop, lambda t: any(e.kind == "reroute" and e.data["source"] == "none" for e in t.events)
    )
    start = np.array(tick.vehicle.xyz_m[:2])
    assert loop.tree.state.leg_m == 20.0 and loop.tree.state.legs == 0
    far = 0.0
    while loop.t_s < tick.t_s + 20.0:
        t = loop.step()
        assert t.decision.phase is Phase.SEARCH
        far = max(far, float(np.linalg.norm(np.array(t.vehicle.xyz_m[:2]) - start)))
    # 20 s at 3 m/s: two 20 m legs of the new spiral, not 60 m along an 80 m one
    assert 15.0 < far < 32.0
