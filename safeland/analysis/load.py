"""Read a recorded flight into `FlightStreams` through `safeland.recording` (reader, sources).

The reader (`open_flight`) gives the pose track, AGL, states, events, truth people and the
recorded segmentation per frame; the map grids (`foxglove_msgs/msg/Grid` on `/safeland/map`) come
from the same file through `safeland.recording.sources.open_source`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from safeland.analysis.streams import (
    EventSample,
    FlightStreams,
    FrameSample,
    GridSample,
    StateSample,
)
from safeland.core.classes import DYNAMIC_CLASSES
from safeland.core.config import SafelandConfig
from safeland.core.errors import RecordingError, SafelandWarning
from safeland.core.events import people_in_view
from safeland.core.geometry import pixels_to_ground
from safeland.core.pipeline import Frame

__all__ = ["GRID_TYPE", "decode_grid", "iter_grids", "load_flight_streams"]

GRID_TYPE = "foxglove_msgs/msg/Grid"
#: ground points kept per frame of a dynamic class (subsampled beyond this)
_MAX_POINTS = 400


def _progress(total: int, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="frame", leave=False, disable=None)


def seg_dynamic_points(frame: Frame) -> npt.NDArray[np.float64] | None:
    """Ground points (N, 2) of the frame's recorded segmentation pixels of a dynamic class."""
    if frame.softmax is None:
        return None
    probs = frame.softmax
    cam = frame.softmax_camera or frame.camera.resized(probs.shape[2], probs.shape[1])
    dyn = probs[list(DYNAMIC_CLASSES)].sum(axis=0) > 0.5
    rows, cols = np.nonzero(dyn)
    if len(rows) == 0:
        return np.zeros((0, 2), dtype=np.float64)
    if len(rows) > _MAX_POINTS:
        keep = np.linspace(0, len(rows) - 1, _MAX_POINTS).astype(np.intp)
        rows, cols = rows[keep], cols[keep]
    uv = np.stack([cols, rows], axis=1).astype(np.float64)
    z_ground = frame.xyz_m[2] - frame.agl_m
    pts, ok = pixels_to_ground(cam, frame.T_world_cam, z_ground, uv)
    return np.asarray(pts[ok, :2], dtype=np.float64)


def decode_grid(msg: Any, stamp_ns: int) -> GridSample | None:
    """A decoded `foxglove_msgs/msg/Grid` -> class ids; None when it has no `class` field."""
    fields = {str(f.name): int(f.offset) for f in msg.fields}
    if "class" not in fields:
        return None
    w = int(msg.column_count)
    stride_c, stride_r = int(msg.cell_stride), int(msg.row_stride)
    data = np.asarray(msg.data, dtype=np.uint8)
    if w <= 0 or stride_c <= 0 or stride_r < w * stride_c or data.size < stride_r:
        return None
    h = data.size // stride_r
    cells = data[: h * stride_r].reshape(h, stride_r)[:, : w * stride_c].reshape(h, w, stride_c)
    classes = np.ascontiguousarray(cells[..., fields["class"]])
    p = msg.pose.position
    cell = float(msg.cell_size.x)
    if not (math.isfinite(cell) and cell > 0):
        return None
    return GridSample(stamp_ns, classes, (float(p.x), float(p.y)), cell, float(p.z))


def iter_grids(path: str | Path, topic: str | None = None) -> Iterator[GridSample]:
    """Every map grid in a recording (on `topic`, else on every Grid topic under /safeland/)."""
    from safeland.recording.sources import DecodeError, open_source

    src = open_source(path)
    try:

        def want(t: str, msgtype: str) -> bool:
            return msgtype == GRID_TYPE and (t == topic if topic else t.startswith("/safeland/"))

        for m in src.scan(want):
            try:
                msg = src.decode(m)
            except DecodeError:
                continue
            ts = msg.timestamp
            stamp = int(ts.sec) * 1_000_000_000 + int(ts.nanosec) or m.log_time_ns
            g = decode_grid(msg, stamp)
            if g is not None:
                yield g
    finally:
        src.close()


def load_flight_streams(
    path: str | Path, *, config: SafelandConfig | None = None, progress: bool = True
) -> FlightStreams:
    """Open a recording and decode what the flight report needs.

    Raises:
        RecordingError: missing file, not a recording, or a recording without SafeLand outputs
            (`/safeland/state` or `/safeland/events`).
    """
    from safeland.recording.reader import open_flight

    p = Path(path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        flight = open_flight(p, config=config, require=())
    with flight:
        roles = flight.roles
        if "state" not in roles and "events" not in roles:
            raise RecordingError(
                f"{p}: not a SafeLand flight recording: no /safeland/state or /safeland/events "
                "topic (re-run it with `safeland process FLIGHT --out OUT.mcap` first)"
            )
        states = [x for d in flight.recorded_states if (x := StateSample.from_json(d))]
        events = [e for d in flight.recorded_events if (e := EventSample.from_json(d))]
        frames: list[FrameSample] = []
        has_truth = "people" in roles and flight.counts.get(roles["people"], 0) > 0
        has_seg = "segmentation" in roles
        if "camera" in roles:
            bar = _progress(flight.camera_count, "report: frames") if progress else None
            for fr in flight.frames(images=False, truth=False, segmentation=has_seg):
                people = None
                if has_truth:
                    people = (
                        np.zeros((0, 2))
                        if fr.people_xy_m is None
                        else np.asarray(fr.people_xy_m, dtype=np.float64).reshape(-1, 2)
                    )
                frames.append(
                    FrameSample(
                        fr.stamp_ns,
                        fr.xyz_m,
                        float(fr.agl_m),
                        people,
                        seg_dynamic_points(fr) if has_seg else None,
                        None
                        if people is None
                        else people_in_view(fr.camera, fr.T_world_cam, people),
                    )
                )
                if bar is not None:
                    bar.update(1)
            if bar is not None:
                bar.close()
        track = flight.pose_track
        agl = np.array([flight.agl_at(int(t)) or math.nan for t in track.stamps_ns])
        counts = {role: int(flight.counts.get(t, 0)) for role, t in roles.items()}
        start_ns, end_ns = flight.start_ns, flight.end_ns
    grids = list(iter_grids(p))
    counts["map"] = len(grids)
    streams = FlightStreams(
        name=p.name,
        start_ns=start_ns,
        end_ns=end_ns,
        states=states,
        events=events,
        frames=frames,
        grids=grids,
        track_ns=np.asarray(track.stamps_ns, dtype=np.int64),
        track_xyz_m=np.asarray(track.xyz_m, dtype=np.float64).reshape(-1, 3),
        track_agl_m=agl,
        topic_counts=counts,
        has_truth=has_truth,
        has_segmentation=has_seg and any(f.seg_dynamic_xy_m is not None for f in frames),
        problems=[str(w.message) for w in caught if issubclass(w.category, SafelandWarning)],
    )
    for w in caught:  # not ours: pass them on unchanged
        if not issubclass(w.category, SafelandWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return streams
