"""`export_rerun(FLIGHT, OUT.rrd)`: a recorded flight and our outputs on a Rerun timeline.

Entities (timeline `flight_time`, seconds from the recording's start, and `stamp`, wall time):

| entity | archetype | what |
|---|---|---|
| `/` | AnnotationContext | the 20 classes with their palette (and unknown = 255) |
| `world` | ViewCoordinates RIGHT_HAND_Z_UP | local ENU |
| `world/path` | LineStrips3D (static) | the whole drone path |
| `world/drone` | Transform3D | body pose (FLU in ENU) |
| `world/drone/camera` | Transform3D + Pinhole + EncodedImage | camera mount, intrinsics, JPEG |
| `segmentation` | SegmentationImage | our recorded segmentation (class ids) |
| `map` | SegmentationImage | the filtered map grid, north up |
| `world/spots/selected`, `world/spots/candidates` | Points3D | spots (radius: r_safe / clearance) |
| `world/people` | Points3D | simulator truth people |
| `phase`, `events` | TextLog | phase changes; interventions, operator actions |
| `metrics/agl_m`, `metrics/latency_s` | Scalars | AGL; response latency at each intervention |
| `intrusions` | TextLog | each intrusion at its entry: response, latency, pre_empted |
| `recording/problems` | TextLog (static) | reader warnings (truncation, skipped channels) |

Rerun is imported here only (never by the package's other modules), and nothing is spawned: the
stream goes straight to the file.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from safeland.analysis.load import iter_grids, load_flight_streams
from safeland.analysis.metrics import FlightMetrics, Intrusion, flight_metrics
from safeland.analysis.streams import FlightStreams, StateSample
from safeland.core.classes import CLASS_NAMES, PALETTE_RGB, UNKNOWN
from safeland.core.config import SafelandConfig
from safeland.core.errors import RecordingError, SafelandWarning
from safeland.core.geometry import quat_from_rot
from safeland.core.pipeline import Frame
from safeland.recording.reader import open_flight

__all__ = ["export_rerun"]


def _quat_xyzw(R: np.ndarray) -> list[float]:
    w, x, y, z = quat_from_rot(R)
    return [x, y, z, w]


def _intrusion_text(intr: Intrusion) -> str:
    """One line per intrusion: the report's record (`Intrusion.to_json` keys)."""
    lat = "none" if intr.latency_s is None else f"{intr.latency_s:.3f} s"
    pre = "true" if intr.pre_empted else "false"
    return f"intrusion: response {intr.response}, latency_s {lat}, pre_empted: {pre}"


