"""One closed-loop landing trial: world, people, vehicle, the pipeline with the landing tree.

`ClosedLoop.step()` advances simulated time by one perception period: the vehicle and people are
integrated at `sim.physics_hz`, the tree is ticked with telemetry at `sim.telemetry_hz`, and at the
end of the period a frame is rendered and processed. Simulated time is the pipeline's only clock.

Ground truth is watched at the physics rate (`TruthMonitor`): a person whose centre comes within
r_safe of the selected spot opens an intrusion; the response latency is the simulated time to the
next safety intervention (pause or abort); an intrusion closed without one is a false negative.
A person who enters after the commit at the landing altitude is a late intrusion (accepted by the
design), reported apart from unsafe landings (touchdown with a person in the zone since before the
commit, or on unsafe ground), which are the pipeline's fault.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from safeland.core.camera import PinholeCamera
from safeland.core.classes import CLASS_NAMES, class_id
from safeland.core.config import SafelandConfig
from safeland.core.decision import Decision, Event, Phase
from safeland.core.errors import InvalidInputError
from safeland.core.events import Intrusion, IntrusionTracker, is_intervention, landing_people
from safeland.core.geometry import T_body_cam_nadir
from safeland.core.operator import OperatorCommand
from safeland.core.pipeline import Frame
from safeland.core.segmenter import Segmenter
from safeland.drive.assembly import build_pipeline, landing_tree
from safeland.sim.people import Crowd
from safeland.sim.render import render, render_classes
from safeland.sim.vehicle import KinematicVehicle, VehicleState
from safeland.sim.world import SCENES, World

__all__ = [
    "ClosedLoop",
    "SimTick",
    "TrialResult",
    "TrialSink",
    "TruthMonitor",
    "run_trial",
]

_NS = 1_000_000_000
#: phases in which the tree flies to (or over) its selected spot
_ZONE_PHASES = (Phase.APPROACH, Phase.DESCEND, Phase.PAUSED, Phase.LANDING, Phase.LANDED)


@dataclass(frozen=True, slots=True)
class SimTick:
    """One perception period of the closed loop.

    Attributes:
        t_s: simulated time of the frame, seconds.
        frame: the processed frame (image when rendered, truth_classes, people_xy_m).
        decision: the pipeline's Decision on that frame.
        telemetry: Decisions of the telemetry ticks since the previous frame (their events count).
        people_xy_m: (K, 2) truth positions at the frame time.
        vehicle: truth vehicle state at the frame time.
    """

    t_s: float
    frame: Frame
    decision: Decision
    telemetry: tuple[Decision, ...]
    people_xy_m: npt.NDArray[np.float64]
    vehicle: VehicleState

    @property
    def events(self) -> tuple[Event, ...]:
        """Every event of this period, telemetry ticks first, in time order."""
        out: list[Event] = []
        for d in self.telemetry:
            out.extend(d.events)
        out.extend(self.decision.events)
        return tuple(out)


class TrialSink(Protocol):
    """Receives every tick of a closed loop (e.g. `safeland.recording.recorder.Recorder`)."""

    def on_tick(self, tick: SimTick) -> None:
        """Called once per frame, after the pipeline decided."""
        ...


def _r4(v: float | None) -> float | None:
    return None if v is None else round(v, 4)


def _intrusion_json(it: Intrusion) -> dict[str, Any]:
    """A trial's intrusion record (RESULTS.json; `preempted` kept for its readers)."""
    lat = it.latency_s
    return {
        "person": it.person,
        "spot_xy": [round(v, 3) for v in it.spot_xy_m],
        "t_enter_s": round(it.t_enter_s, 4),
        "phase": it.phase,
        "agl_m": round(it.agl_m, 4),
        "late": it.late,
        "covered": it.covered,
        "t_exit_s": _r4(it.t_exit_s),
        "intervention": it.intervention,
        "t_intervention_s": _r4(it.t_intervention_s),
        "frames_in_view": it.frames_in_view,
        "preempted": it.pre_empted,
        "t_observed_s": it.t_observed_s,
        "latency_s": _r4(lat),
        "pre_empted": it.pre_empted,
    }


