"""The offline loop: a recorded flight through the pipeline, for `safeland process` and the replay.

`OfflineLoop` is the one loop both use: it reads the flight's frames a few ahead in a thread (and
segments them there, for `process`), ticks the tree on every recorded pose between two frames, steps
the pipeline on each frame and yields an `OfflineStep`, at the consumer's own pace.

`process_flight` (`safeland process`) summarises the run and re-records it. On a recording the
behaviour tree decides but commands nothing (nothing executes its commands). Where the recording
holds our own earlier `/safeland/state`, each new decision is compared with the recorded one at the
same stamp (phase, selected spot within one map cell).
"""

from __future__ import annotations

import math
import queue
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from safeland.core.config import SafelandConfig
from safeland.core.decision import Decision, Event
from safeland.core.errors import RecordingError, SegmentationError
from safeland.core.events import (
    INTERVENTION_KINDS,
    DecisionScorer,
    Intrusion,
    intrusion_json,
    is_intervention,
)
from safeland.core.pipeline import Frame, LandingPipeline
from safeland.core.segmenter import Segmenter
from safeland.drive.assembly import (
    IMAGE_BACKENDS,
    TRUTH_BACKENDS,
    build_pipeline,
    resolve_segmenter,
)
from safeland.recording.reader import Flight, open_flight
from safeland.recording.sources import RawMessage

__all__ = [
    "INTERVENTION_KINDS",
    "SEGMENTER_MODES",
    "OfflineLoop",
    "OfflineStep",
    "ProcessTimings",
    "process_flight",
    "recording_pipeline",
]

#: `safeland process --segmenter` choices (the assembly's rules pick the backend)
SEGMENTER_MODES = ("auto", "truth", "model", "recorded")
#: event kinds the summary lists apart from the interventions (watchdog, operator, link holds)
OTHER_EVENT_KINDS = ("watchdog", "operator", "hold", "failsafe")


def recording_pipeline(
    flight: Flight,
    config: SafelandConfig,
    segmenter: str | Segmenter | None = "auto",
    *,
    log: Callable[[str], None] | None = None,
) -> tuple[str, LandingPipeline]:
    """(resolved segmenter, pipeline) for a recorded flight, by the assembly's rules.

    `segmenter`: "auto" (truth when the recording has `/sim/semantic`, else the model), a backend
    name, "recorded" (the recording's own `/safeland/segmentation`), None (the configured backend)
    or a `Segmenter`.

    Raises:
        SegmentationError: a segmenter this recording cannot feed (one line, with its path).
    """
    truth, recorded = "truth" in flight.roles, "segmentation" in flight.roles
    try:
        if segmenter is None or isinstance(segmenter, str):
            segmenter = resolve_segmenter(
                segmenter,
                config,
                source="recording",
                has_truth=truth,
                has_recorded=recorded,
                log=log,
            )
        pipe = build_pipeline(
            config,
            source="recording",
            segmenter=segmenter,
            has_truth=truth,
            has_recorded=recorded,
        )
    except SegmentationError as err:
        raise SegmentationError(f"{flight.path}: {err}") from err
    return (segmenter if isinstance(segmenter, str) else segmenter.name), pipe


@dataclass
class ProcessTimings:
    """Wall seconds by stage: index (pass 1), decode (images), pipeline, write (--out)."""

    index_s: float = 0.0
    decode_s: float = 0.0
    #: segmentation run ahead in the reader thread (not in `pipeline_s`)
    prefetch_segment_s: float = 0.0
    pipeline_s: float = 0.0
    write_s: float = 0.0
    stages_ms: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "index_s": round(self.index_s, 4),
            "decode_s": round(self.decode_s, 4),
            "prefetch_segment_s": round(self.prefetch_segment_s, 4),
            "pipeline_s": round(self.pipeline_s, 4),
            "write_s": round(self.write_s, 4),
            "pipeline_stages_ms_total": {k: round(v, 2) for k, v in self.stages_ms.items()},
        }


def _same_spot(a: Mapping[str, Any] | None, b: Mapping[str, Any] | None, tol_m: float) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return math.hypot(float(a["x_m"]) - float(b["x_m"]), float(a["y_m"]) - float(b["y_m"])) <= tol_m


class _Copier:
    """Copies every input message into the output recording; our old outputs go under /recorded."""

    def __init__(self, flight: Flight, rec: Any) -> None:
        self.flight, self.rec = flight, rec
        self.copied = 0
        self.not_copied = 0
        self.seconds = 0.0

    def __call__(self, m: RawMessage) -> None:
        t0 = time.perf_counter()
        cdr = self.flight.as_cdr(m)
        if cdr is None:
            self.not_copied += 1
        else:
            topic = m.topic
            if topic.startswith("/safeland/"):
                topic = "/recorded" + topic
            self.rec.write_raw(topic, m.msgtype, cdr[1], m.log_time_ns, schema_text=cdr[0])
            self.copied += 1
        self.seconds += time.perf_counter() - t0


