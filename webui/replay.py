"""`safeland replay FLIGHT`: review a recording on the ground-station page.

The flight is run through the pipeline once at load (progress on stderr), by the same offline loop
as `safeland process` (`safeland.drive.offline.OfflineLoop`), and each frame's result is kept
compactly (class maps zlib-compressed, camera as JPEG), so seeking is instant. A re-run
with other parameters (alpha, r_safe, safe classes) runs in the background and the timeline lists
the frames where its decisions differ. A replay executes nothing. With an autopilot log of the
same flight (`--autopilot-log`), its modes and events run beside the pipeline's decisions on the
same timeline (`webui.autopilot_panel`).
"""

from __future__ import annotations

import queue
import threading
import time
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import numpy.typing as npt
import viser

from safeland.core.camera import PinholeCamera
from safeland.core.classes import CLASS_NAMES
from safeland.core.config import SafelandConfig
from safeland.core.decision import Command, Decision, Event, Phase
from safeland.core.errors import SafelandError
from safeland.core.pipeline import Frame
from safeland.core.spots import HistoryEntry, LandingSpot
from safeland.drive.offline import OfflineLoop, recording_pipeline
from safeland.recording.reader import Flight, open_flight
from webui.scene import ring_segments
from webui.session import INTERVENTION_KINDS, _IntrusionClock
from webui.snapshot import LogLine, Snapshot

if TYPE_CHECKING:
    from webui.autopilot_panel import AutopilotView

__all__ = [
    "ReplayApp",
    "ReplayControls",
    "ReplayFrame",
    "ReplaySession",
    "build_replay",
    "decisions_differ",
    "run_flight",
]

SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)


@dataclass(frozen=True, slots=True)
class ReplayFrame:
    """One processed frame of a recording, kept compact for seeking."""

    t_s: float
    stamp_ns: int
    phase: Phase
    tree_status: tuple[tuple[str, str], ...]
    map_z: bytes | None
    map_shape: tuple[int, int]
    map_origin_xy_m: tuple[float, float]
    map_cell_m: float
    z_ground_m: float
    candidates: tuple[LandingSpot, ...]
    selected: LandingSpot | None
    history: tuple[HistoryEntry, ...]
    T_world_body: npt.NDArray[np.float64]
    T_world_cam: npt.NDArray[np.float64]
    camera: PinholeCamera
    image_jpeg: bytes | None
    seg_z: bytes | None
    seg_shape: tuple[int, int]
    command: Command
    people_xy_m: npt.NDArray[np.float64] | None
    events: tuple[Event, ...]
    timings_ms: dict[str, float]
    latency_ms: float | None = None

    def map_classes(self) -> npt.NDArray[np.uint8] | None:
        """The filtered class map (decompressed)."""
        if self.map_z is None:
            return None
        return np.frombuffer(zlib.decompress(self.map_z), dtype=np.uint8).reshape(self.map_shape)

    def seg_classes(self) -> npt.NDArray[np.uint8] | None:
        """The frame's raw segmentation classes (decompressed)."""
        if self.seg_z is None:
            return None
        return np.frombuffer(zlib.decompress(self.seg_z), dtype=np.uint8).reshape(self.seg_shape)

    def image_rgb(self) -> npt.NDArray[np.uint8] | None:
        """The camera thumbnail (RGB)."""
        if self.image_jpeg is None:
            return None
        bgr = cv2.imdecode(np.frombuffer(self.image_jpeg, dtype=np.uint8), cv2.IMREAD_COLOR)
        return None if bgr is None else np.ascontiguousarray(bgr[:, :, ::-1])


