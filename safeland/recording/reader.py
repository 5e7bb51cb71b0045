"""`open_flight(path) -> Flight`: a recorded flight as `Frame`s, whatever wrote it.

```python
with open_flight("flight.mcap") as flight:
    for frame in flight.frames():
        decision = pipeline.step(frame)
```

Roles are detected by message type (docs/method.md §8); `topics={"pose": "/x"}`
overrides. Poses come out in ENU / FLU in the recording's own world frame: PX4 NED
`VehicleOdometry` is converted with `ned_frd_to_enu_flu`, with no origin shift. The pose is
interpolated to each image stamp (linear position, slerp attitude); AGL is the nearest `Range`
within a tolerance. Frames lacking either are skipped and counted in `Flight.skipped`; NaN poses,
out-of-order and duplicate stamps are dropped and counted in `Flight.dropped`.

Two passes over the file: the first reads every light message (pose, AGL, intrinsics, state), the
second streams the images, so memory stays bounded by the light topics.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from collections import Counter, OrderedDict
from collections.abc import Callable, Iterator, Mapping
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt

from safeland.core.camera import PinholeCamera
from safeland.core.classes import NUM_CLASSES
from safeland.core.config import SafelandConfig
from safeland.core.errors import InvalidInputError, RecordingError, SafelandWarning
from safeland.core.geometry import T_body_cam_nadir, make_T, ned_frd_to_enu_flu, rot_from_quat
from safeland.core.pipeline import Frame
from safeland.recording.sources import DecodeError, RawMessage, Source, open_source

__all__ = ["ROLE_TYPES", "Flight", "PoseTrack", "open_flight"]

#: role -> accepted message types, in order of preference
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "camera": ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image"),
    "camera_info": ("sensor_msgs/msg/CameraInfo",),
    "pose": (
        "geometry_msgs/msg/PoseStamped",
        "nav_msgs/msg/Odometry",
        "px4_msgs/msg/VehicleOdometry",
    ),
    "agl": ("sensor_msgs/msg/Range",),
    "truth": ("sensor_msgs/msg/Image",),
    "people": ("geometry_msgs/msg/PoseArray",),
    "segmentation": ("sensor_msgs/msg/Image",),
    "state": ("std_msgs/msg/String",),
    "events": ("std_msgs/msg/String",),
}
#: roles whose messages are images, read in the second pass
HEAVY_ROLES = ("camera", "truth", "segmentation")
#: topics our own pipeline writes; never taken as inputs
OUTPUT_PREFIXES = ("/safeland/", "/recorded/")

_PX4_ODOM = "px4_msgs/msg/VehicleOdometry"
#: header stamps and log times further apart than this are on different clocks
_CLOCK_TOLERANCE_NS = 10_000_000_000


def _is_truth_topic(topic: str) -> bool:
    t = topic.lower()
    return "semantic" in t or t.startswith("/sim/")


def _detect_roles(
    types: Mapping[str, str], counts: Mapping[str, int], override: Mapping[str, str]
) -> dict[str, str]:
    """role -> topic: overrides first, then by type (preference order, then message count)."""
    roles: dict[str, str] = {}
    for role, topic in override.items():
        if role not in ROLE_TYPES:
            raise RecordingError(
                f"--topic {role}={topic}: unknown role (one of {', '.join(ROLE_TYPES)})"
            )
        if topic not in types:
            raise RecordingError(f"--topic {role}={topic}: no such topic in the recording")
        if types[topic] not in ROLE_TYPES[role]:
            raise RecordingError(
                f"--topic {role}={topic}: type {types[topic]} is not one of "
                + ", ".join(ROLE_TYPES[role])
            )
        roles[role] = topic
    taken = set(roles.values())

    def pick(role: str, ok: Callable[[str], bool]) -> None:
        if role in roles:
            return
        best: tuple[int, int, str] | None = None
        for topic, msgtype in types.items():
            if topic in taken or msgtype not in ROLE_TYPES[role] or not ok(topic):
                continue
            key = (-ROLE_TYPES[role].index(msgtype), counts.get(topic, 0), topic)
            if best is None or key[:2] > best[:2]:
                best = key
        if best is not None:
            roles[role] = best[2]
            taken.add(best[2])

    def is_input(t: str) -> bool:
        return not t.startswith(OUTPUT_PREFIXES)

    pick("segmentation", lambda t: t == "/safeland/segmentation")
    pick("state", lambda t: t == "/safeland/state")
    pick("events", lambda t: t == "/safeland/events")
    pick("truth", lambda t: is_input(t) and _is_truth_topic(t))
    pick("camera", lambda t: is_input(t) and not _is_truth_topic(t))
    for role in ("camera_info", "pose", "agl", "people"):
        pick(role, is_input)
    return roles


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


@dataclass
class PoseTrack:
    """Poses on a time axis; `at(stamp_ns)` interpolates (lerp + slerp) within `max_gap_ns`.

    Attributes:
        stamps_ns: (N,) strictly increasing.
        xyz_m: (N, 3) ENU positions.
        quat_wxyz: (N, 4) FLU -> ENU attitudes, sign-continuous.
    """

    stamps_ns: npt.NDArray[np.int64]
    xyz_m: npt.NDArray[np.float64]
    quat_wxyz: npt.NDArray[np.float64]
    max_gap_ns: int = 500_000_000
    tolerance_ns: int = 100_000_000

    def at(self, stamp_ns: int) -> npt.NDArray[np.float64] | None:
        """`T_world_body` at a stamp, or None when no pose brackets it closely enough."""
        t = self.stamps_ns
        n = len(t)
        if n == 0:
            return None
        i = int(np.searchsorted(t, stamp_ns))
        if i < n and t[i] == stamp_ns:
            return self._T(self.xyz_m[i], self.quat_wxyz[i])
        if 0 < i < n and t[i] - t[i - 1] <= self.max_gap_ns:
            a = (stamp_ns - t[i - 1]) / float(t[i] - t[i - 1])
            p = (1 - a) * self.xyz_m[i - 1] + a * self.xyz_m[i]
            q = _slerp(self.quat_wxyz[i - 1], self.quat_wxyz[i], a)
            return self._T(p, q)
        if i == 0:
            j = 0
        elif i >= n:
            j = n - 1
        else:
            j = i if (t[i] - stamp_ns) < (stamp_ns - t[i - 1]) else i - 1
        if abs(int(t[j]) - stamp_ns) <= self.tolerance_ns:
            return self._T(self.xyz_m[j], self.quat_wxyz[j])
        return None

    @staticmethod
    def _T(p: npt.NDArray[np.float64], q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        return make_T(rot_from_quat(*q), p)


def _slerp(
    q0: npt.NDArray[np.float64], q1: npt.NDArray[np.float64], a: float
) -> npt.NDArray[np.float64]:
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + a * (q1 - q0)
        return np.asarray(q / np.linalg.norm(q))
    th = math.acos(min(d, 1.0))
    s = math.sin(th)
    return np.asarray((math.sin((1 - a) * th) * q0 + math.sin(a * th) * q1) / s)


@dataclass
class _Group:
    """Heavy messages sharing one header stamp (camera + truth + segmentation)."""

    stamp_ns: int
    log_ns: int
    parts: dict[str, Any] = field(default_factory=dict)


class Flight:
    """A recorded flight opened by `open_flight`; iterate `frames()` once or more.

    Attributes:
        path: the recording.
        roles: role -> topic (camera, camera_info, pose, agl, truth, people, segmentation, state).
        types: topic -> message type; counts: topic -> messages.
        start_ns, end_ns: first and last log time of any message.
        skipped: frames skipped by reason (no_pose, no_agl, duplicate_stamp, ...), after `frames()`.
        dropped: input messages dropped by reason (pose_nan, pose_out_of_order, agl_invalid, ...).
        problems: file-level problems (truncation, skipped chunks / channels), also warned once.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        topics: Mapping[str, str] | None = None,
        config: SafelandConfig | None = None,
        require: tuple[str, ...] = ("camera", "pose"),
        agl_tolerance_s: float = 0.25,
        pose_max_gap_s: float = 0.5,
    ) -> None:
        self.path = Path(path)
        self.config = config or SafelandConfig()
        self._src: Source = open_source(self.path)
        self.skipped: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self._agl_tol_ns = int(agl_tolerance_s * 1e9)
        self._pose_gap_ns = int(pose_max_gap_s * 1e9)
        self.bytes_total = self._src.bytes_total
        self.index_wall_s = 0.0
        try:
            self._index(dict(topics or {}), require)
        except BaseException:
            self._src.close()  # a refused recording leaves no open file behind
            raise

    # -- pass 1 -------------------------------------------------------------------------------
    def _index(self, override: dict[str, str], require: tuple[str, ...]) -> None:
        t0 = time.perf_counter()
        src = self._src
        light: dict[str, list[RawMessage]] = {}
        log_min, log_max = None, None
        heavy_types = {"sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"}
        self._heavy_log: dict[str, list[int]] = {}
        #: header stamps present per image topic, so pass 2 knows which parts a frame will get
        self._heavy_stamps: dict[str, set[int]] = {}
        self._heavy_first: dict[str, tuple[int, int]] = {}
        wanted_types = {t for ts in ROLE_TYPES.values() for t in ts} - heavy_types

        def want(topic: str, msgtype: str) -> bool:
            return msgtype in wanted_types or msgtype in heavy_types

        for m in src.scan(want):
            if log_min is None or m.log_time_ns < log_min:
                log_min = m.log_time_ns
            if log_max is None or m.log_time_ns > log_max:
                log_max = m.log_time_ns
            if m.msgtype in heavy_types:
                self._heavy_log.setdefault(m.topic, []).append(m.log_time_ns)
                stamp = src.header_stamp_ns(m)
                self._heavy_stamps.setdefault(m.topic, set()).add(stamp if stamp else m.log_time_ns)
                if stamp and m.topic not in self._heavy_first:
                    self._heavy_first[m.topic] = (stamp, m.log_time_ns)
                continue
            light.setdefault(m.topic, []).append(
                RawMessage(m.topic, m.msgtype, m.log_time_ns, bytes(m.data), m.conn)
            )
        self.types = dict(src.types)
        self.counts = Counter(src.counts)
        total = sum(self.counts.values())
        self.start_ns = int(log_min or 0)
        self.end_ns = int(log_max or 0)
        self.problems = list(src.problems)
        self.truncated = src.truncated
        name = self.path.name
        if src.truncated:
            warnings.warn(
                f"{name}: recording truncated; recovered {total} messages "
                f"({self._n_heavy_camera(override)} camera frames) before the cut",
                SafelandWarning,
                stacklevel=3,
            )
        if src.bad_chunks:
            warnings.warn(
                f"{name}: {src.bad_chunks} corrupt chunk(s) skipped; read {total} messages "
                "from the rest",
                SafelandWarning,
                stacklevel=3,
            )
        for p in src.problems:
            if p.startswith("channel "):
                warnings.warn(f"{name}: {p}", SafelandWarning, stacklevel=3)
        self.roles = _detect_roles(self.types, self.counts, override)
        for role in require:
            if role not in self.roles or self.counts.get(self.roles[role], 0) == 0:
                raise RecordingError(self._missing(role, total))
        # header stamps on another clock than the log times (sim time vs wall time): the offset
        # maps log times onto the header clock (for stampless messages and PX4 boot times)
        first = self._heavy_first.get(self.roles.get("camera", ""))
        self.clock_offset_ns = 0
        if first is not None and abs(first[0] - first[1]) > _CLOCK_TOLERANCE_NS:
            self.clock_offset_ns = first[0] - first[1]
        self._decode_light(light)
        self.agl_from_pose = "agl" not in self.roles
        if self.agl_from_pose and "camera" in self.roles:
            warnings.warn(
                f"{name}: no AGL topic (sensor_msgs/msg/Range): using the pose height above the "
                "world origin as AGL (flat ground at z = 0 assumed)",
                SafelandWarning,
                stacklevel=3,
            )
        self.index_wall_s = time.perf_counter() - t0

    def _n_heavy_camera(self, override: Mapping[str, str]) -> int:
        roles = _detect_roles(self.types, self.counts, override) if self.types else {}
        cam = roles.get("camera")
        return len(self._heavy_log.get(cam, [])) if cam else 0

    def _missing(self, role: str, total: int) -> str:
        what = {
            "camera": "camera topic (sensor_msgs CompressedImage or Image)",
            "pose": "pose topic (PoseStamped, Odometry or px4 VehicleOdometry)",
        }.get(role, f"{role} topic")
        listing = ", ".join(
            f"{t} ({self.types.get(t, '?')}) x{self.counts.get(t, 0)}" for t in sorted(self.types)
        )
        if role in self.roles:
            return f"{self.path}: no messages on the {what} {self.roles[role]}"
        return (
            f"{self.path}: not a flight: no {what}; {total} messages on {len(self.types)} topics"
            + (f": {listing}" if listing else "")
        )[:600]

    def _decode(self, m: RawMessage) -> Any | None:
        try:
            return self._src.decode(m)
        except DecodeError:
            self.dropped[f"{m.topic}:undecodable"] += 1
            return None

    def _decode_light(self, light: dict[str, list[RawMessage]]) -> None:
        r = self.roles
        self.pose_track = self._poses(light.get(r.get("pose", ""), []))
        self._agl_t, self._agl_m = self._agl(light.get(r.get("agl", ""), []))
        self._infos: list[tuple[int, PinholeCamera]] = []
        for m in light.get(r.get("camera_info", ""), []):
            msg = self._decode(m)
            if msg is None:
                continue
            try:
                # ROS 2 names the arrays d / k, ROS 1 D / K
                dd = getattr(msg, "d", None)
                dd = msg.D if dd is None else dd
                kk = getattr(msg, "k", None)
                kk = msg.K if kk is None else kk
                d = list(dd) if len(dd) else [0.0] * 5
                cam = PinholeCamera.from_camera_info(msg.width, msg.height, kk, d)
            except (InvalidInputError, ValueError):
                self.dropped["camera_info_invalid"] += 1
                continue
            self._infos.append((_stamp_ns(msg.header), cam))
        self._infos.sort(key=lambda x: x[0])
        self._people: dict[int, npt.NDArray[np.float64]] = {}
        for m in light.get(r.get("people", ""), []):
            msg = self._decode(m)
            if msg is not None:
                xy = np.array([[p.position.x, p.position.y] for p in msg.poses], dtype=np.float64)
                self._people[_stamp_ns(msg.header)] = xy.reshape(-1, 2)
        self.recorded_states: list[dict[str, Any]] = self._json(light.get(r.get("state", ""), []))
        self.recorded_events: list[dict[str, Any]] = self._json(light.get(r.get("events", ""), []))

    def _json(self, msgs: list[RawMessage]) -> list[dict[str, Any]]:
        out = []
        for m in msgs:
            msg = self._decode(m)
            if msg is None:
                continue
            with suppress(ValueError):
                d = json.loads(msg.data)
                if isinstance(d, dict):
                    out.append(d)
        return out

    def _poses(self, msgs: list[RawMessage]) -> PoseTrack:
        ts: list[int] = []
        ps: list[npt.NDArray[np.float64]] = []
        qs: list[npt.NDArray[np.float64]] = []
        for m in msgs:
            msg = self._decode(m)
            if msg is None:
                continue
            if m.msgtype == _PX4_ODOM:
                stamp = int(msg.timestamp) * 1000
                ref = m.log_time_ns + self.clock_offset_ns
                if abs(stamp - ref) > _CLOCK_TOLERANCE_NS:
                    stamp = ref  # PX4 boot time, not the recording's clock
                p = np.asarray(msg.position, dtype=np.float64)
                q = np.asarray(msg.q, dtype=np.float64)
                if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
                    self.dropped["pose_nan"] += 1
                    continue
                try:
                    T = ned_frd_to_enu_flu(p, rot_from_quat(*q))
                except InvalidInputError:
                    self.dropped["pose_nan"] += 1
                    continue
                from safeland.core.geometry import quat_from_rot

                p_enu, q_enu = T[:3, 3], np.array(quat_from_rot(T[:3, :3]))
            else:
                pose = msg.pose.pose if m.msgtype == "nav_msgs/msg/Odometry" else msg.pose
                stamp = _stamp_ns(msg.header) or m.log_time_ns + self.clock_offset_ns
                o = pose.orientation
                p_enu = np.array(
                    [pose.position.x, pose.position.y, pose.position.z], dtype=np.float64
                )
                q_enu = np.array([o.w, o.x, o.y, o.z], dtype=np.float64)
                nq = float(np.linalg.norm(q_enu))
                if not (np.all(np.isfinite(p_enu)) and math.isfinite(nq) and nq > 1e-9):
                    self.dropped["pose_nan"] += 1
                    continue
                q_enu = q_enu / nq
            if ts and stamp <= ts[-1]:
                self.dropped["pose_duplicate" if stamp == ts[-1] else "pose_out_of_order"] += 1
                continue
            if qs and float(np.dot(qs[-1], q_enu)) < 0:
                q_enu = -q_enu
            ts.append(stamp)
            ps.append(p_enu)
            qs.append(q_enu)
        return PoseTrack(
            np.asarray(ts, dtype=np.int64),
            np.asarray(ps, dtype=np.float64).reshape(-1, 3),
            np.asarray(qs, dtype=np.float64).reshape(-1, 4),
            max_gap_ns=self._pose_gap_ns,
        )

    def _agl(self, msgs: list[RawMessage]) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        ts: list[int] = []
        vals: list[float] = []
        for m in msgs:
            msg = self._decode(m)
            if msg is None:
                continue
            r = float(msg.range)
            lo, hi = float(msg.min_range), float(msg.max_range)
            if not math.isfinite(r) or r <= 0 or (hi > 0 and not (lo <= r <= hi)):
                self.dropped["agl_invalid"] += 1
                continue
            stamp = _stamp_ns(msg.header) or m.log_time_ns + self.clock_offset_ns
            if ts and stamp <= ts[-1]:
                self.dropped["agl_duplicate" if stamp == ts[-1] else "agl_out_of_order"] += 1
                continue
            ts.append(stamp)
            vals.append(r)
        return np.asarray(ts, dtype=np.int64), np.asarray(vals, dtype=np.float64)

    # -- queries ------------------------------------------------------------------------------
    @property
    def duration_s(self) -> float:
        """Span of the recording's log times, seconds."""
        return max(0.0, (self.end_ns - self.start_ns) / 1e9)

    @property
    def camera_count(self) -> int:
        """Camera messages in the recording (frames before skipping)."""
        return int(self.counts.get(self.roles.get("camera", ""), 0))

    def t_s(self, stamp_ns: int) -> float:
        """Seconds from the recording's first message (a header stamp, on the log clock)."""
        return (int(stamp_ns) - self.clock_offset_ns - self.start_ns) / 1e9

    def agl_at(self, stamp_ns: int) -> float | None:
        """Nearest valid AGL within the tolerance, metres (pose height without a Range topic)."""
        if self.agl_from_pose:
            T = self.pose_track.at(stamp_ns)
            z = None if T is None else float(T[2, 3])
            return z if z is not None and z > 0 else None
        t = self._agl_t
        if len(t) == 0:
            return None
        i = int(np.searchsorted(t, stamp_ns))
        best = None
        for j in (i - 1, i):
            if 0 <= j < len(t):
                d = abs(int(t[j]) - stamp_ns)
                if d <= self._agl_tol_ns and (best is None or d < best[0]):
                    best = (d, j)
        return None if best is None else float(self._agl_m[best[1]])

    def camera_at(self, stamp_ns: int, width: int, height: int) -> PinholeCamera:
        """Intrinsics: the latest CameraInfo at or before the stamp, else the configured camera."""
        cam = None
        for s, c in self._infos:
            if s <= stamp_ns or cam is None:
                cam = c
            if s > stamp_ns:
                break
        if cam is None:
            cc = self.config.camera
            cam = PinholeCamera.from_hfov(width, height, cc.hfov_deg, cc.distortion)
        if (cam.width_px, cam.height_px) != (width, height):
            cam = cam.resized(width, height)
        return cam

    # -- pass 2 -------------------------------------------------------------------------------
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
        """Yield `Frame`s in stamp order with pose, AGL and intrinsics at each image stamp.

        Args:
            images: decode the camera images (False: `Frame.image` is None; saves ~1.3 ms a JPEG).
            truth: attach `/sim/semantic` class ids as `truth_classes`.
            segmentation: attach a recorded `/safeland/segmentation` as a one-hot `softmax`.
            require: companions a frame must have ("truth", "segmentation"), else it is skipped.
            on_message: called with every raw message of the recording, in storage order
                (for copying inputs into another recording).
            max_pending: frames held while waiting for their truth / segmentation, at most.
        """
        self.skipped = Counter()
        self.decode_s = 0.0
        r = self.roles
        heavy = {r["camera"]: "camera"} if "camera" in r else {}
        if (truth or "truth" in require) and "truth" in r:
            heavy[r["truth"]] = "truth"
        if (segmentation or "segmentation" in require) and "segmentation" in r:
            heavy[r["segmentation"]] = "segmentation"
        for need in require:
            if need not in r:
                raise RecordingError(f"{self.path}: no {need} topic to run on")
        expected = {role: self._heavy_stamps.get(topic, set()) for topic, role in heavy.items()}
        pending: OrderedDict[int, _Group] = OrderedDict()
        last_stamp: int | None = None

        def want(topic: str, msgtype: str) -> bool:
            return on_message is not None or topic in heavy

        def complete(g: _Group) -> bool:
            return all(r in g.parts for r, st in expected.items() if g.stamp_ns in st)

        def flush(force: bool) -> Iterator[Frame]:
            """Emit groups from the head while complete (all, at the end; the oldest past the
            bound), so frames come out in arrival order whatever the storage order of parts."""
            nonlocal last_stamp
            while pending:
                stamp, g = next(iter(pending.items()))
                if not (force or complete(g) or len(pending) > max_pending):
                    break
                pending.popitem(last=False)
                if "camera" not in g.parts:
                    continue
                if last_stamp is not None and stamp <= last_stamp:
                    self.skipped["duplicate_stamp" if stamp == last_stamp else "out_of_order"] += 1
                    continue
                frame = self._frame(g, images=images, require=require)
                if frame is not None:
                    last_stamp = stamp
                    yield frame

        for m in self._src.scan(want):
            if on_message is not None:
                on_message(m)
            role = heavy.get(m.topic)
            if role is None:
                continue
            t0 = time.perf_counter()
            msg = self._decode(m)
            self.decode_s += time.perf_counter() - t0
            if msg is None:
                if role == "camera":
                    self.skipped["undecodable_image"] += 1
                continue
            stamp = _stamp_ns(msg.header) or m.log_time_ns + self.clock_offset_ns
            g = pending.get(stamp)
            if g is None:
                if role != "camera" and last_stamp is not None and stamp <= last_stamp:
                    continue  # a companion of a frame already emitted (its duplicate)
                g = pending[stamp] = _Group(stamp, m.log_time_ns)
            if role in g.parts:
                if role == "camera":
                    self.skipped["duplicate_stamp"] += 1
                continue
            g.parts[role] = msg
            yield from flush(False)
        yield from flush(True)

    def _frame(self, g: _Group, *, images: bool, require: tuple[str, ...]) -> Frame | None:
        stamp = g.stamp_ns
        t0 = time.perf_counter()
        cam_msg = g.parts["camera"]
        image, size = self._image(cam_msg, decode=images)
        self.decode_s += time.perf_counter() - t0
        if size is None:
            self.skipped["undecodable_image"] += 1
            return None
        for need in require:
            if need not in g.parts:
                self.skipped[f"no_{need}"] += 1
                return None
        T = self.pose_track.at(stamp)
        if T is None:
            self.skipped["no_pose"] += 1
            return None
        agl = self.agl_at(stamp)
        if agl is None:
            self.skipped["no_agl"] += 1
            return None
        w, h = size
        camera = self.camera_at(stamp, w, h)
        truth_ids = None
        if "truth" in g.parts:
            truth_ids = _mono8(g.parts["truth"])
            if truth_ids is not None and truth_ids.shape != (h, w):
                import cv2

                truth_ids = np.asarray(
                    cv2.resize(truth_ids, (w, h), interpolation=cv2.INTER_NEAREST), dtype=np.uint8
                )
        softmax = softmax_cam = None
        if "segmentation" in g.parts:
            ids = _mono8(g.parts["segmentation"])
            if ids is not None:
                softmax = _one_hot(ids)
                softmax_cam = camera.resized(ids.shape[1], ids.shape[0])
        return Frame(
            stamp_ns=stamp,
            camera=camera,
            T_world_body=T,
            agl_m=agl,
            T_body_cam=T_body_cam_nadir(self.config.camera.mount_pitch_deg),
            image=image,
            truth_classes=truth_ids,
            softmax=softmax,
            softmax_camera=softmax_cam,
            people_xy_m=self._people.get(stamp),
        )

    @staticmethod
    def _image(
        msg: Any, *, decode: bool
    ) -> tuple[npt.NDArray[np.uint8] | None, tuple[int, int] | None]:
        """(BGR image or None, (width, height)); size None when the image is unusable."""
        import cv2

        if hasattr(msg, "format"):  # CompressedImage
            buf = np.asarray(msg.data, dtype=np.uint8)
            if not decode:
                size = _jpeg_size(buf)
                if size is not None:
                    return None, size
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
            if img is None:
                return None, None
            out = np.asarray(img, dtype=np.uint8) if decode else None
            return out, (int(img.shape[1]), int(img.shape[0]))
        h, w, enc = int(msg.height), int(msg.width), str(msg.encoding).lower()
        data = np.asarray(msg.data, dtype=np.uint8)
        ch = {"bgr8": 3, "rgb8": 3, "mono8": 1, "bgra8": 4, "rgba8": 4}.get(enc)
        if ch is None or h * w == 0 or int(msg.step) * h > data.size or int(msg.step) < w * ch:
            return None, None
        if not decode:
            return None, (w, h)
        a = data[: int(msg.step) * h].reshape(h, int(msg.step))[:, : w * ch].reshape(h, w, ch)
        conv = {
            "rgb8": cv2.COLOR_RGB2BGR,
            "mono8": cv2.COLOR_GRAY2BGR,
            "bgra8": cv2.COLOR_BGRA2BGR,
            "rgba8": cv2.COLOR_RGBA2BGR,
        }
        img = cv2.cvtColor(a, conv[enc]) if enc in conv else np.ascontiguousarray(a)
        return np.asarray(img, dtype=np.uint8), (w, h)

    # -- copying ------------------------------------------------------------------------------
    def as_cdr(self, m: RawMessage) -> tuple[str, bytes] | None:
        """(schema text, CDR bytes) of a raw message, for writing it into another recording."""
        return self._src.as_cdr(m)

    def close(self) -> None:
        """Release the source."""
        close = getattr(self._src, "close", None)
        if close is not None:
            close()

    def __enter__(self) -> Flight:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _mono8(msg: Any) -> npt.NDArray[np.uint8] | None:
    h, w = int(msg.height), int(msg.width)
    step = int(msg.step) or w
    data = np.asarray(msg.data, dtype=np.uint8)
    if str(msg.encoding).lower() not in ("mono8", "8uc1") or step * h > data.size or h * w == 0:
        return None
    return np.ascontiguousarray(data[: step * h].reshape(h, step)[:, :w])


