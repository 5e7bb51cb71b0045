"""One MCAP recorder for simulator trials, replay re-processing and live runs.

MCAP profile `ros2`, CDR messages, `ros2msg` schemas generated from the rosbags Humble typestore
plus the vendored `.msg` files, so the file reads back with our reader, with rosbags' AnyReader and
in Foxglove. Chunks are small and go straight to the file descriptor (no userspace buffer), so a
process killed with SIGKILL loses at most the chunk it had open.

Topics (docs/method.md §8; names are ours, readers detect roles by type):

| topic | type | what |
|---|---|---|
| /camera/image/compressed | sensor_msgs/msg/CompressedImage | JPEG camera frame |
| /camera/camera_info | sensor_msgs/msg/CameraInfo | intrinsics, plumb_bob |
| /vehicle/pose | geometry_msgs/msg/PoseStamped | body pose, world ENU / body FLU |
| /fmu/out/vehicle_odometry | px4_msgs/msg/VehicleOdometry | instead of the pose, `pose_as="px4"` |
| /vehicle/agl | sensor_msgs/msg/Range | height above ground |
| /tf | tf2_msgs/msg/TFMessage | world -> base_link -> camera, for Foxglove |
| /sim/semantic | sensor_msgs/msg/Image mono8 | simulator truth class ids, full resolution |
| /sim/people | geometry_msgs/msg/PoseArray | simulator truth people |
| /safeland/segmentation | sensor_msgs/msg/Image mono8 | our segmenter's argmax at its resolution |
| /safeland/map | foxglove_msgs/msg/Grid | class id + RGBA per cell, cropped to known cells |
| /safeland/spots | visualization_msgs/msg/MarkerArray | candidates, selected spot, history |
| /safeland/state | std_msgs/msg/String | `Decision.state_json()` |
| /safeland/events | std_msgs/msg/String | `Event.to_json()`: interventions, operator, link |
| /safeland/setpoint | geometry_msgs/msg/PoseStamped | position setpoints the tree commanded |

`/safeland/segmentation` stores the argmax of our segmentation (one byte a pixel at the segmenter's
resolution, e.g. 160 x 120), not the softmax: `--segmenter recorded` re-runs from its one-hot, which
is exact for the argmax but loses the soft class mixtures at segment borders.
"""

from __future__ import annotations

import json
import math
import os
import threading
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from safeland.core.classes import PALETTE_RGB, UNKNOWN
from safeland.core.decision import Decision, Event
from safeland.core.errors import RecordingError
from safeland.core.geometry import enu_flu_to_ned_frd, quat_from_rot, rot_from_euler
from safeland.core.mapping import known_bounds
from safeland.recording.types import msgdef_text, writer_typestore

if TYPE_CHECKING:
    from safeland.core.pipeline import Frame

__all__ = ["TOPICS", "Recorder"]

#: role -> (topic, type) written by the recorder
TOPICS: dict[str, tuple[str, str]] = {
    "camera": ("/camera/image/compressed", "sensor_msgs/msg/CompressedImage"),
    "camera_info": ("/camera/camera_info", "sensor_msgs/msg/CameraInfo"),
    "pose": ("/vehicle/pose", "geometry_msgs/msg/PoseStamped"),
    "px4_odometry": ("/fmu/out/vehicle_odometry", "px4_msgs/msg/VehicleOdometry"),
    "agl": ("/vehicle/agl", "sensor_msgs/msg/Range"),
    "tf": ("/tf", "tf2_msgs/msg/TFMessage"),
    "truth": ("/sim/semantic", "sensor_msgs/msg/Image"),
    "people": ("/sim/people", "geometry_msgs/msg/PoseArray"),
    "segmentation": ("/safeland/segmentation", "sensor_msgs/msg/Image"),
    "map": ("/safeland/map", "foxglove_msgs/msg/Grid"),
    "spots": ("/safeland/spots", "visualization_msgs/msg/MarkerArray"),
    "state": ("/safeland/state", "std_msgs/msg/String"),
    "events": ("/safeland/events", "std_msgs/msg/String"),
    "setpoint": ("/safeland/setpoint", "geometry_msgs/msg/PoseStamped"),
}

