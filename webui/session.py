"""The session: owns source, pipeline, vehicle and recorder, and runs them in its own thread.

The page never touches the pipeline. Its callbacks put requests into `Session.commands` (one
queue); the session thread drains the queue between frames, steps the loop at the perception
rate and publishes an immutable `Snapshot`. Drawing waits on `wait_new()` and always takes the
latest snapshot, so a slow page skips snapshots and never slows the pipeline.
"""

from __future__ import annotations

import contextlib
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from safeland.core.config import SafelandConfig
from safeland.core.decision import Decision, Event, Phase
from safeland.core.errors import SafelandError
from safeland.core.events import INTERVENTION_KINDS, DecisionScorer, intrusion_json
from safeland.core.pipeline import Frame
from webui.gate import OperatorGate
from webui.operator_cmds import OperatorCommand, SelectSpot
from webui.snapshot import LogLine, Snapshot

__all__ = [
    "INTERVENTION_KINDS",
    "DemoSettings",
    "Loop",
    "NewLanding",
    "OperatorRequest",
    "Session",
    "SnapshotSource",
    "Tick",
    "UnlockEvent",
    "snapshot_from_tick",
]


class Tick(Protocol):
    """What one loop step yields (ClosedLoop's SimTick, the stand-in's tick)."""

    @property
    def frame(self) -> Frame: ...
    @property
    def decision(self) -> Decision: ...
    @property
    def t_s(self) -> float: ...


class Loop(Protocol):
    """A closed loop the session steps: `safeland.sim.trial.ClosedLoop`, a live loop."""

    @property
    def done(self) -> bool: ...

    def step(self) -> Any: ...
    def submit(self, cmd: Any) -> None: ...


class Recorder(Protocol):
    """The part of `safeland.recording.recorder.Recorder` the session uses."""

    def write_operator_command(self, *args: Any, **kwargs: Any) -> None: ...
    def close(self) -> None: ...


class SnapshotSource(Protocol):
    """What the page draws from: a session (demo, live) or a replay."""

    mode: str
    commands: queue.Queue[Any]

    def latest(self) -> Snapshot | None: ...
    def wait_new(self, after_seq: int, timeout_s: float) -> Snapshot | None: ...


@dataclass(frozen=True, slots=True)
class DemoSettings:
    """What a new demo landing is made of."""

    seed: int = 0
    scene: str = "park"
    people: int = 3
    segmenter: str = "truth"


@dataclass(frozen=True, slots=True)
class NewLanding:
    """Request: start a new landing with these settings."""

    settings: DemoSettings
    client_id: int = -1


@dataclass(frozen=True, slots=True)
class OperatorRequest:
    """Request from a browser client; the session checks the client against the gate."""

    client_id: int
    command: OperatorCommand


@dataclass(frozen=True, slots=True)
class UnlockEvent:
    """Request: log an unlock attempt (the gate already decided); `alert` for repeated failures
    goes to every viewer's event log and the recording."""

    client_id: int
    ok: bool
    reason: str
    alert: str = ""
    address: str = ""


class _IntrusionClock(DecisionScorer):
    """The page's intrusions and response latencies (ms): `safeland.core.events.DecisionScorer`,
    the campaign's, `process`'s and `report`'s rule, fed with each tick."""

    def __init__(self, r_safe_m: float) -> None:
        super().__init__(r_safe_m=r_safe_m)

    def latencies_ms(self) -> tuple[float, ...]:
        """Latencies of the answered intrusions so far (pre-empted ones 0), ms."""
        return tuple(v * 1e3 for v in self.latencies_s())

    def latency_ms_for(self, stamp_ns: int, kind: str) -> float | None:
        """The latency of the first intrusion an intervention answered (None: none yet), ms."""
        v = self.latency_s_for(stamp_ns, kind)
        return None if v is None else v * 1e3

    def update(
        self,
        t_s: float,
        decision: Decision,
        people_xy_m: npt.NDArray[np.float64] | None,
        events: tuple[Event, ...] | None = None,
        *,
        frame: Frame | None = None,
        telemetry: tuple[Decision, ...] = (),
    ) -> float | None:
        """Score one tick (`t_s` unused: the stamps are the clock); a latency (ms) it settled."""
        del t_s
        lat = self.step(
            decision,
            people_xy_m,
            events=decision.events if events is None and not telemetry else events,
            telemetry=telemetry,
            camera=None if frame is None else frame.camera,
            T_world_cam=None if frame is None else frame.T_world_cam,
            agl_m=math.nan if frame is None else float(frame.agl_m),
        )
        return None if lat is None else lat * 1e3


