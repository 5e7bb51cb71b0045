"""Response latency of one intrusion, from simulator truth (docs/method.md §7, README).

The campaign scores with `safeland.core.events` (its record is `events.Intrusion`)."""

from __future__ import annotations

from safeland.core.events import Intrusion
from safeland.sim.trial import _intrusion_json


def intrusion(**kw: object) -> Intrusion:
    base: dict[str, object] = dict(
        person=0,
        spot_xy_m=(0.0, 0.0),
        t_enter_s=10.0,
        phase="DESCEND",
        agl_m=8.0,
        late=False,
        covered=False,
    )
    base.update(kw)
    return Intrusion(**base)  # type: ignore[arg-type]


def test_latency_runs_from_the_later_of_entry_and_first_sighting() -> None:
    seen_at_entry = intrusion(t_observed_s=10.0, t_intervention_s=10.3, intervention="pause")
    assert seen_at_entry.latency_s is not None and abs(seen_at_entry.latency_s - 0.3) < 1e-9
    seen_later = intrusion(t_observed_s=12.0, t_intervention_s=12.1, intervention="pause")
    assert seen_later.latency_s is not None and abs(seen_later.latency_s - 0.1) < 1e-9


def test_no_intervention_has_no_latency_and_preempted_counts_zero() -> None:
    assert intrusion(t_observed_s=10.0).latency_s is None
    early = intrusion(t_intervention_s=9.5, intervention="abort", pre_empted=True)
    assert early.latency_s == 0.0


def test_a_person_never_in_any_frame_gives_no_latency() -> None:
    # the zone was out of view (approaching a history spot): an intervention 16 s later had
    # another cause and is no response time to this person
    unseen = intrusion(t_intervention_s=26.18, intervention="abort")
    assert unseen.latency_s is None
    assert _intrusion_json(unseen)["latency_s"] is None
