"""Records that flow out of the pipeline: phases, vehicle commands, events and the Decision."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np
import numpy.typing as npt

from safeland.core.mapping import MapSnapshot
from safeland.core.segmenter import Segmentation
from safeland.core.spots import HistoryEntry, LandingSpot

__all__ = ["Command", "CommandKind", "Decision", "Event", "Phase"]


class Phase(str, Enum):
    """Phases shown everywhere (docs/method.md §6)."""

    SEARCH = "SEARCH"
    APPROACH = "APPROACH"
    DESCEND = "DESCEND"
    PAUSED = "PAUSED"
    ABORT_CLIMB = "ABORT_CLIMB"
    LANDING = "LANDING"
    LANDED = "LANDED"
    OPERATOR_HOLD = "OPERATOR_HOLD"
    FAILSAFE_HOLD = "FAILSAFE_HOLD"


class CommandKind(str, Enum):
    """What the vehicle adapter is asked to do."""

    NONE = "none"  # keep doing what it does (replay: the tree decides but commands nothing)
    SETPOINT = "setpoint"  # fly to a position setpoint (world ENU)
    HOLD = "hold"  # hold the current position
    LAND = "land"  # commit: autopilot land


@dataclass(frozen=True, slots=True)
class Command:
    """A vehicle command in the world frame (ENU metres, yaw radians CCW from east)."""

    kind: CommandKind = CommandKind.NONE
    x_m: float = math.nan
    y_m: float = math.nan
    z_m: float = math.nan
    yaw_rad: float = math.nan

    def __post_init__(self) -> None:
        if self.kind is CommandKind.SETPOINT and not all(
            math.isfinite(v) for v in (self.x_m, self.y_m, self.z_m)
        ):
            raise ValueError("Command: a setpoint needs a finite position")

    def to_json(self) -> dict[str, Any]:
        """Plain dict for JSON outputs."""
        out: dict[str, Any] = {"kind": self.kind.value}
        if self.kind is CommandKind.SETPOINT:
            out.update(x_m=self.x_m, y_m=self.y_m, z_m=self.z_m)
            if math.isfinite(self.yaw_rad):
                out["yaw_rad"] = self.yaw_rad
        return out


@dataclass(frozen=True, slots=True)
class Event:
    """Something worth a line in the log: an intervention, an operator action, a watchdog.

    Attributes:
        stamp_ns: frame time of the event.
        kind: e.g. "pause", "abort", "reroute", "resume", "spot_selected", "operator", "watchdog".
        reason: human-readable why.
        data: extra JSON-able fields (spot, client, command).
    """

    stamp_ns: int
    kind: str
    reason: str = ""
    data: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """Plain dict for JSON outputs."""
        return {"stamp_ns": self.stamp_ns, "kind": self.kind, "reason": self.reason, **self.data}


@dataclass(frozen=True, slots=True)
class Decision:
    """Everything the pipeline concluded from one frame (or one telemetry tick).

    Attributes:
        stamp_ns: the frame's stamp; the pipeline's only notion of time.
        phase: behaviour-tree phase after this tick.
        command: what the vehicle adapter should do.
        snapshot: the filtered map (None when this tick mapped nothing and no map exists yet).
        candidates: spots found in this frame's map.
        selected: the spot the tree is flying to, if any.
        history: landing history entries.
        tree_status: (node name, status) pairs in tree order, status one of
            SUCCESS / FAILURE / RUNNING / INVALID.
        events: events raised by this tick.
        timings_ms: per-stage durations (time.perf_counter), milliseconds.
        warnings: input problems met in this frame (invalid pose, AGL, ...).
        perceived: True when this tick processed a camera frame into the map.
    """

    stamp_ns: int
    phase: Phase
    command: Command
    snapshot: MapSnapshot | None
    candidates: tuple[LandingSpot, ...] = ()
    selected: LandingSpot | None = None
    history: tuple[HistoryEntry, ...] = ()
    tree_status: tuple[tuple[str, str], ...] = ()
    events: tuple[Event, ...] = ()
    timings_ms: dict[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    perceived: bool = False
    #: this frame's segmenter output (softmax at the segmenter's resolution), when perceived
    segmentation: Segmentation | None = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def seg_classes(self) -> npt.NDArray[np.uint8] | None:
        """Raw segmentation classes (h, w) of this frame (argmax, computed on first use)."""
        if self.segmentation is None:
            return None
        if "seg_classes" not in self._cache:
            self._cache["seg_classes"] = self.segmentation.probs.argmax(axis=0).astype(np.uint8)
        return self._cache["seg_classes"]  # type: ignore[no-any-return]

    def state_json(self) -> dict[str, Any]:
        """The `/safeland/state` payload: phase, tree status, selected spot, timings."""
        return {
            "stamp_ns": self.stamp_ns,
            "phase": self.phase.value,
            "command": self.command.to_json(),
            "selected": self.selected.to_json() if self.selected else None,
            "candidates": [c.to_json() for c in self.candidates],
            "tree": [{"name": n, "status": s} for n, s in self.tree_status],
            "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
            "warnings": list(self.warnings),
            "perceived": self.perceived,
        }
