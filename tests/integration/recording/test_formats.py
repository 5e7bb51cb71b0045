"""The same flight as a rosbag2 sqlite3 bag, a rosbag2 MCAP folder and a ROS 1 bag (written by
rosbags' own writer and converter) reads back to the same frames as our MCAP file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.convert import convert
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from safeland.recording.reader import open_flight
from safeland.recording.types import writer_typestore

from .conftest import Recorded

INPUTS = (
    "/camera/image/compressed",
    "/camera/camera_info",
    "/vehicle/pose",
    "/vehicle/agl",
    "/sim/semantic",
)


def _messages(path: Path) -> list[tuple[str, str, int, bytes]]:
    with open(path, "rb") as fh:
        return [
            (c.topic, s.name, m.log_time, m.data)
            for s, c, m in make_reader(fh).iter_messages()
            if c.topic in INPUTS
        ]


def _convert(src: Path, dst: Path, kind: str) -> Path:
    ts = writer_typestore()
    msgs = _messages(src)
    if kind == "ros1":
        # rosbags' converter: ROS 2 Humble messages -> ROS 1 Noetic (Header gains seq, K / D ...)
        bag2 = _convert(src, dst.with_name("for_ros1"), "mcap")
        convert(
            [bag2],
            dst,
            dst_storage="sqlite3",
            dst_version=None,
            compress=None,
            compress_mode="file",
            default_typestore=None,
            typestore=get_typestore(Stores.ROS1_NOETIC),
            exclude_topics=[],
            include_topics=[],
            exclude_msgtypes=[],
            include_msgtypes=[],
        )
        return dst
    plugin = StoragePlugin.SQLITE3 if kind == "sqlite3" else StoragePlugin.MCAP
    with Writer2(dst, version=8, storage_plugin=plugin) as w:
        conns = {}
        for topic, msgtype, t, data in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
            w.write(conns[topic], t, data)
    return dst


@pytest.mark.parametrize("kind", ["sqlite3", "mcap", "ros1"])
def test_same_frames_from_every_format(
    tmp_path: Path, recorded_flight: Recorded, kind: str
) -> None:
    dst = _convert(
        recorded_flight.path, tmp_path / ("flight.bag" if kind == "ros1" else "bag"), kind
    )
    with open_flight(dst) as flight:
        frames = list(flight.frames())
        assert not flight.skipped
    src = recorded_flight.frames
    assert [f.stamp_ns for f in frames] == [f.stamp_ns for f in src]
    for a, b in zip(src, frames):
        np.testing.assert_allclose(b.T_world_body, a.T_world_body, atol=1e-9)
        assert b.camera == a.camera and b.agl_m == pytest.approx(a.agl_m, abs=1e-5)
        np.testing.assert_array_equal(b.truth_classes, a.truth_classes)
        assert b.image is not None and b.image.shape == a.image.shape


def test_ros1_bag_cut_in_half_recovers_a_prefix(tmp_path: Path, recorded_flight: Recorded) -> None:
    """rosbags refuses a bag without its index; the record scanner reads what is left."""
    from safeland.core.errors import SafelandWarning

    bag = _convert(recorded_flight.path, tmp_path / "full.bag", "ros1")
    data = bag.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.warns(SafelandWarning, match="truncated"):
        flight = open_flight(cut)
    with flight:
        stamps = [f.stamp_ns for f in flight.frames(images=False)]
    src = [f.stamp_ns for f in recorded_flight.frames]
    assert 0 < len(stamps) < len(src)
    assert stamps == src[: len(stamps)]


def test_real_ros1_bag_cut_in_half(tmp_path: Path, recordings_dir: Path) -> None:
    from safeland.recording.sources import open_source

    data = (recordings_dir / "ros1" / "example.bag").read_bytes()
    cut = tmp_path / "example_cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    with open_source(recordings_dir / "ros1" / "example.bag") as full:
        everything = {
            (m.topic, m.log_time_ns, bytes(m.data)) for m in full.scan(lambda t, ty: True)
        }
    with open_source(cut) as src:
        got = [(m.topic, m.log_time_ns, bytes(m.data)) for m in src.scan(lambda t, ty: True)]
        assert src.truncated and 0 < len(got) < len(everything)
        assert set(got) <= everything
        pose = next(m for m in src.scan(lambda t, ty: t == "/turtle1/pose"))
        assert src.decode(pose).x > 0  # type: ignore[attr-defined]
