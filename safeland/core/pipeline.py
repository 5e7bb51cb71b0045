"""`LandingPipeline.step(frame) -> Decision`: segmentation, mapping, spots, behaviour. No I/O.

Its only clock is the frame's `stamp_ns`, so a replay decides exactly as the live run did.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from time import perf_counter
from typing import Protocol

import numpy as np
import numpy.typing as npt

from safeland.core.camera import PinholeCamera
from safeland.core.classes import class_id
from safeland.core.config import SafelandConfig
from safeland.core.decision import Command, Decision, Event, Phase
from safeland.core.errors import InvalidInputError
from safeland.core.geometry import T_body_cam_nadir, validate_agl, validate_pose
from safeland.core.mapping import GroundMap, MapSnapshot, Observation
from safeland.core.segmenter import Segmentation, Segmenter
from safeland.core.spots import (
    LandingSpot,
    SpotHistory,
    ZoneCheck,
    check_zone,
    find_candidates,
    select_spot,
)

__all__ = [
    "Behavior",
    "BehaviorInput",
    "BehaviorOutput",
    "Frame",
    "LandingPipeline",
    "PerceptionOnly",
    "map_frame",
]


@dataclass(frozen=True, slots=True)
class Frame:
    """One camera frame with the state it was taken in.

    Attributes:
        stamp_ns: image stamp, integer nanoseconds.
        camera: intrinsics of `image` (full resolution).
        T_world_body: 4x4 body pose in the world (ENU / FLU), interpolated to the image stamp.
        agl_m: height above ground of the body, metres.
        T_body_cam: camera mount (default nadir, image top towards body forward).
        image: BGR uint8 (H, W, 3), when the source has one.
        truth_classes: simulator truth class ids (H, W) uint8, when available.
        softmax: a precomputed softmax (C, h, w) with `softmax_camera`, e.g. from a recording.
        people_xy_m: simulator truth people positions (K, 2), for analysis only.
    """

    stamp_ns: int
    camera: PinholeCamera
    T_world_body: npt.NDArray[np.float64]
    agl_m: float
    T_body_cam: npt.NDArray[np.float64] = field(default_factory=T_body_cam_nadir)
    image: npt.NDArray[np.uint8] | None = None
    truth_classes: npt.NDArray[np.uint8] | None = None
    softmax: npt.NDArray[np.float32] | None = None
    softmax_camera: PinholeCamera | None = None
    people_xy_m: npt.NDArray[np.float64] | None = None

    @property
    def T_world_cam(self) -> npt.NDArray[np.float64]:
        """Camera pose in the world: `T_world_body @ T_body_cam`."""
        return np.asarray(self.T_world_body) @ np.asarray(self.T_body_cam)

    @property
    def xyz_m(self) -> tuple[float, float, float]:
        """Body position in the world."""
        t = np.asarray(self.T_world_body)[:3, 3]
        return (float(t[0]), float(t[1]), float(t[2]))


def map_frame(gmap: GroundMap, frame: Frame, seg: Segmentation) -> dict[str, float]:
    """Project one segmentation onto the map at `z_ground = z_uav - agl` and fuse it.

    Raises:
        InvalidInputError: NaN pose, AGL <= 0 or NaN, softmax of the wrong shape.
    """
    validate_pose(frame.T_world_body, frame.agl_m)
    return _map_valid_frame(gmap, frame, seg)


def _map_valid_frame(gmap: GroundMap, frame: Frame, seg: Segmentation) -> dict[str, float]:
    """`map_frame` for a frame whose pose and AGL are already validated."""
    x, y, z = frame.xyz_m
    obs = Observation(
        probs=seg.probs,
        camera=seg.camera,
        T_world_cam=frame.T_world_cam,
        z_ground_m=z - frame.agl_m,
        agl_m=frame.agl_m,
    )
    return gmap.update(obs, (x, y), frame.stamp_ns)


@dataclass(frozen=True, slots=True)
class BehaviorInput:
    """What the behaviour tree sees on one tick (a snapshot; it never blocks).

    Attributes:
        stamp_ns: tick time (frame or telemetry stamp).
        T_world_body: latest body pose, or None when invalid.
        agl_m: latest AGL, or None when invalid / missing.
        perceived: True when this tick carries a newly mapped frame.
        snapshot: latest filtered map (None before the first frame).
        candidates: spots in this frame's map.
        best: the spot selection policy's choice among `candidates`.
        history: the landing history (for rerouting).
        warnings: input problems of this tick.
    """

    stamp_ns: int
    T_world_body: npt.NDArray[np.float64] | None
    agl_m: float | None
    perceived: bool
    snapshot: MapSnapshot | None
    candidates: tuple[LandingSpot, ...]
    best: LandingSpot | None
    history: SpotHistory
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class BehaviorOutput:
    """What the behaviour tree decided."""

    phase: Phase
    command: Command
    selected: LandingSpot | None = None
    tree_status: tuple[tuple[str, str], ...] = ()
    events: tuple[Event, ...] = ()


class Behavior(Protocol):
    """The decision layer: the py_trees landing tree (`safeland.behavior.tree`) or a stand-in."""

    def tick(self, inp: BehaviorInput, zone: ZoneChecker) -> BehaviorOutput:
        """Decide on one tick; must not block."""
        ...


class ZoneChecker(Protocol):
    """Checks the landing zone around a point on the latest map."""

    def __call__(self, x_m: float, y_m: float, *, guard: bool = False) -> ZoneCheck: ...


class PerceptionOnly:
    """Stand-in behaviour: maps and finds spots, commands nothing (phase SEARCH)."""

    def tick(self, inp: BehaviorInput, zone: ZoneChecker) -> BehaviorOutput:
        """Report the best candidate as selected; no command."""
        return BehaviorOutput(phase=Phase.SEARCH, command=Command(), selected=inp.best)


class LandingPipeline:
    """Frame in -> Decision out. Owns the map, the history, the segmenter and the behaviour.

    Args:
        config: the effective configuration.
        segmenter: any `Segmenter`; frames with a precomputed `softmax` bypass it.
        behavior: the decision layer; defaults to `PerceptionOnly`.
    """

    def __init__(
        self,
        config: SafelandConfig | None = None,
        *,
        segmenter: Segmenter | None = None,
        behavior: Behavior | None = None,
    ) -> None:
        self.config = config or SafelandConfig()
        self.segmenter = segmenter
        self.behavior: Behavior = behavior or PerceptionOnly()
        self.map = GroundMap(self.config.map, self.config.fusion)
        self.safe_classes: Sequence[int] = tuple(
            class_id(n) for n in self.config.spots.safe_classes
        )
        self.history = SpotHistory(merge_radius_m=self.config.spots.r_safe_m)
        self._guard_classes = tuple(class_id(n) for n in self.config.behavior.guard_classes)
        self._snapshot: MapSnapshot | None = None
        self._last_pose: npt.NDArray[np.float64] | None = None
        self._last_agl: float | None = None

    @property
    def snapshot(self) -> MapSnapshot | None:
        """The latest filtered map."""
        return self._snapshot

    def check_zone(self, x_m: float, y_m: float, *, guard: bool = False) -> ZoneCheck:
        """The zone checks on the latest map (unsafe observed cells; dynamic obstacles).

        `guard` also looks for people in the ring `behavior.guard_m` wide around the zone.
        """
        if self._snapshot is None:
            return ZoneCheck(0, 0, 0, in_map=False)
        b = self.config.behavior
        return check_zone(
            self._snapshot,
            x_m,
            y_m,
            r_safe_m=self.config.spots.r_safe_m,
            safe_classes=self.safe_classes,
            near_m=b.guard_m if guard else 0.0,
            near_classes=self._guard_classes if guard else (),
            still_s=b.guard_still_s,
        )

    def segment(self, frame: Frame) -> Segmentation:
        """Run the segmenter, or use the frame's precomputed softmax."""
        if frame.softmax is not None:
            cam = frame.softmax_camera or frame.camera.resized(
                frame.softmax.shape[2], frame.softmax.shape[1]
            )
            return Segmentation(np.asarray(frame.softmax, dtype=np.float32), cam)
        if self.segmenter is None:
            raise InvalidInputError(
                "pipeline: no segmenter configured and the frame has no softmax"
            )
        return self.segmenter.segment(frame)

    def step(self, frame: Frame) -> Decision:
        """Process one frame: segment, map, find spots, tick the behaviour.

        An invalid pose or AGL does not raise: the frame is not mapped, the problem is reported in
        `Decision.warnings` and the behaviour sees no valid state (its watchdogs hold).
        """
        t_start = perf_counter()
        timings: dict[str, float] = {}
        warnings: list[str] = []
        perceived = False
        candidates: tuple[LandingSpot, ...] = ()
        best: LandingSpot | None = None
        segmentation: Segmentation | None = None
        try:
            validate_pose(frame.T_world_body, frame.agl_m)
            pose_ok = True
        except InvalidInputError as err:
            warnings.append(str(err))
            pose_ok = False
        if pose_ok:
            t0 = perf_counter()
            seg = self.segment(frame)
            t1 = perf_counter()
            timings["segment"] = (t1 - t0) * 1e3
            timings.update(_map_valid_frame(self.map, frame, seg))  # validated above
            t2 = perf_counter()
            self._snapshot = self.map.snapshot()
            t3 = perf_counter()
            timings["classify"] = (t3 - t2) * 1e3
            candidates = tuple(
                find_candidates(
                    self._snapshot,
                    safe_classes=self.safe_classes,
                    r_safe_m=self.config.spots.r_safe_m,
                )
            )
            self.history.add(candidates, frame.stamp_ns)
            x, y, _ = frame.xyz_m
            best = select_spot(
                candidates,
                safe_classes=self.safe_classes,
                policy=self.config.spots.policy,
                uav_xy_m=(x, y),
            )
            timings["spots"] = (perf_counter() - t3) * 1e3
            segmentation = seg
            perceived = True
            self._last_pose = np.asarray(frame.T_world_body, dtype=np.float64)
            self._last_agl = float(frame.agl_m)
        else:
            self._last_pose, self._last_agl = None, None
        return self._decide(
            frame.stamp_ns,
            perceived=perceived,
            candidates=candidates,
            best=best,
            warnings=tuple(warnings),
            timings=timings,
            t_start=t_start,
            segmentation=segmentation,
        )

    def tick(
        self, stamp_ns: int, T_world_body: npt.ArrayLike | None, agl_m: float | None
    ) -> Decision:
        """Tick the behaviour on a telemetry update, without a camera frame."""
        t_start = perf_counter()
        warnings: list[str] = []
        pose = None if T_world_body is None else np.asarray(T_world_body, dtype=np.float64)
        agl = agl_m
        if pose is not None:
            try:
                validate_pose(pose, agl if agl is not None else 1.0)
            except InvalidInputError as err:
                warnings.append(str(err))
                pose = None
        if agl is not None:
            try:
                validate_agl(agl)
            except InvalidInputError as err:
                warnings.append(str(err))
                agl = None
        self._last_pose, self._last_agl = pose, agl
        return self._decide(
            stamp_ns,
            perceived=False,
            candidates=(),
            best=None,
            warnings=tuple(warnings),
            timings={},
            t_start=t_start,
            segmentation=None,
        )

    def _decide(
        self,
        stamp_ns: int,
        *,
        perceived: bool,
        candidates: tuple[LandingSpot, ...],
        best: LandingSpot | None,
        warnings: tuple[str, ...],
        timings: dict[str, float],
        t_start: float,
        segmentation: Segmentation | None,
    ) -> Decision:
        t0 = perf_counter()
        out = self.behavior.tick(
            BehaviorInput(
                stamp_ns=stamp_ns,
                T_world_body=self._last_pose,
                agl_m=self._last_agl,
                perceived=perceived,
                snapshot=self._snapshot,
                candidates=candidates,
                best=best,
                history=self.history,
                warnings=warnings,
            ),
            self.check_zone,
        )
        t1 = perf_counter()
        timings["behavior"] = (t1 - t0) * 1e3
        timings["total"] = (t1 - t_start) * 1e3
        return Decision(
            stamp_ns=stamp_ns,
            phase=out.phase,
            command=out.command,
            snapshot=self._snapshot,
            candidates=candidates,
            selected=out.selected,
            history=self.history.entries,
            tree_status=out.tree_status,
            events=out.events,
            timings_ms=timings,
            warnings=warnings,
            perceived=perceived,
            segmentation=segmentation,
        )
