"""Decoded message streams of one recorded flight, the input of the flight metrics.

Plain records, no I/O: `safeland.analysis.load` fills them from a recording through
`safeland.recording`; tests may build them directly.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from safeland.core.mapping import MapSnapshot

__all__ = ["EventSample", "FlightStreams", "FrameSample", "GridSample", "StateSample"]


@dataclass(frozen=True, slots=True)
class StateSample:
    """One `/safeland/state` message (`Decision.state_json()`).

    Attributes:
        stamp_ns: decision stamp (the frame or telemetry stamp it was decided on).
        phase: behaviour phase name (SEARCH, APPROACH, ...).
        selected_xy_m: world ENU position of the selected spot, or None.
        perceived: True when the tick processed a camera frame.
        timings_ms: per-stage durations of the tick, milliseconds.
        candidates_xy_m: candidate spots of this frame (x, y, clearance_m).
        warnings: input problems reported by the tick.
    """

    stamp_ns: int
    phase: str
    selected_xy_m: tuple[float, float] | None = None
    perceived: bool = False
    timings_ms: dict[str, float] = field(default_factory=dict)
    candidates_xy_m: tuple[tuple[float, float, float], ...] = ()
    warnings: tuple[str, ...] = ()

    @classmethod
    def from_json(cls, d: dict[str, Any], stamp_ns: int | None = None) -> StateSample | None:
        """Parse a state payload; None when it lacks a stamp or a phase."""
        try:
            stamp = int(d.get("stamp_ns", stamp_ns if stamp_ns is not None else -1))
            phase = str(d["phase"])
        except (KeyError, TypeError, ValueError):
            return None
        if stamp < 0:
            return None
        sel = d.get("selected")
        sel_xy = None
        if isinstance(sel, dict) and _finite(sel.get("x_m")) and _finite(sel.get("y_m")):
            sel_xy = (float(sel["x_m"]), float(sel["y_m"]))
        cands = []
        for c in d.get("candidates") or ():
            if isinstance(c, dict) and _finite(c.get("x_m")) and _finite(c.get("y_m")):
                cands.append((float(c["x_m"]), float(c["y_m"]), float(c.get("clearance_m", 0.0))))
        timings = {str(k): float(v) for k, v in (d.get("timings_ms") or {}).items() if _finite(v)}
        return cls(
            stamp_ns=stamp,
            phase=phase,
            selected_xy_m=sel_xy,
            perceived=bool(d.get("perceived", False)),
            timings_ms=timings,
            candidates_xy_m=tuple(cands),
            warnings=tuple(str(w) for w in d.get("warnings") or ()),
        )


@dataclass(frozen=True, slots=True)
class EventSample:
    """One `/safeland/events` message (`Event.to_json()`): kind, reason and extra data."""

    stamp_ns: int
    kind: str
    reason: str = ""
    data: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> EventSample | None:
        """Parse an event payload; None when it lacks a stamp or a kind."""
        try:
            stamp = int(d["stamp_ns"])
            kind = str(d["kind"])
        except (KeyError, TypeError, ValueError):
            return None
        extra = {k: v for k, v in d.items() if k not in ("stamp_ns", "kind", "reason")}
        return cls(stamp, kind, str(d.get("reason", "")), extra)


@dataclass(frozen=True, slots=True)
class FrameSample:
    """One camera frame as the analysis needs it.

    Attributes:
        stamp_ns: image stamp.
        xyz_m: body position, world ENU.
        agl_m: height above ground.
        people_xy_m: simulator truth people (K, 2) at this frame, None without truth.
        seg_dynamic_xy_m: ground points (N, 2) of the recorded segmentation's dynamic-class pixels
            (person, animal, ...), None when the recording has no segmentation for this frame.
        people_in_view: (K,) which truth people were in the camera's view
            (`safeland.core.events.people_in_view`); None: not known, all count as in view.
    """

    stamp_ns: int
    xyz_m: tuple[float, float, float]
    agl_m: float
    people_xy_m: npt.NDArray[np.float64] | None = None
    seg_dynamic_xy_m: npt.NDArray[np.float64] | None = None
    people_in_view: npt.NDArray[np.bool_] | None = None


@dataclass(frozen=True, slots=True)
class GridSample:
    """One `/safeland/map` grid: class ids of the cropped filtered map.

    Attributes:
        classes: (h, w) uint8 class ids or UNKNOWN; row r is y = origin_y + (r + 0.5) * cell_m.
        origin_xy_m: world position of the corner of cell (0, 0).
        cell_m: cell size, metres.
    """

    stamp_ns: int
    classes: npt.NDArray[np.uint8]
    origin_xy_m: tuple[float, float]
    cell_m: float
    z_ground_m: float = 0.0

    def snapshot(self) -> MapSnapshot:
        """As a `MapSnapshot`, so `safeland.core.spots.check_zone` applies."""
        return MapSnapshot(
            classes=self.classes,
            origin_xy_m=self.origin_xy_m,
            cell_m=self.cell_m,
            observed=np.zeros(self.classes.shape, dtype=bool),
            z_ground_m=self.z_ground_m,
            stamp_ns=self.stamp_ns,
        )


@dataclass
class FlightStreams:
    """Everything the flight report reads, sorted by stamp.

    Attributes:
        name: the recording's file name.
        start_ns, end_ns: first and last log time of any message.
        states, events, frames, grids: the decoded streams.
        track_ns, track_xyz_m, track_agl_m: pose track (N,), (N, 3), (N,) (AGL NaN where none).
        topic_counts: role -> messages (camera, pose, agl, state, map, ...).
        has_truth: the recording carries simulator truth people (`/sim/people`).
        has_segmentation: the recording carries our segmentation (`/safeland/segmentation`).
        problems: reader warnings (truncation, skipped channels), shown in the report.
    """

    name: str
    start_ns: int
    end_ns: int
    states: list[StateSample] = field(default_factory=list)
    events: list[EventSample] = field(default_factory=list)
    frames: list[FrameSample] = field(default_factory=list)
    grids: list[GridSample] = field(default_factory=list)
    track_ns: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    track_xyz_m: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    track_agl_m: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    topic_counts: dict[str, int] = field(default_factory=dict)
    has_truth: bool = False
    has_segmentation: bool = False
    problems: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.states.sort(key=lambda s: s.stamp_ns)
        self.events.sort(key=lambda e: e.stamp_ns)
        self.frames.sort(key=lambda f: f.stamp_ns)
        self.grids.sort(key=lambda g: g.stamp_ns)
        self._state_ns = [s.stamp_ns for s in self.states]
        self._frame_ns = [f.stamp_ns for f in self.frames]

    def t_s(self, stamp_ns: int) -> float:
        """Seconds from the start of the recording."""
        return (int(stamp_ns) - self.start_ns) / 1e9

    def state_at(self, stamp_ns: int) -> StateSample | None:
        """The latest state at or before a stamp."""
        i = bisect.bisect_right(self._state_ns, stamp_ns) - 1
        return self.states[i] if i >= 0 else None

    def state_before(self, stamp_ns: int) -> StateSample | None:
        """The latest state strictly before a stamp (what the tree was doing when it arrived)."""
        i = bisect.bisect_left(self._state_ns, stamp_ns) - 1
        return self.states[i] if i >= 0 else None

    def frame_at(self, stamp_ns: int) -> FrameSample | None:
        """The latest frame at or before a stamp (else the first one)."""
        if not self.frames:
            return None
        i = bisect.bisect_right(self._frame_ns, stamp_ns) - 1
        return self.frames[max(i, 0)]

    def agl_at(self, stamp_ns: int) -> float:
        """AGL from the pose track's nearest sample at or before a stamp (NaN without one)."""
        if len(self.track_ns) == 0:
            return math.nan
        i = int(np.searchsorted(self.track_ns, stamp_ns, side="right")) - 1
        return float(self.track_agl_m[max(i, 0)])


def _finite(v: Any) -> bool:
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False
