"""A downward video plus a telemetry log as one flight (`safeland process LOG --video VIDEO`).

```python
track = open_telemetry("flight.tlog")              # ULog, DataFlash, tlog, or .mcap / rosbag2
video = probe_video("flight.mp4")
sync = sync_video(track, video, "auto")            # trigger | offset=S | auto
with VideoFlight(track, video, sync.offset_s, camera) as flight:
    for frame in flight.frames(): ...
```

Time: the log's `t_s` (seconds from its start, `safeland.recording.autopilot_log`) is the clock;
the video's own time runs from its first frame (the container's presentation stamps, else the
frame index over the frame rate). `offset_s` says when the first frame was taken on the log's
clock: `t_log_s = t_video_s + offset_s`. The pose (ENU / FLU) is interpolated to each frame
(position linear, attitude slerp: `PoseTrack`), the height above ground linearly.

Sync: camera trigger / capture messages in the log first (the k-th trigger is the k-th frame),
then a given offset, then `auto`: image motion against the log's motion, by the cross-correlation
rule of `safeland.recording.timesync` (peak, sharpness, a flat peak refused): the image's rotation
rate (optical flow, similarity transform per frame pair) against the yaw rate, and its scale rate
against -vz / AGL (a nadir camera sinking at vz sees the ground grow by -vz / h per second). Only
lags where the whole video lies inside the log score fully (`ncc(by_overlap=True)`); untracked
frame pairs, the last metre above the ground and scale rates beyond `SCALE_RATE_MAX` are left
out of the correlation.

The video is decoded one frame at a time with OpenCV (FFmpeg); the whole video is never held.
"""

from __future__ import annotations

import math
import os
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from safeland.core.camera import PinholeCamera
from safeland.core.config import SafelandConfig
from safeland.core.errors import InvalidInputError, RecordingError, SafelandError
from safeland.core.geometry import T_body_cam_nadir
from safeland.core.pipeline import Frame
from safeland.recording.reader import Flight, PoseTrack
from safeland.recording.sources import RawMessage
from safeland.recording.timesync import correlation_peak, ncc, smooth, zscore

__all__ = [
    "SYNC_METHODS",
    "ImageMotion",
    "TelemetryTrack",
    "VideoFlight",
    "VideoInfo",
    "VideoSync",
    "image_motion",
    "load_camera_info",
    "open_telemetry",
    "parse_sync",
    "probe_video",
    "sync_video",
    "video_frames",
]

FloatArray = npt.NDArray[np.float64]
SYNC_METHODS = ("trigger", "offset", "auto")
#: least overlap of the video with the log's poses, seconds
MIN_OVERLAP_S = 1.0
#: image motion is measured on frames shrunk to at most this width
MOTION_WIDTH_PX = 320
#: auto sync by scale: heights under this and scale rates beyond this (1/s) are left out
SCALE_MIN_AGL_M = 1.0
SCALE_RATE_MAX = 0.6
_NS = 1_000_000_000


# -- video --------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class VideoInfo:
    """What the container says, checked by decoding the first frame.

    Attributes:
        frames: the container's frame count (an estimate; 0 when unknown).
        duration_s: frames / fps (0 when unknown).
    """

    path: Path
    width_px: int
    height_px: int
    fps: float
    frames: int

    @property
    def duration_s(self) -> float:
        return self.frames / self.fps if self.fps > 0 and self.frames > 0 else 0.0


def _capture(path: Path) -> Any:
    import cv2

    # FFmpeg's and OpenCV's own complaints about a bad file would interleave with our one line
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    if not cap.isOpened():
        cap.release()
        raise RecordingError(f"{path}: video does not decode (not a video FFmpeg can read)")
    return cap


def probe_video(path: str | Path) -> VideoInfo:
    """Open the video and decode its first frame.

    Raises:
        RecordingError: missing, or not decodable (one line naming the file).
    """
    import cv2

    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{p}: no such video file")
    cap = _capture(p)
    try:
        ok, img = cap.read()
        if not ok or img is None or img.size == 0:
            raise RecordingError(f"{p}: video does not decode (no frame could be read)")
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        h, w = img.shape[:2]
    finally:
        cap.release()
    if not (math.isfinite(fps) and 0.1 <= fps <= 1000.0):
        fps = 0.0
    return VideoInfo(p, int(w), int(h), fps, max(n, 0))


