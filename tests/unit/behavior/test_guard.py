"""The guard ring (beyond the paper): people just outside the zone during the final descent.

Below about 7 m a nadir camera no longer sees the whole zone, so someone walking in during the
last seconds would be seen by nobody. Below `behavior.guard_altitude_m` a person within
`r_safe + behavior.guard_m` of the spot pauses the descent (5 s budget, then abort), and spot
selection prefers spots with nobody in that ring.
"""

from __future__ import annotations

import math

import numpy as np

from safeland.core.config import SafelandConfig
from safeland.core.decision import CommandKind, Phase

from .scenes import F1, F2, events_of, make_loop, run_until

OFF = SafelandConfig().with_overrides({"behavior.guard_m": 0.0})


def _descending_below(agl_m: float):
    return lambda t: t.decision.phase is Phase.DESCEND and t.vehicle.agl_m <= agl_m


def test_person_near_the_zone_pauses_the_descent_below_the_guard_altitude_then_resumes() -> None:
    loop = make_loop(fields=[(10.0, 0.0, 16.0)], people=1, altitude_m=20.0)
    run_until(loop, _descending_below(12.0))
    spot = loop.tree.state.spot
    assert spot is not None
    # 4.5 m north of the spot: outside r_safe (3 m), inside the ring (9 m), in view at 10-12 m
    loop.crowd.people[0].pos = np.array([spot.x_m, spot.y_m + 4.5])
    ticks = []
    while not events_of(ticks, "pause") and loop.t_s < 60:
        ticks.append(loop.step())
    pause = events_of(ticks, "pause")[0]
    assert pause.data["guard"] is True and "guard ring" in pause.reason
    assert 3.0 < pause.data["nearest_m"] <= 9.0
    g = SafelandConfig().behavior
    assert g.min_radius_altitude_m < pause.data["agl_m"] < g.guard_altitude_m
    # no abort although the drone is above the minimum-radius altitude: the zone itself is clear
    assert not events_of(ticks, "abort")
    tick = run_until(loop, lambda t: t.t_s >= pause.stamp_ns / 1e9 + 1.5)
    assert tick.decision.phase is Phase.PAUSED and tick.decision.command.kind is CommandKind.HOLD
    loop.crowd.people[0].pos = np.array([spot.x_m + 40.0, spot.y_m])  # walks off, in view
    t_out = loop.t_s
    tick = run_until(loop, lambda t: any(e.kind == "resume" for e in t.events), max_s=t_out + 1)
    assert tick.t_s - t_out <= 0.3 + 1e-6
    res = loop.run()
    assert res.outcome == "landed"
    assert math.hypot(res.landing["x_m"] - spot.x_m, res.landing["y_m"] - spot.y_m) < 1.0
    assert [(iv["kind"], iv["cause"]) for iv in res.interventions] == [("pause", "guard")]


def test_a_person_staying_near_the_zone_aborts_after_5s_and_the_next_spot_keeps_the_ring() -> None:
    loop = make_loop(fields=[(10.0, 0.0, 16.0), (-25.0, 0.0, 12.0)], people=1, altitude_m=20.0)
    run_until(loop, _descending_below(12.0))
    spot = loop.tree.state.spot
    assert spot is not None
    near = np.array([spot.x_m, spot.y_m + 4.5])
    loop.crowd.people[0].pos = near.copy()
    ticks = []
    while loop.t_s < 120 and not events_of(ticks, "abort"):
        ticks.append(loop.step())
    pause, abort = events_of(ticks, "pause")[0], events_of(ticks, "abort")[0]
    assert pause.data["guard"] and "5 s" in abort.reason
    assert 5.0 <= (abort.stamp_ns - pause.stamp_ns) / 1e9 <= 5.0 + 0.1 + 1e-6
    res = loop.run()
    assert res.outcome == "landed" and not res.unsafe_landing
    # the person really stood in the ring: a precaution, not a false positive
    assert [(iv["kind"], iv["cause"]) for iv in res.interventions][:2] == [
        ("pause", "guard"),
        ("abort", "guard"),
    ]
    assert res.false_positive_interventions == 0
    d = math.hypot(res.landing["x_m"] - near[0], res.landing["y_m"] - near[1])
    assert d > SafelandConfig().spots.r_safe_m + SafelandConfig().behavior.guard_m


def test_guard_off_is_the_papers_rule() -> None:
    loop = make_loop(fields=[(10.0, 0.0, 16.0)], people=1, altitude_m=20.0, config=OFF)
    run_until(loop, _descending_below(12.0))
    spot = loop.tree.state.spot
    assert spot is not None
    loop.crowd.people[0].pos = np.array([spot.x_m, spot.y_m + 4.5])
    res = loop.run()
    assert res.outcome == "landed" and res.interventions == []
    assert math.hypot(res.landing["x_m"] - spot.x_m, res.landing["y_m"] - spot.y_m) < 1.0


