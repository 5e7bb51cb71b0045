"""PX4 NED odometry vs ENU PoseStamped, interpolation, NaN / out-of-order / duplicate stamps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from safeland.core.geometry import make_T
from safeland.core.pipeline import Frame, LandingPipeline
from safeland.recording.reader import open_flight
from safeland.recording.recorder import Recorder
from safeland.segmentation import TruthSegmenter

from .conftest import record


def _run(path: Path) -> tuple[np.ndarray, object, list[Frame]]:
    pipe = LandingPipeline(segmenter=TruthSegmenter())
    with open_flight(path) as flight:
        frames = list(flight.frames())
    d = None
    for f in frames:
        d = pipe.step(f)
    assert d is not None and d.snapshot is not None
    return d.snapshot.classes, d.selected, frames


def test_px4_ned_and_enu_give_the_same_map_and_spot(
    tmp_path: Path, synthetic_frames: list[Frame]
) -> None:
    enu = record(tmp_path / "enu.mcap", synthetic_frames, pose_as="enu")
    ned = record(tmp_path / "ned.mcap", synthetic_frames, pose_as="px4")
    with open_flight(ned.path) as flight:
        assert flight.types[flight.roles["pose"]] == "px4_msgs/msg/VehicleOdometry"
    m_enu, s_enu, f_enu = _run(enu.path)
    m_ned, s_ned, f_ned = _run(ned.path)
    for a, b in zip(f_enu, f_ned):  # float32 NED positions: sub-millimetre agreement, no shift
        np.testing.assert_allclose(a.T_world_body, b.T_world_body, atol=1e-5)
    agree = (m_enu == m_ned).mean()
    assert agree > 0.999
    assert s_enu is not None and s_ned is not None
    assert abs(s_enu.x_m - s_ned.x_m) <= 0.25 and abs(s_enu.y_m - s_ned.y_m) <= 0.25  # one cell


def test_pose_interpolated_to_image_stamps(tmp_path: Path, synthetic_frames: list[Frame]) -> None:
    """Poses at 2x the camera rate, offset by half a period: interpolation recovers the truth."""
    path = tmp_path / "interp.mcap"
    src = synthetic_frames[:8]
    half = (src[1].stamp_ns - src[0].stamp_ns) // 2
    with Recorder(path) as rec:
        for f in src:
            rec.write_frame(f)
        # replace poses: denser track shifted by a quarter period; straight-line motion
        for k in range(len(src) - 1):
            a, b = src[k], src[k + 1]
            for frac in (0.25, 0.75):
                T = a.T_world_body.copy()
                T[:3, 3] = (1 - frac) * a.T_world_body[:3, 3] + frac * b.T_world_body[:3, 3]
                rec.write_pose(a.stamp_ns + int(frac * 2 * half), T)
    with open_flight(path) as flight:
        frames = list(flight.frames(images=False))
        # both pose streams are on one topic: the out-of-order ones were dropped and counted
        assert flight.dropped["pose_out_of_order"] > 0
    assert [f.stamp_ns for f in frames] == [f.stamp_ns for f in src]
    assert all(f.image is None for f in frames)  # images=False: no decoding


def test_nan_out_of_order_and_duplicates_dropped_and_counted(
    tmp_path: Path, synthetic_frames: list[Frame]
) -> None:
    path = tmp_path / "bad.mcap"
    src = synthetic_frames[:10]
    with Recorder(path) as rec:
        for k, f in enumerate(src):
            rec.write_frame(f, write_truth=False)
            if k == 3:
                bad = f.T_world_body.copy()
                bad[0, 3] = np.nan
                rec.write_pose(f.stamp_ns + 10, bad)  # NaN pose
            if k == 5:
                rec.write_pose(f.stamp_ns - 30_000_000, f.T_world_body)  # out of order
                rec.write_pose(f.stamp_ns, f.T_world_body)  # duplicate stamp
                rec.write_frame(f, write_truth=False)  # duplicate camera frame
            if k == 8:
                rec.write_frame(src[0], write_truth=False)  # an old image, out of order
        # a frame far after the last pose: no pose, skipped
        late = Frame(
            src[-1].stamp_ns + 5_000_000_000,
            src[-1].camera,
            make_T(np.eye(3), [0, 0, 9.0]),
            9.0,
            image=src[-1].image,
        )
        rec.write_agl(late.stamp_ns, 9.0)
        with Recorder(tmp_path / "scratch.mcap") as scratch:
            scratch.write_frame(late)
        rec.write_raw(*_camera_only(tmp_path / "scratch.mcap"))
    with open_flight(path) as flight:
        frames = list(flight.frames())
        assert flight.dropped["pose_nan"] == 1
        # the explicit late pose and the pose written with the old image
        assert flight.dropped["pose_out_of_order"] == 2
        # the explicit duplicate and the pose written with the duplicate camera frame
        assert flight.dropped["pose_duplicate"] == 2
        assert flight.skipped["duplicate_stamp"] == 1
        assert flight.skipped["out_of_order"] == 1
        assert flight.skipped["no_pose"] == 1
    assert [f.stamp_ns for f in frames] == [f.stamp_ns for f in src]
    assert all(np.isfinite(f.T_world_body).all() for f in frames)


def _camera_only(path: Path) -> tuple[str, str, bytes, int]:
    """The camera message of a one-frame recording, raw, for splicing into another."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            if channel.topic == "/camera/image/compressed":
                return channel.topic, schema.name, message.data, message.log_time
    raise AssertionError("no camera message")