class _Prefetch:
    """Reads (and, given a segmenter, segments) frames in a thread, a few frames ahead.

    The pipeline then finds each frame's softmax precomputed (`Frame.softmax`), so reading, JPEG
    decoding and segmentation overlap the mapping (numba and onnxruntime release the GIL). The
    results are the same as segmenting inside `LandingPipeline.step`.
    """

    _END = object()

    def __init__(self, frames: Iterator[Frame], segmenter: Segmenter | None, depth: int = 4):
        self._frames = frames
        self._seg = segmenter
        self._q: queue.Queue[Any] = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self.segment_s = 0.0
        self._thread = threading.Thread(target=self._run, name="process-prefetch", daemon=True)
        self._thread.start()

    def _put(self, item: Any) -> bool:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _run(self) -> None:
        try:
            for frame in self._frames:
                if self._seg is not None:
                    t0 = time.perf_counter()
                    seg = self._seg.segment(frame)
                    self.segment_s += time.perf_counter() - t0
                    frame = replace(frame, softmax=seg.probs, softmax_camera=seg.camera)
                if not self._put(frame):
                    return
            self._put(self._END)
        except BaseException as err:  # handed to the consumer, raised there
            self._put(err)

    def __iter__(self) -> Iterator[Frame]:
        while True:
            item = self._q.get()
            if item is self._END:
                return
            if isinstance(item, BaseException):
                raise item
            yield item

    def close(self) -> None:
        """Stop the thread (after the loop ended or failed)."""
        self._stop.set()
        self._thread.join(timeout=10)


@dataclass(frozen=True, slots=True)
class OfflineStep:
    """One camera frame of a recorded flight through the pipeline.

    Attributes:
        frame: the frame (with its precomputed softmax when the loop segmented it ahead).
        decision: the pipeline's decision on it.
        telemetry: the tree's decisions on the recorded poses since the previous frame.
    """

    frame: Frame
    decision: Decision
    telemetry: tuple[Decision, ...] = ()

    @property
    def events(self) -> tuple[Event, ...]:
        """Every event of this step, telemetry ticks first, in time order."""
        if not self.telemetry:
            return self.decision.events
        out: list[Event] = []
        for d in self.telemetry:
            out.extend(d.events)
        out.extend(self.decision.events)
        return tuple(out)


class OfflineLoop:
    """The one offline loop (`process` and the replay): iterate it for one `OfflineStep` a frame.

    Frames are read (and, with `prefetch_segmentation`, segmented) a few ahead in a thread; before
    each frame the tree is ticked on every recorded pose since the previous one
    (`LandingPipeline.tick`), then the frame is stepped. Use it as a context manager, or `close()`
    it, so the reader thread stops when the consumer stops early.

    Args:
        flight: the open recording.
        pipeline: from `recording_pipeline` (or `safeland.drive.assembly.build_pipeline`).
        mode: the resolved segmenter ("recorded" reads the recording's own segmentation); the
            frames carry what it needs (images, truth), and frames without it are skipped.
        images / truth: also decode images / attach truth the segmenter does not need (the page).
        on_message: every raw message of the recording, in storage order (re-recording).
        prefetch_segmentation: segment in the reader thread (timed in `segment_s`, not in the
            pipeline's `segment` stage).
        progress: a progress bar on stderr, labelled `desc`.
        cancel: stops the loop before the next frame once set.
    """

    def __init__(
        self,
        flight: Flight,
        pipeline: LandingPipeline,
        *,
        mode: str,
        images: bool = False,
        truth: bool = False,
        on_message: Callable[[RawMessage], None] | None = None,
        prefetch_segmentation: bool = True,
        progress: bool = False,
        desc: str = "process",
        cancel: threading.Event | None = None,
    ) -> None:
        self.flight = flight
        self.pipeline = pipeline
        self.cancel = cancel
        self.progress = progress
        self.desc = desc
        #: wall seconds in the pipeline (telemetry ticks and frame steps)
        self.pipeline_s = 0.0
        #: the frames' stage timings summed, milliseconds
        self.stages_ms: dict[str, float] = {}
        self.frames = 0
        self.telemetry_ticks = 0
        need_truth = mode in TRUTH_BACKENDS
        frames = flight.frames(
            images=images or mode in IMAGE_BACKENDS,
            truth=truth or need_truth,
            segmentation=(mode == "recorded"),
            require=("truth",) if need_truth else ("segmentation",) if mode == "recorded" else (),
            on_message=on_message,
        )
        seg = pipeline.segmenter if prefetch_segmentation and mode != "recorded" else None
        self._prefetch = _Prefetch(frames, seg)

    @property
    def segment_s(self) -> float:
        """Wall seconds of segmentation run ahead in the reader thread."""
        return self._prefetch.segment_s

    def __iter__(self) -> Iterator[OfflineStep]:
        from tqdm import tqdm

        flight, pipe = self.flight, self.pipeline
        pose_t = flight.pose_track.stamps_ns
        prev_stamp: int | None = None
        with tqdm(
            total=flight.camera_count,
            unit="frame",
            desc=self.desc,
            disable=not self.progress,
            file=sys.stderr,
            leave=False,
        ) as bar:
            for frame in self._prefetch:
                if self.cancel is not None and self.cancel.is_set():
                    return
                t0 = time.perf_counter()
                telemetry: list[Decision] = []
                # telemetry ticks: every pose between the previous frame and this one
                if prev_stamp is not None:
                    lo = int(np.searchsorted(pose_t, prev_stamp, side="right"))
                    hi = int(np.searchsorted(pose_t, frame.stamp_ns, side="left"))
                    for stamp in pose_t[lo:hi].tolist():
                        pose = flight.pose_track.at(stamp)
                        telemetry.append(pipe.tick(stamp, pose, flight.agl_at(stamp)))
                prev_stamp = frame.stamp_ns
                d = pipe.step(frame)
                self.pipeline_s += time.perf_counter() - t0
                for k, v in d.timings_ms.items():
                    self.stages_ms[k] = self.stages_ms.get(k, 0.0) + v
                self.frames += 1
                self.telemetry_ticks += len(telemetry)
                bar.update(1)
                yield OfflineStep(frame, d, tuple(telemetry))

    def close(self) -> None:
        """Stop the reader thread."""
        self._prefetch.close()

    def __enter__(self) -> OfflineLoop:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _intrusion_row(flight: Flight, it: Intrusion) -> dict[str, Any]:
    """A truth intrusion (`safeland.core.events`) on the flight's own time axis."""
    row = intrusion_json(it)
    row["t_s"] = round(flight.t_s(int(round(it.t_enter_s * 1e9))), 3)
    row["person"] = it.person
    return row