def _compact(frame: Frame, d: Decision, t_s: float, latency_ms: float | None) -> ReplayFrame:
    snap = d.snapshot
    image_jpeg = None
    if frame.image is not None:
        img = np.asarray(frame.image)
        h, w = img.shape[:2]
        small = cv2.resize(
            img, (320, max(1, int(round(h * 320 / w)))), interpolation=cv2.INTER_AREA
        )
        ok, buf = cv2.imencode(".jpg", small, [int(cv2.IMWRITE_JPEG_QUALITY), 80])
        image_jpeg = buf.tobytes() if ok else None
    z_ground = float(np.asarray(frame.T_world_body)[2, 3]) - frame.agl_m
    return ReplayFrame(
        t_s=t_s,
        stamp_ns=d.stamp_ns,
        phase=d.phase,
        tree_status=d.tree_status,
        map_z=None if snap is None else zlib.compress(snap.classes.tobytes(), 1),
        map_shape=(0, 0) if snap is None else snap.classes.shape,
        map_origin_xy_m=(0.0, 0.0) if snap is None else snap.origin_xy_m,
        map_cell_m=0.25 if snap is None else snap.cell_m,
        z_ground_m=z_ground if snap is None else snap.z_ground_m,
        candidates=d.candidates,
        selected=d.selected,
        history=d.history,
        T_world_body=np.array(frame.T_world_body, dtype=np.float64),
        T_world_cam=np.array(frame.T_world_cam, dtype=np.float64),
        camera=frame.camera,
        image_jpeg=image_jpeg,
        seg_z=None if d.seg_classes is None else zlib.compress(d.seg_classes.tobytes(), 1),
        seg_shape=(0, 0) if d.seg_classes is None else d.seg_classes.shape,
        command=d.command,
        people_xy_m=None if frame.people_xy_m is None else np.array(frame.people_xy_m),
        events=d.events,
        timings_ms=dict(d.timings_ms),
        latency_ms=latency_ms,
    )


def run_flight(
    flight: Flight,
    config: SafelandConfig,
    *,
    start_ns: int | None = None,
    progress: bool = True,
    cancel: threading.Event | None = None,
) -> list[ReplayFrame]:
    """Run a recording through the offline loop and keep each frame's result compactly.

    The pipeline is the assembly's for a recording with the configured segmenter (a truth-based
    one falls back to the model on a flight without truth). Events of the telemetry ticks between
    two frames are shown with the later frame. `start_ns` is time zero (None: the first frame).
    """
    out: list[ReplayFrame] = []
    mode, pipe = recording_pipeline(flight, config, None)
    clock = _IntrusionClock(config.spots.r_safe_m)
    # images and truth for the page's camera panel and people even when the segmenter needs neither;
    # segmentation in this thread, so the page's stage timings show it
    with OfflineLoop(
        flight,
        pipe,
        mode=mode,
        images=True,
        truth=True,
        prefetch_segmentation=False,
        progress=progress,
        desc="replay",
        cancel=cancel,
    ) as loop:
        for st in loop:
            frame, d = st.frame, st.decision
            if st.telemetry:
                d = replace(d, events=st.events)
            start_ns = frame.stamp_ns if start_ns is None else start_ns
            t_s = (frame.stamp_ns - start_ns) / 1e9
            lat = clock.update(
                t_s, d, frame.people_xy_m, d.events, frame=frame, telemetry=st.telemetry
            )
            out.append(_compact(frame, d, t_s, lat))
    return out


def decisions_differ(a: ReplayFrame, b: ReplayFrame, *, tol_m: float = 0.5) -> bool:
    """Phase differs, or one selected a spot and the other not, or the spots are > tol apart."""
    if a.phase is not b.phase:
        return True
    if (a.selected is None) != (b.selected is None):
        return True
    if a.selected is not None and b.selected is not None:
        return a.selected.distance_to(b.selected.x_m, b.selected.y_m) > tol_m
    return False


@dataclass(frozen=True, slots=True)
class Seek:
    """Request: go to frame `index` (paused)."""

    index: int


@dataclass(frozen=True, slots=True)
class Play:
    """Request: play (True) or pause (False)."""

    playing: bool


@dataclass(frozen=True, slots=True)
class SetSpeed:
    """Request: playback speed factor."""

    speed: float


@dataclass(frozen=True, slots=True)
class Step:
    """Request: one frame forward (+1) or back (-1), paused."""

    delta: int