def video_frames(info: VideoInfo) -> Iterator[tuple[float, npt.NDArray[np.uint8]]]:
    """(t_video_s, BGR image) one frame at a time; t from the first frame's presentation stamp.

    Stamps come from the container; where they do not increase, the frame index over the frame
    rate. A frame that fails to decode mid-file ends the video (counted by the caller).
    """
    import cv2

    cap = _capture(info.path)
    try:
        t_first: float | None = None
        last = -math.inf
        k = 0
        period = 1.0 / info.fps if info.fps > 0 else 0.0
        while True:
            ok, img = cap.read()
            if not ok or img is None:
                return
            pos = float(cap.get(cv2.CAP_PROP_POS_MSEC)) / 1e3
            if t_first is None:
                t_first = pos
            t = pos - t_first
            if not math.isfinite(t) or t <= last:
                t = k * period if period > 0 and k * period > last else last + (period or 1e-3)
            last = t
            k += 1
            yield t, np.asarray(img, dtype=np.uint8)
    finally:
        cap.release()


# -- camera info --------------------------------------------------------------------------------
def _matrix(v: Any, name: str, path: Path) -> FloatArray:
    if isinstance(v, dict):
        v = v.get("data")
    try:
        return np.asarray(v, dtype=np.float64).ravel()
    except (TypeError, ValueError) as err:
        raise RecordingError(f"{path}: camera info {name} is not a list of numbers") from err


def _ros_yaml(path: Path) -> tuple[int, int, FloatArray, FloatArray] | None:
    """(width, height, K, D) from a ROS camera_info YAML (camera_calibration_parsers), or None."""
    import yaml

    try:
        d = yaml.safe_load(path.read_text(encoding="utf-8", errors="replace"))
    except yaml.YAMLError:
        return None
    if not isinstance(d, dict):
        return None
    if "camera_matrix" in d or "k" in d or "K" in d:
        K = _matrix(d.get("camera_matrix", d.get("k", d.get("K"))), "camera_matrix", path)
        D = _matrix(
            d.get("distortion_coefficients", d.get("d", d.get("D", []))) or [], "distortion", path
        )
        try:
            w = int(d.get("image_width", d.get("width")) or 0)
            h = int(d.get("image_height", d.get("height")) or 0)
        except (TypeError, ValueError) as err:
            raise RecordingError(f"{path}: camera info image size is not a number") from err
        return w, h, K, D
    return None


def _opencv_storage(path: Path) -> tuple[int, int, FloatArray, FloatArray] | None:
    """(width, height, K, D) from an OpenCV calibration file (cv2.FileStorage YAML / XML)."""
    import cv2

    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_FORMAT_AUTO)
    except cv2.error:
        return None
    try:
        if not fs.isOpened():
            return None
        K = fs.getNode("camera_matrix").mat()
        if K is None:
            K = fs.getNode("cameraMatrix").mat()
        if K is None:
            return None
        D = fs.getNode("distortion_coefficients").mat()
        if D is None:
            D = fs.getNode("dist_coeffs").mat()
        if D is None:
            D = fs.getNode("distCoeffs").mat()
        w = fs.getNode("image_width").real()
        h = fs.getNode("image_height").real()
        return (
            int(w or 0),
            int(h or 0),
            np.asarray(K, dtype=np.float64).ravel(),
            np.zeros(5) if D is None else np.asarray(D, dtype=np.float64).ravel(),
        )
    finally:
        fs.release()


