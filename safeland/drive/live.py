"""The live loop: MAVLink telemetry + a camera -> the pipeline -> guarded commands to the vehicle.

`LiveLoop` follows the web UI's `Loop` protocol (`step()`, `submit(cmd)`, `done`), so the page can
drive it; `run_headless` drives it without a page. Three threads:

- the segmentation worker: takes the newest camera frame (older ones are dropped, never queued),
  pairs it with the telemetry of the frame's arrival (the newest pose received at or before it,
  from a short pose history kept by the link's reader thread; none within the pose timeout: the
  frame carries no pose and is not mapped) and runs the segmenter; it touches no pipeline state
  (segmentation is stateless), so it runs while the map, the tree and the recorder work on the
  frame before;
- `step()` (the caller's thread): waits for the freshest segmented frame and runs
  `LandingPipeline.step` on it (map, spots, tree, command), then records it;
- the telemetry thread: ticks the tree on every new pose (`LandingPipeline.tick`), and at 10 Hz
  when telemetry is silent, so a lost link reaches the tree at once.

The last two touch the pipeline one at a time (a lock held only for the map/tree work, never for
segmentation or recording). Perception that falls behind is never flown on blind: the tree's own
watchdog holds once the newest mapped frame is over 1 s older than the telemetry, and the camera
guard below holds when no frame arrives; a failed segmenter ends the loop (`step()` raises).

Between the tree and the link sits the edge guard (safety beyond the tree): while the link is
lost, the camera is stalled (> 1 s without a frame), the AGL is missing, or the link came back but
the selected spot has not been re-validated on fresh frames yet, any descending command becomes
HOLD. Every guard change, link event and command sent (with its ACK) is logged and recorded.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from safeland.camera.source import CameraFrame, CameraSource
from safeland.core.decision import Command, CommandKind, Decision, Event, Phase
from safeland.core.errors import InvalidInputError
from safeland.core.geometry import validate_pose
from safeland.core.pipeline import Frame, LandingPipeline
from safeland.mavlink.link import LinkEvent, LinkState, MavlinkLink
from safeland.mavlink.telemetry import Telemetry

__all__ = ["LiveLoop", "LiveStats", "LiveTick", "run_headless"]


@dataclass(frozen=True, slots=True)
class LiveTick:
    """What one `step()` yields: the frame, the decision, the link, the guard."""

    frame: Frame
    decision: Decision
    t_s: float
    link: LinkState
    #: the vehicle's fused telemetry at the frame (not `telemetry`: on the closed loop's ticks
    #: that name holds the tree's decisions on telemetry since the last frame)
    vehicle: Telemetry
    guard: tuple[str, ...] = ()
    people_xy_m: npt.NDArray[np.float64] | None = None


@dataclass(frozen=True, slots=True)
class LiveStats:
    """Figures of one live run (wall-clock; noisy on a shared machine).

    Attributes:
        frames: camera frames processed; frame_hz: their rate over the run;
            frames_dropped: frames the camera delivered that were never mapped (segmentation or
            mapping fell behind; only the newest frame is ever kept).
        telemetry_ticks: tree ticks on telemetry.
        latency_ms_p50 / p95 / max: telemetry receipt (reader thread) -> command handed to the
            link, for ticks on fresh telemetry.
        step_ms_p95: camera frame processing time (segmentation + pipeline.step), 95th
            percentile.
        link_losses: link losses seen; camera_stalls: stalls over 1 s.
        landed: touchdown seen.
        segment_ms_p50 / p95: the segmenter's time per frame (the worker thread).
        segment_cpu_ms_p50: the worker thread's CPU time per segmentation (all of the model's
            CPU with `segmentation.threads = 1`; far under segment_ms_p50: the CPU was not there).
        cpu_cores: the process's CPU time over the run / its wall time (what the machine gave it).
        frame_age_ms_p50 / p95: camera frame received -> its decision handed to the link (how old
            the perception behind a decision is).
    """

    frames: int
    frame_hz: float
    frames_dropped: int
    telemetry_ticks: int
    latency_ms_p50: float
    latency_ms_p95: float
    latency_ms_max: float
    step_ms_p95: float
    link_losses: int
    camera_stalls: int
    landed: bool
    duration_s: float
    segment_ms_p50: float = math.nan
    segment_ms_p95: float = math.nan
    segment_cpu_ms_p50: float = math.nan
    cpu_cores: float = math.nan
    frame_age_ms_p50: float = math.nan
    frame_age_ms_p95: float = math.nan

    def to_json(self) -> dict[str, Any]:
        """Plain dict."""
        return {
            k: (round(v, 3) if isinstance(v, float) else v)
            for k, v in ((f, getattr(self, f)) for f in self.__slots__)
        }


def _pct(vals: list[float], q: float) -> float:
    return float(np.percentile(vals, q)) if vals else math.nan


@dataclass
class _Guard:
    """State of the edge guard."""

    camera_stall_s: float = 1.0
    revalidate_frames: int = 3
    reasons: tuple[str, ...] = ()
    resume_needed: bool = False
    good_frames: int = 0
    stalled: bool = False
    _events: list[tuple[str, str]] = field(default_factory=list)


@dataclass(frozen=True, slots=True)
class _Segmented:
    """A camera frame, the pipeline frame made of it with the pose of its arrival (segmented
    when mappable), and the segmentation time (worker output)."""

    cf: CameraFrame
    frame: Frame
    segment_ms: float


def _mappable(frame: Frame) -> bool:
    """The pipeline will map this frame (valid pose and AGL): only then is it worth segmenting."""
    try:
        validate_pose(frame.T_world_body, frame.agl_m)
    except InvalidInputError:
        return False
    return True


class _SegmentationWorker:
    """Segments the newest camera frame in its own thread; `latest(timeout)` hands the
    freshest result to the loop. A result the loop has not taken when a newer one is ready is
    dropped (counted), so the loop never works through a backlog."""

    def __init__(self, loop: LiveLoop) -> None:
        self._loop = loop
        self._closed = False
        self._cond = threading.Condition()
        self._result: _Segmented | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.dropped = 0
        self.segment_ms: deque[float] = deque(maxlen=100_000)
        self.segment_cpu_ms: deque[float] = deque(maxlen=100_000)
        self.error: BaseException | None = None

    def start(self) -> None:
        if self._thread is None and not self._closed:
            self._thread = threading.Thread(target=self._run, name="live-segment", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop for good (a stopped loop never segments again); waits for a segmentation in
        flight up to 3 s."""
        self._closed = True
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None

    def _run(self) -> None:
        loop = self._loop
        last_seq = 0
        try:
            while not self._stop.is_set():
                cf = loop.camera.wait_frame(last_seq, 0.25)
                if cf is None:
                    continue
                if last_seq:
                    self.dropped += max(0, cf.seq - last_seq - 1)  # never segmented
                last_seq = cf.seq
                loop._last_frame_rx_s = cf.rx_s
                tel = loop._telemetry_at(cf.rx_s)
                frame = loop._frame(cf, tel)
                seg_ms = 0.0
                if frame.softmax is None and _mappable(frame):
                    t0, c0 = time.perf_counter(), time.thread_time()
                    seg = loop.pipeline.segment(frame)
                    seg_ms = (time.perf_counter() - t0) * 1e3
                    self.segment_ms.append(seg_ms)
                    self.segment_cpu_ms.append((time.thread_time() - c0) * 1e3)
                    frame = dataclasses.replace(frame, softmax=seg.probs, softmax_camera=seg.camera)
                with self._cond:
                    if self._result is not None:
                        self.dropped += 1  # segmented, but a newer one is here first
                    self._result = _Segmented(cf, frame, seg_ms)
                    self._cond.notify_all()
        except BaseException as err:  # handed to the loop thread, which raises it
            with self._cond:
                self.error = err
                self._cond.notify_all()

    def latest(self, timeout_s: float) -> _Segmented | None:
        """The newest result not taken yet (waiting up to `timeout_s`), or None."""
        with self._cond:
            if self._result is None and self.error is None:
                self._cond.wait(timeout_s)
            if self.error is not None:
                raise self.error
            r, self._result = self._result, None
            return r


