"""The one definition of interventions, intrusions and latency (`safeland.core.events`)."""

from __future__ import annotations

import numpy as np
import pytest

from safeland.core.events import (
    COUNTED_KINDS,
    INTERVENTION_KINDS,
    FrameScorer,
    Intrusion,
    IntrusionTracker,
    entry_time_s,
    in_zone,
    is_intervention,
    landing_people,
    response_latency,
)

SPOT = (0.0, 0.0)
R = 3.0


def xy(*people: tuple[float, float]) -> np.ndarray:
    return np.asarray(people, dtype=np.float64).reshape(-1, 2)


def sample(tr: IntrusionTracker, t: float, people: np.ndarray, phase: str = "DESCEND") -> None:
    tr.update(
        t,
        people,
        None if phase in ("SEARCH", "ABORT_CLIMB") else SPOT,
        phase=phase,
        paused=phase == "PAUSED",
        committed=phase in ("LANDING", "LANDED"),
        agl_m=6.0,
    )


def test_kinds_reroute_is_listed_but_never_counted() -> None:
    assert INTERVENTION_KINDS == ("pause", "abort", "reroute")
    assert COUNTED_KINDS == ("pause", "abort")
    assert is_intervention("pause", {}) and is_intervention("abort", {"source": "pipeline"})
    assert not is_intervention("reroute", {})  # always follows the abort it belongs to
    assert not is_intervention("abort", {"source": "operator"})  # an operator action
    assert not is_intervention("watchdog", {})


def test_latency_is_detection_plus_processing_from_the_later_of_entry_and_sighting() -> None:
    lat = response_latency(
        t_enter_s=10.0, t_intervention_s=10.5, t_observed_s=10.2, t_detect_s=10.3
    )
    assert lat is not None and not lat.pre_empted
    assert lat.latency_s == pytest.approx(0.3)  # the clock starts at the first sighting
    assert lat.detection_delay_s == pytest.approx(0.1)
    assert lat.processing_delay_s == pytest.approx(0.2)
    # a real clock adds the intervention tick's compute time to the processing delay
    real = response_latency(
        t_enter_s=10.0, t_intervention_s=10.5, t_observed_s=10.0, t_detect_s=10.3, compute_s=0.05
    )
    assert real is not None and real.latency_s == pytest.approx(0.55)
    assert real.latency_s == pytest.approx(real.detection_delay_s + real.processing_delay_s)


def test_an_intervention_before_the_entry_pre_empts_it_with_latency_zero() -> None:
    lat = response_latency(t_enter_s=10.0, t_intervention_s=9.87, t_observed_s=None)
    assert lat is not None and lat.pre_empted and lat.latency_s == 0.0
    assert response_latency(t_enter_s=10.0, t_intervention_s=None, t_observed_s=10.0) is None


def test_a_person_never_in_view_gives_no_latency() -> None:
    assert response_latency(t_enter_s=10.0, t_intervention_s=26.2, t_observed_s=None) is None
    tr = IntrusionTracker(r_safe_m=R)
    sample(tr, 0.0, xy((5.0, 0.0)))
    tr.on_frame(0.0, np.array([False]))
    sample(tr, 0.1, xy((2.0, 0.0)))  # in the zone, never in any frame
    tr.on_frame(0.1, np.array([False]))
    tr.on_intervention(0.3, "abort", SPOT, xy((2.0, 0.0)))
    (it,) = tr.intrusions
    assert it.intervention == "abort" and it.latency_s is None and it.frames_in_view == 0
    assert not it.missed and not it.false_negative


def test_abort_before_the_entry_makes_the_entry_pre_empted() -> None:
    # the tree aborts on the person's cells while their centre is still 4 m out, then climbs away
    tr = IntrusionTracker(r_safe_m=R)
    sample(tr, 0.0, xy((4.0, 0.0)))
    tr.on_frame(0.0, np.array([True]))
    tr.on_intervention(0.05, "abort", SPOT, xy((4.0, 0.0)))
    sample(tr, 0.1, xy((3.5, 0.0)), phase="ABORT_CLIMB")
    sample(tr, 0.2, xy((2.5, 0.0)), phase="ABORT_CLIMB")
    (it,) = tr.intrusions
    assert it.pre_empted and it.phase == "left" and it.intervention == "abort"
    assert it.t_enter_s == pytest.approx(0.2) and it.t_intervention_s == pytest.approx(0.05)
    assert it.latency_s == 0.0
    # someone farther than r_safe + 1.5 m at the abort is not closing in: not pre-empted
    far = IntrusionTracker(r_safe_m=R)
    sample(far, 0.0, xy((6.0, 0.0)))
    far.on_intervention(0.05, "abort", SPOT, xy((6.0, 0.0)))
    sample(far, 0.1, xy((2.0, 0.0)), phase="ABORT_CLIMB")
    assert far.intrusions == ()