WORLD_FRAME = "world"
BODY_FRAME = "base_link"
CAMERA_FRAME = "camera"

# Marker constants (visualization_msgs/msg/Marker)
_CYLINDER, _SPHERE = 3, 2
_ADD, _DELETEALL = 0, 3
# PackedElementField.UINT8
_UINT8 = 1


class _UnbufferedFile:
    """A write-only file that hands every write to the kernel at once (survives SIGKILL)."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        """Nothing is buffered here."""

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def _split_ns(stamp_ns: int) -> tuple[int, int]:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return sec, nsec


class Recorder:
    """Writes inputs and pipeline outputs to one MCAP file; a context manager and a `TrialSink`.

    Args:
        path: output `.mcap` file (parent folders are created).
        chunk_size: bytes of uncompressed messages per chunk; smaller loses less on a crash.
        max_chunk_s: also close a chunk once it spans this much message time.
        map_period_s: minimum message time between two `/safeland/map` grids (0: every frame).
        pose_as: write the body pose as ENU `PoseStamped` ("enu") or PX4 NED `VehicleOdometry`
            ("px4", for tests and PX4-like recordings).
        compression: "zstd" or "none".
        metadata: key/value strings stored in an MCAP metadata record named "safeland".
        jpeg_quality: default JPEG quality of `write_frame` / `on_tick` camera images.

    Raises:
        RecordingError: the file cannot be created.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_size: int = 1024 * 1024,
        max_chunk_s: float = 1.0,
        map_period_s: float = 0.5,
        pose_as: Literal["enu", "px4"] = "enu",
        compression: Literal["zstd", "none"] = "zstd",
        metadata: dict[str, str] | None = None,
        jpeg_quality: int = 90,
    ) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = _UnbufferedFile(self.path)
        except OSError as err:
            raise RecordingError(
                f"{self.path}: cannot create recording ({err.strerror or err})"
            ) from err
        comp = CompressionType.ZSTD if compression == "zstd" else CompressionType.NONE
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=comp)  # type: ignore[arg-type]
        self._writer.start(profile="ros2", library="safeland")
        self._ts = writer_typestore()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._lock = threading.Lock()
        self._max_chunk_ns = int(max_chunk_s * 1e9)
        self._chunk_first_ns: int | None = None
        self._map_period_ns = int(map_period_s * 1e9)
        self._last_map_ns: int | None = None
        self._pose_as = pose_as
        self.jpeg_quality = int(jpeg_quality)
        self._last_phase: str | None = None
        self._closed = False
        self.messages_written = 0
        if metadata:
            self._writer.add_metadata("safeland", {str(k): str(v) for k, v in metadata.items()})

    # -- context manager ----------------------------------------------------------------------
    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Write the summary and close the file (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()

    # -- low level ----------------------------------------------------------------------------
    def _channel(self, topic: str, msgtype: str, schema_text: str | None = None) -> int:
        text = schema_text if schema_text is not None else msgdef_text(msgtype)
        key = f"{topic}\0{msgtype}\0{text}"
        cid = self._channels.get(key)
        if cid is None:
            skey = f"{msgtype}\0{text}"
            sid = self._schemas.get(skey)
            if sid is None:
                sid = self._writer.register_schema(msgtype, "ros2msg", text.encode())
                self._schemas[skey] = sid
            cid = self._writer.register_channel(topic, "cdr", sid)
            self._channels[key] = cid
        return cid

    def write_raw(
        self,
        topic: str,
        msgtype: str,
        cdr: bytes | memoryview,
        log_time_ns: int,
        *,
        schema_text: str | None = None,
        publish_time_ns: int | None = None,
    ) -> None:
        """Write one already serialized CDR message (e.g. copied from another recording)."""
        with self._lock:
            if self._closed:
                raise RecordingError(f"{self.path}: recorder is closed")
            cid = self._channel(topic, msgtype, schema_text)
            t = int(log_time_ns)
            if self._chunk_first_ns is None:
                self._chunk_first_ns = t
            elif abs(t - self._chunk_first_ns) >= self._max_chunk_ns:
                self._writer.flush()
                self._chunk_first_ns = t
            pos = self._file.tell()
            self._writer.add_message(
                cid,
                log_time=t,
                data=bytes(cdr),
                publish_time=int(publish_time_ns if publish_time_ns is not None else t),
            )
            if self._file.tell() != pos:  # the writer closed a full chunk: a new one starts
                self._chunk_first_ns = None
            self.messages_written += 1

    def _write(self, role: str, msg: object, stamp_ns: int) -> None:
        topic, msgtype = TOPICS[role]
        self._write_to(topic, msgtype, msg, stamp_ns)

    def _write_to(self, topic: str, msgtype: str, msg: object, stamp_ns: int) -> None:
        data = self._ts.serialize_cdr(msg, msgtype)
        self.write_raw(topic, msgtype, data, stamp_ns)

    # -- message builders ---------------------------------------------------------------------
    def _header(self, stamp_ns: int, frame_id: str) -> Any:
        T = self._ts.types
        sec, nsec = _split_ns(stamp_ns)
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id
        )

    def _pose(self, x: float, y: float, z: float, q: Sequence[float] = (1.0, 0.0, 0.0, 0.0)) -> Any:
        T = self._ts.types
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=float(z)),
            orientation=T["geometry_msgs/msg/Quaternion"](
                x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])
            ),
        )

    def _pose_of(self, T_world: npt.NDArray[np.float64]) -> Any:
        t = T_world[:3, 3]
        return self._pose(t[0], t[1], t[2], quat_from_rot(T_world[:3, :3]))

    def _mono8(self, stamp_ns: int, ids: npt.NDArray[np.uint8], frame_id: str) -> Any:
        T = self._ts.types
        a = np.ascontiguousarray(ids, dtype=np.uint8)
        return T["sensor_msgs/msg/Image"](
            header=self._header(stamp_ns, frame_id),
            height=int(a.shape[0]),
            width=int(a.shape[1]),
            encoding="mono8",
            is_bigendian=0,
            step=int(a.shape[1]),
            data=a.reshape(-1),
        )

    # -- inputs -------------------------------------------------------------------------------
    def write_frame(
        self, frame: Frame, *, jpeg_quality: int | None = None, write_truth: bool = True
    ) -> None:
        """Camera (JPEG), CameraInfo, pose, AGL, TF and, when present, the truth class ids."""
        import cv2

        T = self._ts.types
        s = int(frame.stamp_ns)
        quality = int(jpeg_quality if jpeg_quality is not None else self.jpeg_quality)
        if frame.image is not None:
            ok, buf = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, quality])
            if not ok:
                raise RecordingError("recorder: JPEG encoding failed")
            msg = T["sensor_msgs/msg/CompressedImage"](
                header=self._header(s, CAMERA_FRAME), format="jpeg", data=buf.reshape(-1)
            )
            self._write("camera", msg, s)
        cam = frame.camera
        K = cam.K
        P = np.zeros((3, 4))
        P[:3, :3] = K
        info = T["sensor_msgs/msg/CameraInfo"](
            header=self._header(s, CAMERA_FRAME),
            height=cam.height_px,
            width=cam.width_px,
            distortion_model="plumb_bob",
            d=np.asarray(cam.dist, dtype=np.float64),
            k=K.reshape(-1).astype(np.float64),
            r=np.eye(3).reshape(-1),
            p=P.reshape(-1),
            binning_x=0,
            binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
            ),
        )
        self._write("camera_info", info, s)
        self.write_pose(s, frame.T_world_body)
        self.write_agl(s, frame.agl_m)
        self._write_tf(s, frame.T_world_body, frame.T_body_cam)
        if write_truth and frame.truth_classes is not None:
            self._write("truth", self._mono8(s, frame.truth_classes, CAMERA_FRAME), s)

    def write_pose(self, stamp_ns: int, T_world_body: npt.ArrayLike) -> None:
        """The body pose as ENU PoseStamped, or PX4 NED VehicleOdometry with `pose_as="px4"`."""
        T = self._ts.types
        Twb = np.asarray(T_world_body, dtype=np.float64)
        if self._pose_as == "px4":
            p_ned, R_ned_frd = enu_flu_to_ned_frd(Twb)
            q = quat_from_rot(R_ned_frd)
            nan3 = np.full(3, np.nan, dtype=np.float32)
            msg = T["px4_msgs/msg/VehicleOdometry"](
                timestamp=int(stamp_ns) // 1000,
                timestamp_sample=int(stamp_ns) // 1000,
                pose_frame=1,
                position=np.asarray(p_ned, dtype=np.float32),
                q=np.asarray(q, dtype=np.float32),
                velocity_frame=1,
                velocity=nan3,
                angular_velocity=nan3.copy(),
                position_variance=np.zeros(3, dtype=np.float32),
                orientation_variance=np.zeros(3, dtype=np.float32),
                velocity_variance=np.zeros(3, dtype=np.float32),
                reset_counter=0,
                quality=0,
            )
            self._write("px4_odometry", msg, stamp_ns)
            return
        msg = T["geometry_msgs/msg/PoseStamped"](
            header=self._header(stamp_ns, WORLD_FRAME), pose=self._pose_of(Twb)
        )
        self._write("pose", msg, stamp_ns)

    def write_agl(self, stamp_ns: int, agl_m: float, *, max_range_m: float = 200.0) -> None:
        """Height above ground as a Range (downward rangefinder)."""
        T = self._ts.types
        msg = T["sensor_msgs/msg/Range"](
            header=self._header(stamp_ns, "rangefinder"),
            radiation_type=1,
            field_of_view=0.05,
            min_range=0.05,
            max_range=float(max_range_m),
            range=float(agl_m),
        )
        self._write("agl", msg, stamp_ns)

    def _transform(self, stamp_ns: int, parent: str, child: str, T_parent_child: np.ndarray) -> Any:
        T = self._ts.types
        t = T_parent_child[:3, 3]
        w, x, y, z = quat_from_rot(T_parent_child[:3, :3])
        return T["geometry_msgs/msg/TransformStamped"](
            header=self._header(stamp_ns, parent),
            child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](
                    x=float(t[0]), y=float(t[1]), z=float(t[2])
                ),
                rotation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
            ),
        )

    def _write_tf(
        self, stamp_ns: int, T_world_body: npt.ArrayLike, T_body_cam: npt.ArrayLike
    ) -> None:
        T = self._ts.types
        msg = T["tf2_msgs/msg/TFMessage"](
            transforms=[
                self._transform(stamp_ns, WORLD_FRAME, BODY_FRAME, np.asarray(T_world_body, float)),
                self._transform(stamp_ns, BODY_FRAME, CAMERA_FRAME, np.asarray(T_body_cam, float)),
            ]
        )
        self._write("tf", msg, stamp_ns)

    def write_people(
        self, stamp_ns: int, people_xy_m: npt.ArrayLike | None, *, z_m: float = 0.0
    ) -> None:
        """Simulator truth people (K, 2) world ENU as a PoseArray."""
        T = self._ts.types
        xy = (
            np.zeros((0, 2))
            if people_xy_m is None
            else np.asarray(people_xy_m, float).reshape(-1, 2)
        )
        msg = T["geometry_msgs/msg/PoseArray"](
            header=self._header(stamp_ns, WORLD_FRAME),
            poses=[self._pose(x, y, z_m) for x, y in xy],
        )
        self._write("people", msg, stamp_ns)

    # -- outputs ------------------------------------------------------------------------------
    def write_decision(self, decision: Decision) -> None:
        """State JSON, events, setpoint; on perceived frames also segmentation, map and spots."""
        s = int(decision.stamp_ns)
        T = self._ts.types
        if decision.perceived and decision.seg_classes is not None:
            self._write("segmentation", self._mono8(s, decision.seg_classes, CAMERA_FRAME), s)
        snap = decision.snapshot
        if decision.perceived and snap is not None:
            if self._last_map_ns is None or s - self._last_map_ns >= self._map_period_ns:
                self._last_map_ns = s
                self._write("map", self._grid(s, snap), s)
            self._write("spots", self._spots(s, decision), s)
        self._write("state", T["std_msgs/msg/String"](data=json.dumps(decision.state_json())), s)
        self._last_phase = decision.phase.value
        for ev in decision.events:
            self.write_event(ev)
        cmd = decision.command
        if cmd.kind.value == "setpoint":
            yaw = cmd.yaw_rad if math.isfinite(cmd.yaw_rad) else 0.0
            q = quat_from_rot(rot_from_euler(0.0, 0.0, yaw))
            msg = T["geometry_msgs/msg/PoseStamped"](
                header=self._header(s, WORLD_FRAME), pose=self._pose(cmd.x_m, cmd.y_m, cmd.z_m, q)
            )
            self._write("setpoint", msg, s)

    def write_telemetry_decision(self, decision: Decision) -> None:
        """A telemetry tick's decision: its events and setpoint; its state on a phase change."""
        if decision.phase.value != self._last_phase:
            self.write_decision(decision)
            return
        for ev in decision.events:
            self.write_event(ev)

    def _grid(self, stamp_ns: int, snap: Any) -> Any:
        """The filtered map cropped to its known cells: class id + RGBA per cell."""
        T = self._ts.types
        classes = np.asarray(snap.classes)
        r0, r1, c0, c1 = known_bounds(classes) or (0, 1, 0, 1)
        crop = classes[r0:r1, c0:c1]
        h, w = crop.shape
        cells = np.zeros((h, w, 5), dtype=np.uint8)
        cells[..., 0] = crop
        valid = crop != UNKNOWN
        palette = np.asarray(PALETTE_RGB, dtype=np.uint8)
        cells[..., 1:4][valid] = palette[crop[valid]]
        cells[..., 4] = np.where(valid, 200, 0)
        x0, y0 = snap.origin_xy_m[0] + c0 * snap.cell_m, snap.origin_xy_m[1] + r0 * snap.cell_m
        PEF = T["foxglove_msgs/msg/PackedElementField"]
        sec, nsec = _split_ns(stamp_ns)
        return T["foxglove_msgs/msg/Grid"](
            timestamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
            frame_id=WORLD_FRAME,
            pose=self._pose(x0, y0, snap.z_ground_m),
            column_count=int(w),
            cell_size=T["foxglove_msgs/msg/Vector2"](x=float(snap.cell_m), y=float(snap.cell_m)),
            row_stride=int(w * 5),
            cell_stride=5,
            fields=[
                PEF(name=n, offset=i, type=_UINT8)
                for i, n in enumerate(("class", "red", "green", "blue", "alpha"))
            ],
            data=cells.reshape(-1),
        )

    def _marker(
        self,
        stamp_ns: int,
        ns: str,
        mid: int,
        *,
        kind: int = _CYLINDER,
        action: int = _ADD,
        xyz: tuple[float, float, float] = (0.0, 0.0, 0.0),
        scale: tuple[float, float, float] = (1.0, 1.0, 1.0),
        rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0),
        text: str = "",
    ) -> Any:
        T = self._ts.types
        return T["visualization_msgs/msg/Marker"](
            header=self._header(stamp_ns, WORLD_FRAME),
            ns=ns,
            id=mid,
            type=kind,
            action=action,
            pose=self._pose(*xyz),
            scale=T["geometry_msgs/msg/Vector3"](x=scale[0], y=scale[1], z=scale[2]),
            color=T["std_msgs/msg/ColorRGBA"](r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
            lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
            frame_locked=False,
            points=[],
            colors=[],
            texture_resource="",
            texture=T["sensor_msgs/msg/CompressedImage"](
                header=self._header(0, ""), format="", data=np.zeros(0, dtype=np.uint8)
            ),
            uv_coordinates=[],
            text=text,
            mesh_resource="",
            mesh_file=T["visualization_msgs/msg/MeshFile"](
                filename="", data=np.zeros(0, dtype=np.uint8)
            ),
            mesh_use_embedded_materials=False,
        )

    def _spots(self, stamp_ns: int, decision: Decision) -> Any:
        """Markers: namespace "candidates" (disc of the clearance), "selected", "history"."""
        T = self._ts.types
        z = decision.snapshot.z_ground_m if decision.snapshot is not None else 0.0
        markers = [self._marker(stamp_ns, "", 0, action=_DELETEALL)]
        for i, c in enumerate(decision.candidates):
            d = 2.0 * c.clearance_m
            markers.append(
                self._marker(
                    stamp_ns,
                    "candidates",
                    i,
                    xyz=(c.x_m, c.y_m, z + 0.02),
                    scale=(d, d, 0.04),
                    rgba=(1.0, 0.85, 0.1, 0.35),
                    text=f"{c.cls}",
                )
            )
        sel = decision.selected
        if sel is not None:
            d = 2.0 * sel.clearance_m
            markers.append(
                self._marker(
                    stamp_ns,
                    "selected",
                    0,
                    xyz=(sel.x_m, sel.y_m, z + 0.05),
                    scale=(d, d, 0.08),
                    rgba=(0.1, 0.9, 0.2, 0.6),
                    text=f"{sel.cls}",
                )
            )
        for i, e in enumerate(decision.history):
            rejected = not e.available(stamp_ns)
            rgba = (0.9, 0.1, 0.1, 0.8) if rejected else (0.6, 0.6, 0.6, 0.8)
            markers.append(
                self._marker(
                    stamp_ns,
                    "history",
                    i,
                    kind=_SPHERE,
                    xyz=(e.spot.x_m, e.spot.y_m, z + 0.3),
                    scale=(0.5, 0.5, 0.5),
                    rgba=rgba,
                    text=e.reject_reason,
                )
            )
        return T["visualization_msgs/msg/MarkerArray"](markers=markers)

    def write_event(self, event: Event) -> None:
        """One event as JSON on `/safeland/events`."""
        T = self._ts.types
        s = int(event.stamp_ns)
        self._write("events", T["std_msgs/msg/String"](data=json.dumps(event.to_json())), s)

    def write_operator_command(
        self, stamp_ns: int, command: str, *, client: str = "", reason: str = "", **data: Any
    ) -> None:
        """An operator command (abort, hold, resume, override...) as an event of kind "operator"."""
        self.write_event(
            Event(int(stamp_ns), "operator", reason, {"command": command, "client": client, **data})
        )

    def write_link_event(
        self, stamp_ns: int, status: str, *, reason: str = "", **data: Any
    ) -> None:
        """A MAVLink / camera link event (connected, lost, restored) as an event of kind "link"."""
        self.write_event(Event(int(stamp_ns), "link", reason, {"status": status, **data}))

    # -- TrialSink ----------------------------------------------------------------------------
    def on_tick(self, tick: Any) -> None:
        """`TrialSink`: write one simulator tick (frame, truth people, decision).

        The telemetry ticks between two frames contribute their events and setpoints, and
        their state when the phase changed, so no intervention between frames is lost.
        """
        frame = getattr(tick, "frame", None)
        decision = getattr(tick, "decision", None)
        for td in getattr(tick, "telemetry", ()) or ():
            self.write_telemetry_decision(td)
        if frame is not None:
            self.write_frame(frame)
            people = getattr(tick, "people_xy_m", None)
            if people is None:
                people = frame.people_xy_m
            self.write_people(frame.stamp_ns, people)
        if decision is not None:
            self.write_decision(decision)
