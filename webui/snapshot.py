"""The immutable record the session publishes and the page draws; built in the session thread."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from safeland.core.camera import PinholeCamera
from safeland.core.decision import Command, Event, Phase
from safeland.core.spots import HistoryEntry, LandingSpot

__all__ = ["LogLine", "Snapshot"]


@dataclass(frozen=True, slots=True)
class LogLine:
    """One line of the event log.

    Attributes:
        wall_ns: wall-clock time the session logged it (time.time_ns()).
        t_s: flight time of the frame it belongs to, seconds.
        kind: event kind ("abort", "pause", "operator", "refused", ...).
        text: human-readable line.
        data: JSON-able extras (client, command, spot).
    """

    wall_ns: int
    t_s: float
    kind: str
    text: str
    data: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Everything the page shows for one processed frame.

    Attributes:
        seq: increasing snapshot number (per session; restarts with a new landing).
        mode: "demo", "replay" or "live".
        wall_ns: wall-clock time the pipeline finished this frame (latency reference).
        t_s: flight time, seconds since the start of the flight.
        stamp_ns: the frame's stamp.
        phase: behaviour phase.
        tree_status: (node, status) pairs in tree order.
        map_classes: (N, N) uint8 filtered classes, row r at y = origin_y + (r + 0.5) * cell_m.
        map_origin_xy_m: world xy of the corner of map cell (0, 0).
        map_cell_m: cell size, metres.
        z_ground_m: ground height of the frame, metres.
        candidates: spots found in this frame's map.
        selected: the spot the tree is flying to.
        history: landing history entries.
        T_world_body: 4x4 body pose.
        T_world_cam: 4x4 camera pose.
        camera: camera intrinsics of `image`.
        image_rgb: camera image (H, W, 3) RGB, or None.
        seg_classes: the frame's raw segmentation classes (h, w), or None.
        trajectory_xyz_m: (K, 3) recent body positions.
        command: the vehicle command of this frame.
        people_xy_m: simulator-truth people (P, 2) or None (no truth).
        events: events raised by this frame.
        log: the recent event log (newest last).
        interventions: (t_s, kind, reason, latency_ms or None), newest last.
        latencies_ms: response latencies of the interventions so far (ground truth).
        timings_ms: this frame's per-stage timings.
        rates_hz: measured rates ("pipeline", ...).
        r_safe_m: the safety radius the rings are drawn with.
        done: the flight is over (landed, or end of recording).
        outcome: the trial's outcome when done.
        extra: mode-specific fields (replay: index, count, playing, speed, diff).
    """

    seq: int
    mode: str
    wall_ns: int
    t_s: float
    stamp_ns: int
    phase: Phase
    tree_status: tuple[tuple[str, str], ...]
    map_classes: npt.NDArray[np.uint8] | None
    map_origin_xy_m: tuple[float, float]
    map_cell_m: float
    z_ground_m: float
    candidates: tuple[LandingSpot, ...]
    selected: LandingSpot | None
    history: tuple[HistoryEntry, ...]
    T_world_body: npt.NDArray[np.float64]
    T_world_cam: npt.NDArray[np.float64]
    camera: PinholeCamera
    image_rgb: npt.NDArray[np.uint8] | None
    seg_classes: npt.NDArray[np.uint8] | None
    trajectory_xyz_m: npt.NDArray[np.float64]
    command: Command
    people_xy_m: npt.NDArray[np.float64] | None
    events: tuple[Event, ...]
    log: tuple[LogLine, ...]
    interventions: tuple[tuple[float, str, str, float | None], ...]
    latencies_ms: tuple[float, ...]
    timings_ms: dict[str, float]
    rates_hz: dict[str, float]
    r_safe_m: float
    done: bool = False
    outcome: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def rejected(self) -> tuple[HistoryEntry, ...]:
        """History entries rejected at this frame's stamp."""
        return tuple(e for e in self.history if not e.available(self.stamp_ns))
