"""Flight metrics on hand-built streams: latency split, false positives / negatives, outcome."""

from __future__ import annotations

import json

import numpy as np
import pytest

from safeland.analysis.metrics import flight_metrics
from safeland.analysis.streams import (
    EventSample,
    FlightStreams,
    FrameSample,
    GridSample,
    StateSample,
)
from safeland.core.classes import UNKNOWN, Cls

S = 1_000_000_000
T0 = 1_000 * S
SPOT = (10.0, 5.0)


def _state(t_s: float, phase: str, *, total_ms: float = 20.0) -> StateSample:
    return StateSample(
        T0 + int(t_s * S),
        phase,
        SPOT if phase not in ("SEARCH",) else None,
        True,
        {"segment": total_ms / 2, "total": total_ms},
    )


def _streams(
    *,
    people: dict[float, tuple[float, float]] | None = None,
    seg_hits: tuple[float, ...] = (),
    events: list[EventSample] | None = None,
    phases: list[tuple[float, str]] | None = None,
    truth: bool = True,
    grids_person: tuple[float, ...] = (),
    n: int = 100,
    hz: float = 10.0,
) -> FlightStreams:
    """A flight of n frames: DESCEND over SPOT unless `phases` says otherwise."""
    phases = phases or [(0.0, "DESCEND")]
    states, frames, grids = [], [], []
    for k in range(n):
        t = k / hz
        phase = [p for t0, p in phases if t0 <= t][-1]
        states.append(_state(t, phase))
        xy = None
        if truth:
            p = (people or {}).get(round(t, 3))
            xy = np.asarray([p], dtype=float) if p is not None else np.zeros((0, 2))
        seg = np.asarray([SPOT], dtype=float) if round(t, 3) in seg_hits else np.zeros((0, 2))
        frames.append(
            FrameSample(
                T0 + int(t * S), (SPOT[0], SPOT[1], 10.0 - t * 0.1), 10.0 - t * 0.1, xy, seg
            )
        )
        classes = np.full((40, 40), int(Cls.GRASS), dtype=np.uint8)
        classes[:2, :2] = UNKNOWN
        if round(t, 3) in grids_person:
            classes[20, 20] = Cls.PERSON
        grids.append(GridSample(T0 + int(t * S), classes, (SPOT[0] - 5.0, SPOT[1] - 5.0), 0.25))
    track_ns = np.asarray([f.stamp_ns for f in frames], dtype=np.int64)
    return FlightStreams(
        name="hand.mcap",
        start_ns=T0,
        end_ns=T0 + int((n - 1) / hz * S),
        states=states,
        events=events or [],
        frames=frames,
        grids=grids,
        track_ns=track_ns,
        track_xyz_m=np.asarray([f.xyz_m for f in frames]),
        track_agl_m=np.asarray([f.agl_m for f in frames]),
        has_truth=truth,
        has_segmentation=True,
    )


def _walk(t_enter_frame: float, t_leave: float) -> dict[float, tuple[float, float]]:
    """A person 2 m east of the spot from t_enter_frame, 6 m away before (1 m/s walk in)."""
    out = {}
    for k in range(100):
        t = round(k / 10, 3)
        if t < t_enter_frame - 0.35:
            continue
        if t < t_enter_frame:
            out[t] = (SPOT[0] + 3.5, SPOT[1])  # outside r_safe = 3
        elif t < t_leave:
            out[t] = (SPOT[0] + 2.0, SPOT[1])
    return out


def test_latency_split_matches_events() -> None:
    ev = EventSample(
        T0 + int(3.3 * S),
        "pause",
        "person in the landing zone (3 cells)",
        {"spot": {"x_m": SPOT[0], "y_m": SPOT[1]}, "source": "pipeline"},
    )
    s = _streams(people=_walk(3.0, 6.0), seg_hits=(3.1, 3.2, 3.3), events=[ev])
    m = flight_metrics(s, r_safe_m=3.0)
    assert len(m.intrusions) == 1
    it = m.intrusions[0]
    # the person went from 3.5 m (t=2.9) to 2.0 m (t=3.0): r_safe crossed 1/3 of the way
    entry = 2.9 + 0.1 * (0.5 / 1.5)
    assert it.t_s == pytest.approx(entry, abs=1e-6)
    assert it.response == "pause"
    assert it.detection_delay_s == pytest.approx(3.1 - entry, abs=1e-6)
    # simulated time stands still while the pipeline runs: no compute time on a truth flight
    assert it.processing_delay_s == pytest.approx(3.3 - 3.1, abs=1e-6)
    assert it.latency_s == pytest.approx(3.3 - entry, abs=1e-6)
    assert it.compute_ms == pytest.approx(20.0) and not it.pre_empted
    assert it.latency_s == pytest.approx(it.detection_delay_s + it.processing_delay_s)
    assert m.false_negatives == [] and m.false_positives == []