class TruthMonitor:
    """Intrusions (`safeland.core.events.IntrusionTracker` at the physics rate), interventions
    and their causes from ground truth (docs/method.md §7)."""

    def __init__(
        self,
        world: World,
        *,
        r_safe_m: float,
        safe_classes: tuple[int, ...],
        guard_m: float = 0.0,
    ) -> None:
        self.world = world
        self.r_safe_m = r_safe_m
        self.guard_m = guard_m
        self.safe_classes = safe_classes
        self.tracker = IntrusionTracker(r_safe_m=r_safe_m)
        self.interventions: list[dict[str, Any]] = []
        #: person-caused interventions before anyone's centre entered the zone
        self.preempted = 0

    def _inside(
        self, people_xy: np.ndarray, spot: tuple[float, float], margin: float = 0.0
    ) -> np.ndarray:
        return self.tracker.inside(people_xy, spot, margin)

    @property
    def intrusions(self) -> tuple[Intrusion, ...]:
        """Every intrusion so far."""
        return self.tracker.intrusions

    def update(
        self, t_s: float, people_xy: np.ndarray, decision: Decision, agl_m: float, committed: bool
    ) -> None:
        """Call after every physics step with the latest decision (phase, spot)."""
        spot = None
        if decision.selected is not None and decision.phase in _ZONE_PHASES:
            spot = (decision.selected.x_m, decision.selected.y_m)
        self.tracker.update(
            t_s,
            people_xy,
            spot,
            phase=decision.phase.value,
            paused=decision.phase is Phase.PAUSED,
            committed=committed,
            agl_m=agl_m,
        )

    def on_frame(self, t_s: float, people_in_view: np.ndarray) -> None:
        """Count the frames in which each open intrusion's person was in the camera's view.

        A person in view on the last frame before entering is observable from the entry on.
        """
        self.tracker.on_frame(t_s, people_in_view)

    def _cause(self, ev: Event, people_xy: np.ndarray) -> str:
        """Why the tree intervened, from truth: person, guard, false_positive, ground, unknown."""
        spot_d = ev.data.get("spot") or {}
        if "x_m" not in spot_d:
            return "person" if "zone not clear" in ev.reason else "unknown"
        sx, sy = float(spot_d["x_m"]), float(spot_d["y_m"])
        if self._inside(people_xy, (sx, sy), margin=1.0).any():
            return "person"
        if (
            ev.data.get("guard")
            and self._inside(people_xy, (sx, sy), margin=self.guard_m + 1.0).any()
        ):
            return "guard"  # a person really was near: a precaution, not a false alarm
        ground = self.world.disc_classes(sx, sy, self.r_safe_m)
        if np.isin(ground, np.asarray(self.safe_classes)).all():
            return "false_positive"
        return "ground"

    def on_events(self, events: tuple[Event, ...], people_xy: np.ndarray) -> None:
        """Attach interventions to open intrusions; classify each intervention's cause."""
        for ev in events:
            if not is_intervention(ev.kind, ev.data):
                continue
            t = ev.stamp_ns / _NS
            cause = self._cause(ev, people_xy)
            if cause == "person" and not self.tracker.open_count and self.tracker.spot is not None:
                # a person close to the zone made the map intervene before their centre
                # crossed r_safe (person cells are conservative): a pre-emptive intervention
                self.preempted += 1
            self.interventions.append(
                {
                    "t_s": round(t, 4),
                    "kind": ev.kind,
                    "reason": ev.reason,
                    "cause": cause,
                    "agl_m": None
                    if ev.data.get("agl_m") is None
                    else round(float(ev.data["agl_m"]), 3),
                }
            )
            spot_d = ev.data.get("spot") or {}
            spot = (float(spot_d["x_m"]), float(spot_d["y_m"])) if "x_m" in spot_d else None
            self.tracker.on_intervention(t, ev.kind, spot, people_xy)

    def finish(self, t_s: float) -> None:
        """Close every open intrusion at the end of the trial."""
        self.tracker.finish(t_s)

    def people_in_zone(self, people_xy: np.ndarray, xy: tuple[float, float]) -> list[int]:
        """Indices of the people whose centre is within r_safe of a point."""
        return [int(i) for i in np.nonzero(self._inside(people_xy, xy))[0]]

    @property
    def missed(self) -> list[Intrusion]:
        """Intrusions that got no intervention (late and covered ones excluded)."""
        return [it for it in self.intrusions if it.missed]

    @property
    def false_negatives(self) -> list[Intrusion]:
        """Missed intrusions whose person was in the camera's view at least once."""
        return [it for it in self.intrusions if it.false_negative]


