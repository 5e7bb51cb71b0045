"""Flight metrics over decoded streams: intrusions and response latency, false positives and
negatives, outcome, rates, stage timings (docs/method.md §7). Pure functions, no I/O.

Intrusions, interventions, pre-emption, late intrusions and the latency arithmetic are those of
`safeland.core.events` (the campaign, the page and `process` score with the same code):

- *Intrusion* (with truth `/sim/people`): a person's centre within r_safe of the selected spot
  while the tree flies to or over it (APPROACH, DESCEND, PAUSED, LANDING, LANDED before the frame
  arrives), entry interpolated between frames; answered by the first pause or abort (`source`
  not "operator") after it; pre-empted (latency 0) when an abort left the zone before a person
  closing in entered it; late (listed apart) after the commit. Without truth, an intrusion is a
  run of frames whose recorded segmentation puts a dynamic-class pixel inside the zone (or,
  without a segmentation topic, map grids with dynamic cells there), answered by an intervention
  from `pre_s` before it to `post_s` after it (one before it pre-empts it).
- *Latency* = detection delay (the clock's start, the later of the entry and the first frame
  with the person in view, to the first frame whose segmentation shows the obstacle in the zone)
  + processing delay (that frame to the intervention). A simulated flight's clock stands still
  while the pipeline runs, so it adds no compute time; without truth (a real flight) the
  detection delay is unknown (None) and the processing delay adds the intervention tick's
  compute time (`timings_ms.total`).
- *False negative*: a missed intrusion (no intervention, not covered by a pause in force, not
  late) with the person in view at least once.
- *False positive* (needs truth): an obstacle intervention with no person within
  `r + margin` of the spot (kind "intervention"; its duration is how long it delayed the
  landing: until the vehicle is back in its phase, or further along, at or below the AGL it had),
  or map grids with dynamic cells in the zone and no real person near that caused no
  intervention (kind "map_person"; its duration is how long the cells stayed). An intervention
  with a real person just outside the zone is "pre-emptive" (justified); one for unsafe ground is
  not judged (the recording holds no ground truth of the terrain).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from safeland.analysis.streams import EventSample, FlightStreams, FrameSample, GridSample
from safeland.core import events
from safeland.core.classes import DEFAULT_SAFE_CLASSES
from safeland.core.events import is_intervention, is_operator
from safeland.core.spots import check_zone

__all__ = [
    "DESCENDING_PHASES",
    "INTERVENTION_KINDS",
    "MONITORED_PHASES",
    "ZONE_PHASES",
    "FalseNegative",
    "FalsePositive",
    "FlightMetrics",
    "Intrusion",
    "flight_metrics",
    "min_distance_m",
    "zone_dynamic_cells",
]

#: the counted safety interventions (`safeland.core.events.COUNTED_KINDS`)
INTERVENTION_KINDS: tuple[str, ...] = events.COUNTED_KINDS
#: phases in which the tree flies to or over its selected spot (intrusions can open)
ZONE_PHASES: tuple[str, ...] = events.ZONE_PHASE_NAMES
MONITORED_PHASES: tuple[str, ...] = ("APPROACH", "DESCEND", "PAUSED")
DESCENDING_PHASES: tuple[str, ...] = ("DESCEND", "LANDING", "LANDED")
_SAME_SPOT_M = 0.5
#: AGL at which a recorded vehicle counts as on the ground when no "landed" event says so
TOUCHDOWN_AGL_M = 0.3


@dataclass(frozen=True, slots=True)
class Intrusion:
    """One obstacle entering the selected landing zone and what the tree did about it."""

    entry_ns: int
    end_ns: int
    t_s: float
    spot_xy_m: tuple[float, float]
    source: str  # "truth", "segmentation" or "map"
    people: int = 0
    response: str = "none"
    response_ns: int | None = None
    response_reason: str = ""
    detect_ns: int | None = None
    detected_by: str = ""
    latency_s: float | None = None
    detection_delay_s: float | None = None
    processing_delay_s: float | None = None
    compute_ms: float = 0.0
    #: the intervention came before the entry (latency 0)
    pre_empted: bool = False
    #: the truth person's index (None without truth)
    person: int | None = None
    #: the tree's phase at the entry ("left": a zone an abort had left)
    phase: str = ""

    def to_json(self) -> dict[str, Any]:
        """The report JSON's intrusion record."""
        return {
            "t_s": round(self.t_s, 3),
            "latency_s": _r(self.latency_s),
            "detection_delay_s": _r(self.detection_delay_s),
            "processing_delay_s": _r(self.processing_delay_s),
            "response": self.response,
            "pre_empted": self.pre_empted,
        }