@dataclass(frozen=True, slots=True)
class JumpEvent:
    """Request: jump to the previous (-1) or next (+1) frame with an event."""

    direction: int


@dataclass(frozen=True, slots=True)
class Rerun:
    """Request: re-run the flight with these parameter overrides (dotted config keys)."""

    overrides: dict[str, Any] = field(default_factory=dict)


class ReplaySession:
    """Plays a processed flight: a timeline index moved by play / seek / step requests.

    Args:
        frames: the processed flight (`run_flight`).
        config: the configuration it was run with.
        flight_path: the recording (re-runs read it again).
        speed: initial playback speed.
    """

    mode = "replay"

    def __init__(
        self,
        frames: list[ReplayFrame],
        config: SafelandConfig,
        *,
        flight_path: str | Path | None = None,
        speed: float = 1.0,
        publish_hz: float = 10.0,
    ) -> None:
        if not frames:
            raise SafelandError("replay: the flight has no usable frames")
        self.frames = frames
        self.config = config
        self.flight_path = flight_path
        self.speed = speed
        self.playing = False
        self.index = 0
        self.commands: queue.Queue[Any] = queue.Queue()
        self.event_indices = [i for i, f in enumerate(frames) if f.events]
        self.rerun_frames: list[ReplayFrame] | None = None
        self.rerun_overrides: dict[str, Any] = {}
        self.diff_indices: list[int] = []
        self.rerun_status = ""
        self._rerun_thread: threading.Thread | None = None
        self._cancel = threading.Event()
        self._period_s = 1.0 / publish_hz
        self._cond = threading.Condition()
        self._latest: Snapshot | None = None
        self._seq = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._dirty = True

    # -- SnapshotSource -----------------------------------------------------------------------
    def latest(self) -> Snapshot | None:
        with self._cond:
            return self._latest

    def wait_new(self, after_seq: int, timeout_s: float) -> Snapshot | None:
        with self._cond:
            self._cond.wait_for(
                lambda: self._latest is not None and self._latest.seq != after_seq, timeout_s
            )
            return self._latest

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="safeland-replay", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._cancel.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    # -- requests -----------------------------------------------------------------------------
    def _clamp(self, i: int) -> int:
        return max(0, min(len(self.frames) - 1, int(i)))

    def _handle(self, req: Any) -> None:
        self._dirty = True
        if isinstance(req, Seek):
            self.index, self.playing = self._clamp(req.index), False
        elif isinstance(req, Play):
            self.playing = req.playing
            if self.playing and self.index >= len(self.frames) - 1:
                self.index = 0
        elif isinstance(req, SetSpeed):
            if 0.25 <= req.speed <= 16:
                self.speed = float(req.speed)
        elif isinstance(req, Step):
            self.index, self.playing = self._clamp(self.index + req.delta), False
        elif isinstance(req, JumpEvent):
            idx = self.event_indices
            if req.direction > 0:
                nxt = [i for i in idx if i > self.index]
                if nxt:
                    self.index = nxt[0]
            else:
                prv = [i for i in idx if i < self.index]
                if prv:
                    self.index = prv[-1]
            self.playing = False
        elif isinstance(req, Rerun):
            self._start_rerun(req.overrides)

    def _start_rerun(self, overrides: dict[str, Any]) -> None:
        if self.flight_path is None:
            self.rerun_status = "re-run needs the recording"
            return
        if self._rerun_thread is not None and self._rerun_thread.is_alive():
            self.rerun_status = "a re-run is already running"
            return
        try:
            cfg = self.config.with_overrides(overrides)
        except SafelandError as err:
            self.rerun_status = f"bad parameters: {err}"
            return
        self.rerun_status = "re-running..."
        path = self.flight_path

        def work() -> None:
            try:
                with open_flight(path, config=cfg) as flight:
                    out = run_flight(
                        flight, cfg, start_ns=None, progress=False, cancel=self._cancel
                    )
            except SafelandError as err:
                self.rerun_status = f"re-run failed: {err}"
                self._dirty = True
                return
            n = min(len(out), len(self.frames))
            diff = [i for i in range(n) if decisions_differ(self.frames[i], out[i])]
            self.rerun_frames, self.rerun_overrides, self.diff_indices = out, overrides, diff
            self.rerun_status = (
                f"re-run done: decisions differ in {len(diff)} of {n} frames"
                if diff
                else f"re-run done: same decisions in all {n} frames"
            )
            self._dirty = True

        self._rerun_thread = threading.Thread(target=work, name="safeland-rerun", daemon=True)
        self._rerun_thread.start()

    # -- the thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            while True:
                try:
                    self._handle(self.commands.get_nowait())
                except queue.Empty:
                    break
            now = time.monotonic()
            if self.playing:
                t_target = self.frames[self.index].t_s + (now - last) * self.speed
                i = self.index
                while i + 1 < len(self.frames) and self.frames[i + 1].t_s <= t_target:
                    i += 1
                if i != self.index:
                    self.index = i
                    self._dirty = True
                    last = now
                elif i + 1 >= len(self.frames):
                    self.playing = False
                    self._dirty = True
            else:
                last = now
            if self._dirty:
                self._dirty = False
                self._publish()
            self._stop.wait(self._period_s / 2)

    def _publish(self) -> None:
        i = self.index
        f = self.frames[i]
        log: list[LogLine] = []
        interventions: list[tuple[float, str, str, float | None]] = []
        latencies: list[float] = []
        for g in self.frames[: i + 1]:
            if g.latency_ms is not None:
                latencies.append(g.latency_ms)
            for e in g.events:
                text = f"{e.kind}: {e.reason}" if e.reason else e.kind
                log.append(LogLine(0, g.t_s, e.kind, text, dict(e.data)))
                if e.kind in INTERVENTION_KINDS:
                    interventions.append((g.t_s, e.kind, e.reason, g.latency_ms))
        traj = np.array([g.T_world_body[:3, 3] for g in self.frames[: i + 1]], dtype=np.float64)
        rerun = None
        if self.rerun_frames is not None and i < len(self.rerun_frames):
            rerun = self.rerun_frames[i]
        self._seq += 1
        snap = Snapshot(
            seq=self._seq,
            mode="replay",
            wall_ns=time.time_ns(),
            t_s=f.t_s,
            stamp_ns=f.stamp_ns,
            phase=f.phase,
            tree_status=f.tree_status,
            map_classes=f.map_classes(),
            map_origin_xy_m=f.map_origin_xy_m,
            map_cell_m=f.map_cell_m,
            z_ground_m=f.z_ground_m,
            candidates=f.candidates,
            selected=f.selected,
            history=f.history,
            T_world_body=f.T_world_body,
            T_world_cam=f.T_world_cam,
            camera=f.camera,
            image_rgb=f.image_rgb(),
            seg_classes=f.seg_classes(),
            trajectory_xyz_m=traj,
            command=f.command,
            people_xy_m=f.people_xy_m,
            events=f.events,
            log=tuple(log[-200:]),
            interventions=tuple(interventions[-50:]),
            latencies_ms=tuple(latencies),
            timings_ms=f.timings_ms,
            rates_hz={},
            r_safe_m=self.config.spots.r_safe_m,
            done=i >= len(self.frames) - 1,
            outcome=None,
            extra={
                "index": i,
                "count": len(self.frames),
                "playing": self.playing,
                "speed": self.speed,
                "rerun": rerun,
                "rerun_status": self.rerun_status,
                "rerun_overrides": self.rerun_overrides,
                "diff_indices": self.diff_indices,
                "event_indices": self.event_indices,
                "error": None,
            },
        )
        with self._cond:
            self._latest = snap
            self._cond.notify_all()