def load_camera_info(path: str | Path, width_px: int, height_px: int) -> PinholeCamera:
    """Intrinsics from a ROS camera_info YAML or an OpenCV calibration file (YAML / XML).

    The file's image size must match the video's (a file without a size is taken at the video's).

    Raises:
        RecordingError: unreadable, no camera matrix, zero / negative focal length, a size that
            does not match the video, or a distortion model other than plumb_bob (one line).
    """
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{p}: no such camera info file")
    text_head = p.read_bytes()[:64].lstrip()
    parsed = None
    if text_head.startswith(b"<?xml") or text_head.startswith(b"%YAML"):
        parsed = _opencv_storage(p)
    if parsed is None:
        parsed = _ros_yaml(p)
    if parsed is None:
        parsed = _opencv_storage(p)
    if parsed is None:
        raise RecordingError(
            f"{p}: not a camera info file (ROS camera_info YAML with camera_matrix, or an OpenCV "
            "calibration with camera_matrix)"
        )
    w, h, K, D = parsed
    if K.size != 9:
        raise RecordingError(f"{p}: camera_matrix has {K.size} numbers, expected 9 (3x3)")
    if not np.all(np.isfinite(K)):
        raise RecordingError(f"{p}: camera_matrix is not finite")
    fx, fy = float(K[0]), float(K[4])
    if fx <= 0 or fy <= 0:
        raise RecordingError(f"{p}: focal length must be positive, got fx={fx:g}, fy={fy:g}")
    if (w, h) == (0, 0):
        w, h = width_px, height_px
    if (w, h) != (width_px, height_px):
        raise RecordingError(
            f"{p}: camera info is for {w}x{h} images, the video is {width_px}x{height_px}"
        )
    if D.size > 5 and np.any(D[5:] != 0):
        raise RecordingError(
            f"{p}: {D.size} distortion coefficients; only plumb_bob (k1 k2 p1 p2 k3) is supported"
        )
    try:
        return PinholeCamera.from_camera_info(w, h, K, D[:5] if D.size else np.zeros(5))
    except InvalidInputError as err:
        raise RecordingError(f"{p}: {err}") from err


# -- telemetry ----------------------------------------------------------------------------------
@dataclass
class TelemetryTrack:
    """Pose and height above ground of a log, on the log's clock.

    Attributes:
        path, kind: the file and what it is (in words).
        origin_ns: the stamp (ns, `pose` clock) of t_s = 0; UNIX time when the log carries it.
        pose: ENU / FLU poses, stamps in ns on the `origin_ns` clock.
        agl_t_s, agl_m: height above ground at t_s; agl_source: in words.
        triggers_t_s: camera trigger / capture stamps (t_s).
        duration_s: the log's span.
        problems: one line each (no attitude, height not AGL, ...).
    """

    path: Path
    kind: str
    origin_ns: int
    pose: PoseTrack
    agl_t_s: FloatArray
    agl_m: FloatArray
    agl_source: str
    triggers_t_s: list[float] = field(default_factory=list)
    duration_s: float = 0.0
    problems: list[str] = field(default_factory=list)

    @property
    def pose_t_s(self) -> FloatArray:
        return np.asarray((self.pose.stamps_ns - self.origin_ns) / 1e9, dtype=np.float64)

    def stamp_ns(self, t_s: float) -> int:
        return self.origin_ns + int(round(t_s * 1e9))

    def agl_at(self, t_s: float) -> float | None:
        """Height above ground at t_s (linear), None outside the samples or not positive."""
        t = self.agl_t_s
        if t.size == 0 or not (t[0] - 0.05 <= t_s <= t[-1] + 0.05):
            return None
        v = float(np.interp(t_s, t, self.agl_m))
        return v if v > 0 and math.isfinite(v) else None


def _sign_continuous(q: FloatArray) -> FloatArray:
    q = q.copy()
    for i in range(1, len(q)):
        if float(np.dot(q[i - 1], q[i])) < 0:
            q[i] = -q[i]
    return q


