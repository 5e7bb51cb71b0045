"""Safety events defined once: intervention kinds, intrusion rule, latency (docs/method.md §7).

The tree raises the intervention kinds; the page, `safeland process`, `safeland report`, the
campaign and the Rerun export read them, and score intrusions with `IntrusionTracker`, from here.

The intrusion rule (docs/method.md §7):

- *Intrusion*: a person's centre comes within r_safe of the selected spot while the tree flies to
  or over it (the caller passes the guarded spot, None when none is guarded). It opens at the
  entry and closes when the person leaves, the spot changes or guarding stops. Fed at a frame
  rate (`interpolate=True`), the entry is interpolated between the last sample outside and the
  first inside, as a physics-rate feed would find it.
- *Clock*: the response latency runs from the later of the entry and the first frame with the
  person in the camera's view (a camera cannot react to what it never saw); a person in view on
  the last frame before the entry is observable from the entry on. A person never in view during
  the intrusion gives no latency (an intervention then had another cause).
- *Pre-empted*: the intervention came before the entry. After an abort, the people who were
  closing in on the zone it left (within r_safe + 1.5 m) and enter it within 10 s are intrusions
  the abort pre-empted: latency 0, `pre_empted=True`, listed like any other.
- *Covered*: an entry while the descent is already paused (the pause is in force, perhaps for
  someone else: not missed, no latency).
- *Late*: an entry after the commit at the landing altitude: the tree makes no more decisions
  then, by design; reported apart, never a missed intrusion.
- *Unsafe landing*: a touchdown with a person within r_safe whose intrusion began before the
  commit (`landing_people`).
- *Latency* = detection delay (clock start to the first frame whose segmentation shows the
  obstacle in the zone; unknown: the response frame) + processing delay (that frame to the
  intervention, plus the intervention tick's compute time where the clock does not already hold
  it: simulated time stands still while the pipeline runs, so simulated flights add none).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from safeland.core.camera import PinholeCamera
    from safeland.core.decision import Decision, Event

__all__ = [
    "ABORT",
    "COUNTED_KINDS",
    "COMMITTED_PHASE_NAMES",
    "INTERVENTIONS",
    "INTERVENTION_KINDS",
    "PAUSE",
    "REROUTE",
    "ZONE_PHASE_NAMES",
    "DecisionScorer",
    "FrameScorer",
    "Intrusion",
    "IntrusionTracker",
    "InterventionKind",
    "Latency",
    "entry_time_s",
    "event_spot",
    "intrusion_json",
    "in_zone",
    "is_intervention",
    "is_operator",
    "landing_people",
    "people_in_view",
    "response_latency",
]

PAUSE = "pause"
ABORT = "abort"
REROUTE = "reroute"


@dataclass(frozen=True, slots=True)
class InterventionKind:
    """One kind of safety intervention the landing tree raises.

    Attributes:
        name: the event kind (`Event.kind`).
        meaning: what the tree does when it raises it.
        counted: counts as an intervention of its own (a response to an intrusion). False for a
            kind that only ever follows one that is counted (so one response is counted once).
    """

    name: str
    meaning: str
    counted: bool


#: the safety interventions, in the order docs/method.md §7 names them
INTERVENTIONS: tuple[InterventionKind, ...] = (
    InterventionKind(
        PAUSE,
        "below the minimum-radius altitude a dynamic obstacle is in the zone: hold the descent "
        "until it clears (then resume), for at most behavior.pause_s (then abort)",
        counted=True,
    ),
    InterventionKind(
        ABORT,
        "the spot is no longer valid (unsafe ground observed, or a dynamic obstacle in the zone "
        "above the minimum-radius altitude, or a pause that timed out): climb to the search "
        "altitude and give the spot up",
        counted=True,
    ),
    InterventionKind(
        REROUTE,
        "after an abort's climb: the new selection (view, else history; none found: a new search "
        "spiral). Part of the abort's response, never counted on its own",
        counted=False,
    ),
)

#: every event kind that is a safety intervention (the page's and `process`'s intervention lists)
INTERVENTION_KINDS: tuple[str, ...] = tuple(k.name for k in INTERVENTIONS)
#: the kinds that count as an intervention and answer an intrusion (latency is timed to the first)
COUNTED_KINDS: tuple[str, ...] = tuple(k.name for k in INTERVENTIONS if k.counted)


def is_operator(data: Mapping[str, Any]) -> bool:
    """True for an event an operator raised (its `source` is "operator")."""
    return data.get("source") == "operator"


def is_intervention(kind: str, data: Mapping[str, Any]) -> bool:
    """A counted safety intervention raised by the pipeline (an operator's pause or abort is an
    operator action, not a response of the pipeline)."""
    return kind in COUNTED_KINDS and not is_operator(data)


# -- the intrusion rule and the latency arithmetic ---------------------------------------------
#: after an abort, people this far beyond r_safe of the zone it left count as closing in
CLOSING_MARGIN_M = 1.5
#: how long after an abort the people closing in are watched for entering the zone it left
WATCH_S = 10.0
#: the phase recorded for an intrusion into a zone the drone had left (pre-empted)
LEFT = "left"
#: phases in which the tree flies to or over its selected spot (an intrusion can open)
ZONE_PHASE_NAMES: tuple[str, ...] = ("APPROACH", "DESCEND", "PAUSED", "LANDING", "LANDED")
#: phases after the commit at the landing altitude (an entry then is late)
COMMITTED_PHASE_NAMES: tuple[str, ...] = ("LANDING", "LANDED")

XY = npt.NDArray[np.float64]


def _same_spot(a: tuple[float, float], b: tuple[float, float] | None) -> bool:
    """The same spot (an event's rounded copy of it included)."""
    return b is not None and math.dist(a, b) <= 0.01


@dataclass(frozen=True, slots=True)
class Latency:
    """Response latency of one intrusion, seconds (latency = detection + processing)."""

    latency_s: float
    detection_delay_s: float
    processing_delay_s: float
    pre_empted: bool = False


def response_latency(
    *,
    t_enter_s: float,
    t_intervention_s: float | None,
    t_observed_s: float | None,
    t_detect_s: float | None = None,
    compute_s: float = 0.0,
    pre_empted: bool = False,
) -> Latency | None:
    """The latency arithmetic (see the module docstring).

    Args:
        t_enter_s: the person's centre crossed r_safe.
        t_intervention_s: stamp of the first intervention that answered it (None: none did).
        t_observed_s: first frame with the person in view during the intrusion (None: never).
        t_detect_s: first frame whose segmentation showed the obstacle in the zone (None: not
            known; the detection delay then runs to the intervention).
        compute_s: the intervention tick's compute time, where the stamps do not hold it.
        pre_empted: the intervention came before the entry (also when t_intervention < entry).

    Returns:
        None without an intervention, or for a person never in view; 0 when pre-empted.
    """
    if t_intervention_s is None:
        return None
    pre_empted = pre_empted or t_intervention_s < t_enter_s
    if pre_empted or t_intervention_s <= t_enter_s:  # before (or with) the entry: nothing to time
        return Latency(0.0, 0.0, 0.0, pre_empted=pre_empted)
    if t_observed_s is None:
        return None
    start = max(t_enter_s, t_observed_s)
    if t_intervention_s <= start:  # intervened before the camera saw them: nothing to time
        return Latency(compute_s, 0.0, compute_s)
    det = t_intervention_s if t_detect_s is None else min(max(t_detect_s, start), t_intervention_s)
    return Latency(
        (t_intervention_s - start) + compute_s,
        det - start,
        (t_intervention_s - det) + compute_s,
    )


def in_zone(
    people_xy_m: XY | None, spot_xy_m: tuple[float, float], r_m: float
) -> npt.NDArray[np.bool_]:
    """(K,) True where a person's centre is within `r_m` of the spot (the intrusion rule)."""
    if people_xy_m is None or people_xy_m.size == 0:
        return np.zeros(0, dtype=bool)
    xy = np.asarray(people_xy_m, dtype=np.float64).reshape(-1, 2)
    return np.array(_in_zone_flags(xy, spot_xy_m, r_m), dtype=bool)


#: relative band of squared distances around r^2 that `_in_zone_flags` leaves to np.hypot: far
#: wider than the few ulps between dx*dx + dy*dy and hypot(dx, dy)^2
_HYPOT_BAND = 1e-9


def _in_zone_flags(xy: XY, spot_xy_m: tuple[float, float], r_m: float) -> list[bool]:
    """`in_zone` of (K, 2) people as a list, decided the way np.hypot(dx, dy) <= r decides.

    Python floats for the few people of a step (numpy's per-call cost dominates): a squared
    distance clearly below or above r^2 decides alone; one within `_HYPOT_BAND` of it (and any
    NaN, or an r out of the normal range) is decided by numpy's hypot itself, so the flags are
    always those of the array expression.
    """
    sx, sy = float(spot_xy_m[0]), float(spot_xy_m[1])
    r = float(r_m)
    flags: list[bool] = []
    if 1e-100 < r < 1e100:
        r2 = r * r
        below, above = r2 * (1.0 - _HYPOT_BAND), r2 * (1.0 + _HYPOT_BAND)
        for x, y in xy.tolist():
            dx, dy = x - sx, y - sy
            q = dx * dx + dy * dy
            if q < below:
                flags.append(True)
            elif q > above:
                flags.append(False)
            else:
                break
        else:
            return flags
    d = np.hypot(xy[:, 0] - spot_xy_m[0], xy[:, 1] - spot_xy_m[1])
    return (d <= r_m).tolist()


def entry_time_s(t0_s: float, d0_m: float, t1_s: float, d1_m: float, r_m: float) -> float:
    """When a centre at distance d0 (time t0, outside) and d1 (t1, inside) crossed r: linear."""
    if not (math.isfinite(d0_m) and d0_m > r_m >= d1_m) or t1_s <= t0_s:
        return t1_s
    return t0_s + (d0_m - r_m) / (d0_m - d1_m) * (t1_s - t0_s)


@dataclass(frozen=True, slots=True)
class Intrusion:
    """One person's centre inside the selected landing zone, and the intervention that answered.

    Attributes:
        person: index of the person in the truth list.
        spot_xy_m: the zone's centre, world ENU.
        t_enter_s: entry time (flight seconds); t_exit_s: when it ended (None: still open).
        phase: the tree's phase at the entry ("left": a zone the drone had left, pre-empted).
        agl_m: height above ground at the entry.
        late: entered after the commit (no decisions by design).
        covered: entered while the descent was already paused.
        intervention: kind of the first intervention that answered it (None: none).
        t_intervention_s: its stamp, flight seconds.
        t_observed_s: first frame with the person in the camera's view during the intrusion.
        frames_in_view: frames with the person in view during the intrusion.
        pre_empted: the intervention came before the entry (latency 0).
        compute_s: the intervention tick's compute time added to the processing delay.
    """

    person: int
    spot_xy_m: tuple[float, float]
    t_enter_s: float
    phase: str
    agl_m: float
    late: bool
    covered: bool
    t_exit_s: float | None = None
    intervention: str | None = None
    t_intervention_s: float | None = None
    t_observed_s: float | None = None
    frames_in_view: int = 0
    pre_empted: bool = False
    compute_s: float = 0.0

    @property
    def latency(self) -> Latency | None:
        """The response latency (`response_latency`)."""
        return response_latency(
            t_enter_s=self.t_enter_s,
            t_intervention_s=self.t_intervention_s,
            t_observed_s=self.t_observed_s,
            compute_s=self.compute_s,
            pre_empted=self.pre_empted,
        )

    @property
    def latency_s(self) -> float | None:
        """Seconds, or None (no intervention, or never in view)."""
        lat = self.latency
        return None if lat is None else lat.latency_s

    @property
    def missed(self) -> bool:
        """No intervention answered it (late and covered ones are not missed)."""
        return self.intervention is None and not self.late and not self.covered

    @property
    def false_negative(self) -> bool:
        """Missed, with the person in the camera's view at least once."""
        return self.missed and self.frames_in_view > 0


@dataclass(slots=True)
class _Left:
    """A zone an abort left, watched for the people who were closing in."""

    spot_xy_m: tuple[float, float]
    kind: str
    t_s: float
    closing: set[int]
    done: set[int] = field(default_factory=set)


class IntrusionTracker:
    """Scores intrusions from truth people, the guarded spot and the interventions, in time order.

    Feed it in stamp order: `update` with every truth sample (people, guarded spot), `on_frame`
    with every camera frame (who was in view) before that frame's events, `on_intervention` with
    every counted intervention (`is_intervention`), `finish` at the end. The simulator feeds it at
    the physics rate; recordings, the page and `process` at the frame rate (`interpolate=True`).

    Args:
        r_safe_m: the landing zone's radius.
        interpolate: interpolate entries between samples (sparse feeds); interventions between
            the interpolated entry and the sample that found it then answer the intrusion.
    """

    def __init__(self, *, r_safe_m: float, interpolate: bool = False) -> None:
        self.r_safe_m = float(r_safe_m)
        self.interpolate = interpolate
        #: every intrusion in the order they began; `_open`: person -> index in `_all`
        self._all: list[Intrusion] = []
        self._open: dict[int, int] = {}
        self._left: list[_Left] = []
        self._spot: tuple[float, float] | None = None
        self._in_view = np.zeros(0, dtype=bool)
        self._prev_t: float | None = None
        self._prev_xy: XY | None = None
        #: the previous sample's (phase, paused, committed, agl_m)
        self._prev_state: tuple[str, bool, bool, float] = ("", False, False, math.nan)
        #: counted interventions since the last sample: (t_s, kind, compute_s)
        self._recent: list[tuple[float, str, float]] = []

    # -- what callers read ----------------------------------------------------------------------
    @property
    def spot(self) -> tuple[float, float] | None:
        """The guarded spot of the last sample."""
        return self._spot

    @property
    def open_count(self) -> int:
        """Intrusions open now."""
        return len(self._open)

    @property
    def intrusions(self) -> tuple[Intrusion, ...]:
        """Every intrusion so far, in the order they began."""
        return tuple(self._all)

    def inside(
        self, people_xy_m: XY, spot_xy_m: tuple[float, float], margin_m: float = 0.0
    ) -> npt.NDArray[np.bool_]:
        """(K,) people whose centre is within r_safe + margin of a point."""
        return in_zone(people_xy_m, spot_xy_m, self.r_safe_m + margin_m)

    # -- feeding ---------------------------------------------------------------------------------
    def update(
        self,
        t_s: float,
        people_xy_m: XY,
        spot_xy_m: tuple[float, float] | None,
        *,
        phase: str,
        paused: bool,
        committed: bool,
        agl_m: float,
    ) -> None:
        """One truth sample: people (K, 2) and the spot the tree guards now (None: none)."""
        xy = np.asarray(people_xy_m, dtype=np.float64).reshape(-1, 2)
        prev_spot = self._spot
        self._watch_left(t_s, xy, agl_m)
        if spot_xy_m != self._spot:
            self._close_all(t_s)
            self._spot = spot_xy_m
        if spot_xy_m is not None:
            inside = _in_zone_flags(xy, spot_xy_m, self.r_safe_m)
            for i, ins in enumerate(inside):
                if ins and i not in self._open:
                    t_enter = t_s
                    if prev_spot == spot_xy_m:
                        t_enter = self._entry(i, t_s, xy, spot_xy_m)
                    seen = bool(i < self._in_view.size and self._in_view[i])
                    it = Intrusion(
                        person=i,
                        spot_xy_m=spot_xy_m,
                        t_enter_s=t_enter,
                        phase=phase,
                        agl_m=agl_m,
                        late=committed,
                        covered=paused,
                        t_observed_s=t_enter if seen else None,
                    )
                    if not it.late:
                        for t_iv, kind, compute_s in self._recent:
                            if t_iv >= t_enter:  # it came after the entry: the entry was first
                                it = replace(
                                    it,
                                    intervention=kind,
                                    t_intervention_s=t_iv,
                                    compute_s=compute_s,
                                    covered=False,
                                )
                                break
                    self._open[i] = len(self._all)
                    self._all.append(it)
                elif not ins and i in self._open:
                    self._change(self._open.pop(i), t_exit_s=t_s)
            for i in [i for i in self._open if i >= len(inside)]:  # no longer in the truth list
                self._change(self._open.pop(i), t_exit_s=t_s)
        self._prev_t, self._prev_xy = t_s, xy
        self._prev_state = (phase, paused, committed, agl_m)
        self._recent.clear()

    def on_frame(self, t_s: float, people_in_view: npt.ArrayLike | None) -> None:
        """A camera frame: which people were in view ((K,) bool; None: not known, all)."""
        if people_in_view is None:
            n = 0 if self._prev_xy is None else len(self._prev_xy)
            view = np.ones(n, dtype=bool)
        else:
            view = np.asarray(people_in_view, dtype=bool).reshape(-1)
        self._in_view = view
        for i, k in self._open.items():
            if i < view.size and view[i]:
                it = self._all[k]
                t_observed_s = t_s if it.t_observed_s is None else it.t_observed_s
                self._change(k, frames_in_view=it.frames_in_view + 1, t_observed_s=t_observed_s)

    def on_intervention(
        self,
        t_s: float,
        kind: str,
        spot_xy_m: tuple[float, float] | None,
        people_xy_m: XY,
        *,
        compute_s: float = 0.0,
    ) -> None:
        """A counted intervention: answers every open intrusion (not late) that has none yet; an
        abort also starts watching the people closing in on the zone it leaves."""
        for k in self._open.values():
            it = self._all[k]
            if it.intervention is None and not it.late:
                self._change(k, intervention=kind, t_intervention_s=t_s, compute_s=compute_s)
        if self.interpolate:
            self._recent.append((t_s, kind, compute_s))
        if kind == ABORT and spot_xy_m is not None:
            xy = np.asarray(people_xy_m, dtype=np.float64).reshape(-1, 2)
            near = self.inside(xy, spot_xy_m, CLOSING_MARGIN_M)
            closing = set(np.nonzero(near)[0].tolist())
            already = set(self._open)  # keyed by person
            if closing - already:
                self._left.append(_Left(spot_xy_m, kind, t_s, closing - already))

    def finish(self, t_s: float) -> None:
        """Close every open intrusion at the end of the flight."""
        self._close_all(t_s)

    # -- internals -------------------------------------------------------------------------------
    def _entry(self, i: int, t_s: float, xy: XY, spot: tuple[float, float]) -> float:
        """Entry time of person i found inside at t_s (interpolated when the feed is sparse)."""
        prev = self._prev_xy
        if not self.interpolate or self._prev_t is None or prev is None or i >= len(prev):
            return t_s
        d0 = float(math.hypot(prev[i, 0] - spot[0], prev[i, 1] - spot[1]))
        d1 = float(math.hypot(xy[i, 0] - spot[0], xy[i, 1] - spot[1]))
        return entry_time_s(self._prev_t, d0, t_s, d1, self.r_safe_m)

    def _change(self, k: int, **fields: Any) -> None:
        """Intrusion k with some fields changed (records are frozen: replaced in place)."""
        self._all[k] = replace(self._all[k], **fields)

    def _close_all(self, t_s: float) -> None:
        for k in self._open.values():
            self._change(k, t_exit_s=t_s)
        self._open.clear()

    def _watch_left(self, t_s: float, xy: XY, agl_m: float) -> None:
        """People who were closing in on a zone when the drone left it, entering it later."""
        keep = []
        for lz in self._left:
            if t_s - lz.t_s > WATCH_S:
                continue
            keep.append(lz)
            inside = self.inside(xy, lz.spot_xy_m)
            for i in lz.closing - lz.done:
                if i < inside.size and inside[i]:
                    lz.done.add(i)
                    t_enter = self._entry(i, t_s, xy, lz.spot_xy_m)
                    if t_enter <= lz.t_s and _same_spot(lz.spot_xy_m, self._spot):
                        # a sparse feed: they had entered before the abort, which answered them
                        self._all.append(self._answered_before(i, t_enter, lz))
                        continue
                    self._all.append(
                        Intrusion(
                            person=i,
                            spot_xy_m=lz.spot_xy_m,
                            t_enter_s=t_enter,
                            phase=LEFT,
                            agl_m=agl_m,
                            late=False,
                            covered=False,
                            t_exit_s=t_enter,
                            intervention=lz.kind,
                            t_intervention_s=lz.t_s,
                            pre_empted=True,
                        )
                    )
        self._left = keep

    def _answered_before(self, i: int, t_enter: float, lz: _Left) -> Intrusion:
        """An entry found after the abort it preceded (between two samples): answered by it."""
        phase, paused, committed, agl_m = self._prev_state
        seen = bool(i < self._in_view.size and self._in_view[i])
        return Intrusion(
            person=i,
            spot_xy_m=lz.spot_xy_m,
            t_enter_s=t_enter,
            phase=phase,
            agl_m=agl_m,
            late=committed,
            covered=False,
            t_exit_s=lz.t_s,
            intervention=None if committed else lz.kind,
            t_intervention_s=None if committed else lz.t_s,
            t_observed_s=t_enter if seen else None,
        )


def landing_people(
    people_xy_m: XY,
    touchdown_xy_m: tuple[float, float],
    intrusions: Sequence[Intrusion],
    *,
    r_safe_m: float,
) -> tuple[list[int], list[int]]:
    """(people whose intrusion began before the commit: an unsafe landing, late people) of those
    within r_safe of the touchdown point."""
    inside = [int(i) for i in np.nonzero(in_zone(people_xy_m, touchdown_xy_m, r_safe_m))[0]]
    late = {it.person for it in intrusions if it.late}
    return [i for i in inside if i not in late], [i for i in inside if i in late]


def intrusion_json(it: Intrusion) -> dict[str, Any]:
    """The shared JSON keys of an intrusion record (times in flight seconds)."""
    lat = it.latency
    return {
        "t_enter_s": round(it.t_enter_s, 4),
        "latency_s": None if lat is None else round(lat.latency_s, 4),
        "intervention": it.intervention,
        "pre_empted": it.pre_empted or (lat is not None and lat.pre_empted),
    }


def people_in_view(
    camera: PinholeCamera, T_world_cam: npt.ArrayLike, people_xy_m: XY | None
) -> npt.NDArray[np.bool_]:
    """(K,) True where a person's ground point projects inside the image (the clock's "in view")."""
    if people_xy_m is None or np.size(people_xy_m) == 0:
        return np.zeros(0, dtype=bool)
    xy = np.asarray(people_xy_m, dtype=np.float64).reshape(-1, 2)
    T_cam_world = np.linalg.inv(np.asarray(T_world_cam, dtype=np.float64))
    pts = np.c_[xy, np.zeros(len(xy))]
    pc = pts @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    uv, front = camera.project(pc)
    return np.asarray(
        front
        & (uv[:, 0] >= 0)
        & (uv[:, 0] <= camera.width_px - 1)
        & (uv[:, 1] >= 0)
        & (uv[:, 1] <= camera.height_px - 1),
        dtype=bool,
    )


def event_spot(data: Mapping[str, Any]) -> tuple[float, float] | None:
    """The spot an event is about (its `spot` data: x_m, y_m), or None."""
    d = data.get("spot")
    if not isinstance(d, Mapping):
        return None
    try:
        return (float(d["x_m"]), float(d["y_m"]))
    except (KeyError, TypeError, ValueError):
        return None


class FrameScorer:
    """`IntrusionTracker` fed at the frame rate (recordings, the page, `process`).

    Call `event` for every event and `frame` for every camera frame with truth people, in stamp
    order; a frame's own events come after it. Interventions between two frames are scored at
    the next frame with the people interpolated to their stamp (the simulator's monitor sees
    them at the physics rate). `guarded` maps the tree's phase and selected spot before a frame
    to the spot it guards, as the campaign does.

    Args:
        r_safe_m: the landing zone's radius.
    """

    def __init__(self, *, r_safe_m: float) -> None:
        self.tracker = IntrusionTracker(r_safe_m=r_safe_m, interpolate=True)
        self._pending: list[tuple[float, str, tuple[float, float] | None, float]] = []
        self._prev: tuple[float, XY] | None = None

    @property
    def intrusions(self) -> tuple[Intrusion, ...]:
        """Every intrusion so far."""
        return self.tracker.intrusions

    def event(
        self, t_s: float, kind: str, data: Mapping[str, Any], *, compute_s: float = 0.0
    ) -> None:
        """Any event; the counted interventions among them are scored."""
        if not is_intervention(kind, data):
            return
        if self._prev is not None and t_s <= self._prev[0]:  # the last frame's own: its people
            self.tracker.on_intervention(
                t_s, kind, event_spot(data), self._prev[1], compute_s=compute_s
            )
            return
        self._pending.append((t_s, kind, event_spot(data), compute_s))

    def frame(
        self,
        t_s: float,
        people_xy_m: XY,
        *,
        phase: str,
        selected_xy_m: tuple[float, float] | None,
        agl_m: float,
        people_in_view: npt.ArrayLike | None = None,
    ) -> None:
        """A frame: truth people (K, 2), the tree's phase and selected spot before it arrived."""
        xy = np.asarray(people_xy_m, dtype=np.float64).reshape(-1, 2)
        self._flush(t_s, xy)
        spot = selected_xy_m if phase in ZONE_PHASE_NAMES else None
        self.tracker.update(
            t_s,
            xy,
            spot,
            phase=phase,
            paused=phase == "PAUSED",
            committed=phase in COMMITTED_PHASE_NAMES,
            agl_m=agl_m,
        )
        self.tracker.on_frame(t_s, people_in_view)
        self._prev = (t_s, xy)

    def finish(self, t_s: float) -> None:
        """The end of the flight: score what is pending, close what is open."""
        if self._prev is not None:
            self._flush(math.inf, self._prev[1])
        self.tracker.finish(t_s)

    def _flush(self, t_s: float, xy: XY) -> None:
        for t_iv, kind, spot, compute_s in self._pending:
            self.tracker.on_intervention(
                t_iv, kind, spot, self._people_at(t_iv, t_s, xy), compute_s=compute_s
            )
        self._pending.clear()

    def _people_at(self, t_iv: float, t1: float, xy1: XY) -> XY:
        """People at an intervention's stamp: linear between the previous frame and this one."""
        if self._prev is None:
            return xy1
        t0, xy0 = self._prev
        if xy0.shape != xy1.shape or not math.isfinite(t1) or t1 <= t0:
            return xy0
        a = min(max((t_iv - t0) / (t1 - t0), 0.0), 1.0)
        return xy0 + a * (xy1 - xy0)


class DecisionScorer:
    """`FrameScorer` fed with the pipeline's own outputs (the page, `process`): per frame, its
    decision, the telemetry ticks' decisions before it and the truth people.

    Events stamped before the frame are scored before it, the frame's own after it; the latest
    decision before the frame (a telemetry tick's, else the previous frame's) says which zone the
    tree guards. Times are the decisions' stamps in seconds.

    Args:
        r_safe_m: the landing zone's radius.
    """

    def __init__(self, *, r_safe_m: float) -> None:
        self.r_safe_m = r_safe_m
        self.scorer = FrameScorer(r_safe_m=r_safe_m)
        self._before: Decision | None = None
        self._answered: set[int] = set()

    @property
    def intrusions(self) -> tuple[Intrusion, ...]:
        """Every intrusion so far."""
        return self.scorer.intrusions

    def latencies_s(self) -> tuple[float, ...]:
        """Latencies of the answered intrusions so far (pre-empted ones 0), seconds."""
        return tuple(lat for it in self.intrusions if (lat := it.latency_s) is not None)

    def latency_s_for(self, stamp_ns: int, kind: str) -> float | None:
        """The latency of the first intrusion an intervention answered (None: none so far)."""
        t_s = stamp_ns / 1e9
        for it in self.intrusions:
            if (
                it.intervention == kind
                and it.t_intervention_s is not None
                and abs(it.t_intervention_s - t_s) < 1e-6
                and it.latency_s is not None
            ):
                return it.latency_s
        return None

    def step(
        self,
        decision: Decision,
        people_xy_m: XY | None,
        *,
        events: Sequence[Event] | None = None,
        telemetry: Sequence[Decision] = (),
        camera: PinholeCamera | None = None,
        T_world_cam: npt.ArrayLike | None = None,
        agl_m: float = math.nan,
    ) -> float | None:
        """Score one frame; returns the newest latency (s) it settled, else None.

        Args:
            decision: the frame's decision.
            people_xy_m: truth people (K, 2) at the frame (None: no truth, nothing to score).
            events: every event since the previous frame, telemetry ticks first (default: the
                telemetry decisions' and this decision's).
            telemetry: the telemetry ticks' decisions since the previous frame.
            camera, T_world_cam: say who was in view (None: everyone counts as in view).
            agl_m: height above ground at the frame.
        """
        if events is None:
            events = [e for d in (*telemetry, decision) for e in d.events]
        stamp = decision.stamp_ns
        for e in events:
            if e.stamp_ns < stamp:
                self.scorer.event(e.stamp_ns / 1e9, e.kind, e.data)
        before = telemetry[-1] if telemetry else self._before
        if people_xy_m is not None:
            xy = np.asarray(people_xy_m, dtype=np.float64).reshape(-1, 2)
            sel = before.selected if before is not None else None
            view = None
            if camera is not None and T_world_cam is not None:
                view = people_in_view(camera, T_world_cam, xy)
            self.scorer.frame(
                stamp / 1e9,
                xy,
                phase=before.phase.value if before is not None else "",
                selected_xy_m=None if sel is None else (sel.x_m, sel.y_m),
                agl_m=agl_m,
                people_in_view=view,
            )
        for e in events:
            if e.stamp_ns >= stamp:
                self.scorer.event(e.stamp_ns / 1e9, e.kind, e.data)
        self._before = decision
        new = None
        for i, it in enumerate(self.intrusions):
            if i not in self._answered and (lat := it.latency_s) is not None:
                self._answered.add(i)
                new = lat
        return new

    def finish(self, stamp_ns: int) -> None:
        """The end of the flight."""
        self.scorer.finish(stamp_ns / 1e9)
