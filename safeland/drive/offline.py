"""`safeland process`: run the pipeline headless on a recorded flight, summarise, re-record.

On a recording the behaviour tree decides but commands nothing (nothing executes its commands).
Where the recording holds our own earlier `/safeland/state`, each new decision is compared with the
recorded one at the same stamp (phase, selected spot within one map cell).
"""

from __future__ import annotations

import math
import queue
import sys
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from safeland.behavior.tree import LandingTree
from safeland.core.config import SafelandConfig
from safeland.core.decision import Decision
from safeland.core.errors import RecordingError, SegmentationError
from safeland.core.pipeline import Behavior, Frame, LandingPipeline
from safeland.core.segmenter import Segmenter
from safeland.recording.reader import Flight, open_flight
from safeland.recording.sources import RawMessage
from safeland.segmentation.factory import make_segmenter
from safeland.segmentation.truth import TruthSegmenter

__all__ = [
    "INTERVENTION_KINDS",
    "SEGMENTER_MODES",
    "ProcessTimings",
    "make_behavior",
    "process_flight",
]

SEGMENTER_MODES = ("auto", "truth", "model", "recorded")
#: event kinds that count as safety interventions in the summary
INTERVENTION_KINDS = ("pause", "abort", "reroute", "hold", "failsafe", "watchdog", "operator")


def make_behavior(config: SafelandConfig) -> Behavior:
    """The landing tree for `config`."""
    return LandingTree(config)


def _make_segmenter(
    mode: str, flight: Flight, config: SafelandConfig
) -> tuple[str, Segmenter | None]:
    """(resolved mode, segmenter); `recorded` needs none (frames carry the recorded softmax)."""
    if mode not in SEGMENTER_MODES:
        raise SegmentationError(f"--segmenter: one of {', '.join(SEGMENTER_MODES)}, got {mode!r}")
    if mode == "auto":
        mode = "truth" if "truth" in flight.roles else "model"
    if mode == "truth":
        if "truth" not in flight.roles:
            raise RecordingError(
                f"{flight.path}: no truth segmentation topic (/sim/semantic); "
                "use --segmenter model or recorded"
            )
        return mode, TruthSegmenter(downsample=4)
    if mode == "recorded":
        if "segmentation" not in flight.roles:
            raise RecordingError(
                f"{flight.path}: no recorded segmentation (/safeland/segmentation) to reuse"
            )
        return mode, None
    seg_cfg = config.segmentation
    return mode, make_segmenter(
        type(seg_cfg)(backend="model", model_path=seg_cfg.model_path, threads=seg_cfg.threads)
    )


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