def test_spot_choice_skips_a_spot_with_a_person_in_its_ring() -> None:
    def first_choice(config: SafelandConfig | None) -> tuple[float, float]:
        loop = make_loop(people=1, altitude_m=40.0, config=config)
        # on the road 6.5 m east of F1's centre: outside F1, inside its 9 m ring
        loop.crowd.people[0].pos = np.array([F1[0] + 6.5, F1[1]])
        tick = run_until(loop, lambda t: any(e.kind == "spot_selected" for e in t.events))
        ev = next(e for e in tick.events if e.kind == "spot_selected")
        return ev.data["spot"]["x_m"], ev.data["spot"]["y_m"]

    x, y = first_choice(None)
    assert math.hypot(x - F2[0], y - F2[1]) < 1.0  # the smaller field, away from the person
    x, y = first_choice(OFF)
    assert math.hypot(x - F1[0], y - F1[1]) < 1.0  # the paper's rule takes the larger one


def test_someone_seen_standing_by_the_zone_long_enough_does_not_pause_the_descent() -> None:
    def descend_past(config: SafelandConfig):
        loop = make_loop(fields=[(10.0, 0.0, 16.0)], people=1, altitude_m=40.0, config=config)
        run_until(loop, _descending_below(30.0))
        spot = loop.tree.state.spot
        assert spot is not None
        # 4.5 m north of the spot, in view, standing there for the rest of the descent (10 s
        # from 30 m down to the guard altitude)
        loop.crowd.people[0].pos = np.array([spot.x_m, spot.y_m + 4.5])
        return loop.run(), spot

    res, spot = descend_past(SafelandConfig().with_overrides({"behavior.guard_still_s": 5.0}))
    assert res.outcome == "landed" and res.interventions == []
    assert math.hypot(res.landing["x_m"] - spot.x_m, res.landing["y_m"] - spot.y_m) < 1.0
    # watched for longer than they have stood: the guard pauses as for a walker
    res, _ = descend_past(SafelandConfig().with_overrides({"behavior.guard_still_s": 60.0}))
    assert [(iv["kind"], iv["cause"]) for iv in res.interventions][:1] == [("pause", "guard")]


def test_a_history_spot_with_a_person_in_its_zone_is_not_chosen() -> None:
    loop = make_loop(people=2, altitude_m=40.0)  # TWO_FIELDS: F1 first, F2 the fallback
    run_until(loop, lambda t: any(e.kind == "spot_selected" for e in t.events))
    assert len(loop.pipeline.history.entries) >= 2  # both fields seen from 40 m
    # someone stops in the middle of F2 while it is in view; later a person walks into F1's zone
    loop.crowd.people[1].pos = np.array(F2)
    run_until(loop, lambda t: t.t_s >= 2.0)
    assert loop.pipeline.check_zone(*F2).has_dynamic  # the map saw them
    run_until(loop, _descending_below(20.0))
    spot = loop.tree.state.spot
    assert spot is not None and math.hypot(spot.x_m - F1[0], spot.y_m - F1[1]) < 2.0
    loop.crowd.people[0].pos = np.array([spot.x_m, spot.y_m])
    ticks = []
    while loop.t_s < 60.0:
        ticks.append(loop.step())
    assert events_of(ticks, "abort")
    chosen = [
        e.data["spot"]
        for e in events_of(ticks, "spot_selected") + events_of(ticks, "reroute")
        if e.data.get("spot")
    ]
    # F2's history entry predates the person: choosing it would abort on the next frame
    assert all(math.hypot(s["x_m"] - F2[0], s["y_m"] - F2[1]) > 3.0 for s in chosen)
    assert len(events_of(ticks, "abort")) == 1


def test_with_someone_in_the_ring_of_the_only_spot_the_drone_still_goes_there() -> None:
    # one field, a person on the road 6.5 m east of its centre (inside the 9 m ring): rather
    # than search away for good, the drone takes the spot; the guard holds the descent
    still = SafelandConfig().with_overrides({"behavior.guard_still_s": math.inf})
    loop = make_loop(fields=[(10.0, 0.0, 10.0)], people=1, altitude_m=40.0, config=still)
    loop.crowd.people[0].pos = np.array([F1[0] + 6.5, F1[1]])
    tick = run_until(loop, lambda t: any(e.kind == "spot_selected" for e in t.events), max_s=5.0)
    ev = next(e for e in tick.events if e.kind == "spot_selected")
    assert math.hypot(ev.data["spot"]["x_m"] - F1[0], ev.data["spot"]["y_m"] - F1[1]) < 1.0
    assert loop.pipeline.check_zone(F1[0], F1[1], guard=True).has_dynamic_near
    ticks = [tick]
    while loop.t_s < 60.0 and not events_of(ticks, "abort"):
        ticks.append(loop.step())
    pause = events_of(ticks, "pause")[0]
    assert pause.data["guard"] and pause.data["agl_m"] < SafelandConfig().behavior.guard_altitude_m
    # by default someone seen standing there for 20 s is left out of the ring: it lands
    loop = make_loop(fields=[(10.0, 0.0, 10.0)], people=1, altitude_m=40.0)
    person = np.array([F1[0] + 6.5, F1[1]])
    loop.crowd.people[0].pos = person.copy()
    res = loop.run()
    assert res.outcome == "landed" and not res.unsafe_landing
    x, y = res.landing["x_m"], res.landing["y_m"]
    assert abs(x - F1[0]) < 5.0 and abs(y - F1[1]) < 5.0  # on the only field
    assert math.hypot(x - person[0], y - person[1]) > SafelandConfig().spots.r_safe_m
