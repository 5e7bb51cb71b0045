"""A small scripted landing recorded to MCAP, for the analysis tests (independent of the sim loop).

A drone hovers at 14 m over a grass field with a road, descends onto the spot the pipeline
selected, and a stand-in behaviour pauses while the zone check reports a dynamic obstacle. The
pipeline, map, zone check, segmenter and recorder are the real ones; only the tree is a stand-in
(the events it raises carry the same kinds as the real tree's).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from safeland.core.camera import PinholeCamera
from safeland.core.classes import Cls
from safeland.core.config import MapConfig, SafelandConfig
from safeland.core.decision import Command, CommandKind, Event, Phase
from safeland.core.geometry import T_body_cam_nadir, make_T, rot_from_euler
from safeland.core.pipeline import (
    BehaviorInput,
    BehaviorOutput,
    Frame,
    LandingPipeline,
    ZoneChecker,
)
from safeland.core.segmenter import Segmentation
from safeland.recording.recorder import Recorder
from safeland.segmentation.truth import TruthSegmenter
from safeland.sim.render import render
from safeland.sim.world import World

HZ = 10.0
T0_NS = 1_700_000_000_000_000_000


class StandInTree:
    """SEARCH -> APPROACH -> DESCEND -> (PAUSED) -> LANDING -> LANDED, pausing on dynamic cells."""

    def __init__(self, *, descend_m_s: float = 1.0) -> None:
        self.phase = Phase.SEARCH
        self.spot = None
        self.frames = 0
        self.descend_m_s = descend_m_s

    def tick(self, inp: BehaviorInput, zone: ZoneChecker) -> BehaviorOutput:
        events: list[Event] = []
        s = inp.stamp_ns
        if inp.perceived:
            self.frames += 1
        agl = inp.agl_m if inp.agl_m is not None else math.inf
        if self.phase is Phase.SEARCH and self.frames >= 5 and inp.best is not None:
            self.spot = inp.best
            self.phase = Phase.APPROACH
            spot = {"spot": inp.best.to_json()}
            events.append(Event(s, "spot_selected", "largest clearance", spot))
        elif self.phase is Phase.APPROACH:
            self.phase = Phase.DESCEND
        elif self.phase in (Phase.DESCEND, Phase.PAUSED) and self.spot is not None:
            zc = zone(self.spot.x_m, self.spot.y_m)
            if self.phase is Phase.DESCEND and zc.has_dynamic:
                self.phase = Phase.PAUSED
                data = {"spot": self.spot.to_json(), "source": "pipeline", "agl_m": agl}
                events.append(Event(s, "pause", zc.reason(), data))
            elif self.phase is Phase.PAUSED and not zc.has_dynamic:
                self.phase = Phase.DESCEND
                events.append(Event(s, "resume", "zone clear"))
            elif self.phase is Phase.DESCEND and agl <= 2.0:
                self.phase = Phase.LANDING
                events.append(Event(s, "landing", "landing altitude"))
        elif self.phase is Phase.LANDING and agl <= 0.15:
            self.phase = Phase.LANDED
            events.append(Event(s, "landed", "touchdown"))
        cmd = Command()
        if self.phase is Phase.DESCEND and self.spot is not None:
            cmd = Command(CommandKind.SETPOINT, self.spot.x_m, self.spot.y_m, 0.0)
        elif self.phase is Phase.PAUSED:
            cmd = Command(CommandKind.HOLD)
        elif self.phase is Phase.LANDING:
            cmd = Command(CommandKind.LAND)
        return BehaviorOutput(self.phase, cmd, self.spot, (("StandIn", "RUNNING"),), tuple(events))


class FalseBlob:
    """Wraps a segmenter and paints one person blob at the image centre on chosen frames."""

    name = "false-blob"

    def __init__(self, inner: TruthSegmenter, frames: Sequence[int], size_px: int = 3) -> None:
        self.inner, self.frames, self.size, self.k = inner, set(frames), size_px, -1

    def segment(self, frame: Frame) -> Segmentation:
        seg = self.inner.segment(frame)
        self.k += 1
        if self.k in self.frames:
            probs = seg.probs.copy()
            _, h, w = probs.shape
            r0, c0 = h // 2 - self.size // 2, w // 2 - self.size // 2
            probs[:, r0 : r0 + self.size, c0 : c0 + self.size] = 0.0
            probs[Cls.PERSON, r0 : r0 + self.size, c0 : c0 + self.size] = 1.0
            return Segmentation(probs, seg.camera)
        return seg


@dataclass
class Walker:
    """A person walking from `start` to `stop`, staying `stay_s`, then walking to `leave`."""

    start_xy: tuple[float, float]
    stop_xy: tuple[float, float]
    leave_xy: tuple[float, float]
    t_start_s: float
    stay_s: float = 3.0
    speed_m_s: float = 1.5
    path: list[tuple[float, float]] = field(default_factory=list)

    def at(self, t_s: float) -> tuple[float, float] | None:
        a, b, c = map(np.asarray, (self.start_xy, self.stop_xy, self.leave_xy))
        if t_s < self.t_start_s:
            return None
        t = t_s - self.t_start_s
        d1 = float(np.linalg.norm(b - a)) / self.speed_m_s
        if t < d1:
            return tuple(a + (b - a) * t / d1)  # type: ignore[return-value]
        if t < d1 + self.stay_s:
            return tuple(b)  # type: ignore[return-value]
        t -= d1 + self.stay_s
        d2 = float(np.linalg.norm(c - b)) / self.speed_m_s
        if t < d2:
            return tuple(b + (c - b) * t / d2)  # type: ignore[return-value]
        return None


def make_world() -> World:
    n = 600  # 60 m at 0.1 m
    ids = np.full((n, n), int(Cls.GRASS), dtype=np.uint8)
    ids[:, 420:460] = Cls.ROAD  # a road at x = 12..16 m
    ids[100:160, 100:180] = Cls.ROOF
    return World.from_classes(ids, res_m=0.1)


def record_landing(
    path: Path,
    *,
    walker: Walker | None = None,
    blob_frames: Sequence[int] = (),
    max_s: float = 30.0,
    start_agl_m: float = 12.0,
    write_people: bool = True,
) -> dict[str, float]:
    """Fly the scripted landing and record it; returns a few truth figures for the tests."""
    cfg = SafelandConfig(map=MapConfig(size_m=40.0))
    seg = TruthSegmenter(downsample=4)
    segmenter = FalseBlob(seg, blob_frames) if blob_frames else seg
    tree = StandInTree()
    pipe = LandingPipeline(cfg, segmenter=segmenter, behavior=tree)
    world = make_world()
    cam = PinholeCamera.from_hfov(320, 240, 60.0)
    T_bc = T_body_cam_nadir()
    rng = np.random.default_rng(0)
    xyz = np.array([1.0, -2.0, start_agl_m])
    info: dict[str, float] = {}
    with Recorder(path, map_period_s=0.0) as rec:
        k = 0
        while k < int(max_s * HZ):
            t_s = k / HZ
            stamp = T0_NS + int(round(k * 1e9 / HZ))
            people = [] if walker is None else [p for p in [walker.at(t_s)] if p is not None]
            people_xy = np.asarray(people, dtype=np.float64).reshape(-1, 2)
            T_wb = make_T(rot_from_euler(0.0, 0.0, 0.0), xyz)
            ids, bgr = render(world, cam, T_wb @ T_bc, people_xy, rng=rng)
            frame = Frame(
                stamp_ns=stamp,
                camera=cam,
                T_world_body=T_wb,
                agl_m=float(xyz[2]),
                image=bgr,
                truth_classes=ids,
                people_xy_m=people_xy,
            )
            dec = pipe.step(frame)
            rec.write_frame(frame)
            if write_people:
                rec.write_people(stamp, people_xy)
            rec.write_decision(dec)
            cmd = dec.command
            if cmd.kind is CommandKind.SETPOINT:
                target = np.array([cmd.x_m, cmd.y_m])
                dxy = target - xyz[:2]
                step = min(float(np.linalg.norm(dxy)), 3.0 / HZ)
                if step > 1e-9:
                    xyz[:2] += dxy / np.linalg.norm(dxy) * step
                xyz[2] = max(xyz[2] - tree.descend_m_s / HZ, 0.1)
            elif cmd.kind is CommandKind.LAND:
                xyz[2] = max(xyz[2] - 1.0 / HZ, 0.1)
            if dec.phase is Phase.LANDED:
                info["touchdown_s"] = t_s
                break
            k += 1
    if tree.spot is not None:
        info["spot_x_m"], info["spot_y_m"] = tree.spot.x_m, tree.spot.y_m
    return info