def test_no_response_is_a_false_negative() -> None:
    s = _streams(people=_walk(3.0, 5.0))
    m = flight_metrics(s, r_safe_m=3.0)
    assert len(m.false_negatives) == 1
    fn = m.false_negatives[0]
    assert fn.duration_s == pytest.approx(5.0 - fn.t_s, abs=0.11)
    assert fn.min_distance_m == pytest.approx(2.0)
    assert m.intrusions[0].response == "none" and m.intrusions[0].latency_s is None


def test_intrusion_while_paused_is_covered_not_missed() -> None:
    s = _streams(people=_walk(3.0, 5.0), phases=[(0.0, "DESCEND"), (2.0, "PAUSED")])
    m = flight_metrics(s, r_safe_m=3.0)
    assert m.false_negatives == []
    assert m.intrusions[0].response == "covered"


def test_false_positive_pause_and_its_delay() -> None:
    # a pause at 4.0 s with nobody around; descending again at 5.5 s at the same AGL
    evs = [
        EventSample(
            T0 + 4 * S, "pause", "person in the landing zone (1 cells)", {"source": "pipeline"}
        ),
        EventSample(T0 + int(5.5 * S), "resume", "zone clear"),
    ]
    s = _streams(
        events=evs,
        phases=[(0.0, "DESCEND"), (4.0, "PAUSED"), (5.5, "DESCEND")],
        seg_hits=(3.9, 4.0),
        grids_person=(3.9, 4.0, 4.1, 4.2),
    )
    # hold the AGL during the pause, as the vehicle does
    agl = s.track_agl_m.copy()
    paused = (s.track_ns >= T0 + 4 * S) & (s.track_ns < T0 + int(5.5 * S))
    agl[paused] = agl[s.track_ns == T0 + 4 * S][0]
    after = s.track_ns >= T0 + int(5.5 * S)
    agl[after] = agl[after] - 0.2
    s.track_agl_m = agl
    m = flight_metrics(s, r_safe_m=3.0)
    assert [f.kind for f in m.false_positives] == ["intervention"]
    fp = m.false_positives[0]
    assert fp.t_s == pytest.approx(4.0)
    assert fp.duration_s == pytest.approx(1.5, abs=0.11)
    assert fp.cleared_by.startswith("resume")
    assert fp.seg_frames == 2
    assert fp.map_s == pytest.approx(0.4, abs=1e-6)
    assert m.intrusions == []
    assert m.intervention_causes == ["false positive"]


def test_person_at_the_edge_explains_an_intervention() -> None:
    people = {round(k / 10, 3): (SPOT[0] + 3.6, SPOT[1]) for k in range(100)}
    ev = EventSample(
        T0 + 4 * S, "abort", "person in the landing zone (2 cells)", {"source": "pipeline"}
    )
    m = flight_metrics(_streams(people=people, events=[ev]), r_safe_m=3.0)
    assert m.false_positives == [] and m.intrusions == []
    assert m.intervention_causes == ["person near the zone (pre-emptive)"]


def test_unsafe_ground_and_operator_are_not_false_positives() -> None:
    evs = [
        EventSample(
            T0 + 2 * S,
            "abort",
            "unsafe ground in the landing zone (12 cells)",
            {"source": "pipeline"},
        ),
        EventSample(T0 + 3 * S, "pause", "operator pause", {"source": "operator"}),
        EventSample(
            T0 + 4 * S, "operator", "abort requested", {"command": "abort", "client": "c1"}
        ),
    ]
    m = flight_metrics(_streams(events=evs), r_safe_m=3.0)
    assert m.false_positives == []
    assert [e.kind for e in m.interventions] == ["abort"]
    assert m.intervention_causes == ["unsafe ground"]
    assert [e.kind for e in m.operator_actions] == ["pause", "operator"]


def test_map_person_cells_without_intervention() -> None:
    s = _streams(grids_person=(2.0, 2.1, 2.2))
    m = flight_metrics(s, r_safe_m=3.0)
    assert [f.kind for f in m.false_positives] == ["map_person"]
    assert m.false_positives[0].duration_s == pytest.approx(0.3, abs=1e-6)


def test_without_truth_intrusions_come_from_segmentation() -> None:
    ev = EventSample(T0 + int(3.3 * S), "pause", "person in the landing zone (3 cells)", {})
    s = _streams(truth=False, seg_hits=(3.1, 3.2, 3.3, 3.4), events=[ev])
    m = flight_metrics(s, r_safe_m=3.0)
    assert len(m.intrusions) == 1
    it = m.intrusions[0]
    assert it.source == "segmentation" and it.detection_delay_s is None
    assert it.latency_s == pytest.approx(0.2 + 0.020, abs=1e-6)
    assert m.notes and "no simulator truth" in m.notes[0]