class _Timeline:
    """One recording stream and the flight's clock (`flight_time` from its start, `stamp`)."""

    def __init__(self, rr: Any, rec: Any, start_ns: int) -> None:
        self.rr, self.rec, self.start_ns = rr, rec, start_ns

    def at(self, stamp_ns: int) -> None:
        self.rec.set_time("flight_time", duration=(int(stamp_ns) - self.start_ns) / 1e9)
        self.rec.set_time("stamp", timestamp=np.datetime64(int(stamp_ns), "ns"))

    def statics(self, streams: FlightStreams) -> None:
        """The class palette, the world frame and the whole path."""
        rr, rec = self.rr, self.rec
        labels = [
            rr.AnnotationInfo(id=i, label=n, color=tuple(int(v) for v in PALETTE_RGB[i]))
            for i, n in enumerate(CLASS_NAMES)
        ] + [rr.AnnotationInfo(id=UNKNOWN, label="unknown", color=(40, 40, 46))]
        rec.log("/", rr.AnnotationContext(labels), static=True)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if len(streams.track_ns):
            rec.log(
                "world/path",
                rr.LineStrips3D([streams.track_xyz_m], colors=[(20, 20, 20)], radii=[0.05]),
                static=True,
            )

    def frame(self, fr: Frame, *, first: bool) -> None:
        """Pose, camera (mount once), image, segmentation, truth people and AGL of one frame."""
        rr, rec = self.rr, self.rec
        self.at(fr.stamp_ns)
        rec.log(
            "world/drone",
            rr.Transform3D(
                translation=fr.T_world_body[:3, 3],
                quaternion=rr.Quaternion(xyzw=_quat_xyzw(fr.T_world_body[:3, :3])),
            ),
        )
        if first:
            T_bc = np.asarray(fr.T_body_cam)
            rec.log(
                "world/drone/camera",
                rr.Transform3D(
                    translation=T_bc[:3, 3], quaternion=rr.Quaternion(xyzw=_quat_xyzw(T_bc[:3, :3]))
                ),
                static=True,
            )
        cam = fr.camera
        rec.log(
            "world/drone/camera",
            rr.Pinhole(
                image_from_camera=cam.K,
                resolution=[cam.width_px, cam.height_px],
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=2.0,
            ),
        )
        if fr.image is not None:
            rec.log(
                "world/drone/camera",
                rr.Image(fr.image, color_model="BGR").compress(jpeg_quality=80),
            )
        if fr.softmax is not None:
            ids = np.asarray(fr.softmax.argmax(axis=0), dtype=np.uint8)
            ids[fr.softmax.max(axis=0) <= 0] = UNKNOWN
            rec.log("segmentation", rr.SegmentationImage(ids))
        if fr.people_xy_m is not None:
            xy = np.asarray(fr.people_xy_m, dtype=np.float64).reshape(-1, 2)
            z = fr.xyz_m[2] - fr.agl_m
            pts = np.column_stack([xy, np.full(len(xy), z + 0.9)])
            rec.log("world/people", rr.Points3D(pts, radii=0.3, colors=[(230, 30, 30)]))
        rec.log("metrics/agl_m", rr.Scalars(fr.agl_m))

    def states(self, streams: FlightStreams, r_safe_m: float) -> int:
        """Phase changes and the spots of every state; returns how many states."""
        rr, rec = self.rr, self.rec
        last_phase = None
        for st in streams.states:
            self.at(st.stamp_ns)
            if st.phase != last_phase:
                rec.log("phase", rr.TextLog(st.phase, level="INFO"))
                last_phase = st.phase
            if st.perceived or st.selected_xy_m is not None:
                self._spots(streams, st, r_safe_m)
        return len(streams.states)

    def _spots(self, streams: FlightStreams, st: StateSample, r_safe_m: float) -> None:
        rr, rec = self.rr, self.rec
        z = streams.agl_at(st.stamp_ns)
        z0 = 0.0
        if len(streams.track_ns):
            i = int(np.searchsorted(streams.track_ns, st.stamp_ns, side="right")) - 1
            z0 = float(streams.track_xyz_m[max(i, 0), 2]) - (z if np.isfinite(z) else 0.0)
        if st.selected_xy_m is not None:
            rec.log(
                "world/spots/selected",
                rr.Points3D(
                    [[*st.selected_xy_m, z0 + 0.05]], radii=r_safe_m, colors=[(30, 220, 60)]
                ),
            )
        else:
            rec.log("world/spots/selected", rr.Clear(recursive=False))
        if st.candidates_xy_m:
            c = np.asarray(st.candidates_xy_m, dtype=np.float64)
            rec.log(
                "world/spots/candidates",
                rr.Points3D(
                    np.column_stack([c[:, :2], np.full(len(c), z0 + 0.02)]),
                    radii=np.maximum(c[:, 2], 0.1),
                    colors=[(255, 215, 0)],
                ),
            )

    def events(self, streams: FlightStreams, metrics: FlightMetrics) -> tuple[int, int]:
        """Events, intrusions (at their entry) and latencies (at the response); the counts."""
        rr, rec = self.rr, self.rec
        levels = {"pause": "WARN", "abort": "ERROR", "reroute": "WARN", "watchdog": "WARN"}
        for e in streams.events:
            self.at(e.stamp_ns)
            text = f"{e.kind}: {e.reason}" if e.reason else e.kind
            rec.log("events", rr.TextLog(text, level=levels.get(e.kind, "INFO")))
        for intr in metrics.intrusions:
            self.at(intr.entry_ns)
            rec.log("intrusions", rr.TextLog(_intrusion_text(intr), level="WARN"))
            if intr.response_ns is not None and intr.latency_s is not None:
                self.at(intr.response_ns)
                rec.log("metrics/latency_s", rr.Scalars(intr.latency_s))
        return len(streams.events), len(metrics.intrusions)


def export_rerun(
    path: str | Path,
    out: str | Path,
    *,
    config: SafelandConfig | None = None,
    progress: bool = True,
) -> dict[str, int]:
    """Write the flight to an `.rrd` file; returns counts of what was logged.

    Raises:
        RecordingError: missing / not a recording / no pose, or the output cannot be written.
    """
    import rerun as rr

    cfg = config or SafelandConfig()
    p, out_p = Path(path), Path(out)
    # metrics first (it validates the input with one clear line)
    streams = load_flight_streams(p, config=cfg, progress=False)
    metrics = flight_metrics(streams, r_safe_m=cfg.spots.r_safe_m)
    try:
        out_p.parent.mkdir(parents=True, exist_ok=True)
        out_p.touch()
    except OSError as err:
        raise RecordingError(f"{out_p}: cannot write ({err.strerror or err})") from err
    rec = rr.RecordingStream("safeland", recording_id=p.stem, send_properties=False)
    rec.save(str(out_p))
    tl = _Timeline(rr, rec, streams.start_ns)
    tl.statics(streams)
    counts = {"frames": 0, "grids": 0}
    with warnings.catch_warnings():
        # the same reader warnings were collected into `streams.problems` above
        warnings.simplefilter("ignore", SafelandWarning)
        flight = open_flight(p, config=cfg, require=())
    with flight:
        bar = tqdm(
            total=flight.camera_count,
            desc="export-rerun",
            unit="frame",
            leave=False,
            disable=not progress,
        )
        for fr in flight.frames(images=True, truth=False, segmentation=True):
            tl.frame(fr, first=counts["frames"] == 0)
            counts["frames"] += 1
            bar.update(1)
        bar.close()
    for g in iter_grids(p):
        tl.at(g.stamp_ns)
        rec.log("map", rr.SegmentationImage(np.ascontiguousarray(g.classes[::-1])))
        counts["grids"] += 1
    counts["states"] = tl.states(streams, cfg.spots.r_safe_m)
    counts["events"], counts["intrusions"] = tl.events(streams, metrics)
    for problem in streams.problems:
        rec.log("recording/problems", rr.TextLog(problem, level="WARN"), static=True)
    rec.flush()
    rec.disconnect()
    counts["problems"] = len(streams.problems)
    return counts