@dataclass(frozen=True, slots=True)
class FalsePositive:
    """An intervention, or person cells in the zone, with no real obstacle there.

    Attributes:
        duration_s: for an intervention, how long it delayed the landing; for map cells, how long
            they stayed in the zone.
        cleared_by: how it ended (the event that followed, e.g. "resume: zone clear").
        seg_frames: frames whose segmentation showed a dynamic class in the zone around it.
        map_s: how long the map held dynamic cells in the zone around it (None: no grids).
        recovered: False when the flight never got back to where it was.
        cut_by_next: the delay is counted up to the next intervention only.
    """

    start_ns: int
    t_s: float
    duration_s: float
    kind: str  # "intervention" or "map_person"
    response: str = ""
    reason: str = ""
    cleared_by: str = ""
    seg_frames: int = 0
    seg_span_s: float = 0.0
    map_s: float | None = None
    recovered: bool = True
    #: the delay was cut at the next intervention, which takes it over
    cut_by_next: bool = False
    nearest_person_m: float | None = None

    def to_json(self) -> dict[str, Any]:
        """The report JSON's false-positive record."""
        return {
            "t_s": round(self.t_s, 3),
            "duration_s": round(self.duration_s, 3),
            "kind": self.kind,
        }


@dataclass(frozen=True, slots=True)
class FalseNegative:
    """An intrusion that got no intervention."""

    entry_ns: int
    t_s: float
    duration_s: float
    phase: str
    min_distance_m: float | None
    source: str

    def to_json(self) -> dict[str, Any]:
        """The report JSON's false-negative record."""
        return {
            "t_s": round(self.t_s, 3),
            "duration_s": round(self.duration_s, 3),
            "min_distance_m": _r(self.min_distance_m),
            "phase": self.phase,
        }