def process_flight(
    path: str | Path,
    *,
    segmenter: str = "auto",
    config: SafelandConfig | None = None,
    out: str | Path | None = None,
    topics: Mapping[str, str] | None = None,
    progress: bool = True,
    prefetch_segmentation: bool = True,
) -> dict[str, Any]:
    """Run the pipeline on every frame of a recording and return the summary.

    Returns:
        The summary: frames, frames_skipped, duration_s, wall_s, realtime_factor, phases,
        selected_spots, interventions (the issue's `--json` keys), plus `comparison` (with the
        recording's own earlier decisions, or None) and `diagnostics` (skip reasons, dropped
        inputs, stage timings, roles, segmenter, behaviour).

    Raises:
        RecordingError / SegmentationError: a recording or segmenter that cannot be used.
    """
    from tqdm import tqdm

    cfg = config or SafelandConfig()
    if out is not None and Path(out).resolve() == Path(path).resolve():
        raise RecordingError(f"--out {out}: would overwrite the flight being read")
    wall0 = time.perf_counter()
    flight = open_flight(path, topics, config=cfg)
    with flight:
        mode, seg = _make_segmenter(segmenter, flight, cfg)
        behavior = make_behavior(cfg)
        pipe = LandingPipeline(cfg, segmenter=seg, behavior=behavior)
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
            copier = _Copier(flight, rec)
        tm = ProcessTimings(index_s=flight.index_wall_s)
        phases: list[dict[str, Any]] = []
        spots: list[dict[str, Any]] = []
        interventions: list[dict[str, Any]] = []
        recorded = {int(s["stamp_ns"]): s for s in flight.recorded_states if "stamp_ns" in s}
        cmp: dict[str, Any] = {
            "states_compared": 0,
            "phase_mismatches": 0,
            "spot_mismatches": 0,
            "first": [],
        }
        tol = cfg.map.cell_m
        n = 0
        telemetry = 0
        frames = flight.frames(
            images=(mode == "model"),
            truth=(mode == "truth"),
            segmentation=(mode == "recorded"),
            require=("truth",)
            if mode == "truth"
            else ("segmentation",)
            if mode == "recorded"
            else (),
            on_message=copier,
        )
        prefetch = _Prefetch(frames, seg if prefetch_segmentation else None)
        frames = iter(prefetch)
        bar = tqdm(
            total=flight.camera_count,
            unit="frame",
            desc="process",
            disable=not progress,
            file=sys.stderr,
            leave=False,
        )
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
                if ev.kind in INTERVENTION_KINDS:
                    interventions.append(
                        {
                            "t_s": round(flight.t_s(ev.stamp_ns), 3),
                            "kind": ev.kind,
                            "reason": ev.reason,
                        }
                    )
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

        pose_t = flight.pose_track.stamps_ns
        prev_stamp: int | None = None
        try:
            for frame in frames:
                t0 = time.perf_counter()
                # telemetry ticks: every pose between the previous frame and this one
                if prev_stamp is not None:
                    lo = int(np.searchsorted(pose_t, prev_stamp, side="right"))
                    hi = int(np.searchsorted(pose_t, frame.stamp_ns, side="left"))
                    for stamp in pose_t[lo:hi].tolist():
                        td = pipe.tick(stamp, flight.pose_track.at(stamp), flight.agl_at(stamp))
                        telemetry += 1
                        account(td)
                        if rec is not None:
                            rec.write_telemetry_decision(td)
                prev_stamp = frame.stamp_ns
                d: Decision = pipe.step(frame)
                t1 = time.perf_counter()
                tm.pipeline_s += t1 - t0
                for k, v in d.timings_ms.items():
                    tm.stages_ms[k] = tm.stages_ms.get(k, 0.0) + v
                if rec is not None:
                    rec.write_decision(d)
                    tm.write_s += time.perf_counter() - t1
                n += 1
                bar.update(1)
                account(d)
        finally:
            prefetch.close()
            bar.close()
            if rec is not None:
                t1 = time.perf_counter()
                rec.close()
                tm.write_s += time.perf_counter() - t1
        tm.decode_s = flight.decode_s
        tm.prefetch_segment_s = prefetch.segment_s
        if copier is not None:
            tm.write_s += copier.seconds
        wall = time.perf_counter() - wall0
        duration = flight.duration_s
        return {
            "frames": n,
            "frames_skipped": int(sum(flight.skipped.values())),
            "duration_s": round(duration, 3),
            "wall_s": round(wall, 3),
            "realtime_factor": round(duration / wall, 2) if wall > 0 else None,
            "phases": phases,
            "selected_spots": spots,
            "interventions": interventions,
            "comparison": cmp if recorded else None,
            "diagnostics": {
                "skipped_by_reason": dict(flight.skipped),
                "dropped": dict(flight.dropped),
                "timings": tm.to_json(),
                "roles": dict(flight.roles),
                "segmenter": mode,
                "behavior": type(pipe.behavior).__name__,
                "bytes": flight.bytes_total,
                "telemetry_ticks": telemetry,
                "copied_messages": copier.copied if copier else 0,
                "not_copied_messages": copier.not_copied if copier else 0,
            },
        }