def process_flight(
    path: str | Path,
    *,
    segmenter: str = "auto",
    config: SafelandConfig | None = None,
    out: str | Path | None = None,
    topics: Mapping[str, str] | None = None,
    progress: bool = True,
    prefetch_segmentation: bool = True,
    flight: Flight | None = None,
    segmenter_obj: Segmenter | None = None,
) -> dict[str, Any]:
    """Run the pipeline on every frame of a recording and return the summary.

    `flight`: an already open flight (e.g. `safeland.recording.video.VideoFlight`) instead of
    opening `path`; one without raw messages to copy (`raw_messages = False`) is re-recorded
    frame by frame. `segmenter_obj`: a `Segmenter` to use instead of `segmenter`'s rule.

    Returns:
        The summary: frames, frames_skipped, duration_s, wall_s, realtime_factor, phases,
        selected_spots, interventions (the issue's `--json` keys: pause, abort, reroute of
        `safeland.core.events`, each with its `source` and whether it is `counted`), plus
        `other_events` (watchdog, operator, link holds), `intrusions` (with truth people: the
        campaign's rule, each with `latency_s` and `pre_empted`), `comparison` (with the
        recording's own earlier decisions, or None) and `diagnostics` (skip reasons, dropped
        inputs, stage timings, roles, segmenter, behaviour).

    Raises:
        RecordingError / SegmentationError: a recording or segmenter that cannot be used.
    """
    cfg = config or SafelandConfig()
    if segmenter not in SEGMENTER_MODES:
        raise SegmentationError(
            f"--segmenter: one of {', '.join(SEGMENTER_MODES)}, got {segmenter!r}"
        )
    if out is not None and Path(out).resolve() == Path(path).resolve():
        raise RecordingError(f"--out {out}: would overwrite the flight being read")
    wall0 = time.perf_counter()
    if flight is None:
        flight = open_flight(path, topics, config=cfg)
    copy_raw = getattr(flight, "raw_messages", True)
    with flight:
        mode, pipe = recording_pipeline(flight, cfg, segmenter_obj or segmenter)
        rec = None
        copier = None
        if out is not None:
            from safeland.recording.recorder import Recorder

            rec = Recorder(
                out,
                metadata={
                    "source": str(path),
                    "segmenter": mode,
                    "behavior": type(pipe.behavior).__name__,
                },
            )
            copier = _Copier(flight, rec) if copy_raw else None
        tm = ProcessTimings(index_s=flight.index_wall_s)
        phases: list[dict[str, Any]] = []
        spots: list[dict[str, Any]] = []
        interventions: list[dict[str, Any]] = []
        other_events: list[dict[str, Any]] = []
        scorer = DecisionScorer(r_safe_m=cfg.spots.r_safe_m)
        recorded = {int(s["stamp_ns"]): s for s in flight.recorded_states if "stamp_ns" in s}
        cmp: dict[str, Any] = {
            "states_compared": 0,
            "phase_mismatches": 0,
            "spot_mismatches": 0,
            "first": [],
        }
        tol = cfg.map.cell_m
        state: dict[str, Any] = {"last_phase": None, "last_spot": None}

        def account(d: Decision) -> None:
            """Summary bookkeeping and comparison for one decision (frame or telemetry tick)."""
            t_s = round(flight.t_s(d.stamp_ns), 3)
            if d.phase != state["last_phase"]:
                phases.append({"t_s": t_s, "phase": d.phase.value})
                state["last_phase"] = d.phase
            sel = d.selected.to_json() if d.selected is not None else None
            if sel is not None and not _same_spot(sel, state["last_spot"], tol):
                spots.append({"t_s": t_s, **sel})
            state["last_spot"] = sel
            for ev in d.events:
                if ev.kind in INTERVENTION_KINDS or ev.kind in OTHER_EVENT_KINDS:
                    row = {"t_s": round(flight.t_s(ev.stamp_ns), 3), "kind": ev.kind}
                    row["reason"] = ev.reason
                    if ev.kind not in INTERVENTION_KINDS:
                        other_events.append(row)
                        continue
                    row["source"] = str(ev.data.get("source", "pipeline"))
                    row["counted"] = is_intervention(ev.kind, ev.data)
                    interventions.append(row)
            old = recorded.get(int(d.stamp_ns))
            if old is None:
                return
            cmp["states_compared"] += 1
            phase_ok = old.get("phase") == d.phase.value
            spot_ok = _same_spot(old.get("selected"), sel, tol)
            cmp["phase_mismatches"] += int(not phase_ok)
            cmp["spot_mismatches"] += int(not spot_ok)
            if (not phase_ok or not spot_ok) and len(cmp["first"]) < 10:
                cmp["first"].append(
                    {
                        "t_s": t_s,
                        "recorded_phase": old.get("phase"),
                        "phase": d.phase.value,
                        "recorded_selected": old.get("selected"),
                        "selected": sel,
                    }
                )

        loop = OfflineLoop(
            flight,
            pipe,
            mode=mode,
            on_message=copier,
            prefetch_segmentation=prefetch_segmentation,
            progress=progress,
            desc="process",
        )
        try:
            for st in loop:
                for td in st.telemetry:
                    account(td)
                    if rec is not None:
                        rec.write_telemetry_decision(td)
                if rec is not None:
                    t1 = time.perf_counter()
                    if not copy_raw:
                        rec.write_frame(st.frame)
                    rec.write_decision(st.decision)
                    tm.write_s += time.perf_counter() - t1
                account(st.decision)
                fr = st.frame
                scorer.step(
                    st.decision,
                    fr.people_xy_m,
                    telemetry=st.telemetry,
                    camera=fr.camera,
                    T_world_cam=fr.T_world_cam,
                    agl_m=float(fr.agl_m),
                )
        finally:
            loop.close()
            if rec is not None:
                t1 = time.perf_counter()
                rec.close()
                tm.write_s += time.perf_counter() - t1
        tm.pipeline_s = loop.pipeline_s
        tm.stages_ms = loop.stages_ms
        tm.decode_s = flight.decode_s
        tm.prefetch_segment_s = loop.segment_s
        if copier is not None:
            tm.write_s += copier.seconds
        wall = time.perf_counter() - wall0
        duration = flight.duration_s
        scorer.finish(flight.end_ns)
        return {
            "frames": loop.frames,
            "frames_skipped": int(sum(flight.skipped.values())),
            "duration_s": round(duration, 3),
            "wall_s": round(wall, 3),
            "realtime_factor": round(duration / wall, 2) if wall > 0 else None,
            "phases": phases,
            "selected_spots": spots,
            "interventions": interventions,
            "other_events": other_events,
            "intrusions": [_intrusion_row(flight, it) for it in scorer.intrusions],
            "comparison": cmp if recorded else None,
            "diagnostics": {
                "skipped_by_reason": dict(flight.skipped),
                "dropped": dict(flight.dropped),
                "timings": tm.to_json(),
                "roles": dict(flight.roles),
                "segmenter": mode,
                "behavior": type(pipe.behavior).__name__,
                "bytes": flight.bytes_total,
                "telemetry_ticks": loop.telemetry_ticks,
                "copied_messages": copier.copied if copier else 0,
                "not_copied_messages": copier.not_copied if copier else 0,
            },
        }