class ReplayControls:
    """Timeline, play / pause, speed, step, previous / next event, re-run with parameters;
    with `autopilot`, the autopilot log's panel below them."""

    def __init__(
        self,
        server: viser.ViserServer,
        session: ReplaySession,
        autopilot: AutopilotView | None = None,
    ) -> None:
        self.server = server
        self.session = session
        gui = server.gui
        n = len(session.frames)
        cfg = session.config
        with gui.add_folder("Replay", expand_by_default=True):
            self.timeline = gui.add_slider(
                "Frame", min=0, max=max(1, n - 1), step=1, initial_value=0
            )
            self.time = gui.add_markdown(self._time_text(0))
            self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            speeds = tuple(f"{s:g}x" for s in SPEEDS)
            self.speed = gui.add_dropdown(
                "Speed",
                speeds,
                initial_value=f"{session.speed:g}x" if f"{session.speed:g}x" in speeds else "1x",
            )
            back = gui.add_button("Step back", icon=viser.Icon.PLAYER_TRACK_PREV)
            fwd = gui.add_button("Step", icon=viser.Icon.PLAYER_TRACK_NEXT)
            prev_ev = gui.add_button("Previous event", icon=viser.Icon.PLAYER_SKIP_BACK)
            next_ev = gui.add_button("Next event", icon=viser.Icon.PLAYER_SKIP_FORWARD)
        with gui.add_folder("Re-run with parameters", expand_by_default=False):
            alpha = gui.add_slider(
                "alpha", min=0.01, max=1.0, step=0.01, initial_value=cfg.fusion.alpha
            )
            r_safe = gui.add_slider(
                "r_safe (m)", min=0.5, max=10.0, step=0.25, initial_value=cfg.spots.r_safe_m
            )
            safe = gui.add_text("safe classes", initial_value=", ".join(cfg.spots.safe_classes))
            rerun = gui.add_button("Re-run", icon=viser.Icon.REFRESH)
            self.rerun_md = gui.add_markdown("")
            next_diff = gui.add_button("Next difference", icon=viser.Icon.ARROW_RIGHT)
        self.autopilot: Any = None
        if autopilot is not None:
            from webui.autopilot_panel import AutopilotPanel, PipelineTrack

            fr = session.frames
            track = PipelineTrack(
                t_s=[f.t_s for f in fr],
                phases=[f.phase.value for f in fr],
                height_m=[float(f.T_world_body[2, 3]) - f.z_ground_m for f in fr],
                interventions=[
                    (f.t_s, e.kind, e.reason)
                    for f in fr
                    for e in f.events
                    if e.kind in INTERVENTION_KINDS
                ],
            )
            self.autopilot = AutopilotPanel(server, autopilot, track)
        self._setting_slider = False
        self._last_index = -1
        self._last_status = ""
        self._playing = False
        self.rerun_ring: Any = None
        self._rerun_key: Any = None
        q = session.commands

        @self.timeline.on_update
        def _(_: viser.GuiEvent) -> None:
            if not self._setting_slider:
                q.put(Seek(int(self.timeline.value)))

        @self.play.on_click
        def _(_: viser.GuiEvent) -> None:
            q.put(Play(not self._playing))

        @self.speed.on_update
        def _(_: viser.GuiEvent) -> None:
            q.put(SetSpeed(float(str(self.speed.value).rstrip("x"))))

        back.on_click(lambda _: q.put(Step(-1)))
        fwd.on_click(lambda _: q.put(Step(+1)))
        prev_ev.on_click(lambda _: q.put(JumpEvent(-1)))
        next_ev.on_click(lambda _: q.put(JumpEvent(+1)))

        @rerun.on_click
        def _(_: viser.GuiEvent) -> None:
            names = tuple(n.strip().lower() for n in str(safe.value).split(",") if n.strip())
            bad = [n for n in names if n not in CLASS_NAMES]
            if bad or not names:
                self.rerun_md.content = f"unknown class: {', '.join(bad) or '(none)'}"
                return
            q.put(
                Rerun(
                    {
                        "fusion.alpha": float(alpha.value),
                        "spots.r_safe_m": float(r_safe.value),
                        "spots.safe_classes": list(names),
                    }
                )
            )

        @next_diff.on_click
        def _(_: viser.GuiEvent) -> None:
            diff = self.session.diff_indices
            nxt = [i for i in diff if i > self.session.index]
            if nxt:
                q.put(Seek(nxt[0]))

    def _time_text(self, i: int) -> str:
        f = self.session.frames[i]
        total = self.session.frames[-1].t_s
        return f"t = {f.t_s:.2f} s of {total:.2f} s · frame {i + 1} / {len(self.session.frames)}"

    def draw(self, s: Snapshot) -> None:
        """Sync the controls, the re-run overlay and the autopilot panel with the snapshot."""
        i = int(s.extra.get("index", 0))
        if i != self._last_index:
            self._last_index = i
            self._setting_slider = True
            try:
                if int(self.timeline.value) != i:
                    self.timeline.value = i  # type: ignore[misc]
            finally:
                self._setting_slider = False
            self.time.content = self._time_text(i)
        playing = bool(s.extra.get("playing"))
        if playing != self._playing:
            self._playing = playing
            self.play.label = "Pause" if playing else "Play"
        status = str(s.extra.get("rerun_status", ""))
        rerun: ReplayFrame | None = s.extra.get("rerun")
        diff = s.extra.get("diff_indices") or []
        if rerun is not None:
            here = "differs here" if i in diff else "same here"
            sel = rerun.selected
            where = "none" if sel is None else f"({sel.x_m:.1f}, {sel.y_m:.1f})"
            status += f"  \nre-run at this frame: **{rerun.phase.value}**, spot {where} ({here})"
            if diff:
                status += "  \ndiffering frames: " + ", ".join(str(d + 1) for d in diff[:20])
                if len(diff) > 20:
                    status += ", ..."
        if status != self._last_status:
            self._last_status = status
            self.rerun_md.content = status
        key = (
            None
            if rerun is None or rerun.selected is None
            else (round(rerun.selected.x_m, 2), round(rerun.selected.y_m, 2), s.z_ground_m)
        )
        if key != self._rerun_key:
            self._rerun_key = key
            if self.rerun_ring is not None:
                self.rerun_ring.remove()
                self.rerun_ring = None
            if key is not None and rerun is not None and rerun.selected is not None:
                r = float(s.extra.get("rerun_overrides", {}).get("spots.r_safe_m", s.r_safe_m))
                segs = ring_segments(
                    [(rerun.selected.x_m, rerun.selected.y_m)], r, s.z_ground_m + 0.25
                )
                self.rerun_ring = self.server.scene.add_line_segments(
                    "/spots/rerun_selected", points=segs, colors=(220, 0, 220), thickness=0.3
                )
        if self.autopilot is not None:
            self.autopilot.draw(s)