class _RateMeter:
    """Rate from the intervals between calls (exponential moving average)."""

    def __init__(self) -> None:
        self._last: float | None = None
        self._dt: float | None = None

    def tick(self) -> float:
        now = time.perf_counter()
        if self._last is not None:
            dt = now - self._last
            self._dt = dt if self._dt is None else 0.9 * self._dt + 0.1 * dt
        self._last = now
        return 1.0 / self._dt if self._dt else 0.0


def snapshot_from_tick(
    tick: Any,
    *,
    seq: int,
    mode: str,
    trajectory: npt.NDArray[np.float64],
    log: tuple[LogLine, ...],
    interventions: tuple[tuple[float, str, str, float | None], ...],
    latencies_ms: tuple[float, ...],
    rates_hz: dict[str, float],
    r_safe_m: float,
    done: bool = False,
    outcome: str | None = None,
    extra: dict[str, Any] | None = None,
) -> Snapshot:
    """Build the page's snapshot of one tick (copies what the loop may still mutate)."""
    frame: Frame = tick.frame
    d: Decision = tick.decision
    snap = d.snapshot
    image_rgb = None
    if frame.image is not None:
        image_rgb = np.ascontiguousarray(np.asarray(frame.image)[:, :, ::-1])
    people = getattr(tick, "people_xy_m", None)
    if people is None:
        people = frame.people_xy_m
    T_world_body = np.array(frame.T_world_body, dtype=np.float64)
    return Snapshot(
        seq=seq,
        mode=mode,
        wall_ns=time.time_ns(),
        t_s=float(tick.t_s),
        stamp_ns=d.stamp_ns,
        phase=d.phase,
        tree_status=d.tree_status,
        map_classes=None if snap is None else snap.classes.copy(),
        map_origin_xy_m=(0.0, 0.0) if snap is None else snap.origin_xy_m,
        map_cell_m=0.25 if snap is None else snap.cell_m,
        z_ground_m=(float(T_world_body[2, 3]) - frame.agl_m) if snap is None else snap.z_ground_m,
        candidates=d.candidates,
        selected=d.selected,
        history=d.history,
        T_world_body=T_world_body,
        T_world_cam=np.array(frame.T_world_cam, dtype=np.float64),
        camera=frame.camera,
        image_rgb=image_rgb,
        seg_classes=None if d.seg_classes is None else d.seg_classes.copy(),
        trajectory_xyz_m=trajectory,
        command=d.command,
        people_xy_m=None if people is None else np.array(people, dtype=np.float64),
        events=tuple(getattr(tick, "events", None) or d.events),
        log=log,
        interventions=interventions,
        latencies_ms=latencies_ms,
        timings_ms=dict(d.timings_ms),
        rates_hz=rates_hz,
        r_safe_m=r_safe_m,
        done=done,
        outcome=outcome,
        extra=extra or {},
    )


def _event_from_dict(e: dict[str, Any]) -> Event:
    """An Event from a live loop's event record (source, kind, reason, stamp_ns, data...)."""
    rest = {k: v for k, v in e.items() if k not in ("stamp_ns", "kind", "reason")}
    return Event(
        int(e.get("stamp_ns", 0) or 0), str(e.get("kind", "")), str(e.get("reason", "")), rest
    )


def _event_text(e: Event) -> str:
    return f"{e.kind}: {e.reason}" if e.reason else e.kind