def _from_autopilot_log(path: Path) -> TelemetryTrack:
    from safeland.recording.autopilot_log import read_autopilot_log

    log = read_autopilot_log(path)
    if not log.has_position:
        raise RecordingError(
            f"{path}: {log.format_name} has no position (no local position / odometry): "
            "the pipeline cannot be run without a pose"
        )
    problems: list[str] = []
    q = np.asarray(log.quat_wxyz, dtype=np.float64).copy()
    bad = ~np.all(np.isfinite(q), axis=1)
    if bad.all():
        problems.append("no attitude in the log: the camera is taken level, facing east")
    if bad.any():
        q[bad] = (1.0, 0.0, 0.0, 0.0)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    origin_ns = int(round((log.start_unix_s or 0.0) * 1e9))
    stamps = origin_ns + np.rint(log.pose_t_s * 1e9).astype(np.int64)
    keep = np.ones(stamps.size, bool)
    keep[1:] = np.diff(stamps) > 0
    pose = PoseTrack(stamps[keep], log.xyz_m[keep], _sign_continuous(q[keep]))
    src = log.height_source
    if src and src.startswith("not AGL"):
        problems.append("height above ground: none in the log; using height above home")
    return TelemetryTrack(
        path=path,
        kind=log.format_name,
        origin_ns=origin_ns,
        pose=pose,
        agl_t_s=np.asarray(log.height_t_s, dtype=np.float64),
        agl_m=np.asarray(log.height_m, dtype=np.float64),
        agl_source=src or "none",
        triggers_t_s=list(log.camera_triggers_t_s),
        duration_s=float(log.duration_s),
        problems=problems,
    )


def _from_recording(path: Path, config: SafelandConfig | None) -> TelemetryTrack:
    from safeland.recording.reader import open_flight

    flight = open_flight(path, config=config, require=())
    with flight:
        if "pose" not in flight.roles or len(flight.pose_track.stamps_ns) < 2:
            raise RecordingError(
                f"{path}: no position (no PoseStamped, Odometry or px4 VehicleOdometry topic): "
                "the pipeline cannot be run without a pose"
            )
        origin = int(flight.start_ns + flight.clock_offset_ns)
        pose = flight.pose_track
        problems: list[str] = []
        if "camera" in flight.roles:
            problems.append(
                f"its camera topic {flight.roles['camera']} is ignored: the frames come from "
                "the video"
            )
        if flight.agl_from_pose:
            problems.append("no AGL topic (Range): using the pose height above the world origin")
        agl_t: list[float] = []
        agl_v: list[float] = []
        for s in pose.stamps_ns.tolist():
            a = flight.agl_at(int(s))
            if a is not None:
                agl_t.append((int(s) - origin) / 1e9)
                agl_v.append(a)
        return TelemetryTrack(
            path=path,
            kind="recording",
            origin_ns=origin,
            pose=pose,
            agl_t_s=np.asarray(agl_t, dtype=np.float64),
            agl_m=np.asarray(agl_v, dtype=np.float64),
            agl_source="pose height" if flight.agl_from_pose else "Range topic",
            duration_s=flight.duration_s,
            problems=problems,
        )


def open_telemetry(path: str | Path, config: SafelandConfig | None = None) -> TelemetryTrack:
    """The pose and AGL of a ULog / DataFlash / tlog, or of a `.mcap` / rosbag2 / ROS 1 recording.

    Raises:
        RecordingError: missing, unreadable, or without position (one line naming the file).
    """
    from safeland.recording.sniff import sniff

    p = Path(path)
    kind = sniff(p).kind
    if kind == "missing":
        raise RecordingError(f"{p}: no such file or folder")
    if kind in ("ulog", "dataflash", "dataflash_text", "tlog"):
        return _from_autopilot_log(p)
    return _from_recording(p, config)


# -- image motion -------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class ImageMotion:
    """Per frame pair: the time between them (video clock) and the image's similarity motion.

    Attributes:
        t_s: midpoints of consecutive frames, seconds of video time.
        scale_rate: d log(scale) / dt, 1/s (the ground grows when the camera sinks).
        rot_rate: image rotation rate, rad/s (x right, y down; + = the yaw rate of a nadir camera).
        ok: pairs where enough features were tracked.
        frames: frames decoded; seconds: wall time.
    """

    t_s: FloatArray
    scale_rate: FloatArray
    rot_rate: FloatArray
    ok: npt.NDArray[np.bool_]
    frames: int
    seconds: float