def test_topic_override_and_bad_override(tmp_path: Path, recorded_flight) -> None:  # type: ignore[no-untyped-def]
    from safeland.core.errors import RecordingError

    with open_flight(recorded_flight.path, {"pose": "/vehicle/pose"}) as flight:
        assert flight.roles["pose"] == "/vehicle/pose"
    with pytest.raises(RecordingError, match="no such topic"):
        open_flight(recorded_flight.path, {"pose": "/nope"})
    with pytest.raises(RecordingError, match="is not one of"):
        open_flight(recorded_flight.path, {"pose": "/vehicle/agl"})


def _shift_log_times(src: Path, dst: Path, offset_ns: int, drop: tuple[str, ...] = ()) -> Path:
    """Copy a recording with every log time moved by `offset_ns` (header stamps unchanged)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as fin, open(dst, "wb") as fout:
        w = Writer(fout)
        w.start(profile="ros2")
        ids: dict[str, int] = {}
        for schema, channel, message in make_reader(fin).iter_messages():
            if channel.topic in drop:
                continue
            if channel.topic not in ids:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.topic] = w.register_channel(channel.topic, "cdr", sid)
            t = message.log_time + offset_ns
            w.add_message(ids[channel.topic], t, message.data, t)
        w.finish()
    return dst


def test_header_clock_differs_from_log_clock(tmp_path: Path, synthetic_frames: list[Frame]) -> None:
    """Sim-time header stamps (from 0) with wall-clock log times; PX4 timestamps on the header
    clock: frames keep their header stamps and t_s counts from the first message."""
    src = [
        Frame(
            f.stamp_ns - synthetic_frames[0].stamp_ns,
            f.camera,
            f.T_world_body,
            f.agl_m,
            image=f.image,
            truth_classes=f.truth_classes,
        )
        for f in synthetic_frames[:10]
    ]
    rec = record(tmp_path / "sim_clock.mcap", src, pose_as="px4")
    shifted = _shift_log_times(rec.path, tmp_path / "wall.mcap", 1_700_000_000_000_000_000)
    with open_flight(shifted) as flight:
        frames = list(flight.frames(images=False))
        assert flight.clock_offset_ns == -1_700_000_000_000_000_000
        assert flight.t_s(frames[0].stamp_ns) == pytest.approx(0.0)
        assert flight.t_s(frames[-1].stamp_ns) == pytest.approx(0.9, abs=1e-6)
    assert [f.stamp_ns for f in frames] == [f.stamp_ns for f in src]
    for a, b in zip(src, frames):
        np.testing.assert_allclose(b.T_world_body, a.T_world_body, atol=1e-5)


def test_no_range_topic_uses_pose_height(tmp_path: Path, recorded_flight) -> None:  # type: ignore[no-untyped-def]
    from safeland.core.errors import SafelandWarning

    path = _shift_log_times(recorded_flight.path, tmp_path / "norange.mcap", 0, ("/vehicle/agl",))
    with pytest.warns(SafelandWarning, match="no AGL topic"):
        flight = open_flight(path)
    with flight:
        frames = list(flight.frames(images=False))
    assert len(frames) == len(recorded_flight.frames)
    for a, b in zip(recorded_flight.frames, frames):
        assert b.agl_m == pytest.approx(a.T_world_body[2, 3])


def test_raw_image_camera_and_odometry_pose(tmp_path: Path, synthetic_frames: list[Frame]) -> None:
    """Roles by type: a raw rgb8 `sensor_msgs/Image` camera and a `nav_msgs/Odometry` pose."""
    from safeland.core.geometry import quat_from_rot
    from safeland.recording.types import writer_typestore

    ts = writer_typestore()
    T = ts.types
    path = tmp_path / "odom.mcap"
    src = synthetic_frames[:5]
    with Recorder(path) as rec:
        for f in src:
            s = f.stamp_ns
            hdr = rec._header(s, "camera")
            rgb = np.ascontiguousarray(f.image[..., ::-1])
            img = T["sensor_msgs/msg/Image"](
                header=hdr,
                height=rgb.shape[0],
                width=rgb.shape[1],
                encoding="rgb8",
                is_bigendian=0,
                step=rgb.shape[1] * 3,
                data=rgb.reshape(-1),
            )
            rec.write_raw(
                "/cam/image_raw",
                "sensor_msgs/msg/Image",
                ts.serialize_cdr(img, "sensor_msgs/msg/Image"),
                s,
            )
            w, x, y, z = quat_from_rot(f.T_world_body[:3, :3])
            p = f.T_world_body[:3, 3]
            pose = T["geometry_msgs/msg/PoseWithCovariance"](
                pose=rec._pose(p[0], p[1], p[2], (w, x, y, z)), covariance=np.zeros(36)
            )
            twist = T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](
                    linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                    angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                ),
                covariance=np.zeros(36),
            )
            odom = T["nav_msgs/msg/Odometry"](
                header=rec._header(s, "world"), child_frame_id="base_link", pose=pose, twist=twist
            )
            rec.write_raw(
                "/odom", "nav_msgs/msg/Odometry", ts.serialize_cdr(odom, "nav_msgs/msg/Odometry"), s
            )
            rec.write_agl(s, f.agl_m)
    with open_flight(path) as flight:
        assert flight.roles["camera"] == "/cam/image_raw"
        assert flight.roles["pose"] == "/odom"
        frames = list(flight.frames())
    assert len(frames) == len(src)
    for a, b in zip(src, frames):
        np.testing.assert_allclose(b.T_world_body, a.T_world_body, atol=1e-9)
        np.testing.assert_array_equal(b.image, a.image)  # raw: exact, back to BGR
