"""The pipeline on a video plus a telemetry log (`safeland process LOG --video VIDEO`).

The video and the log become one `VideoFlight` (`safeland.recording.video`), put on the log's
clock by the sync rule (camera triggers, else a given offset, else image motion against the log's
motion); the shared offline loop then runs it like any recording (`process_flight`), and `--out`
re-records it: the frames (JPEG), CameraInfo, the poses interpolated to them (ENU), AGL, TF and
our outputs. The output is written under a temporary name and renamed at the end, so a run that
fails leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from safeland.core.config import SafelandConfig
from safeland.core.errors import RecordingError
from safeland.core.segmenter import Segmenter
from safeland.drive.offline import process_flight
from safeland.recording.video import (
    VideoFlight,
    image_motion,
    load_camera_info,
    open_telemetry,
    parse_sync,
    probe_video,
    sync_video,
    video_frames,
)

__all__ = ["process_video"]


def _count_frames(video: Any) -> int:
    return sum(1 for _ in video_frames(video))


def process_video(
    log_path: str | Path,
    video_path: str | Path,
    *,
    camera_info: str | Path | None = None,
    sync: str | None = None,
    segmenter: str | Segmenter = "auto",
    config: SafelandConfig | None = None,
    out: str | Path | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the pipeline on the video's frames with the log's pose and AGL; the summary.

    Args:
        log_path: ULog / DataFlash / tlog, or a `.mcap` / rosbag2 / ROS 1 recording with pose.
        video_path: any video FFmpeg decodes.
        camera_info: ROS camera_info YAML or OpenCV calibration (None: the configured camera).
        sync: "trigger", "offset=S", "auto" or None (the rule: triggers, else auto).
        segmenter: a name (`process --segmenter`) or a `Segmenter`.
        out: re-record to this MCAP.
        log: told the camera used, the sync and the log's problems (one line each).

    Returns:
        `process_flight`'s summary plus `sync` ({method, offset_s, sharpness, peak, signals}),
        `camera` ({source, width_px, height_px, fx, fy, cx, cy}), `log` ({path, kind,
        agl_source, problems}) and `video` ({path, frames, fps, width_px, height_px}).

    Raises:
        RecordingError / SafelandError: bad input (one line naming the file); nothing written.
    """
    say = log or (lambda _s: None)
    cfg = config or SafelandConfig()
    lp, vp = Path(log_path), Path(video_path)
    if out is not None and Path(out).resolve() in (lp.resolve(), vp.resolve()):
        raise RecordingError(f"--out {out}: would overwrite an input")
    t0 = time.perf_counter()
    method, offset = parse_sync(sync)
    video = probe_video(vp)
    track = open_telemetry(lp, cfg)
    camera = None
    if camera_info is not None:
        camera = load_camera_info(camera_info, video.width_px, video.height_px)
        say(
            f"camera: {camera_info} ({camera.width_px}x{camera.height_px}, fx {camera.fx:.1f}, "
            f"fy {camera.fy:.1f} px)"
        )
    for p in track.problems:
        say(f"{lp.name}: {p}")
    motion = None
    has_trig = len(track.triggers_t_s) >= 2
    if method == "auto" or (method is None and not has_trig and offset is None):
        motion = image_motion(video)
    s = sync_video(track, video, method, offset, motion=motion)
    say(s.line())
    n = motion.frames if motion is not None else video.frames or _count_frames(video)
    flight = VideoFlight(track, video, s.offset_s, camera, config=cfg, frame_count=n)
    if camera is None:
        c = flight.camera
        say(
            f"camera: no camera info; the configured camera ({cfg.camera.hfov_deg:g} deg "
            f"horizontal field of view at the video's {c.width_px}x{c.height_px}, fx "
            f"{c.fx:.1f} px)"
        )
    tmp = None
    if out is not None:
        o = Path(out)
        tmp = o.with_name(f".{o.name}.{os.getpid()}.part")
    try:
        summary = process_flight(
            vp,
            segmenter=segmenter if isinstance(segmenter, str) else "auto",
            segmenter_obj=None if isinstance(segmenter, str) else segmenter,
            config=cfg,
            out=tmp,
            progress=progress,
            flight=flight,
        )
        if summary["frames"] == 0:
            raise RecordingError(
                f"{vp}: no frame inside the log's poses and heights at offset {s.offset_s:+.3f} s"
            )
        if tmp is not None and out is not None:
            os.replace(tmp, out)
    except BaseException:
        if tmp is not None:
            with contextlib.suppress(OSError):
                tmp.unlink()
        raise
    c = flight.camera
    summary["wall_s"] = round(time.perf_counter() - t0, 3)
    summary["sync"] = s.to_json()
    summary["camera"] = {
        "source": str(camera_info) if camera_info is not None else "configured",
        "width_px": c.width_px,
        "height_px": c.height_px,
        "fx": round(c.fx, 3),
        "fy": round(c.fy, 3),
        "cx": round(c.cx, 3),
        "cy": round(c.cy, 3),
    }
    summary["log"] = {
        "path": str(lp),
        "kind": track.kind,
        "agl_source": track.agl_source,
        "problems": list(track.problems),
    }
    summary["video"] = {
        "path": str(vp),
        "frames": n,
        "fps": round(video.fps, 4),
        "width_px": video.width_px,
        "height_px": video.height_px,
        "motion_s": None if motion is None else round(motion.seconds, 3),
    }
    return summary