@dataclass(slots=True)
class TrialResult:
    """A trial's outcome and measurements (JSON-able via `to_json`)."""

    seed: int
    scene: str
    people: int
    segmenter: str
    perception_hz: float
    altitude_m: float
    outcome: str  # landed | unsafe | late_intrusion | timeout
    success: bool
    time_to_land_s: float | None
    sim_time_s: float
    frames: int
    interventions: list[dict[str, Any]] = field(default_factory=list)
    #: response latency of every intrusion that got an intervention (pre-empted ones count 0)
    latencies_s: list[float] = field(default_factory=list)
    #: the same for intrusions whose person entered before the intervention
    latencies_entered_s: list[float] = field(default_factory=list)
    preempted_intrusions: int = 0
    intrusions: list[dict[str, Any]] = field(default_factory=list)
    false_negatives: int = 0
    false_negatives_unobserved: int = 0
    false_positive_interventions: int = 0
    preempted_interventions: int = 0
    late_intrusions: int = 0
    unsafe_landing: bool = False
    landing: dict[str, Any] | None = None
    phases_s: dict[str, float] = field(default_factory=dict)
    timings_ms: dict[str, float] = field(default_factory=dict)
    wall_s: float = 0.0
    #: process CPU time of the trial (less sensitive to a shared machine than wall time)
    cpu_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """Plain dict for RESULTS.json."""
        return asdict(self)