def _similarity(prev: Any, cur: Any) -> tuple[float, float] | None:
    """(log scale, rotation rad) of `cur` against `prev` (grey images), None if not trackable."""
    import cv2

    p0 = cv2.goodFeaturesToTrack(prev, maxCorners=300, qualityLevel=0.01, minDistance=6)
    if p0 is None or len(p0) < 12:
        return None
    p1, st, _err = cv2.calcOpticalFlowPyrLK(prev, cur, p0, None, winSize=(21, 21), maxLevel=3)
    if p1 is None:
        return None
    good = st.reshape(-1) == 1
    if int(good.sum()) < 12:
        return None
    M, inl = cv2.estimateAffinePartial2D(
        p0[good], p1[good], method=cv2.RANSAC, ransacReprojThreshold=1.5
    )
    if M is None or inl is None or int(inl.sum()) < 10:
        return None
    a, b = float(M[0, 0]), float(M[1, 0])
    s = math.hypot(a, b)
    if not (s > 0 and math.isfinite(s)):
        return None
    return math.log(s), math.atan2(b, a)


def image_motion(info: VideoInfo, *, progress: Callable[[int], None] | None = None) -> ImageMotion:
    """Optical-flow scale and rotation rate of the whole video, one frame in memory at a time."""
    import cv2

    t0 = time.perf_counter()
    scale = min(1.0, MOTION_WIDTH_PX / max(1, info.width_px))
    size = (max(8, int(round(info.width_px * scale))), max(8, int(round(info.height_px * scale))))
    ts: list[float] = []
    sr: list[float] = []
    rr: list[float] = []
    ok: list[bool] = []
    prev = None
    prev_t = 0.0
    n = 0
    for t, img in video_frames(info):
        g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        if scale < 1.0:
            g = cv2.resize(g, size, interpolation=cv2.INTER_AREA)
        n += 1
        if prev is not None:
            dt = max(t - prev_t, 1e-6)
            m = _similarity(prev, g)
            ts.append(0.5 * (t + prev_t))
            ok.append(m is not None)
            sr.append(m[0] / dt if m is not None else 0.0)
            rr.append(m[1] / dt if m is not None else 0.0)
        prev, prev_t = g, t
        if progress is not None:
            progress(n)
    return ImageMotion(
        np.asarray(ts),
        np.asarray(sr),
        np.asarray(rr),
        np.asarray(ok, dtype=bool),
        n,
        time.perf_counter() - t0,
    )


# -- sync ---------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class VideoSync:
    """When the video's first frame was taken on the log's clock.

    Attributes:
        method: trigger | offset | auto.
        offset_s: t_log_s = t_video_s + offset_s.
        sharpness: the correlation peak's sharpness (auto; None otherwise).
        peak: the correlation at the peak (auto; None otherwise).
        signals: what auto correlated ("scale rate vs -vz/AGL", "rotation vs yaw rate").
        detail: one line of how (trigger counts, ...).
    """

    method: str
    offset_s: float
    sharpness: float | None = None
    peak: float | None = None
    signals: tuple[str, ...] = ()
    detail: str = ""

    def line(self) -> str:
        if self.method == "auto":
            return (
                f"sync auto: offset {self.offset_s:+.3f} s (peak {self.peak:.3f}, sharpness "
                f"{self.sharpness:.3f}; {', '.join(self.signals)})"
            )
        return f"sync {self.method}: offset {self.offset_s:+.3f} s" + (
            f" ({self.detail})" if self.detail else ""
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "offset_s": round(self.offset_s, 4),
            "sharpness": None if self.sharpness is None else round(self.sharpness, 4),
            "peak": None if self.peak is None else round(self.peak, 4),
            "signals": list(self.signals),
        }


def parse_sync(text: str | None) -> tuple[str | None, float | None]:
    """`--sync` -> (method or None for the default rule, offset for offset=S).

    Raises:
        SafelandError: anything but trigger, auto or offset=S with a finite S.
    """
    if text is None:
        return None, None
    s = text.strip().lower()
    if s in ("trigger", "auto"):
        return s, None
    if s.startswith("offset="):
        try:
            v = float(s.split("=", 1)[1])
        except ValueError:
            v = math.nan
        if math.isfinite(v):
            return "offset", v
    raise SafelandError(f"--sync {text!r}: expected trigger, offset=S (seconds) or auto")


