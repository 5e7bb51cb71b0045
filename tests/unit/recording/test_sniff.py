"""The content sniffer, robust span and NED conversion on bytes and arrays the tests build."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from safeland.core.geometry import ned_frd_to_enu_flu, rot_from_euler, rot_from_quat
from safeland.recording.autopilot_log import robust_end
from safeland.recording.ned import (
    enu_from_ned,
    quat_enu_flu_from_euler_ned,
    quat_enu_flu_from_ned_frd,
)
from safeland.recording.sniff import READABLE_FORMATS, not_a_recording_message, sniff


def _tlog_bytes(n: int = 3, *, v2: bool = True) -> bytes:
    from pymavlink.dialects.v20 import ardupilotmega as mav2

    mav = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    if not v2:
        mav.WIRE_PROTOCOL_VERSION = "1.0"
    out = b""
    for i in range(n):
        hb = mav.heartbeat_encode(2, 12, 128, 0, 4)
        out += struct.pack(">Q", 1_700_000_000_000_000 + i * 1000) + hb.pack(mav)
    return out


@pytest.mark.parametrize(
    ("name", "data", "kind"),
    [
        ("a.ulg", b"ULog\x01\x12\x35\x01" + bytes(8), "ulog"),
        ("a.bin", b"\xa3\x95\x80\x80\x59FMT" + bytes(80), "dataflash"),
        ("a.log", b"FMT, 128, 89, FMT, BBnNZ, Type,Length,Name,Format,Columns\n", "dataflash_text"),
        ("a.mcap", b"\x89MCAP0\r\n" + bytes(8), "mcap"),
        ("a.bag", b"#ROSBAG V2.0\n" + bytes(8), "ros1"),
        ("a.db3", b"SQLite format 3\x00" + bytes(8), "sqlite3"),
        ("RESULTS.json", json.dumps({"aggregate": {}, "trials": []}).encode(), "results"),
        ("notes.txt", b"hello world, not a log", "unknown"),
        ("zero.tlog", b"", "empty"),
    ],
)
def test_sniff_by_content(tmp_path: Path, name: str, data: bytes, kind: str) -> None:
    p = tmp_path / name
    p.write_bytes(data)
    assert sniff(p).kind == kind


@pytest.mark.parametrize("v2", [True, False])
def test_tlog_sniffed_whatever_its_name(tmp_path: Path, v2: bool) -> None:
    for name in ("flight.tlog", "flight.bin", "flight"):
        p = tmp_path / name
        p.write_bytes(_tlog_bytes(v2=v2))
        assert sniff(p).kind == "tlog", name
    # a ULog named .tlog is a ULog
    q = tmp_path / "really_a_ulog.tlog"
    q.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(8))
    assert sniff(q).kind == "ulog"


def test_tlog_needs_plausible_stamps_and_frames(tmp_path: Path) -> None:
    good = _tlog_bytes()
    bad_stamp = struct.pack(">Q", 12345) + good[8:]
    p = tmp_path / "x"
    p.write_bytes(bad_stamp)
    assert sniff(p).kind == "unknown"
    bad_frame = good[:8] + b"\x00" + good[9:]
    p.write_bytes(bad_frame)
    assert sniff(p).kind == "unknown"


def test_folder_and_missing(tmp_path: Path) -> None:
    assert sniff(tmp_path / "nope").kind == "missing"
    (tmp_path / "bag").mkdir()
    assert sniff(tmp_path / "bag").kind == "unknown"
    (tmp_path / "bag" / "metadata.yaml").write_text("x")
    assert sniff(tmp_path / "bag").kind == "rosbag2"


def test_messages_name_the_format_and_list_all(tmp_path: Path) -> None:
    p = tmp_path / "x.ulg"
    p.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(8))
    msg = not_a_recording_message(p)
    assert "is a PX4 ULog (telemetry only" in msg and f"safeland report {p}" in msg
    assert f"safeland replay {p}" in msg
    for f in READABLE_FORMATS:
        assert f in msg
    q = tmp_path / "notes.txt"
    q.write_bytes(b"hello")
    msg = not_a_recording_message(q)
    assert "not a recording" in msg and all(f in msg for f in READABLE_FORMATS)


def test_robust_end_ignores_a_stray_late_stamp() -> None:
    t = np.linspace(20.0, 27.0, 2000)
    assert robust_end(np.append(t, 1194.0)) == pytest.approx(27.0)
    # a real long silence with plenty of data after it is data
    t2 = np.concatenate([t, np.linspace(100.0, 200.0, 500)])
    assert robust_end(t2) == pytest.approx(200.0)
    assert robust_end(np.array([5.0])) == 5.0


def test_ned_conversion_matches_geometry() -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    qe = quat_enu_flu_from_ned_frd(q)
    rpy = rng.uniform(-1.0, 1.0, size=(20, 3))
    qe2 = quat_enu_flu_from_euler_ned(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    for i in range(20):
        T = ned_frd_to_enu_flu([1.0, 2.0, 3.0], rot_from_quat(*q[i]))
        assert np.allclose(rot_from_quat(*qe[i]), T[:3, :3], atol=1e-12)
        np.testing.assert_allclose(enu_from_ned([[1.0, 2.0, 3.0]])[0], T[:3, 3])
        T2 = ned_frd_to_enu_flu([0.0, 0.0, 0.0], rot_from_euler(*rpy[i]))
        assert np.allclose(rot_from_quat(*qe2[i]), T2[:3, :3], atol=1e-12)