class Session:
    """Runs one closed loop (demo or live) in its own thread at the perception rate.

    Args:
        make_loop: builds a loop for a set of demo settings.
        settings: the first landing's settings.
        config: the effective configuration (r_safe for the rings).
        gate: the operator PIN gate; every operator request is checked against it here.
        perception_hz: frames per second of wall-clock time.
        recorder_factory: called with the landing number (0, 1, ...), returns a recorder or
            None; every tick, operator command and refusal of that landing is written to it.
        mode: "demo" or "live".
        paced: sleep to the perception rate between steps (demo); a live loop's `step()` waits
            for the next camera frame itself, so live runs unpaced.
        record_ticks: write every tick to the recorder; False when the loop records its own
            frames (live) and the session adds operator commands and refusals only, leaving the
            recorder to its owner to close.
        camera_every: for loops with a `render_bgr` switch (the simulator): given a landing's
            settings, render the camera image on every n-th frame only (1: every frame). The
            demo uses it when nothing but the camera panel looks at the image (no recording, a
            truth-based segmenter); whatever records or segments the image gets every frame.
    """

    def __init__(
        self,
        make_loop: Callable[[DemoSettings], Loop],
        settings: DemoSettings,
        *,
        config: SafelandConfig,
        gate: OperatorGate,
        perception_hz: float = 10.0,
        recorder_factory: Callable[[int], Any] | None = None,
        mode: str = "demo",
        paced: bool = True,
        record_ticks: bool = True,
        log_size: int = 200,
        trajectory_size: int = 600,
        camera_every: Callable[[DemoSettings], int] | None = None,
    ) -> None:
        if not (math.isfinite(perception_hz) and perception_hz > 0):
            raise ValueError("perception_hz must be positive")
        self.mode = mode
        self.paced = paced
        self.record_ticks = record_ticks
        self.config = config
        self.gate = gate
        self.settings = settings
        self.period_s = 1.0 / perception_hz
        self._recorder_factory = recorder_factory
        self._landing = 0
        self.recorder: Any = None
        #: recordings written so far (one per landing)
        self.recordings: list[Any] = []
        self.commands: queue.Queue[Any] = queue.Queue()
        self._make_loop = make_loop
        self._loop: Loop | None = None
        self._cond = threading.Condition()
        self._latest: Snapshot | None = None
        self._seq = 0
        self._log: deque[LogLine] = deque(maxlen=log_size)
        self._traj: deque[tuple[float, float, float]] = deque(maxlen=trajectory_size)
        #: (t_s, kind, reason, stamp_ns) of the interventions shown
        self._interventions: deque[tuple[float, str, str, int]] = deque(maxlen=50)
        self._clock = _IntrusionClock(config.spots.r_safe_m)
        self._rate = _RateMeter()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t_s = 0.0
        self._last_live_event: Any = None
        self._error: str | None = None
        self.operator_log: list[LogLine] = []
        #: wall-clock duration of each loop step, seconds (for the pipeline-rate figure)
        self.step_wall_s: deque[float] = deque(maxlen=2000)
        self.step_times: deque[float] = deque(maxlen=2000)
        self._camera_every = camera_every
        self._landing_frames = 0

    # -- lifecycle ----------------------------------------------------------------------------
    def _open_recorder(self) -> None:
        self._close_recorder()
        if self._recorder_factory is not None:
            self.recorder = self._recorder_factory(self._landing)
            self.recordings.append(getattr(self.recorder, "path", None))

    def _close_recorder(self) -> None:
        if self.recorder is not None and not self.record_ticks:
            self.recorder = None  # not ours: its owner closes it
        if self.recorder is not None:
            try:
                self.recorder.close()
            except SafelandError as err:
                self._log_line("error", f"recorder: {err}")
            self.recorder = None

    def start(self) -> None:
        """Build the first loop and start the session thread."""
        self._loop = self._make_loop(self.settings)
        self._open_recorder()
        self._thread = threading.Thread(target=self._run, name="safeland-session", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and close the recorder."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._close_recorder()

    # -- what the page reads ------------------------------------------------------------------
    def latest(self) -> Snapshot | None:
        """The latest snapshot (None before the first frame)."""
        with self._cond:
            return self._latest

    def wait_new(self, after_seq: int, timeout_s: float) -> Snapshot | None:
        """Block until a snapshot newer than `after_seq` exists (or timeout); return the latest."""
        with self._cond:
            self._cond.wait_for(
                lambda: self._latest is not None and self._latest.seq != after_seq, timeout_s
            )
            return self._latest

    @property
    def loop(self) -> Loop | None:
        """The current loop (for tests and the live wiring; the page must not mutate it)."""
        return self._loop

    # -- the thread ---------------------------------------------------------------------------
    def _log_line(self, kind: str, text: str, **data: Any) -> LogLine:
        line = LogLine(time.time_ns(), self._t_s, kind, text, dict(data))
        self._log.append(line)
        return line

    def _handle(self, req: Any) -> None:
        if isinstance(req, OperatorRequest):
            cmd = req.command
            name = type(cmd).__name__
            if not self.gate.is_unlocked(req.client_id):
                line = self._log_line(
                    "refused",
                    f"refused {name} from client {req.client_id}: not unlocked",
                    client=req.client_id,
                    command=name,
                )
                self.operator_log.append(line)
                self._record_operator(req.client_id, cmd, accepted=False)
                return
            if self._loop is None or self._loop.done:
                line = self._log_line(
                    "ignored",
                    f"{name} from client {req.client_id}: the flight is over",
                    client=req.client_id,
                    command=name,
                )
                self.operator_log.append(line)
                return
            stamp_ns = int(round(self._t_s * 1e9))
            with contextlib.suppress(TypeError, ValueError):
                cmd = replace(cmd, stamp_ns=stamp_ns)  # type: ignore[type-var]
            self._loop.submit(cmd)
            text = f"operator {name} from client {req.client_id}"
            if isinstance(cmd, SelectSpot):
                text += f" at ({cmd.x_m:.1f}, {cmd.y_m:.1f}) m"
            line = self._log_line("operator", text, client=req.client_id, command=name)
            self.operator_log.append(line)
            self._record_operator(req.client_id, cmd, accepted=True)
        elif isinstance(req, UnlockEvent):
            kind = "unlock" if req.ok else "unlock_failed"
            line = self._log_line(
                kind, f"client {req.client_id}: {req.reason}", client=req.client_id
            )
            self.operator_log.append(line)
            if req.alert:
                self._alert(req)
        elif isinstance(req, NewLanding):
            # a browser (client id >= 0) must have unlocked; -1 is this process (tools, tests)
            if (
                req.client_id >= 0
                and self.gate.enabled
                and not self.gate.is_unlocked(req.client_id)
            ):
                line = self._log_line(
                    "refused",
                    f"refused NewLanding from client {req.client_id}: not unlocked",
                    client=req.client_id,
                    command="NewLanding",
                )
                self.operator_log.append(line)
                return
            self.settings = req.settings
            self._new_landing()

    def _alert(self, req: UnlockEvent) -> None:
        """Repeated wrong PINs: a line in the shared event log and an "alert" event recorded."""
        text = f"ALERT: {req.alert}"
        line = self._log_line("alert", text, client=req.client_id, address=req.address)
        self.operator_log.append(line)
        if self.recorder is None:
            return
        data = {"client": str(req.client_id), "address": req.address}
        try:
            self.recorder.write_event(Event(int(round(self._t_s * 1e9)), "alert", text, data))
        except SafelandError as err:
            self._log_line("error", f"recorder: {err}")

    def _record_operator(self, client_id: int, cmd: Any, *, accepted: bool) -> None:
        rec = self.recorder
        if rec is None:
            return
        extra: dict[str, Any] = {"accepted": accepted}
        if hasattr(cmd, "x_m"):
            extra.update(x_m=float(cmd.x_m), y_m=float(cmd.y_m))
        try:
            rec.write_operator_command(
                int(round(self._t_s * 1e9)),
                type(cmd).__name__,
                client=str(client_id),
                reason="accepted" if accepted else "refused: client has not unlocked",
                **extra,
            )
        except SafelandError as err:
            self._log_line("error", f"recorder: {err}")

    def _record_tick(self, tick: Any) -> None:
        if self.recorder is None or not self.record_ticks:
            return
        try:
            self.recorder.on_tick(tick)
        except SafelandError as err:
            self._log_line("error", f"recorder stopped: {err}")
            self._close_recorder()

    def _new_landing(self) -> None:
        try:
            self._loop = self._make_loop(self.settings)
        except SafelandError as err:
            self._log_line("error", f"new landing: {err}")
            return
        self._landing += 1
        try:
            self._open_recorder()
        except SafelandError as err:
            self._log_line("error", f"recorder: {err}")
        self._landing_frames = 0
        self._traj.clear()
        self._interventions.clear()
        self._clock = _IntrusionClock(self.config.spots.r_safe_m)
        self._error = None
        s = self.settings
        self._log_line(
            "new_landing",
            f"new landing: seed {s.seed}, scene {s.scene}, {s.people} people, {s.segmenter}",
        )

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            handled = False
            while True:
                try:
                    req = self.commands.get_nowait()
                except queue.Empty:
                    break
                self._handle(req)
                handled = True
            seq = self._seq
            loop = self._loop
            if loop is not None and not loop.done and self._error is None:
                self._pace_camera(loop)
                t0 = time.perf_counter()
                try:
                    tick = loop.step()
                except SafelandError as err:
                    self._error = str(err)
                    self._log_line("error", f"loop stopped: {err}")
                else:
                    if tick is not None:  # a live source may have nothing new this period
                        self._landing_frames += 1
                        self.step_wall_s.append(time.perf_counter() - t0)
                        self.step_times.append(time.monotonic())
                        self._record_tick(tick)
                        self._publish(tick, loop)
            if handled and self._seq == seq:
                self._publish_log()
            if not self.paced:
                if loop is None or loop.done or self._error is not None:
                    self._stop.wait(self.period_s)  # nothing to step: do not spin
                continue
            next_t += self.period_s
            delay = next_t - time.monotonic()
            if delay < -self.period_s:  # fell behind: do not burst to catch up
                next_t = time.monotonic()
                delay = 0.0
            self._stop.wait(max(0.0, delay))

    def _publish_log(self) -> None:
        """The latest snapshot again with the current log: lines logged while no frame comes to
        carry them (the flight over, a silent live camera), an alert among them, still reach
        every viewer's event log."""
        with self._cond:
            if self._latest is None:
                return
            self._seq += 1
            self._latest = replace(self._latest, seq=self._seq, log=tuple(self._log))
            self._cond.notify_all()

    def _pace_camera(self, loop: Loop) -> None:
        """Switch the simulator's RGB render for the next frame (see `camera_every`)."""
        if self._camera_every is None or not hasattr(loop, "render_bgr"):
            return
        every = 1 if self.recorder is not None else max(1, int(self._camera_every(self.settings)))
        loop.render_bgr = self._landing_frames % every == 0  # type: ignore[attr-defined]

    def _new_live_events(self, live: list[Any] | deque[Any]) -> list[dict[str, Any]]:
        """Records appended since the last call (by identity: a bounded deque drops old ones)."""
        snap = list(live)  # one C-level copy under the GIL; the loop's threads keep appending
        last = self._last_live_event
        new: list[dict[str, Any]] = []
        for e in reversed(snap):
            if e is last:
                break
            new.append(e)
        if snap:
            self._last_live_event = snap[-1]
        return [e for e in reversed(new) if isinstance(e, dict)]

    def _publish(self, tick: Any, loop: Loop) -> None:
        self._t_s = float(tick.t_s)
        d: Decision = tick.decision
        x, y, z = tick.frame.xyz_m
        self._traj.append((x, y, z))
        people = getattr(tick, "people_xy_m", None)
        # ClosedLoop's tick also carries the events of the telemetry ticks since the last frame
        events: tuple[Event, ...] = tuple(getattr(tick, "events", None) or d.events)
        live_events = getattr(loop, "events", None)
        if isinstance(live_events, (list, deque)):  # a live loop logs every event it sees
            events = tuple(_event_from_dict(e) for e in self._new_live_events(live_events))
        # the closed loop's tick carries the decisions of the telemetry ticks since the last
        # frame; a live tick has none (its ticks' events are in the loop's event log above)
        self._clock.update(
            self._t_s,
            d,
            people,
            events,
            frame=tick.frame,
            telemetry=tuple(getattr(tick, "telemetry", ())),
        )
        for e in events:
            self._log_line(e.kind, _event_text(e), **{k: v for k, v in e.data.items()})
            if e.kind in INTERVENTION_KINDS:
                self._interventions.append((self._t_s, e.kind, e.reason, e.stamp_ns))
        if loop.done:
            self._log_line("done", f"flight over: {getattr(loop, 'outcome', None)}")
        self._seq += 1
        snap = snapshot_from_tick(
            tick,
            seq=self._seq,
            mode=self.mode,
            trajectory=np.array(self._traj, dtype=np.float64),
            log=tuple(self._log),
            interventions=tuple(
                (t, kind, reason, self._clock.latency_ms_for(stamp_ns, kind))
                for t, kind, reason, stamp_ns in self._interventions
            ),
            latencies_ms=self._clock.latencies_ms(),
            rates_hz={"pipeline": self._rate.tick()},
            r_safe_m=self.config.spots.r_safe_m,
            done=bool(loop.done),
            outcome=getattr(loop, "outcome", None),
            extra={
                "settings": self.settings,
                "error": self._error,
                "intrusions": tuple(intrusion_json(it) for it in self._clock.intrusions),
            },
        )
        with self._cond:
            self._latest = snap
            self._cond.notify_all()

    # -- helpers for the page -----------------------------------------------------------------
    def phase(self) -> Phase | None:
        """The latest phase (None before the first frame)."""
        s = self.latest()
        return None if s is None else s.phase
