"""Flight metrics over decoded streams: intrusions and response latency, false positives and
negatives, outcome, rates, stage timings (DESIGN step 7). Pure functions, no I/O.

Definitions (times are recording stamps; `r` = r_safe):

- *Intrusion* (with truth `/sim/people`): a person whose centre comes within `r + person_radius`
  (default 0, as the simulator's truth monitor counts it) of the selected spot while the tree
  guards the zone (phase APPROACH, DESCEND or PAUSED before the frame arrives). The entry time is
  interpolated between the last frame outside and the first inside. It ends when the zone is clear
  again, the spot changes or guarding stops. Without truth, an intrusion is a run of frames whose
  recorded segmentation puts a dynamic-class pixel inside the zone (or, without a segmentation
  topic, map grids with dynamic cells there). People in the zone after the commit (LANDING) are
  *late intrusions*, listed apart: the tree makes no more decisions then, by design.
- *Intervention*: a pause or abort raised by the pipeline (`source` not "operator"; the tree's
  "reroute" is the new selection after an abort, not an intervention of its own).
- *Response*: the first intervention from `pre_s` before the entry to `post_s` after the
  intrusion ends. `latency = detection_delay + processing_delay`, where the detection delay runs
  from the entry to the first frame whose segmentation shows the obstacle in the zone (falling
  back on the first map grid, else the response frame) and the processing delay from that frame's
  stamp to the intervention's stamp plus the intervention tick's compute time
  (`timings_ms.total`). Without truth the detection delay is unknown (None) and
  `latency = processing_delay`.
- *False negative*: an intrusion with no response (one that began while the descent was already
  paused is "covered", not missed).
- *False positive* (needs truth): an obstacle intervention with no person within
  `r + person_radius + margin` of the spot (kind "intervention"; its duration is how long it
  delayed the landing: until the vehicle is back in its phase, or further along, at or below the
  AGL it had), or map grids with dynamic cells in the zone and no real person near that caused no
  intervention (kind "map_person"; its duration is how long the cells stayed). An intervention
  with a real person just outside the zone is "pre-emptive" (justified); one for unsafe ground is
  not judged (the recording holds no ground truth of the terrain).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from safeland.analysis.streams import EventSample, FlightStreams, FrameSample, GridSample
from safeland.core.classes import DEFAULT_SAFE_CLASSES
from safeland.core.spots import check_zone

__all__ = [
    "DESCENDING_PHASES",
    "INTERVENTION_KINDS",
    "MONITORED_PHASES",
    "FalseNegative",
    "FalsePositive",
    "FlightMetrics",
    "Intrusion",
    "flight_metrics",
    "min_distance_m",
    "zone_dynamic_cells",
]

#: safety interventions (the tree's "reroute" is a new selection after an abort, not one itself)
INTERVENTION_KINDS: tuple[str, ...] = ("pause", "abort")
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

    def to_json(self) -> dict[str, Any]:
        """The report JSON's intrusion record."""
        return {
            "t_s": round(self.t_s, 3),
            "latency_s": _r(self.latency_s),
            "detection_delay_s": _r(self.detection_delay_s),
            "processing_delay_s": _r(self.processing_delay_s),
            "response": self.response,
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


@dataclass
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


def _entry_ns(
    prev: FrameSample | None, f: FrameSample, spot: tuple[float, float], r_m: float
) -> int:
    """When the nearest person crossed r: linear between the previous frame and this one."""
    if prev is None or prev.people_xy_m is None:
        return f.stamp_ns
    d0, d1 = min_distance_m(prev.people_xy_m, spot), min_distance_m(f.people_xy_m, spot)
    if not (math.isfinite(d0) and d0 > r_m >= d1):
        return f.stamp_ns
    a = (d0 - r_m) / (d0 - d1)
    return int(prev.stamp_ns + a * (f.stamp_ns - prev.stamp_ns))


def _late_episodes(s: FlightStreams, r_m: float) -> list[_Episode]:
    """People within r of the spot after the commit (LANDING): no decisions by design."""
    eps: list[_Episode] = []
    cur: _Episode | None = None
    for f in s.frames:
        st = s.state_before(f.stamp_ns)
        spot = st.selected_xy_m if st is not None and st.phase == "LANDING" else None
        d = min_distance_m(f.people_xy_m, spot) if spot is not None else math.inf
        if d <= r_m and spot is not None:
            if cur is None:
                cur = _Episode(f.stamp_ns, f.stamp_ns, spot, phase="LANDING")
            cur.end_ns, cur.min_d = f.stamp_ns, min(cur.min_d, d)
        elif cur is not None:
            cur.end_ns = f.stamp_ns
            eps.append(cur)
            cur = None
    if cur is not None:
        eps.append(cur)
    return eps


def _truth_episodes(s: FlightStreams, r_m: float) -> list[_Episode]:
    eps: list[_Episode] = []
    cur: _Episode | None = None
    prev: FrameSample | None = None
    for f in s.frames:
        if f.people_xy_m is None:
            continue
        spot = _monitored_spot(s, f.stamp_ns)
        inside = False
        n_in, d = 0, math.inf
        if spot is not None and len(f.people_xy_m):
            dd = np.hypot(f.people_xy_m[:, 0] - spot[0], f.people_xy_m[:, 1] - spot[1])
            n_in, d = int((dd <= r_m).sum()), float(dd.min())
            inside = n_in > 0
        if cur is not None and not (inside and _same(cur.spot, spot)):
            cur.end_ns = f.stamp_ns
            eps.append(cur)
            cur = None
        if inside and cur is None and spot is not None:
            st = s.state_before(f.stamp_ns)
            same_before = prev is not None and _same(_monitored_spot(s, prev.stamp_ns), spot)
            entry = _entry_ns(prev if same_before else None, f, spot, r_m)
            cur = _Episode(entry, f.stamp_ns, spot, phase=st.phase if st else "")
            cur.first_frame_ns = f.stamp_ns
        prev = f
        if cur is not None:
            cur.end_ns = f.stamp_ns
            cur.people = max(cur.people, n_in)
            cur.min_d = min(cur.min_d, d)
    if cur is not None:
        eps.append(cur)
    return eps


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


def flight_metrics(
    s: FlightStreams,
    *,
    r_safe_m: float = 3.0,
    person_radius_m: float = 0.0,
    margin_m: float = 1.0,
    pre_s: float = 0.5,
    post_s: float = 0.5,
) -> FlightMetrics:
    """All the figures of the flight report.

    Args:
        s: the decoded flight.
        r_safe_m: the landing zone radius the tree guards.
        person_radius_m: added to r_safe for the truth entry (0: a person's centre within
            r_safe, as the simulator's truth monitor counts it).
        margin_m: a real person this much beyond the zone still explains an intervention.
        pre_s, post_s: how far before the entry / after the intrusion a response may fall.
    """
    r_truth = r_safe_m + person_radius_m
    pre_ns, post_ns = int(pre_s * 1e9), int(post_s * 1e9)
    interventions = [
        e for e in s.events if e.kind in INTERVENTION_KINDS and e.data.get("source") != "operator"
    ]
    operator = [
        e
        for e in s.events
        if e.kind == "operator"
        or (e.kind in INTERVENTION_KINDS and e.data.get("source") == "operator")
    ]
    causes = ["false positive"] * len(interventions)
    notes: list[str] = []
    if s.has_truth:
        episodes, source = _truth_episodes(s, r_truth), "truth"
    else:
        episodes, source = _observed_episodes(s, r_safe_m, gap_ns=int(1e9))
        notes.append(
            "no simulator truth (/sim/people): intrusions come from our own "
            f"{source}, so the detection delay is unknown and false positives cannot be told apart"
        )
    used: set[int] = set()
    intrusions: list[Intrusion] = []
    fns: list[FalseNegative] = []
    for ep in episodes:
        resp = None
        window_end = ep.end_ns + post_ns + (int(1e9) if source != "truth" else 0)
        for i, e in enumerate(interventions):
            if i in used or not (ep.start_ns - pre_ns <= e.stamp_ns <= window_end):
                continue
            about = _event_spot(s, e, fallback=False)
            if about is not None and not _same(about, ep.spot):
                continue  # an intervention about another spot (e.g. the one left just before)
            resp = (i, e)
            break
        t_s = s.t_s(ep.start_ns)
        if resp is None:
            covered = ep.phase == "PAUSED"  # entered while the descent was already paused
            intrusions.append(
                Intrusion(
                    ep.start_ns,
                    ep.end_ns,
                    t_s,
                    ep.spot,
                    source,
                    people=ep.people,
                    response="covered" if covered else "none",
                )
            )
            if covered:
                continue
            fns.append(
                FalseNegative(
                    ep.start_ns,
                    t_s,
                    (ep.end_ns - ep.start_ns) / 1e9,
                    ep.phase,
                    None if not math.isfinite(ep.min_d) else ep.min_d,
                    source,
                )
            )
            continue
        i, e = resp
        used.add(i)
        causes[i] = "intrusion"
        compute_ms = _compute_ms(s, e.stamp_ns)
        detection: float | None
        if e.stamp_ns < ep.start_ns:
            # the tree intervened on the person's cells before their centre crossed r: pre-empted,
            # counted as 0 (as the simulator's truth monitor does)
            det, by, detection = ep.start_ns, "pre-empted", 0.0
            processing = latency = 0.0
        else:
            if source == "truth":
                det_ns, by = _first_detection(
                    s, ep.spot, ep.first_frame_ns, max(e.stamp_ns, ep.first_frame_ns), r_safe_m
                )
                if det_ns is None:
                    det_ns, by = max(e.stamp_ns, ep.start_ns), "response"
                det = det_ns
                detection = (det - ep.start_ns) / 1e9
            else:
                det, by, detection = ep.start_ns, source, None
            processing = (e.stamp_ns - det) / 1e9 + compute_ms / 1e3
            latency = (e.stamp_ns - ep.start_ns) / 1e9 + compute_ms / 1e3
        intrusions.append(
            Intrusion(
                ep.start_ns,
                ep.end_ns,
                t_s,
                ep.spot,
                source,
                people=ep.people,
                response=e.kind,
                response_ns=e.stamp_ns,
                response_reason=e.reason,
                detect_ns=det,
                detected_by=by,
                latency_s=latency,
                detection_delay_s=detection,
                processing_delay_s=processing,
                compute_ms=compute_ms,
            )
        )
    # false positives
    fps: list[FalsePositive] = []
    fp_windows: list[tuple[int, int]] = []
    for i, e in enumerate(interventions):
        if i in used:
            continue
        spot = _event_spot(s, e)
        near = math.inf
        if not _dynamic_reason(e.reason):
            causes[i] = "unsafe ground"  # not an obstacle call; the ground truth is not recorded
            continue
        if s.has_truth and spot is not None:
            near = _nearest_person(s, spot, e.stamp_ns - int(1e9), e.stamp_ns)
            if near <= r_truth + margin_m:
                causes[i] = "person near the zone (pre-emptive)"
                continue
        elif not s.has_truth:
            causes[i] = "not explained by the segmentation"
        rec = _recovery_ns(s, e)
        end = rec if rec is not None else s.end_ns
        # the next intervention takes over the delay from there (no double counting)
        nxt = next((x.stamp_ns for x in interventions if x.stamp_ns > e.stamp_ns), None)
        cut = nxt is not None and nxt < end
        if cut and nxt is not None:
            end = nxt
        n_seg, seg_span = (0, 0.0)
        map_s = None
        if spot is not None:
            n_seg, seg_span = _seg_frames(s, spot, e.stamp_ns - int(2e9), end, r_safe_m)
            map_s = _map_span(s, spot, e.stamp_ns - int(2e9), end, r_safe_m)
        fp_windows.append((e.stamp_ns - int(2e9), end))
        fps.append(
            FalsePositive(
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
        )
    if s.has_truth:
        fps += _map_false_positives(s, r_safe_m, r_truth + margin_m, fp_windows, intrusions)
    fps.sort(key=lambda f: f.start_ns)
    # outcome
    touchdown = _touchdown(s)
    final_phase = s.states[-1].phase if s.states else "?"
    unsafe = 0
    if touchdown is None:
        outcome = "not_landed"
    else:
        outcome = "landed"
        f = s.frame_at(touchdown)
        if f is not None and f.people_xy_m is not None:
            xy = (f.xyz_m[0], f.xyz_m[1])
            if len(s.track_ns):
                k = int(np.searchsorted(s.track_ns, touchdown, side="right")) - 1
                xy = (float(s.track_xyz_m[max(k, 0), 0]), float(s.track_xyz_m[max(k, 0), 1]))
            d = np.hypot(f.people_xy_m[:, 0] - xy[0], f.people_xy_m[:, 1] - xy[1])
            unsafe = int((d <= r_safe_m).sum()) if len(d) else 0
            if unsafe:
                outcome = "unsafe_landing"
    # rates
    span = max(s.end_ns - s.start_ns, 1)
    perceived = [st.stamp_ns for st in s.states if st.perceived]
    totals = [
        st.timings_ms["total"] for st in s.states if st.perceived and "total" in st.timings_ms
    ]
    rates = {
        "camera": _stamps_rate([f.stamp_ns for f in s.frames])
        or _rate(s.topic_counts.get("camera", 0), span),
        "perception": _stamps_rate(perceived),
        "state": _stamps_rate([st.stamp_ns for st in s.states]),
        "map": _stamps_rate([g.stamp_ns for g in s.grids]),
        "pose": _stamps_rate(list(map(int, s.track_ns))),
        "end_to_end": 1000.0 / float(np.median(totals))
        if totals and np.median(totals) > 0
        else 0.0,
    }
    # key moments for the map snapshots
    moments: list[tuple[str, int, tuple[float, float] | None]] = []
    sel = [e for e in s.events if e.kind == "spot_selected"]
    if sel:
        moments.append(("spot selected", sel[0].stamp_ns, _event_spot(s, sel[0])))
    else:
        first = next((st for st in s.states if st.phase == "APPROACH" and st.selected_xy_m), None)
        if first is not None:
            moments.append(("spot selected", first.stamp_ns, first.selected_xy_m))
    for e in interventions:
        moments.append((f"{e.kind} at {s.t_s(e.stamp_ns):.1f} s", e.stamp_ns, _event_spot(s, e)))
    if touchdown is not None:
        moments.append(("touchdown", touchdown, None))
    elif s.states:
        moments.append(("end of recording", s.states[-1].stamp_ns, None))
    return FlightMetrics(
        name=s.name,
        outcome=outcome,
        duration_s=(s.end_ns - s.start_ns) / 1e9,
        final_phase=final_phase,
        touchdown_ns=touchdown,
        intrusions=intrusions,
        false_positives=fps,
        false_negatives=fns,
        rates_hz=rates,
        stage_ms=_stage_stats(s),
        phases=_phases(s),
        interventions=interventions,
        intervention_causes=causes,
        operator_actions=operator,
        key_moments=moments,
        has_truth=s.has_truth,
        r_safe_m=r_safe_m,
        person_radius_m=person_radius_m,
        counts=dict(s.topic_counts),
        notes=notes,
        unsafe_people=unsafe,
        late_intrusions=[
            (s.t_s(e.start_ns), (e.end_ns - e.start_ns) / 1e9, e.min_d)
            for e in (_late_episodes(s, r_truth) if s.has_truth else [])
        ],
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