@dataclass(frozen=True, slots=True)
class FlightMetrics:
    """Everything the flight report shows; `to_json()` is the `--json` file."""

    name: str
    outcome: str
    duration_s: float
    final_phase: str
    touchdown_ns: int | None
    intrusions: list[Intrusion]
    false_positives: list[FalsePositive]
    false_negatives: list[FalseNegative]
    rates_hz: dict[str, float]
    stage_ms: dict[str, dict[str, float]]
    phases: list[tuple[str, int, int]]
    interventions: list[EventSample]
    intervention_causes: list[str]
    operator_actions: list[EventSample]
    #: (label, stamp, spot the moment is about or None) for the map snapshots
    key_moments: list[tuple[str, int, tuple[float, float] | None]]
    has_truth: bool
    r_safe_m: float
    person_radius_m: float = 0.0
    counts: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    unsafe_people: int = 0
    #: (t_s, duration_s, closest_m) of people in the zone after the commit (not false negatives)
    late_intrusions: list[tuple[float, float, float]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """`{"outcome", "duration_s", "intrusions", "false_positives", "false_negatives",
        "rates_hz"}`."""
        return {
            "outcome": self.outcome,
            "duration_s": round(self.duration_s, 3),
            "intrusions": [i.to_json() for i in self.intrusions],
            "false_positives": [f.to_json() for f in self.false_positives],
            "false_negatives": [f.to_json() for f in self.false_negatives],
            "rates_hz": {k: round(v, 3) for k, v in self.rates_hz.items()},
        }


def _r(v: float | None, nd: int = 3) -> float | None:
    return None if v is None or not math.isfinite(v) else round(float(v), nd)


def min_distance_m(xy: npt.NDArray[np.float64] | None, spot: tuple[float, float]) -> float:
    """Distance from a point to the nearest of (N, 2) points; inf when there are none."""
    if xy is None or len(xy) == 0:
        return math.inf
    d = np.hypot(xy[:, 0] - spot[0], xy[:, 1] - spot[1])
    return float(d.min())


def _same(a: tuple[float, float] | None, b: tuple[float, float] | None) -> bool:
    return a is not None and b is not None and math.dist(a, b) <= _SAME_SPOT_M


def _monitored_spot(s: FlightStreams, stamp_ns: int) -> tuple[float, float] | None:
    """The spot the tree guards when a frame arrives, or None when it guards none."""
    st = s.state_before(stamp_ns)
    if st is None or st.phase not in MONITORED_PHASES:
        return None
    return st.selected_xy_m


def _seg_in_zone(f: FrameSample, spot: tuple[float, float], r_m: float) -> bool:
    return f.seg_dynamic_xy_m is not None and min_distance_m(f.seg_dynamic_xy_m, spot) <= r_m


def zone_dynamic_cells(g: GridSample, spot: tuple[float, float], r_m: float) -> int:
    """Dynamic-class cells of a map grid within `r_m` of a spot (`spots.check_zone`)."""
    zc = check_zone(g.snapshot(), spot[0], spot[1], r_safe_m=r_m, safe_classes=DEFAULT_SAFE_CLASSES)
    return zc.dynamic_cells


def _compute_ms(s: FlightStreams, stamp_ns: int) -> float:
    st = s.state_at(stamp_ns)
    if st is None or st.stamp_ns != stamp_ns:
        return 0.0
    return float(st.timings_ms.get("total", 0.0))


@dataclass
class _Episode:
    start_ns: int
    end_ns: int
    spot: tuple[float, float]
    people: int = 0
    min_d: float = math.inf
    phase: str = ""
    first_frame_ns: int = 0


def _observed_episodes(s: FlightStreams, r_m: float, gap_ns: int) -> tuple[list[_Episode], str]:
    """Intrusions seen by our own perception (no truth): segmentation, else map grids."""
    obs: list[tuple[int, tuple[float, float] | None, bool]] = []
    if s.has_segmentation:
        src = "segmentation"
        for f in s.frames:
            spot = _monitored_spot(s, f.stamp_ns)
            obs.append((f.stamp_ns, spot, spot is not None and _seg_in_zone(f, spot, r_m)))
    else:
        src = "map"
        for g in s.grids:
            spot = _monitored_spot(s, g.stamp_ns)
            obs.append(
                (g.stamp_ns, spot, spot is not None and zone_dynamic_cells(g, spot, r_m) > 0)
            )
    eps: list[_Episode] = []
    cur: _Episode | None = None
    for stamp, spot, inside in obs:
        if cur is not None and (
            not _same(cur.spot, spot) or (not inside and stamp - cur.end_ns > gap_ns)
        ):
            eps.append(cur)
            cur = None
        if inside and spot is not None:
            if cur is None:
                st = s.state_before(stamp)
                cur = _Episode(
                    stamp, stamp, spot, phase=st.phase if st else "", first_frame_ns=stamp
                )
            cur.end_ns = stamp
    if cur is not None:
        eps.append(cur)
    return eps, src


def _first_detection(
    s: FlightStreams, spot: tuple[float, float], t0: int, t1: int, r_m: float
) -> tuple[int | None, str]:
    if s.has_segmentation:
        for f in s.frames:
            if t0 <= f.stamp_ns <= t1 and _seg_in_zone(f, spot, r_m):
                return f.stamp_ns, "segmentation"
    for g in s.grids:
        if t0 <= g.stamp_ns <= t1 and zone_dynamic_cells(g, spot, r_m) > 0:
            return g.stamp_ns, "map"
    return None, ""


def _dynamic_reason(reason: str) -> bool:
    """True when an intervention's reason names a dynamic obstacle (or names nothing)."""
    return "unsafe ground" not in reason.lower()


def _event_spot(
    s: FlightStreams, e: EventSample, *, fallback: bool = True
) -> tuple[float, float] | None:
    """The spot an event is about: its own `spot` data, else (`fallback`) the selected spot."""
    d = e.data.get("spot")
    if isinstance(d, dict):
        try:
            return (float(d["x_m"]), float(d["y_m"]))
        except (KeyError, TypeError, ValueError):
            pass
    if not fallback:
        return None
    st = s.state_before(e.stamp_ns) or s.state_at(e.stamp_ns)
    return st.selected_xy_m if st else None


def _touchdown(s: FlightStreams) -> int | None:
    for e in s.events:
        if e.kind == "landed":
            return e.stamp_ns
    for st in s.states:
        if st.phase == "LANDED":
            return st.stamp_ns
    # a re-processed replay commands nothing: its tree may stop at LANDING while the recorded
    # vehicle touched down; take the first pose at or below touchdown height after the commit
    landing = next((st.stamp_ns for st in s.states if st.phase == "LANDING"), None)
    if landing is not None and len(s.track_ns):
        after = (s.track_ns >= landing) & (s.track_agl_m <= TOUCHDOWN_AGL_M)
        if after.any():
            return int(s.track_ns[np.argmax(after)])
    return None


def _phases(s: FlightStreams) -> list[tuple[str, int, int]]:
    out: list[tuple[str, int, int]] = []
    for st in s.states:
        if out and out[-1][0] == st.phase:
            continue
        if out:
            out[-1] = (out[-1][0], out[-1][1], st.stamp_ns)
        out.append((st.phase, st.stamp_ns, st.stamp_ns))
    if out:
        out[-1] = (out[-1][0], out[-1][1], max(s.end_ns, out[-1][1]))
    return out


def _rate(n: int, span_ns: float) -> float:
    return (n - 1) / (span_ns / 1e9) if n > 1 and span_ns > 0 else 0.0


def _stamps_rate(stamps: list[int]) -> float:
    return _rate(len(stamps), float(stamps[-1] - stamps[0])) if len(stamps) > 1 else 0.0


def _stage_stats(s: FlightStreams) -> dict[str, dict[str, float]]:
    per: dict[str, list[float]] = {}
    for st in s.states:
        if st.perceived:
            for k, v in st.timings_ms.items():
                per.setdefault(k, []).append(v)
    out = {}
    for k, vals in per.items():
        a = np.asarray(vals, dtype=np.float64)
        out[k] = {
            "mean": float(a.mean()),
            "p50": float(np.percentile(a, 50)),
            "p95": float(np.percentile(a, 95)),
            "max": float(a.max()),
            "n": float(len(a)),
        }
    return out


def _recovery_ns(s: FlightStreams, ev: EventSample) -> int | None:
    """First stamp after an intervention at which the flight is back where it was: descending (or
    landing) at or below the AGL it had. An abort during the approach thus costs the flight to
    another spot and the start of its descent; a pause, the time held."""
    ok_phases = set(DESCENDING_PHASES)
    agl0 = s.agl_at(ev.stamp_ns)
    for st in s.states:
        if st.stamp_ns <= ev.stamp_ns or st.phase not in ok_phases:
            continue
        agl = s.agl_at(st.stamp_ns)
        if st.phase == "LANDED" or not math.isfinite(agl0) or agl <= agl0 + 0.25:
            return st.stamp_ns
    return None


def _cleared_by(s: FlightStreams, ev: EventSample) -> str:
    """What ended an intervention: the resume (zone cleared), a new spot, or the next call."""
    follow = ("resume", "reroute", "spot_selected", "landing", "landed")
    for e in s.events:
        if (
            e.stamp_ns >= ev.stamp_ns
            and e is not ev
            and (e.kind in follow or (e.kind in INTERVENTION_KINDS and e.stamp_ns > ev.stamp_ns))
        ):
            return f"{e.kind}: {e.reason}" if e.reason else e.kind
    return "nothing (flight ended)"


def _seg_frames(
    s: FlightStreams, spot: tuple[float, float], t0: int, t1: int, r_m: float
) -> tuple[int, float]:
    hits = [f.stamp_ns for f in s.frames if t0 <= f.stamp_ns <= t1 and _seg_in_zone(f, spot, r_m)]
    return len(hits), ((hits[-1] - hits[0]) / 1e9 if hits else 0.0)


def _map_span(
    s: FlightStreams, spot: tuple[float, float], t0: int, t1: int, r_m: float
) -> float | None:
    if not s.grids:
        return None
    first = last_clear = None
    for g in s.grids:
        if g.stamp_ns < t0:
            continue
        dyn = zone_dynamic_cells(g, spot, r_m) > 0
        if dyn and first is None:
            first = g.stamp_ns
        elif not dyn and first is not None:
            last_clear = g.stamp_ns
            break
        if g.stamp_ns > t1 and first is None:
            break
    if first is None:
        return 0.0
    end = last_clear if last_clear is not None else s.grids[-1].stamp_ns
    return (end - first) / 1e9


def _nearest_person(s: FlightStreams, spot: tuple[float, float], t0: int, t1: int) -> float:
    d = math.inf
    for f in s.frames:
        if t0 <= f.stamp_ns <= t1 and f.people_xy_m is not None:
            d = min(d, min_distance_m(f.people_xy_m, spot))
    return d


@dataclass(frozen=True, slots=True)
class _Split:
    """The flight's events sorted into what the metrics count."""

    #: counted pipeline interventions (pause, abort; not an operator's)
    interventions: list[EventSample]
    operator: list[EventSample]


def _split_events(s: FlightStreams) -> _Split:
    interventions = [e for e in s.events if is_intervention(e.kind, e.data)]
    operator = [
        e
        for e in s.events
        if e.kind == "operator" or (e.kind in INTERVENTION_KINDS and is_operator(e.data))
    ]
    return _Split(interventions, operator)


def _track_truth(s: FlightStreams, r_m: float) -> tuple[events.Intrusion, ...]:
    """Score the recorded truth, phases and events with `safeland.core.events.FrameScorer`: a
    frame's sample before its own events, the tree's state before the frame (as the simulator's
    monitor sees them)."""
    scorer = events.FrameScorer(r_safe_m=r_m)
    j = 0
    evs = s.events
    for f in s.frames:
        if f.people_xy_m is None:
            continue
        while j < len(evs) and evs[j].stamp_ns < f.stamp_ns:
            scorer.event(s.t_s(evs[j].stamp_ns), evs[j].kind, evs[j].data)
            j += 1
        st = s.state_before(f.stamp_ns)
        scorer.frame(
            s.t_s(f.stamp_ns),
            f.people_xy_m,
            phase=st.phase if st is not None else "",
            selected_xy_m=st.selected_xy_m if st is not None else None,
            agl_m=f.agl_m,
            people_in_view=f.people_in_view,
        )
    for e in evs[j:]:
        scorer.event(s.t_s(e.stamp_ns), e.kind, e.data)
    scorer.finish(s.t_s(s.end_ns))
    return scorer.intrusions


def _ns(s: FlightStreams, t_s: float) -> int:
    return s.start_ns + int(round(t_s * 1e9))


def _closest_m(s: FlightStreams, it: events.Intrusion) -> float:
    """The person's closest approach to the spot during the intrusion (inf: no frame)."""
    t1 = it.t_exit_s if it.t_exit_s is not None else s.t_s(s.end_ns)
    d = math.inf
    for f in s.frames:
        xy = f.people_xy_m
        if xy is not None and it.person < len(xy) and it.t_enter_s <= s.t_s(f.stamp_ns) <= t1:
            d = min(d, math.dist(tuple(xy[it.person]), it.spot_xy_m))
    return d


def _report_intrusion(
    s: FlightStreams, it: events.Intrusion, ivs: Sequence[EventSample], r_m: float
) -> tuple[Intrusion, int | None]:
    """The report's record of a tracked intrusion, and the index of its intervention."""
    entry, end = _ns(s, it.t_enter_s), _ns(s, it.t_exit_s if it.t_exit_s is not None else 0.0)
    base = Intrusion(
        entry,
        max(end, entry),
        it.t_enter_s,
        it.spot_xy_m,
        "truth",
        people=1,
        response="covered" if it.covered and it.intervention is None else "none",
        person=it.person,
        phase=it.phase,
    )
    if it.t_intervention_s is None:
        return base, None
    t_iv = it.t_intervention_s
    i = min(range(len(ivs)), key=lambda k: abs(s.t_s(ivs[k].stamp_ns) - t_iv))
    e = ivs[i]
    det_ns, by = None, "response"
    lat = it.latency
    if lat is not None and lat.pre_empted:
        det_ns, by = entry, "pre-empted"
    elif lat is not None and it.t_observed_s is not None:
        start = _ns(s, max(it.t_enter_s, it.t_observed_s))
        det_ns, by = _first_detection(s, it.spot_xy_m, start, e.stamp_ns, r_m)
        if det_ns is None:
            det_ns, by = e.stamp_ns, "response"
        lat = events.response_latency(
            t_enter_s=it.t_enter_s,
            t_intervention_s=it.t_intervention_s,
            t_observed_s=it.t_observed_s,
            t_detect_s=s.t_s(det_ns),
        )
    return (
        Intrusion(
            entry,
            base.end_ns,
            it.t_enter_s,
            it.spot_xy_m,
            "truth",
            people=1,
            response=e.kind,
            response_ns=e.stamp_ns,
            response_reason=e.reason,
            detect_ns=det_ns,
            detected_by=by,
            latency_s=None if lat is None else lat.latency_s,
            detection_delay_s=None if lat is None else lat.detection_delay_s,
            processing_delay_s=None if lat is None else lat.processing_delay_s,
            compute_ms=_compute_ms(s, e.stamp_ns),
            pre_empted=lat is not None and lat.pre_empted,
            person=it.person,
            phase=it.phase,
        ),
        i,
    )


@dataclass(frozen=True, slots=True)
class _Scored:
    """Intrusions with what answered them."""

    intrusions: list[Intrusion]
    false_negatives: list[FalseNegative]
    #: indices (into the counted interventions) that answered an intrusion
    used: set[int]
    late: list[tuple[float, float, float]] = field(default_factory=list)
    #: the tracked records (truth only), for the unsafe-landing verdict
    tracked: tuple[events.Intrusion, ...] = ()


def _truth_intrusions(s: FlightStreams, r_m: float, ivs: Sequence[EventSample]) -> _Scored:
    """Intrusions from simulator truth, scored by `safeland.core.events.IntrusionTracker`."""
    tracked = _track_truth(s, r_m)
    out: list[Intrusion] = []
    fns: list[FalseNegative] = []
    late: list[tuple[float, float, float]] = []
    used: set[int] = set()
    for it in tracked:
        if it.late:
            dur = (it.t_exit_s if it.t_exit_s is not None else s.t_s(s.end_ns)) - it.t_enter_s
            late.append((it.t_enter_s, dur, _closest_m(s, it)))
            continue
        rec, i = _report_intrusion(s, it, ivs, r_m)
        out.append(rec)
        if i is not None:
            used.add(i)
        if it.false_negative:
            d = _closest_m(s, it)
            fns.append(
                FalseNegative(
                    rec.entry_ns,
                    rec.t_s,
                    (rec.end_ns - rec.entry_ns) / 1e9,
                    it.phase,
                    None if not math.isfinite(d) else d,
                    "truth",
                )
            )
    return _Scored(out, fns, used, late, tracked)


def _observed_response(
    s: FlightStreams,
    ep: _Episode,
    ivs: Sequence[EventSample],
    used: set[int],
    *,
    pre_ns: int,
    post_ns: int,
) -> tuple[int, EventSample] | None:
    """The first free intervention about this episode's spot in its window."""
    window_end = ep.end_ns + post_ns + int(1e9)
    for i, e in enumerate(ivs):
        if i in used or not (ep.start_ns - pre_ns <= e.stamp_ns <= window_end):
            continue
        about = _event_spot(s, e, fallback=False)
        if about is not None and not _same(about, ep.spot):
            continue  # an intervention about another spot (e.g. the one left just before)
        return i, e
    return None


def _observed_intrusions(
    s: FlightStreams, r_m: float, ivs: Sequence[EventSample], *, pre_ns: int, post_ns: int
) -> tuple[_Scored, str]:
    """Intrusions seen by our own perception (no truth): the detection delay is unknown and the
    processing delay counts the intervention tick's compute time (a real clock)."""
    episodes, source = _observed_episodes(s, r_m, gap_ns=int(1e9))
    out: list[Intrusion] = []
    fns: list[FalseNegative] = []
    used: set[int] = set()
    for ep in episodes:
        t_s = s.t_s(ep.start_ns)
        resp = _observed_response(s, ep, ivs, used, pre_ns=pre_ns, post_ns=post_ns)
        if resp is None:
            covered = ep.phase == "PAUSED"  # entered while the descent was already paused
            out.append(
                Intrusion(
                    ep.start_ns,
                    ep.end_ns,
                    t_s,
                    ep.spot,
                    source,
                    response="covered" if covered else "none",
                    phase=ep.phase,
                )
            )
            if not covered:
                dur = (ep.end_ns - ep.start_ns) / 1e9
                fns.append(FalseNegative(ep.start_ns, t_s, dur, ep.phase, None, source))
            continue
        i, e = resp
        used.add(i)
        compute_ms = _compute_ms(s, e.stamp_ns)
        lat = events.response_latency(
            t_enter_s=t_s,
            t_intervention_s=s.t_s(e.stamp_ns),
            t_observed_s=t_s,
            t_detect_s=t_s,
            compute_s=compute_ms / 1e3,
        )
        if lat is None:  # never: an intervention and an observed entry always time
            continue
        out.append(
            Intrusion(
                ep.start_ns,
                ep.end_ns,
                t_s,
                ep.spot,
                source,
                response=e.kind,
                response_ns=e.stamp_ns,
                response_reason=e.reason,
                detect_ns=ep.start_ns,
                detected_by="pre-empted" if lat.pre_empted else source,
                latency_s=lat.latency_s,
                detection_delay_s=0.0 if lat.pre_empted else None,
                processing_delay_s=lat.processing_delay_s,
                compute_ms=compute_ms,
                pre_empted=lat.pre_empted,
                phase=ep.phase,
            )
        )
    return _Scored(out, fns, used), source


def _false_positive_interventions(
    s: FlightStreams,
    ivs: Sequence[EventSample],
    used: set[int],
    causes: list[str],
    *,
    r_m: float,
    real_m: float,
) -> tuple[list[FalsePositive], list[tuple[int, int]]]:
    """Interventions that answered no intrusion and had no real person near (sets `causes`)."""
    fps: list[FalsePositive] = []
    windows: list[tuple[int, int]] = []
    for i, e in enumerate(ivs):
        if i in used:
            continue
        spot = _event_spot(s, e)
        near = math.inf
        if not _dynamic_reason(e.reason):
            causes[i] = "unsafe ground"  # not an obstacle call; the ground truth is not recorded
            continue
        if s.has_truth and spot is not None:
            near = _nearest_person(s, spot, e.stamp_ns - int(1e9), e.stamp_ns)
            if near <= real_m:
                causes[i] = "person near the zone (pre-emptive)"
                continue
        elif not s.has_truth:
            causes[i] = "not explained by the segmentation"
        fp, window = _false_positive(s, e, ivs, spot, near, r_m)
        fps.append(fp)
        windows.append(window)
    return fps, windows


def _false_positive(
    s: FlightStreams,
    e: EventSample,
    ivs: Sequence[EventSample],
    spot: tuple[float, float] | None,
    near: float,
    r_m: float,
) -> tuple[FalsePositive, tuple[int, int]]:
    """One false-positive intervention: how long it delayed the landing, what it saw."""
    rec = _recovery_ns(s, e)
    end = rec if rec is not None else s.end_ns
    # the next intervention takes over the delay from there (no double counting)
    nxt = next((x.stamp_ns for x in ivs if x.stamp_ns > e.stamp_ns), None)
    cut = nxt is not None and nxt < end
    if cut and nxt is not None:
        end = nxt
    n_seg, seg_span = (0, 0.0)
    map_s = None
    if spot is not None:
        n_seg, seg_span = _seg_frames(s, spot, e.stamp_ns - int(2e9), end, r_m)
        map_s = _map_span(s, spot, e.stamp_ns - int(2e9), end, r_m)
    fp = FalsePositive(
        e.stamp_ns,
        s.t_s(e.stamp_ns),
        (end - e.stamp_ns) / 1e9,
        "intervention",
        response=e.kind,
        reason=e.reason,
        cleared_by=_cleared_by(s, e),
        seg_frames=n_seg,
        seg_span_s=seg_span,
        map_s=map_s,
        recovered=rec is not None,
        nearest_person_m=None if not math.isfinite(near) else near,
        cut_by_next=cut,
    )
    return fp, (e.stamp_ns - int(2e9), end)


def _outcome(
    s: FlightStreams, touchdown: int | None, tracked: Sequence[events.Intrusion], r_m: float
) -> tuple[str, int]:
    """(outcome, people in the zone at touchdown whose intrusion began before the commit)."""
    if touchdown is None:
        return "not_landed", 0
    f = s.frame_at(touchdown)
    if f is None or f.people_xy_m is None:
        return "landed", 0
    xy = (f.xyz_m[0], f.xyz_m[1])
    if len(s.track_ns):
        k = max(int(np.searchsorted(s.track_ns, touchdown, side="right")) - 1, 0)
        xy = (float(s.track_xyz_m[k, 0]), float(s.track_xyz_m[k, 1]))
    early, _ = events.landing_people(f.people_xy_m, xy, tracked, r_safe_m=r_m)
    return ("unsafe_landing" if early else "landed"), len(early)


def _rates(s: FlightStreams) -> dict[str, float]:
    span = max(s.end_ns - s.start_ns, 1)
    perceived = [st.stamp_ns for st in s.states if st.perceived]
    totals = [
        st.timings_ms["total"] for st in s.states if st.perceived and "total" in st.timings_ms
    ]
    med = float(np.median(totals)) if totals else 0.0
    return {
        "camera": _stamps_rate([f.stamp_ns for f in s.frames])
        or _rate(s.topic_counts.get("camera", 0), span),
        "perception": _stamps_rate(perceived),
        "state": _stamps_rate([st.stamp_ns for st in s.states]),
        "map": _stamps_rate([g.stamp_ns for g in s.grids]),
        "pose": _stamps_rate(list(map(int, s.track_ns))),
        "end_to_end": 1000.0 / med if med > 0 else 0.0,
    }


def _key_moments(
    s: FlightStreams, ivs: Sequence[EventSample], touchdown: int | None
) -> list[tuple[str, int, tuple[float, float] | None]]:
    """(label, stamp, spot) of the map snapshots: selection, interventions, touchdown."""
    moments: list[tuple[str, int, tuple[float, float] | None]] = []
    sel = [e for e in s.events if e.kind == "spot_selected"]
    if sel:
        moments.append(("spot selected", sel[0].stamp_ns, _event_spot(s, sel[0])))
    else:
        first = next((st for st in s.states if st.phase == "APPROACH" and st.selected_xy_m), None)
        if first is not None:
            moments.append(("spot selected", first.stamp_ns, first.selected_xy_m))
    for e in ivs:
        moments.append((f"{e.kind} at {s.t_s(e.stamp_ns):.1f} s", e.stamp_ns, _event_spot(s, e)))
    if touchdown is not None:
        moments.append(("touchdown", touchdown, None))
    elif s.states:
        moments.append(("end of recording", s.states[-1].stamp_ns, None))
    return moments


def flight_metrics(
    s: FlightStreams,
    *,
    r_safe_m: float = 3.0,
    margin_m: float = 1.0,
    pre_s: float = 0.5,
    post_s: float = 0.5,
) -> FlightMetrics:
    """All the figures of the flight report.

    Args:
        s: the decoded flight.
        r_safe_m: the landing zone radius the tree guards.
        margin_m: a real person this much beyond the zone still explains an intervention.
        pre_s, post_s: without truth, how far before the entry / after the intrusion a response
            may fall.
    """
    split = _split_events(s)
    ivs = split.interventions
    notes: list[str] = []
    if s.has_truth:
        scored = _truth_intrusions(s, r_safe_m, ivs)
    else:
        scored, source = _observed_intrusions(
            s, r_safe_m, ivs, pre_ns=int(pre_s * 1e9), post_ns=int(post_s * 1e9)
        )
        notes.append(
            "no simulator truth (/sim/people): intrusions come from our own "
            f"{source}, so the detection delay is unknown and false positives cannot be told apart"
        )
    causes = ["intrusion" if i in scored.used else "false positive" for i in range(len(ivs))]
    fps, windows = _false_positive_interventions(
        s, ivs, scored.used, causes, r_m=r_safe_m, real_m=r_safe_m + margin_m
    )
    if s.has_truth:
        fps += _map_false_positives(s, r_safe_m, r_safe_m + margin_m, windows, scored.intrusions)
    fps.sort(key=lambda f: f.start_ns)
    touchdown = _touchdown(s)
    outcome, unsafe = _outcome(s, touchdown, scored.tracked, r_safe_m)
    return FlightMetrics(
        name=s.name,
        outcome=outcome,
        duration_s=(s.end_ns - s.start_ns) / 1e9,
        final_phase=s.states[-1].phase if s.states else "?",
        touchdown_ns=touchdown,
        intrusions=scored.intrusions,
        false_positives=fps,
        false_negatives=scored.false_negatives,
        rates_hz=_rates(s),
        stage_ms=_stage_stats(s),
        phases=_phases(s),
        interventions=ivs,
        intervention_causes=causes,
        operator_actions=split.operator,
        key_moments=_key_moments(s, ivs, touchdown),
        has_truth=s.has_truth,
        r_safe_m=r_safe_m,
        counts=dict(s.topic_counts),
        notes=notes,
        unsafe_people=unsafe,
        late_intrusions=scored.late,
    )


def _map_false_positives(
    s: FlightStreams,
    r_m: float,
    real_m: float,
    fp_windows: list[tuple[int, int]],
    intrusions: list[Intrusion],
) -> list[FalsePositive]:
    """Grids with dynamic cells in the guarded zone and no real person near it."""
    busy = fp_windows + [
        (i.entry_ns - int(2e9), (i.response_ns or i.end_ns) + int(1e9)) for i in intrusions
    ]
    out: list[FalsePositive] = []
    cur: list[int] = []
    cur_spot: tuple[float, float] | None = None

    def close(clear_ns: int | None) -> None:
        nonlocal cur
        if cur and not any(a <= cur[0] <= b for a, b in busy):
            end = clear_ns if clear_ns is not None else cur[-1]
            spot = cur_spot or (0.0, 0.0)
            n_seg, span = _seg_frames(s, spot, cur[0] - int(1e9), end, r_m)
            out.append(
                FalsePositive(
                    cur[0],
                    s.t_s(cur[0]),
                    (end - cur[0]) / 1e9,
                    "map_person",
                    cleared_by="the filter: the zone was observed clear"
                    if clear_ns is not None
                    else "not cleared before the recording ended",
                    seg_frames=n_seg,
                    seg_span_s=span,
                    map_s=(end - cur[0]) / 1e9,
                    recovered=clear_ns is not None,
                )
            )
        cur = []

    for g in s.grids:
        spot = _monitored_spot(s, g.stamp_ns)
        if cur and not _same(spot, cur_spot):
            close(g.stamp_ns)
        if spot is None:
            continue
        fr = s.frame_at(g.stamp_ns)
        real = fr is not None and min_distance_m(fr.people_xy_m, spot) <= real_m
        if not real and zone_dynamic_cells(g, spot, r_m) > 0:
            if not cur:
                cur_spot = spot
            cur.append(g.stamp_ns)
        elif cur:
            close(g.stamp_ns)
    if cur:
        close(None)
    return out