class LiveLoop:
    """One live landing: link + camera + pipeline (+ recorder).

    Args:
        link: a connected `MavlinkLink`.
        camera: a started camera source.
        pipeline: the pipeline with the landing tree as its behaviour.
        recorder: a `safeland.recording.recorder.Recorder`, or None.
        exit_when_landed: `done` becomes True after touchdown.
        camera_stall_s: pause descending after this long without a frame.
        revalidate_frames: after a link loss, the selected spot must pass the zone check on this
            many fresh frames before a descent resumes.
        log: where one-line log messages go (default stderr).
    """

    def __init__(
        self,
        link: MavlinkLink,
        camera: CameraSource,
        pipeline: LandingPipeline,
        *,
        recorder: Any = None,
        exit_when_landed: bool = False,
        camera_stall_s: float = 1.0,
        revalidate_frames: int = 3,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.link = link
        self.camera = camera
        self.pipeline = pipeline
        self.recorder = recorder
        self.exit_when_landed = exit_when_landed
        self.done = False
        self.landed = False
        self._log = log or (lambda s: print(f"safeland live: {s}", file=sys.stderr, flush=True))
        self._lock = threading.Lock()
        self._guard = _Guard(camera_stall_s=camera_stall_s, revalidate_frames=revalidate_frames)
        self._ops: queue.Queue[Any] = queue.Queue()
        self._last_frame_rx_s = time.monotonic()
        self._t0 = time.monotonic()
        self._cpu0 = time.process_time()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._latencies_ms: deque[float] = deque(maxlen=100_000)
        self._step_ms: deque[float] = deque(maxlen=100_000)
        self._age_ms: deque[float] = deque(maxlen=100_000)
        self._worker = _SegmentationWorker(self)
        #: recent valid poses (the reader thread appends on each new pose), newest last
        self._poses: deque[Telemetry] = deque(maxlen=256)
        self._poses_lock = threading.Lock()
        self._pose_timeout_s = float(link.limits.telemetry_timeout_s)
        self._frames = 0
        self._tel_ticks = 0
        self._stalls = 0
        self._last_tel_rx = 0.0
        self._last_sent: dict[str, Any] | None = None
        self._last_phase: Phase | None = None
        self._recorded_phase: Phase | None = None
        self.latest_decision: Decision | None = None
        #: everything logged (link, guard, commands, tree events), newest last
        self.events: deque[dict[str, Any]] = deque(maxlen=20_000)
        link.add_listener(self._remember_pose)
        link.add_listener(self._wake.set)

    # ----------------------------------------------------------------- lifecycle

    def start(self) -> None:
        """Start the telemetry thread and the segmentation worker."""
        if self._thread is None:
            self._t0 = time.monotonic()
            self._cpu0 = time.process_time()
            self._last_frame_rx_s = self._t0
            self._thread = threading.Thread(
                target=self._telemetry_loop, name="live-telemetry", daemon=True
            )
            self._thread.start()
        self._worker.start()

    def stop(self) -> None:
        """Stop the threads (the caller closes link, camera and recorder)."""
        self._stop.set()
        self._wake.set()
        self._worker.stop()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None

    def submit(self, cmd: Any) -> None:
        """An operator command from the UI; handed to the tree on its next tick."""
        self._ops.put(cmd)

    def stats(self) -> LiveStats:
        """Figures so far."""
        lat = list(self._latencies_ms)
        dur = time.monotonic() - self._t0
        seg = list(self._worker.segment_ms)
        age = list(self._age_ms)
        return LiveStats(
            frames=self._frames,
            frame_hz=self._frames / dur if dur > 0 else 0.0,
            frames_dropped=self._worker.dropped,
            telemetry_ticks=self._tel_ticks,
            latency_ms_p50=_pct(lat, 50),
            latency_ms_p95=_pct(lat, 95),
            latency_ms_max=max(lat) if lat else math.nan,
            step_ms_p95=_pct(list(self._step_ms), 95),
            link_losses=self.link.state().losses,
            camera_stalls=self._stalls,
            landed=self.landed,
            duration_s=dur,
            segment_ms_p50=_pct(seg, 50),
            segment_ms_p95=_pct(seg, 95),
            segment_cpu_ms_p50=_pct(list(self._worker.segment_cpu_ms), 50),
            cpu_cores=(time.process_time() - self._cpu0) / dur if dur > 0 else math.nan,
            frame_age_ms_p50=_pct(age, 50),
            frame_age_ms_p95=_pct(age, 95),
        )

    # ----------------------------------------------------------------- the camera step

    def step(self, timeout_s: float = 0.25) -> LiveTick | None:
        """Wait for the freshest segmented frame (up to `timeout_s`) and process it; None on a
        stall. Segmentation runs in the worker (started by `start()`, or here on first use; never
        again after `stop()`).

        Raises:
            Exception: whatever the segmenter raised in the worker.
        """
        self._worker.start()
        got = self._worker.latest(timeout_s)
        if got is None:
            return None
        cf, frame, seg_ms = got.cf, got.frame, got.segment_ms
        t0 = time.perf_counter()
        with self._lock:
            self._deliver_ops()
            decision = self.pipeline.step(frame)
            decision.timings_ms["segment"] = seg_ms
            self._step_ms.append((time.perf_counter() - t0) * 1e3 + seg_ms)
            self._frames += 1
            # the frame was mapped with the pose of its arrival; the guard and the command go by
            # where the vehicle is now (a carrot from an old pose would lead it by that much)
            tel = self.link.telemetry()
            link_state = self.link.state()
            self._update_guard(decision, tel, link_state, perceived=decision.perceived)
            self._act(decision, tel, link_state)
            self._age_ms.append((time.monotonic() - cf.rx_s) * 1e3)
        self._record_frame(frame, decision, cf)  # JPEG encoding outside the lock
        return LiveTick(
            frame,
            decision,
            time.monotonic() - self._t0,
            link_state,
            tel,
            self._guard.reasons,
            cf.people_xy_m,
        )

    def _remember_pose(self) -> None:
        """Reader thread, on each new valid pose: keep the snapshot for `_telemetry_at`."""
        tel = self.link.telemetry()
        if tel.T_world_body is not None:
            with self._poses_lock:
                if not self._poses or tel.pose_rx_s > self._poses[-1].pose_rx_s:
                    self._poses.append(tel)

    def _telemetry_at(self, rx_s: float) -> Telemetry:
        """The telemetry when a frame arrived (monotonic `rx_s`): the newest pose received at or
        before it. A pose received after the frame is where the vehicle went next, not where the
        camera was; no pose within the pose timeout before the frame: no pose (not mapped)."""
        now = self.link.telemetry()
        if now.T_world_body is None or now.pose_rx_s <= rx_s:
            return now
        with self._poses_lock:
            poses = list(self._poses)
        for tel in reversed(poses):
            if tel.pose_rx_s <= rx_s:
                if rx_s - tel.pose_rx_s <= self._pose_timeout_s:
                    return tel
                break
        return Telemetry(landed_state=now.landed_state)

    def _frame(self, cf: CameraFrame, tel: Telemetry) -> Frame:
        T = cf.T_world_body if cf.T_world_body is not None else tel.T_world_body
        agl = cf.agl_m if cf.agl_m is not None else tel.agl_m
        nan_T = np.full((4, 4), np.nan)
        body_cam = getattr(self.camera, "T_body_cam", None)
        extra: dict[str, Any] = {}
        if body_cam is not None:
            extra["T_body_cam"] = body_cam
        return Frame(
            stamp_ns=cf.stamp_ns,
            camera=cf.camera,
            T_world_body=T if T is not None else nan_T,
            agl_m=float(agl) if agl is not None else math.nan,
            image=cf.image,
            truth_classes=cf.truth_classes,
            people_xy_m=cf.people_xy_m,
            **extra,
        )

    # ----------------------------------------------------------------- the telemetry thread

    def _telemetry_loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(0.1)
            self._wake.clear()
            if self._stop.is_set():
                return
            tel = self.link.telemetry()
            fresh = tel.T_world_body is not None and tel.pose_rx_s > self._last_tel_rx
            with self._lock:
                self._deliver_ops()
                stamp = tel.stamp_ns if fresh else time.time_ns()
                decision = self.pipeline.tick(
                    stamp, tel.T_world_body, tel.agl_m if tel.T_world_body is not None else None
                )
                self._tel_ticks += 1
                link_state = self.link.state()
                self._update_guard(decision, tel, link_state, perceived=False)
                self._act(decision, tel, link_state)
                if fresh:
                    self._last_tel_rx = tel.pose_rx_s
                    self._latencies_ms.append((time.monotonic() - tel.pose_rx_s) * 1e3)
                self._record_tick(decision, tel)

    # ----------------------------------------------------------------- guard and act

    def _deliver_ops(self) -> None:
        submit = getattr(self.pipeline.behavior, "submit", None)
        while True:
            try:
                op = self._ops.get_nowait()
            except queue.Empty:
                return
            if submit is not None:
                submit(op)

    def _update_guard(
        self, decision: Decision, tel: Telemetry, link: LinkState, *, perceived: bool
    ) -> None:
        g = self._guard
        now = time.monotonic()
        reasons: list[str] = []
        if not link.connected:
            reasons.append(f"link {link.status}")  # the link's own event says why
            if link.status == "lost" and not g.resume_needed:
                g.resume_needed, g.good_frames = True, 0
        stalled = now - self._last_frame_rx_s > g.camera_stall_s
        if stalled:
            reasons.append(f"camera stalled (no frame for over {g.camera_stall_s:g} s)")
            if not g.stalled:
                self._stalls += 1
        g.stalled = stalled
        if tel.agl_m is None:
            reasons.append("no height above ground")
        if g.resume_needed and link.connected:
            if perceived:
                sel = decision.selected
                ok = False
                if sel is not None:
                    zc = self.pipeline.check_zone(sel.x_m, sel.y_m)
                    ok = zc.in_map and not zc.has_unsafe and not zc.has_dynamic
                g.good_frames = g.good_frames + 1 if ok else 0
                if g.good_frames >= g.revalidate_frames:
                    g.resume_needed = False
                    self._note(
                        decision.stamp_ns,
                        "link",
                        "resume",
                        f"spot re-validated on {g.good_frames} fresh frames after the "
                        "link loss: descent allowed again",
                    )
            if g.resume_needed:
                reasons.append("re-validating the spot after the link loss")
        new = tuple(reasons)
        if new != g.reasons:
            if new:
                self._note(decision.stamp_ns, "guard", "hold", "descent paused: " + "; ".join(new))
            else:
                self._note(decision.stamp_ns, "guard", "clear", "guard clear")
            g.reasons = new

    def _guarded(self, cmd: Command, tel: Telemetry) -> Command:
        if not self._guard.reasons:
            return cmd
        xyz = tel.xyz_m
        descending = cmd.kind is CommandKind.LAND or (
            cmd.kind is CommandKind.SETPOINT and (xyz is None or cmd.z_m < xyz[2] - 0.3)
        )
        if self.link.land_committed:
            return cmd  # a committed landing is the autopilot's now
        return Command(CommandKind.HOLD) if descending else cmd

    def _act(self, decision: Decision, tel: Telemetry, link: LinkState) -> None:
        cmd = self._guarded(decision.command, tel)
        self.link.command(cmd, tel.xyz_m, tel.velocity_enu_m_s)
        sent = cmd.to_json()
        if cmd.kind is not CommandKind.NONE and sent != self._last_sent:
            if self._last_sent is None or sent["kind"] != self._last_sent["kind"]:
                self._note(
                    decision.stamp_ns,
                    "command",
                    cmd.kind.value,
                    f"command {cmd.kind.value}",
                    command=sent,
                )
            self._last_sent = sent
        for ev in decision.events:
            self._record_event(ev)
            self._log(f"{ev.kind}: {ev.reason}")
        if decision.phase != self._last_phase:
            self._log(f"phase {decision.phase.value}")
            self._last_phase = decision.phase
        for le in self.link.drain_events():
            self._on_link_event(le)
        self.latest_decision = decision
        if not self.landed and (
            decision.phase is Phase.LANDED
            or (tel.landed_state == "on_ground" and self.link.land_committed)
            or (self.link.land_committed and not link.armed and link.status != "connecting")
        ):
            self.landed = True
            self._note(decision.stamp_ns, "vehicle", "landed", "touchdown")
            if self.exit_when_landed:
                self.done = True

    def _on_link_event(self, le: LinkEvent) -> None:
        quiet = le.kind == "ack" and str(le.data.get("ack", {}).get("label", "")).startswith("rate")
        if not quiet:
            self._log(f"link {le.kind}: {le.reason}")
        self.events.append({"source": "link", **le.to_json()})
        rec = self.recorder
        if rec is not None:
            rec.write_link_event(le.stamp_ns, le.kind, reason=le.reason, **le.data)

    def _note(self, stamp_ns: int, source: str, kind: str, reason: str, **data: Any) -> None:
        self._log(reason)
        self.events.append(
            {"source": source, "kind": kind, "reason": reason, "stamp_ns": stamp_ns, **data}
        )
        rec = self.recorder
        if rec is None:
            return
        if source == "link" or source == "guard":
            rec.write_link_event(stamp_ns, kind, reason=reason, source=source, **data)
        else:
            rec.write_event(
                Event(
                    stamp_ns,
                    source if source != "vehicle" else kind,
                    reason,
                    {"what": kind, **data},
                )
            )

    # ----------------------------------------------------------------- recording

    def _record_event(self, ev: Event) -> None:
        # the recorder writes the tree's events with their decision (write_decision)
        self.events.append({"source": "tree", **ev.to_json()})

    def _record_frame(self, frame: Frame, decision: Decision, cf: CameraFrame) -> None:
        rec = self.recorder
        if rec is None:
            return
        if np.all(np.isfinite(frame.T_world_body)):
            rec.write_frame(frame)
        if cf.people_xy_m is not None:
            rec.write_people(frame.stamp_ns, cf.people_xy_m)
        rec.write_decision(decision)

    def _record_tick(self, decision: Decision, tel: Telemetry) -> None:
        rec = self.recorder
        if rec is None:
            return
        if tel.T_world_body is not None:
            rec.write_pose(decision.stamp_ns, tel.T_world_body)
        if tel.agl_m is not None:
            rec.write_agl(decision.stamp_ns, tel.agl_m)
        if decision.events or decision.phase != self._recorded_phase:
            rec.write_decision(decision)  # state, events, setpoint of telemetry ticks that matter
            self._recorded_phase = decision.phase


def run_headless(
    loop: LiveLoop,
    *,
    stop: threading.Event | None = None,
    max_s: float | None = None,
) -> LiveStats:
    """Step the loop until done (landed with exit_when_landed), `stop`, or `max_s`."""
    stop = stop or threading.Event()
    loop.start()
    t_end = math.inf if max_s is None else time.monotonic() + max_s
    try:
        while not loop.done and not stop.is_set() and time.monotonic() < t_end:
            loop.step(timeout_s=0.25)
    finally:
        loop.stop()
    return loop.stats()