@dataclass
class ReplayApp:
    """A running replay: the replay thread and the page."""

    session: ReplaySession
    station: Any

    def stop(self) -> None:
        self.station.stop()
        self.session.stop()


def load_flight(
    path: str | Path, config: SafelandConfig, *, progress: bool = True
) -> list[ReplayFrame]:
    """Open a recording and run the pipeline over it.

    Raises:
        RecordingError: not a recording, no camera or pose (one line).
    """
    with open_flight(path, config=config) as flight:
        frames = run_flight(flight, config, start_ns=flight.start_ns, progress=progress)
    if not frames:
        raise SafelandError(f"{path}: no usable frames (skipped: {dict(flight.skipped)})")
    return frames


def build_replay(
    path: str | Path,
    *,
    config: SafelandConfig | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    speed: float = 1.0,
    progress: bool = True,
    autopilot: AutopilotView | None = None,
) -> ReplayApp:
    """Load a flight, start the replay thread and serve the page (with `autopilot`, an
    autopilot log aligned to it: `AutopilotView.load`)."""
    from webui.app import GroundStation
    from webui.gate import OperatorGate

    cfg = config or SafelandConfig()
    frames = load_flight(path, cfg, progress=progress)
    session = ReplaySession(frames, cfg, flight_path=path, speed=speed)
    station = GroundStation(
        session,
        OperatorGate(""),
        host=host,
        port=port,
        title=f"replay · {Path(path).name}",
        extra_controls=lambda server: ReplayControls(server, session, autopilot),
    )
    session.start()
    station.start()
    return ReplayApp(session, station)