def test_outcome_and_json_shape() -> None:
    evs = [EventSample(T0 + int(9.9 * S), "landed", "touchdown")]
    people = {9.9: (SPOT[0] + 1.0, SPOT[1])}
    m = flight_metrics(_streams(events=evs, people=people), r_safe_m=3.0)
    assert m.outcome == "unsafe_landing" and m.unsafe_people == 1
    d = json.loads(json.dumps(m.to_json()))
    assert set(d) == {
        "outcome",
        "duration_s",
        "intrusions",
        "false_positives",
        "false_negatives",
        "rates_hz",
    }
    assert d["rates_hz"]["perception"] == pytest.approx(10.0)
    assert d["rates_hz"]["end_to_end"] == pytest.approx(50.0)
    m2 = flight_metrics(_streams(), r_safe_m=3.0)
    assert m2.outcome == "not_landed"


def test_state_json_round_trip() -> None:
    d = {
        "stamp_ns": 5,
        "phase": "DESCEND",
        "selected": {"x_m": 1.0, "y_m": 2.0, "clearance_m": 4.0, "class": "grass"},
        "candidates": [{"x_m": 1.0, "y_m": 2.0, "clearance_m": 4.0}],
        "timings_ms": {"total": 3.5},
        "perceived": True,
        "warnings": ["w"],
    }
    st = StateSample.from_json(d)
    assert st is not None and st.selected_xy_m == (1.0, 2.0) and st.timings_ms["total"] == 3.5
    assert StateSample.from_json({"phase": "X"}) is None
    assert EventSample.from_json({"kind": "pause"}) is None
    e = EventSample.from_json({"stamp_ns": 3, "kind": "pause", "reason": "r", "agl_m": 4.0})
    assert e is not None and e.data == {"agl_m": 4.0}


def test_person_after_the_commit_is_a_late_intrusion() -> None:
    people = {round(k / 10, 3): (SPOT[0] + 1.0, SPOT[1]) for k in range(60, 80)}
    s = _streams(people=people, phases=[(0.0, "DESCEND"), (5.0, "LANDING")])
    m = flight_metrics(s, r_safe_m=3.0)
    assert m.intrusions == [] and m.false_negatives == []
    assert len(m.late_intrusions) == 1
    t, dur, closest = m.late_intrusions[0]
    assert t == pytest.approx(6.0) and dur == pytest.approx(2.0, abs=0.11) and closest == 1.0


def test_intervention_about_another_spot_is_not_the_response() -> None:
    # an abort for a spot elsewhere, just before a person walks into the spot now selected
    other = EventSample(
        T0 + int(2.8 * S),
        "abort",
        "person in the landing zone (2 cells)",
        {"spot": {"x_m": SPOT[0] + 20.0, "y_m": SPOT[1]}, "source": "pipeline"},
    )
    mine = EventSample(
        T0 + int(3.4 * S),
        "pause",
        "person in the landing zone (3 cells)",
        {"spot": {"x_m": SPOT[0], "y_m": SPOT[1]}},
    )
    m = flight_metrics(_streams(people=_walk(3.0, 6.0), events=[other, mine]), r_safe_m=3.0)
    assert [i.response for i in m.intrusions] == ["pause"]
    assert m.intrusions[0].response_ns == mine.stamp_ns
    assert [f.t_s for f in m.false_positives] == [pytest.approx(2.8)]


def test_abort_just_before_the_entry_pre_empts_it_latency_zero() -> None:
    # the tree aborts on the person's cells 0.13 s before their centre crosses r_safe and climbs
    # away: the entry into the zone it left is a pre-empted intrusion (core.events), latency 0
    ev = EventSample(
        T0 + int(2.8 * S),
        "abort",
        "person in the landing zone (1 cells)",
        {"spot": {"x_m": SPOT[0], "y_m": SPOT[1]}},
    )
    s = _streams(
        people=_walk(3.0, 6.0), events=[ev], phases=[(0.0, "DESCEND"), (2.85, "ABORT_CLIMB")]
    )
    m = flight_metrics(s, r_safe_m=3.0)
    assert len(m.intrusions) == 1
    it = m.intrusions[0]
    assert it.response == "abort" and it.detected_by == "pre-empted" and it.pre_empted
    assert it.t_s == pytest.approx(2.9 + 0.1 / 3, abs=1e-6)
    assert it.latency_s == 0.0 and it.detection_delay_s == 0.0 and it.processing_delay_s == 0.0
    assert it.to_json()["pre_empted"] is True and it.to_json()["latency_s"] == 0.0
    assert m.false_negatives == [] and m.false_positives == []
    assert m.intervention_causes == ["intrusion"]


def test_pause_in_force_at_the_entry_covers_it() -> None:
    # a pause before the entry keeps the zone guarded: the entry is covered, not missed, and has
    # no latency (the campaign's rule: the pause may have been for someone else)
    ev = EventSample(T0 + int(2.8 * S), "pause", "person in the landing zone (1 cells)", {})
    s = _streams(people=_walk(3.0, 6.0), events=[ev], phases=[(0.0, "DESCEND"), (2.8, "PAUSED")])
    m = flight_metrics(s, r_safe_m=3.0)
    it = m.intrusions[0]
    assert it.response == "covered" and it.latency_s is None and not it.pre_empted
    assert m.false_negatives == []