class ClosedLoop:
    """The simulator around a `LandingPipeline` with a `LandingTree`.

    Args:
        config: effective configuration (the `[sim]` section sets rates, limits and people).
        seed: world, people, noise seed.
        scene: scene family (None: `config.sim.scene`).
        people: number of people (0..10 typical).
        segmenter: "truth", "noisy" (seeded by `seed`), another backend name or any Segmenter
            (built by `safeland.drive.assembly.build_pipeline`).
        altitude_m: start altitude (None: `config.sim.altitude_m`).
        perception_hz: frame rate in simulated time (None: `config.sim.perception_hz`).
        sink: receives every SimTick (e.g. a Recorder).
        world: a prepared world (tests); overrides seed / scene for the terrain.
        render_bgr: render the RGB image too (off in campaigns with a truth-based segmenter).
        start_xy_m: start position over the world.
        yaw_rad: heading (None: drawn from the seed).
        crowd: prepared people (tests); overrides `people`.
    """

    def __init__(
        self,
        config: SafelandConfig | None = None,
        *,
        seed: int = 0,
        scene: str | None = None,
        people: int = 5,
        segmenter: str | Segmenter = "truth",
        altitude_m: float | None = None,
        perception_hz: float | None = None,
        sink: TrialSink | None = None,
        world: World | None = None,
        render_bgr: bool = True,
        start_xy_m: tuple[float, float] = (0.0, 0.0),
        yaw_rad: float | None = None,
        crowd: Crowd | None = None,
    ) -> None:
        self.config = config or SafelandConfig()
        sc = self.config.sim
        self.seed = int(seed)
        self.scene = scene or sc.scene
        if self.scene not in SCENES and world is None:
            raise InvalidInputError(f"sim: unknown scene {self.scene!r}; expected one of {SCENES}")
        if people < 0 or people > 50:
            raise InvalidInputError(f"sim: people must be in 0..50, got {people}")
        self.altitude_m = float(altitude_m if altitude_m is not None else sc.altitude_m)
        self.perception_hz = float(perception_hz if perception_hz is not None else sc.perception_hz)
        if not (self.altitude_m > self.config.behavior.search_altitude_m):
            raise InvalidInputError(
                f"sim: altitude must be above the search altitude "
                f"({self.config.behavior.search_altitude_m:g} m), got {self.altitude_m:g}"
            )
        if not (0.1 <= self.perception_hz <= sc.physics_hz):
            raise InvalidInputError(
                f"sim: perception_hz must be in [0.1, {sc.physics_hz:g}], got {self.perception_hz}"
            )
        rng = np.random.default_rng([self.seed & 0xFFFFFFFF, 7])
        self.world = world or World.generate(
            self.seed, self.scene, size_m=sc.world_size_m, res_m=sc.world_res_m
        )
        if world is not None:
            self.scene = world.scene
        cc = self.config.camera
        self.camera = PinholeCamera.from_hfov(
            cc.width_px, cc.height_px, sc.camera_hfov_deg, cc.distortion
        )
        self.T_body_cam = T_body_cam_nadir(cc.mount_pitch_deg)
        self.vehicle = KinematicVehicle(
            (start_xy_m[0], start_xy_m[1], self.altitude_m),
            yaw_rad=float(rng.uniform(-math.pi, math.pi)) if yaw_rad is None else float(yaw_rad),
            max_h_speed_m_s=sc.max_h_speed_m_s,
            max_v_speed_m_s=sc.max_v_speed_m_s,
            max_accel_m_s2=sc.max_accel_m_s2,
            land_speed_m_s=sc.land_speed_m_s,
            pose_noise_m=sc.pose_noise_m,
            agl_noise_m=sc.agl_noise_m,
            attitude_noise_rad=sc.attitude_noise_rad,
            rng=np.random.default_rng([self.seed & 0xFFFFFFFF, 11]),
        )
        self.crowd = crowd or Crowd(
            people,
            np.random.default_rng([self.seed & 0xFFFFFFFF, 13]),
            world=self.world,
            center_xy_m=start_xy_m,
            spread_m=sc.people_spread_m,
            intruder_fraction=sc.intruder_fraction,
            standing_fraction=sc.standing_fraction,
            stay_prob=sc.intruder_stay_prob,
            landing_altitude_m=self.config.behavior.landing_altitude_m,
        )
        self.n_people = len(self.crowd.people)
        self.pipeline = build_pipeline(
            self.config, source="sim", segmenter=segmenter, seed=self.seed, has_truth=True
        )
        self.tree = landing_tree(self.pipeline)
        self.segmenter = self.pipeline.segmenter
        self.segmenter_name = segmenter if isinstance(segmenter, str) else segmenter.name
        self.sink = sink
        self.render_bgr = render_bgr
        self._img_rng = np.random.default_rng([self.seed & 0xFFFFFFFF, 17])
        self.safe_classes = tuple(class_id(n) for n in self.config.spots.safe_classes)
        self.monitor = TruthMonitor(
            self.world,
            r_safe_m=self.config.spots.r_safe_m,
            safe_classes=self.safe_classes,
            guard_m=self.config.behavior.guard_m,
        )
        # integer-nanosecond clocks
        self.dt_ns = int(round(_NS / sc.physics_hz))
        self.telemetry_every = max(1, int(round(sc.physics_hz / sc.telemetry_hz)))
        self.period_ns = int(round(_NS / self.perception_hz))
        self.max_ns = int(sc.max_time_s * _NS)
        self.t_ns = 0
        self._physics_steps = 0
        self._next_frame_ns = 0
        self.frames = 0
        self.last: Decision | None = None
        #: touched down or out of time (a plain attribute: `webui`'s Loop protocol declares it)
        self.done = False
        self.outcome: str | None = None
        self.result: TrialResult | None = None
        self._landed_ns: int | None = None
        self._touchdown_people: npt.NDArray[np.float64] | None = None
        self._phase_ns: dict[str, int] = {}
        self._timing_sum: dict[str, float] = {}
        self._wall0 = time.perf_counter()
        self._cpu0 = time.process_time()

    # -- public ------------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Simulated time, seconds."""
        return self.t_ns / _NS

    def submit(self, cmd: OperatorCommand) -> None:
        """An operator command for the tree (enters through its queue)."""
        self.tree.submit(cmd)

    def __iter__(self) -> Iterator[SimTick]:
        while not self.done:
            yield self.step()

    def run(self) -> TrialResult:
        """Step until done; the trial's result."""
        while not self.done:
            self.step()
        assert self.result is not None
        return self.result

    def close(self) -> None:
        """Release the tree's blackboard."""
        self.tree.close()

    # -- the loop ----------------------------------------------------------------------------
    def _telemetry(self) -> tuple[npt.NDArray[np.float64], float]:
        return self.vehicle.telemetry()

    def _physics(self) -> None:
        dt_ns = self.dt_ns
        dt_s = dt_ns / _NS
        vehicle = self.vehicle
        vehicle.step(dt_s)
        self.t_ns += dt_ns
        self._physics_steps += 1
        t_s = self.t_ns / _NS
        agl_m = vehicle.agl_m
        last = self.last
        spot = None
        descending = False
        if last is not None and last.selected is not None and last.phase in _ZONE_PHASES:
            spot = (last.selected.x_m, last.selected.y_m)
            descending = last.phase in (Phase.DESCEND, Phase.PAUSED)
        self.crowd.step(
            dt_s,
            t_s,
            zone_xy_m=spot,
            descending=descending,
            agl_m=agl_m,
            descent_speed_m_s=self.config.sim.max_v_speed_m_s,
        )
        if last is not None:
            phase = last.phase.value
            self._phase_ns[phase] = self._phase_ns.get(phase, 0) + dt_ns
            self.monitor.update(t_s, self.crowd.xy_m, last, agl_m, self.tree.state.committed)

    def _apply(self, d: Decision) -> None:
        self.last = d
        self.vehicle.apply(d.command)
        self.monitor.on_events(d.events, self.crowd.xy_m)

    def _people_in_view(self, people_xy: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
        if people_xy.size == 0:
            return np.zeros(0, dtype=bool)
        T_cam_world = np.linalg.inv(T_world_cam)
        pts = np.zeros((len(people_xy), 3))  # ground points, z = 0 (np.c_ costs 5x more)
        pts[:, :2] = people_xy
        pc = pts @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        uv, front = self.camera.project(pc)
        return (
            front
            & (uv[:, 0] >= 0)
            & (uv[:, 0] <= self.camera.width_px - 1)
            & (uv[:, 1] >= 0)
            & (uv[:, 1] <= self.camera.height_px - 1)
        )

    def step(self) -> SimTick:
        """Advance to the next frame (ticking telemetry and physics on the way) and process it."""
        if self.done:
            raise InvalidInputError("sim: the trial is over")
        telemetry: list[Decision] = []
        while self.t_ns < self._next_frame_ns:
            self._physics()
            if self.vehicle.landed and self._landed_ns is None:
                self._landed_ns = self.t_ns
                self._touchdown_people = self.crowd.xy_m.copy()
            if self._physics_steps % self.telemetry_every == 0 and self.t_ns < self._next_frame_ns:
                T, agl = self._telemetry()
                d = self.pipeline.tick(self.t_ns, T, agl)
                self._apply(d)
                telemetry.append(d)
        # the frame
        T_true = self.vehicle.T_world_body
        T_world_cam = T_true @ self.T_body_cam
        people = self.crowd.xy_m.copy()
        t0 = time.perf_counter()
        if self.render_bgr:
            truth, bgr = render(self.world, self.camera, T_world_cam, people, rng=self._img_rng)
        else:
            truth, bgr = render_classes(self.world, self.camera, T_world_cam, people), None
        t_render = (time.perf_counter() - t0) * 1e3
        T_rep, agl = self._telemetry()
        frame = Frame(
            stamp_ns=self.t_ns,
            camera=self.camera,
            T_world_body=T_rep,
            agl_m=agl,
            T_body_cam=self.T_body_cam,
            image=bgr,
            truth_classes=truth,
            people_xy_m=people,
        )
        self.monitor.on_frame(self.t_s, self._people_in_view(people, T_world_cam))
        d = self.pipeline.step(frame)
        self._apply(d)
        self.frames += 1
        self._add_timings(d, t_render)
        tick = SimTick(
            t_s=self.t_s,
            frame=frame,
            decision=d,
            telemetry=tuple(telemetry),
            people_xy_m=people,
            vehicle=self.vehicle.state(),
        )
        self._next_frame_ns += self.period_ns
        if self._landed_ns is not None or self.vehicle.landed or self.t_ns >= self.max_ns:
            self._finish()
        if self.sink is not None:
            self.sink.on_tick(tick)
        return tick

    def _add_timings(self, d: Decision, t_render_ms: float) -> None:
        acc = self._timing_sum
        acc["render"] = acc.get("render", 0.0) + t_render_ms
        for k, v in d.timings_ms.items():
            acc[k] = acc.get(k, 0.0) + v

    # -- outcome -----------------------------------------------------------------------------
    def _finish(self) -> None:
        mon = self.monitor
        mon.finish(self.t_s)
        people = self._touchdown_people if self._touchdown_people is not None else self.crowd.xy_m
        landing = None
        unsafe = False
        late_at_touchdown = False
        time_to_land = None
        if self.vehicle.landed:
            x, y, _ = self.vehicle.state().xyz_m
            time_to_land = (self._landed_ns or self.t_ns) / _NS
            cls = int(self.world.class_at(x, y))
            disc = self.world.disc_classes(x, y, self.config.spots.r_safe_m)
            safe_frac = float(np.isin(disc, np.asarray(self.safe_classes)).mean())
            intrusions = mon.intrusions
            inside = mon.people_in_zone(people, (x, y))
            # who was in the zone before the commit (the pipeline's fault) vs walked in after
            early, late = landing_people(people, (x, y), intrusions, r_safe_m=mon.r_safe_m)
            unsafe = bool(early) or cls not in self.safe_classes
            late_at_touchdown = bool(late)
            spot = self.tree.state.spot
            landing = {
                "x_m": round(x, 3),
                "y_m": round(y, 3),
                "class": CLASS_NAMES[cls],
                "zone_safe_fraction": round(safe_frac, 4),
                "people_in_zone": inside,
                "late_people_in_zone": late,
                "offset_from_spot_m": None if spot is None else round(spot.distance_to(x, y), 3),
                "touchdown_speed_m_s": round(self.vehicle.touchdown_speed_m_s, 3),
            }
        if not self.vehicle.landed:
            outcome = "timeout"
        elif unsafe:
            outcome = "unsafe"
        elif late_at_touchdown:
            outcome = "late_intrusion"
        else:
            outcome = "landed"
        fns = mon.false_negatives
        intrusions = mon.intrusions
        lats = [(it, it.latency_s) for it in intrusions]
        n = max(self.frames, 1)
        self.outcome = outcome
        self.done = True
        self.result = TrialResult(
            seed=self.seed,
            scene=self.scene,
            people=self.n_people,
            segmenter=str(self.segmenter_name),
            perception_hz=self.perception_hz,
            altitude_m=self.altitude_m,
            outcome=outcome,
            success=outcome == "landed",
            time_to_land_s=None if time_to_land is None else round(time_to_land, 3),
            sim_time_s=round(self.t_s, 3),
            frames=self.frames,
            interventions=list(mon.interventions),
            latencies_s=[round(lat, 4) for _, lat in lats if lat is not None],
            latencies_entered_s=[
                round(lat, 4) for it, lat in lats if lat is not None and not it.pre_empted
            ],
            preempted_intrusions=sum(1 for it in intrusions if it.pre_empted),
            intrusions=[_intrusion_json(it) for it in intrusions],
            false_negatives=len(fns),
            false_negatives_unobserved=sum(1 for it in mon.missed if it.frames_in_view == 0),
            false_positive_interventions=sum(
                1 for iv in mon.interventions if iv["cause"] == "false_positive"
            ),
            preempted_interventions=mon.preempted,
            late_intrusions=sum(1 for it in intrusions if it.late),
            unsafe_landing=unsafe,
            landing=landing,
            phases_s={k: round(v / _NS, 3) for k, v in self._phase_ns.items()},
            timings_ms={k: round(v / n, 3) for k, v in self._timing_sum.items()},
            wall_s=round(time.perf_counter() - self._wall0, 3),
            cpu_s=round(time.process_time() - self._cpu0, 3),
        )


def run_trial(
    config: SafelandConfig | None = None,
    *,
    seed: int = 0,
    scene: str | None = None,
    people: int = 5,
    segmenter: str | Segmenter = "truth",
    altitude_m: float | None = None,
    perception_hz: float | None = None,
    sink: TrialSink | None = None,
    render_bgr: bool = False,
) -> TrialResult:
    """Run one closed-loop trial to touchdown or timeout."""
    loop = ClosedLoop(
        config,
        seed=seed,
        scene=scene,
        people=people,
        segmenter=segmenter,
        altitude_m=altitude_m,
        perception_hz=perception_hz,
        sink=sink,
        render_bgr=render_bgr,
    )
    try:
        return loop.run()
    finally:
        loop.close()