def _one_hot(ids: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
    """Class ids (h, w) -> one-hot softmax (C, h, w); ids outside 0..19 give all zeros."""
    h, w = ids.shape
    out = np.zeros((NUM_CLASSES, h * w), dtype=np.float32)
    flat = ids.reshape(-1).astype(np.intp)
    ok = flat < NUM_CLASSES
    out[flat[ok], np.flatnonzero(ok)] = 1.0
    return out.reshape(NUM_CLASSES, h, w)


def _jpeg_size(buf: npt.NDArray[np.uint8]) -> tuple[int, int] | None:
    """(width, height) from a JPEG's SOF marker without decoding it; None if not found."""
    b = buf.tobytes() if buf.size < 4096 else buf[:65536].tobytes()
    if not b.startswith(b"\xff\xd8"):
        return None
    i = 2
    while i + 9 < len(b):
        if b[i] != 0xFF:
            return None
        marker = b[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        seg = int.from_bytes(b[i + 2 : i + 4], "big")
        if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
            h = int.from_bytes(b[i + 5 : i + 7], "big")
            w = int.from_bytes(b[i + 7 : i + 9], "big")
            return (w, h) if w and h else None
        i += 2 + seg
    return None


def open_flight(
    path: str | Path,
    topics: Mapping[str, str] | None = None,
    *,
    config: SafelandConfig | None = None,
    require: tuple[str, ...] = ("camera", "pose"),
) -> Flight:
    """Open a recorded flight (`.mcap`, rosbag2 folder with MCAP or sqlite3 storage, ROS 1 `.bag`).

    Args:
        path: the recording.
        topics: role -> topic overrides, e.g. `{"pose": "/mavros/local_position/pose"}`.
        config: the camera default and mount come from here when the recording has no CameraInfo.
        require: roles that must be present (default camera and pose).

    Raises:
        RecordingError: missing / empty / not a recording, or a required role is absent (one line).

    Warns:
        SafelandWarning: truncated file (with counts), skipped chunks, skipped channels.
    """
    return Flight(path, topics=topics, config=config, require=require)