def _trigger_sync(track: TelemetryTrack, frame_t_s: FloatArray | None) -> VideoSync:
    trig = np.asarray(sorted(track.triggers_t_s), dtype=np.float64)
    if frame_t_s is None or frame_t_s.size == 0:
        return VideoSync("trigger", float(trig[0]), detail=f"{trig.size} triggers")
    n = min(trig.size, frame_t_s.size)
    d = trig[:n] - frame_t_s[:n]
    off = float(np.median(d))
    spread = float(np.max(np.abs(d - off))) if n else 0.0
    detail = f"{trig.size} triggers for {frame_t_s.size} frames, pairs agree within {spread:.3f} s"
    return VideoSync("trigger", off, detail=detail)


def _yaw(q: FloatArray) -> FloatArray:
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.unwrap(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def _spread(x: FloatArray, w: FloatArray | None) -> float:
    """Peak-to-peak of the samples a mask keeps (0 when none)."""
    v = x if w is None else x[w > 0]
    return float(np.ptp(v)) if v.size else 0.0


def _auto_sync(
    track: TelemetryTrack,
    motion: ImageMotion,
    *,
    hz: float,
    min_overlap_s: float = 3.0,
    what: str,
) -> VideoSync:
    dt = 1.0 / hz
    lt = track.pose_t_s
    if motion.t_s.size < 4 or int(motion.ok.sum()) < 4:
        raise SafelandError(f"{what}: too few frames with trackable image motion to sync by")
    if lt.size < 4:
        raise SafelandError(f"{what}: the log has fewer than 4 poses to sync by")
    gl = np.arange(lt[0], lt[-1], dt)
    gv = np.arange(motion.t_s[0], motion.t_s[-1], dt)
    if gv.size < int(min_overlap_s * hz):
        raise SafelandError(
            f"{what}: the video is under {min_overlap_s:g} s long, too short to sync"
        )
    min_overlap = max(int(min_overlap_s * hz), gv.size // 2)
    k = max(1, int(round(0.3 * hz)))
    vm_ok = motion.ok
    # the video's samples between two tracked frame pairs count; untracked stretches do not
    wv = (np.interp(gv, motion.t_s, vm_ok.astype(np.float64)) > 0.99).astype(np.float64)
    curves: list[FloatArray] = []
    used: list[str] = []
    # scale rate against -vz / AGL = -d log(AGL) / dt; the last metre and rates beyond
    # SCALE_RATE_MAX are left out on both sides (a rangefinder's centimetres, a blurred close-up)
    if track.agl_t_s.size >= 4:
        h_raw = np.interp(gl, track.agl_t_s, track.agl_m)
        log_sr = -np.gradient(smooth(np.log(np.maximum(h_raw, 0.1)), k), dt)
        wl = ((h_raw >= SCALE_MIN_AGL_M) & (np.abs(log_sr) <= SCALE_RATE_MAX)).astype(np.float64)
        vid_sr = smooth(np.interp(gv, motion.t_s[vm_ok], motion.scale_rate[vm_ok]), k)
        ws = wv * (np.abs(vid_sr) <= SCALE_RATE_MAX)
        if _spread(log_sr, wl) > 0.02 and _spread(vid_sr, ws) > 0.005:
            curves.append(
                ncc(zscore(log_sr), zscore(vid_sr), min_overlap, by_overlap=True, wa=wl, wb=ws)
            )
            used.append("image scale rate vs -vz/AGL")
    # rotation rate against the yaw rate
    yaw = _yaw(np.asarray(track.pose.quat_wxyz, dtype=np.float64))
    if yaw.size >= 4:
        yr = np.gradient(smooth(np.interp(gl, lt, yaw), k), dt)
        vid_rr = smooth(np.interp(gv, motion.t_s[vm_ok], motion.rot_rate[vm_ok]), k)
        if _spread(yr, None) > 0.05 and _spread(vid_rr, wv) > 0.02:
            curves.append(ncc(zscore(yr), zscore(vid_rr), min_overlap, by_overlap=True, wb=wv))
            used.append("image rotation vs yaw rate")
    if not curves:
        raise SafelandError(
            f"{what}: flat correlation peak: the log neither climbs, sinks nor turns while the "
            "video runs (no motion to sync by); give --sync offset=S"
        )
    c = np.mean(np.stack(curves), axis=0)
    try:
        pk = correlation_peak(c, gv.size, hz, what=what)
    except SafelandError as err:
        raise SafelandError(f"{err}; give --sync offset=S") from err
    off = pk.offset_s(float(gl[0]), float(gv[0]), hz)
    return VideoSync("auto", off, sharpness=pk.sharpness, peak=pk.peak, signals=tuple(used))


def sync_video(
    track: TelemetryTrack,
    video: VideoInfo,
    method: str | None = None,
    offset_s: float | None = None,
    *,
    motion: ImageMotion | None = None,
) -> VideoSync:
    """Put the video on the log's clock: triggers first, then a given offset, then auto.

    `method` None is that rule (triggers when the log has them, else the given offset, else
    auto); a named method is used or refused.

    Raises:
        SafelandError: `trigger` without triggers in the log; a flat auto peak (one line).
    """
    has_trig = len(track.triggers_t_s) >= 2
    if method is None:
        method = "trigger" if has_trig else "offset" if offset_s is not None else "auto"
    if method == "trigger":
        if not has_trig:
            raise SafelandError(
                f"{track.path}: --sync trigger: the log has {len(track.triggers_t_s)} camera "
                "trigger / capture messages (CAMERA_FEEDBACK, CAMERA_IMAGE_CAPTURED, "
                "camera_capture / camera_trigger, CAM / TRIG); use offset=S or auto"
            )
        times: list[float] = [t for t, _ in _frame_times(video)]
        return _trigger_sync(track, np.asarray(times))
    if method == "offset":
        if offset_s is None:
            raise SafelandError("--sync offset=S: give S in seconds")
        return VideoSync("offset", float(offset_s), detail="given")
    if method != "auto":
        raise SafelandError(f"--sync {method!r}: expected trigger, offset=S or auto")
    m = motion if motion is not None else image_motion(video)
    hz = max(20.0, 4.0 * video.fps) if video.fps > 0 else 40.0
    return _auto_sync(track, m, hz=hz, what=f"{video.path}: --sync auto against {track.path}")


def _frame_times(video: VideoInfo) -> Iterator[tuple[float, None]]:
    for t, _img in video_frames(video):
        yield t, None


# -- the flight ---------------------------------------------------------------------------------
class VideoFlight(Flight):
    """A video and a telemetry track as a `Flight` for the offline loop (`process`).

    Frames carry the video's images, the pose interpolated to each (lerp + slerp, ENU / FLU), the
    AGL interpolated to it and `camera` (from camera info, else the configured camera at the
    video's size). Frames outside the log's poses or heights are skipped and counted
    (`no_pose`, `no_agl`). `raw_messages` is False: there is nothing to copy, so a re-recording
    writes each frame (`Recorder.write_frame`).

    Raises:
        RecordingError: the video does not overlap the log's poses at the offset by at least
            `MIN_OVERLAP_S` (one line naming both spans).
    """

    raw_messages = False

    def __init__(  # noqa: D107 - the class says it
        self,
        track: TelemetryTrack,
        video: VideoInfo,
        offset_s: float,
        camera: PinholeCamera | None = None,
        *,
        config: SafelandConfig | None = None,
        frame_count: int | None = None,
    ) -> None:
        self.path = video.path
        self.track = track
        self.video = video
        self.offset_s = float(offset_s)
        self.config = config or SafelandConfig()
        cc = self.config.camera
        self.camera_source = "camera info" if camera is not None else "configured"
        self.camera = camera or PinholeCamera.from_hfov(
            video.width_px, video.height_px, cc.hfov_deg, cc.distortion
        )
        self.T_body_cam = T_body_cam_nadir(cc.mount_pitch_deg)
        self.skipped: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self.problems = list(track.problems)
        self.truncated = False
        self.bytes_total = video.path.stat().st_size
        self.index_wall_s = 0.0
        self.decode_s = 0.0
        self.pose_track = track.pose
        self.agl_from_pose = False
        self.clock_offset_ns = 0
        self.recorded_states: list[dict[str, Any]] = []
        self.roles = {"camera": str(video.path), "pose": str(track.path), "agl": str(track.path)}
        self.types: dict[str, str] = {}
        self.counts: Counter[str] = Counter()
        self._infos: list[tuple[int, PinholeCamera]] = []
        self._people: dict[int, npt.NDArray[np.float64]] = {}
        n = frame_count if frame_count is not None else video.frames
        self._n_frames = int(n)
        lt = track.pose_t_s
        v0 = self.offset_s
        v1 = self.offset_s + ((n - 1) / video.fps if video.fps > 0 and n > 1 else video.duration_s)
        lo, hi = max(v0, float(lt[0])), min(v1, float(lt[-1]))
        if hi - lo < MIN_OVERLAP_S:
            raise RecordingError(
                f"{video.path}: the video (log t {v0:.2f} to {v1:.2f} s at offset {v0:+.3f} s) "
                f"does not overlap the poses of {track.path.name} ({lt[0]:.2f} to {lt[-1]:.2f} s)"
                + (f" by {MIN_OVERLAP_S:g} s" if hi > lo else "")
            )
        self.start_ns = track.origin_ns
        self.end_ns = track.stamp_ns(hi)
        self._t_first_s, self._t_last_s = lo, hi

    @property
    def duration_s(self) -> float:
        """The span of the video inside the log's poses, seconds."""
        return max(0.0, self._t_last_s - self._t_first_s)

    @property
    def camera_count(self) -> int:
        return self._n_frames

    def t_s(self, stamp_ns: int) -> float:
        """Seconds on the log's clock (its `t_s`)."""
        return (int(stamp_ns) - self.track.origin_ns) / 1e9

    def agl_at(self, stamp_ns: int) -> float | None:
        return self.track.agl_at(self.t_s(stamp_ns))

    def camera_at(self, stamp_ns: int, width: int, height: int) -> PinholeCamera:
        cam = self.camera
        if (cam.width_px, cam.height_px) != (width, height):
            cam = cam.resized(width, height)
        return cam

    def frames(
        self,
        *,
        images: bool = True,
        truth: bool = True,
        segmentation: bool = False,
        require: tuple[str, ...] = (),
        on_message: Callable[[RawMessage], None] | None = None,
        max_pending: int = 256,
    ) -> Iterator[Frame]:
        """Yield a `Frame` per video frame inside the log's poses and heights.

        Raises:
            RecordingError: a segmenter that needs truth or a recorded segmentation.
        """
        for need in require:
            raise RecordingError(f"{self.path}: a video has no {need} to run on")
        self.skipped = Counter()
        self.decode_s = 0.0
        n = 0
        t_dec = time.perf_counter()
        for t_v, img in video_frames(self.video):
            n += 1
            t_log = t_v + self.offset_s
            stamp = self.track.stamp_ns(t_log)
            T = self.pose_track.at(stamp) if t_log <= self._t_last_s + 1e-6 else None
            if T is None or t_log < float(self.track.pose_t_s[0]):
                self.skipped["no_pose"] += 1
                self.decode_s += time.perf_counter() - t_dec
                t_dec = time.perf_counter()
                continue
            agl = self.track.agl_at(t_log)
            if agl is None:
                self.skipped["no_agl"] += 1
                self.decode_s += time.perf_counter() - t_dec
                t_dec = time.perf_counter()
                continue
            h, w = img.shape[:2]
            frame = Frame(
                stamp_ns=stamp,
                camera=self.camera_at(stamp, w, h),
                T_world_body=T,
                agl_m=agl,
                T_body_cam=self.T_body_cam,
                image=img,  # decoded anyway; a re-recording writes it
            )
            self.decode_s += time.perf_counter() - t_dec
            yield frame
            t_dec = time.perf_counter()
        self._n_frames = n

    def as_cdr(self, m: RawMessage) -> tuple[str, bytes] | None:
        return None

    def close(self) -> None:
        """Nothing stays open between frames() calls."""
