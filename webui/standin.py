"""A small stand-in closed loop for the page, used until `safeland.sim.trial.ClosedLoop` exists.

A synthetic truth raster (grass, roads, roofs, trees, water) is looked at by a nadir camera on a
kinematic drone; a minimal landing behaviour (search, approach, descend, pause/abort, land) and a
few walkers make the phases change. It mirrors the ClosedLoop interface the session uses:
`step() -> tick`, `done`, `outcome`, `submit(cmd)`, `pipeline`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from safeland.camera import PinholeCamera
from safeland.classes import Cls, colorize
from safeland.config import SafelandConfig
from safeland.decision import Command, CommandKind, Decision, Event, Phase
from safeland.geometry import T_body_cam_nadir, make_T, rot_from_euler
from safeland.pipeline import BehaviorInput, BehaviorOutput, Frame, LandingPipeline, ZoneChecker
from safeland.segmentation import TruthSegmenter
from safeland.spots import LandingSpot

from .operator_cmds import Abort, ClearOverride, OperatorCommand, Pause, Resume, SelectSpot

__all__ = ["StandInLoop", "StandInTick", "synthetic_world"]

_WORLD_M = 240.0
_WORLD_CELL_M = 0.25


def synthetic_world(seed: int, scene: str = "park") -> npt.NDArray[np.uint8]:
    """Class-id raster (N, N), row = north index, centred on the world origin."""
    rng = np.random.default_rng(seed)
    n = int(_WORLD_M / _WORLD_CELL_M)
    w = np.full((n, n), int(Cls.GRASS), dtype=np.uint8)
    yy, xx = np.mgrid[0:n, 0:n]
    c = n // 2

    def disc(x0: int, y0: int, r: int, cls: int) -> None:
        w[(xx - x0) ** 2 + (yy - y0) ** 2 <= r * r] = cls

    dense = scene == "suburb"
    for _ in range(6 if not dense else 3):  # roads
        if rng.random() < 0.5:
            r0 = int(rng.integers(0, n))
            w[max(0, r0 - 14) : r0 + 14, :] = int(Cls.ROAD)
        else:
            c0 = int(rng.integers(0, n))
            w[:, max(0, c0 - 14) : c0 + 14] = int(Cls.ROAD)
    for _ in range(40 if dense else 12):  # roofs
        x0, y0 = (int(v) for v in rng.integers(0, n, 2))
        bw, bh = (int(v) for v in rng.integers(30, 70, 2))
        w[y0 : y0 + bh, x0 : x0 + bw] = int(Cls.ROOF)
    for _ in range(90 if not dense else 50):  # trees
        x0, y0 = (int(v) for v in rng.integers(0, n, 2))
        disc(x0, y0, int(rng.integers(6, 20)), int(Cls.TREE))
    for _ in range(3):  # gravel patches, a pond
        x0, y0 = (int(v) for v in rng.integers(0, n, 2))
        disc(x0, y0, int(rng.integers(20, 40)), int(Cls.GRAVEL))
    x0, y0 = (int(v) for v in rng.integers(0, n, 2))
    disc(x0, y0, int(rng.integers(25, 50)), int(Cls.WATER))
    # an open field near the start, so a spot is found
    w[c - 20 : c + 140, c - 60 : c + 60] = int(Cls.GRASS)
    return w


@dataclass(frozen=True, slots=True)
class StandInTick:
    """One step of the loop (the subset of ClosedLoop's SimTick the page uses)."""

    frame: Frame
    decision: Decision
    people_xy_m: npt.NDArray[np.float64]
    t_s: float


@dataclass
class _Behavior:
    """A minimal landing behaviour with operator commands (stand-in for `LandingTree`)."""

    config: SafelandConfig
    phase: Phase = Phase.SEARCH
    target: LandingSpot | None = None
    override: LandingSpot | None = None
    pending: list[OperatorCommand] = field(default_factory=list)
    held_from: Phase | None = None
    pause_since_ns: int | None = None

    def tick(self, inp: BehaviorInput, zone: ZoneChecker) -> BehaviorOutput:
        b = self.config.behavior
        events: list[Event] = []
        pose = inp.T_world_body
        if pose is None or inp.agl_m is None:
            return BehaviorOutput(Phase.FAILSAFE_HOLD, Command(CommandKind.HOLD), self.target)
        x, y, z = (float(v) for v in pose[:3, 3])
        z_ground = z - inp.agl_m
        for cmd in self.pending:
            events.extend(self._operator(cmd, inp, zone))
        self.pending.clear()
        if self.phase is Phase.OPERATOR_HOLD:
            return self._out(Command(CommandKind.HOLD), events, "OperatorHold")
        if self.phase in (Phase.LANDED,):
            return self._out(Command(), events, "Landed")
        if self.phase is Phase.LANDING:
            if inp.agl_m < 0.15:
                self.phase = Phase.LANDED
            return self._out(Command(CommandKind.LAND), events, "Land")
        if self.phase is Phase.ABORT_CLIMB:
            if inp.agl_m >= b.search_altitude_m - 0.3:
                self.phase = Phase.SEARCH
            else:
                return self._out(
                    Command(CommandKind.SETPOINT, x, y, z_ground + b.search_altitude_m),
                    events,
                    "AbortClimb",
                )
        if self.phase is Phase.SEARCH:
            spot = self.override or inp.best
            if spot is not None and not inp.history.is_rejected(spot.x_m, spot.y_m, inp.stamp_ns):
                self.target = spot
                self.phase = Phase.APPROACH
                events.append(
                    Event(inp.stamp_ns, "spot_selected", "best clearance", spot.to_json())
                )
            else:
                return self._out(
                    Command(CommandKind.SETPOINT, x, y + 6.0, z_ground + b.search_altitude_m),
                    events,
                    "Search",
                )
        assert self.target is not None
        t = self.target
        zc = zone(t.x_m, t.y_m)
        high = inp.agl_m > b.min_radius_altitude_m
        if zc.in_map and (zc.has_dynamic or (high and zc.has_unsafe)):
            if high or self.phase is not Phase.PAUSED and not zc.has_dynamic:
                return self._abort(inp, zc.reason(), events)
            if self.phase is not Phase.PAUSED:
                self.phase, self.pause_since_ns = Phase.PAUSED, inp.stamp_ns
                events.append(Event(inp.stamp_ns, "pause", zc.reason()))
            elif inp.stamp_ns - (self.pause_since_ns or 0) > b.pause_s * 1e9:
                return self._abort(inp, "zone still blocked after pause", events)
            return self._out(Command(CommandKind.HOLD), events, "Paused")
        if self.phase is Phase.PAUSED:
            self.phase = Phase.DESCEND
            events.append(Event(inp.stamp_ns, "resume", "zone clear"))
        if self.phase is Phase.APPROACH:
            if math.hypot(t.x_m - x, t.y_m - y) <= b.waypoint_tolerance_m:
                self.phase = Phase.DESCEND
            return self._out(
                Command(CommandKind.SETPOINT, t.x_m, t.y_m, z_ground + b.search_altitude_m),
                events,
                "Approach",
            )
        if inp.agl_m <= b.landing_altitude_m + 0.1:
            self.phase = Phase.LANDING
            events.append(Event(inp.stamp_ns, "land", "landing altitude reached"))
            return self._out(Command(CommandKind.LAND), events, "Land")
        self.phase = Phase.DESCEND
        return self._out(
            Command(CommandKind.SETPOINT, t.x_m, t.y_m, z_ground + b.landing_altitude_m),
            events,
            "Descend",
        )

    def _abort(self, inp: BehaviorInput, reason: str, events: list[Event]) -> BehaviorOutput:
        t = self.target
        if t is not None:
            inp.history.reject(
                t.x_m, t.y_m, inp.stamp_ns, until_ns=inp.stamp_ns + 30_000_000_000, reason=reason
            )
        self.target, self.override, self.phase = None, None, Phase.ABORT_CLIMB
        events.append(Event(inp.stamp_ns, "abort", reason))
        pose = inp.T_world_body
        assert pose is not None and inp.agl_m is not None
        x, y, z = (float(v) for v in pose[:3, 3])
        zg = z - inp.agl_m
        return self._out(
            Command(CommandKind.SETPOINT, x, y, zg + self.config.behavior.search_altitude_m),
            events,
            "AbortClimb",
        )

    def _operator(self, cmd: OperatorCommand, inp: BehaviorInput, zone: ZoneChecker) -> list[Event]:
        data: dict[str, Any] = {"client": cmd.client_id, "command": type(cmd).__name__}
        ev = Event(inp.stamp_ns, "operator", type(cmd).__name__, data)
        if isinstance(cmd, Abort) and self.phase not in (Phase.LANDING, Phase.LANDED):
            self._abort(inp, f"operator abort (client {cmd.client_id})", [])
            return [ev, Event(inp.stamp_ns, "abort", f"operator abort (client {cmd.client_id})")]
        if isinstance(cmd, Pause) and self.phase is not Phase.OPERATOR_HOLD:
            self.held_from, self.phase = self.phase, Phase.OPERATOR_HOLD
        elif isinstance(cmd, Resume) and self.phase is Phase.OPERATOR_HOLD:
            self.phase = self.held_from or Phase.SEARCH
        elif isinstance(cmd, SelectSpot):
            zc = zone(cmd.x_m, cmd.y_m)
            if not zc.in_map or zc.has_dynamic or zc.has_unsafe:
                why = zc.reason() if zc.in_map else "outside the map"
                return [ev, Event(inp.stamp_ns, "override_rejected", why, data)]
            self.override = LandingSpot(cmd.x_m, cmd.y_m, 0.0, int(Cls.GRASS))
            self.target, self.phase = self.override, Phase.APPROACH
            return [ev, Event(inp.stamp_ns, "override", "operator spot", self.override.to_json())]
        elif isinstance(cmd, ClearOverride):
            self.override = None
            if self.phase in (Phase.APPROACH, Phase.DESCEND):
                self.phase, self.target = Phase.SEARCH, None
        return [ev]

    def _out(self, cmd: Command, events: list[Event], running: str) -> BehaviorOutput:
        names = ("Search", "Approach", "Descend", "Paused", "AbortClimb", "Land", "OperatorHold")
        status = tuple((n, "RUNNING" if n == running else "INVALID") for n in names)
        return BehaviorOutput(self.phase, cmd, self.target, status, tuple(events))


class StandInLoop:
    """Drone, camera, people and pipeline stepping at a fixed rate (simulated time)."""

    def __init__(
        self,
        config: SafelandConfig | None = None,
        *,
        seed: int = 0,
        scene: str = "park",
        people: int = 3,
        altitude_m: float = 30.0,
        perception_hz: float = 10.0,
    ) -> None:
        self.config = config or SafelandConfig()
        self.rng = np.random.default_rng(seed)
        self.world = synthetic_world(seed, scene)
        self.behavior = _Behavior(self.config)
        self.pipeline = LandingPipeline(
            self.config, segmenter=TruthSegmenter(downsample=4), behavior=self.behavior
        )
        cc = self.config.camera
        self.camera = PinholeCamera.from_hfov(cc.width_px // 2, cc.height_px // 2, cc.hfov_deg)
        self.dt_s = 1.0 / perception_hz
        self.t_s = 0.0
        self.xyz_m = np.array([0.0, -10.0, altitude_m])
        self.yaw_rad = math.pi / 2  # heading north
        self.people_xy_m = self.rng.uniform(-15, 15, size=(people, 2)) + np.array([0.0, 12.0])
        self._goals = self.people_xy_m.copy()
        self._rays_cam = self._pixel_rays()
        self._last: Decision | None = None
        self.done = False
        self.outcome: str | None = None

    def _pixel_rays(self) -> npt.NDArray[np.float64]:
        cam = self.camera
        u, v = np.meshgrid(np.arange(cam.width_px) + 0.5, np.arange(cam.height_px) + 0.5)
        uv = np.stack([u.ravel(), v.ravel()], axis=1)
        return cam.pixels_to_rays(uv)

    def submit(self, cmd: OperatorCommand) -> None:
        """Queue an operator command for the next tick."""
        self.behavior.pending.append(cmd)

    def _render(self, T_world_cam: npt.NDArray[np.float64]) -> npt.NDArray[np.uint8]:
        d = self._rays_cam @ T_world_cam[:3, :3].T
        o = T_world_cam[:3, 3]
        t = -o[2] / np.minimum(d[:, 2], -1e-6)
        gx, gy = o[0] + d[:, 0] * t, o[1] + d[:, 1] * t
        n = self.world.shape[0]
        ci = np.clip(((gx + _WORLD_M / 2) / _WORLD_CELL_M).astype(np.int64), 0, n - 1)
        ri = np.clip(((gy + _WORLD_M / 2) / _WORLD_CELL_M).astype(np.int64), 0, n - 1)
        cls = self.world[ri, ci]
        for px, py in self.people_xy_m:
            cls = np.where((gx - px) ** 2 + (gy - py) ** 2 <= 0.35**2, np.uint8(Cls.PERSON), cls)
        return cls.reshape(self.camera.height_px, self.camera.width_px).astype(np.uint8)

    def _move_people(self) -> None:
        sel = self._last.selected if self._last is not None else None
        for i in range(len(self.people_xy_m)):
            d = self._goals[i] - self.people_xy_m[i]
            dist = float(np.hypot(*d))
            if dist < 0.5:
                if sel is not None and self.rng.random() < 0.3:
                    self._goals[i] = np.array([sel.x_m, sel.y_m]) + self.rng.normal(0, 1.0, 2)
                else:
                    self._goals[i] = self.people_xy_m[i] + self.rng.uniform(-12, 12, 2)
                continue
            self.people_xy_m[i] += d / dist * min(dist, 1.4 * self.dt_s)

    def _fly(self, cmd: Command) -> None:
        if cmd.kind is CommandKind.SETPOINT:
            d = np.array([cmd.x_m, cmd.y_m, cmd.z_m]) - self.xyz_m
            h = float(np.hypot(d[0], d[1]))
            if h > 1e-6:
                self.xyz_m[:2] += d[:2] / h * min(h, 5.0 * self.dt_s)
            self.xyz_m[2] += float(np.clip(d[2], -2.0 * self.dt_s, 2.0 * self.dt_s))
        elif cmd.kind is CommandKind.LAND:
            self.xyz_m[2] = max(0.05, self.xyz_m[2] - 0.8 * self.dt_s)

    def step(self) -> StandInTick:
        """Advance one perception period: people move, the camera looks, the pipeline decides."""
        self._move_people()
        T_world_body = make_T(rot_from_euler(0.0, 0.0, self.yaw_rad), self.xyz_m)
        T_body_cam = T_body_cam_nadir()
        truth = self._render(T_world_body @ T_body_cam)
        frame = Frame(
            stamp_ns=int(round(self.t_s * 1e9)),
            camera=self.camera,
            T_world_body=T_world_body,
            agl_m=float(self.xyz_m[2]),
            T_body_cam=T_body_cam,
            image=colorize(truth)[:, :, ::-1].copy(),
            truth_classes=truth,
            people_xy_m=self.people_xy_m.copy(),
        )
        decision = self.pipeline.step(frame)
        self._last = decision
        self._fly(decision.command)
        if decision.phase is Phase.LANDED:
            self.done = True
            near = (
                np.hypot(*(self.people_xy_m - self.xyz_m[:2]).T).min()
                if len(self.people_xy_m)
                else math.inf
            )
            self.outcome = "unsafe_landing" if near < self.config.spots.r_safe_m else "landed"
        tick = StandInTick(frame, decision, self.people_xy_m.copy(), self.t_s)
        self.t_s += self.dt_s
        return tick