def test_entry_after_the_commit_is_late_never_missed() -> None:
    tr = IntrusionTracker(r_safe_m=R)
    sample(tr, 0.0, xy((5.0, 0.0)), phase="LANDING")
    sample(tr, 0.1, xy((2.0, 0.0)), phase="LANDING")
    tr.on_frame(0.1, np.array([True]))
    tr.on_intervention(0.2, "pause", SPOT, xy((2.0, 0.0)))  # no decision answers a late entry
    (it,) = tr.intrusions
    assert it.late and it.intervention is None and not it.missed and not it.false_negative
    # at touchdown the late person is not an unsafe landing; one inside since before is
    early, late = landing_people(xy((1.0, 0.0)), SPOT, tr.intrusions, r_safe_m=R)
    assert (early, late) == ([], [0])


def test_person_in_the_zone_before_the_commit_is_an_unsafe_landing() -> None:
    tr = IntrusionTracker(r_safe_m=R)
    sample(tr, 0.0, xy((2.0, 0.0)))
    tr.on_frame(0.0, np.array([True]))
    sample(tr, 0.1, xy((1.0, 0.0)), phase="LANDING")  # still inside at the commit
    (it,) = tr.intrusions
    assert not it.late and it.missed and it.false_negative
    early, late = landing_people(xy((1.0, 0.0)), SPOT, tr.intrusions, r_safe_m=R)
    assert (early, late) == ([0], [])


def test_entry_while_paused_is_covered() -> None:
    tr = IntrusionTracker(r_safe_m=R)
    sample(tr, 0.0, xy((5.0, 0.0)), phase="PAUSED")
    sample(tr, 0.1, xy((2.0, 0.0)), phase="PAUSED")
    (it,) = tr.intrusions
    assert it.covered and not it.missed and it.latency_s is None


def test_sparse_feed_interpolates_the_entry_and_answers_it_with_a_later_intervention() -> None:
    # frames at 0.0 and 0.2 s; the centre crosses r_safe at 0.05 s; a pause at 0.1 s (between
    # the frames) answers it: latency 0.05 s from the entry (in view on the frame before)
    sc = FrameScorer(r_safe_m=R)
    sc.frame(0.0, xy((3.5, 0.0)), phase="DESCEND", selected_xy_m=SPOT, agl_m=4.0)
    sc.event(0.1, "pause", {"spot": {"x_m": 0.0, "y_m": 0.0}})
    sc.frame(0.2, xy((1.5, 0.0)), phase="PAUSED", selected_xy_m=SPOT, agl_m=4.0)
    sc.finish(1.0)
    (it,) = sc.intrusions
    assert it.t_enter_s == pytest.approx(entry_time_s(0.0, 3.5, 0.2, 1.5, R)) == pytest.approx(0.05)
    assert it.intervention == "pause" and not it.covered and not it.pre_empted
    assert it.latency_s == pytest.approx(0.05)


def test_sparse_feed_entry_before_an_abort_between_frames_is_answered_not_pre_empted() -> None:
    sc = FrameScorer(r_safe_m=R)
    sc.frame(0.0, xy((3.5, 0.0)), phase="DESCEND", selected_xy_m=SPOT, agl_m=8.0)
    sc.event(0.15, "abort", {"spot": {"x_m": 0.0, "y_m": 0.0}})
    sc.frame(0.2, xy((1.5, 0.0)), phase="ABORT_CLIMB", selected_xy_m=None, agl_m=8.0)
    sc.finish(1.0)
    (it,) = sc.intrusions
    assert not it.pre_empted and it.phase == "DESCEND" and it.intervention == "abort"
    assert it.latency_s == pytest.approx(0.1)


def test_operator_and_reroute_events_answer_nothing() -> None:
    sc = FrameScorer(r_safe_m=R)
    sc.frame(0.0, xy((2.0, 0.0)), phase="DESCEND", selected_xy_m=SPOT, agl_m=8.0)
    sc.event(0.1, "abort", {"source": "operator"})
    sc.event(0.1, "reroute", {})
    sc.frame(0.2, xy((2.0, 0.0)), phase="DESCEND", selected_xy_m=SPOT, agl_m=8.0)
    sc.finish(0.3)
    (it,) = sc.intrusions
    assert it.intervention is None and it.missed


def test_intrusion_record_is_frozen() -> None:
    it = Intrusion(0, SPOT, 1.0, "DESCEND", 5.0, late=False, covered=False)
    with pytest.raises(AttributeError):
        it.t_enter_s = 2.0  # type: ignore[misc]


def test_in_zone_decides_as_hypot_on_the_boundary():
    """Centres on the circle to the last ulp (and NaN, inf) get np.hypot(dx, dy) <= r's flags."""
    rng = np.random.default_rng(1)
    for r in (2.5, 3.0, 4.0, 0.0):
        a = rng.uniform(0.0, 2.0 * np.pi, 200)
        d = r * (1.0 + rng.normal(0.0, 1e-15, a.size))
        people = np.c_[1.0 + d * np.cos(a), -2.0 + d * np.sin(a)]
        people = np.vstack([people, [[1.0 + r, -2.0], [np.nan, 0.0], [np.inf, 0.0], [1e200, 0.0]]])
        expected = np.hypot(people[:, 0] - 1.0, people[:, 1] + 2.0) <= r
        np.testing.assert_array_equal(in_zone(people, (1.0, -2.0), r), expected)
