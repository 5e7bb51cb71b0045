"""Bad input: truncated, corrupt chunk, empty, text, no camera / pose, unparsable schemas."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from safeland.cli.main import main
from safeland.core.errors import RecordingError, SafelandWarning
from safeland.core.pipeline import Frame
from safeland.recording.reader import open_flight

from .conftest import Recorded, record


def _chunks(path: Path) -> list[tuple[int, int, int]]:
    """(start offset, length, message_end_time) of every chunk, from the intact file's index."""
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return [
        (c.chunk_start_offset, c.chunk_length, c.message_end_time) for c in summary.chunk_indexes
    ]


def _cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    rc = main(["process", "--no-progress", *args])
    out, err = capsys.readouterr()
    return rc, out, err


def test_truncated_at_half_recovers_everything_before_the_cut(
    tmp_path: Path, recorded_flight: Recorded, capsys: pytest.CaptureFixture[str]
) -> None:
    data = recorded_flight.path.read_bytes()
    cut = len(data) // 2
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:cut])
    stamps = [f.stamp_ns for f in recorded_flight.frames]
    complete_before = max(
        end for start, length, end in _chunks(recorded_flight.path) if start + length <= cut
    )
    must = [s for s in stamps if s <= complete_before]
    with pytest.warns(SafelandWarning, match=r"truncated; recovered \d+ messages"):
        flight = open_flight(path)
    with flight:
        got = [f.stamp_ns for f in flight.frames()]
    assert got == stamps[: len(got)]  # a prefix, in order
    assert len(got) >= len(must) and len(got) < len(stamps)
    rc, out, err = _cli(capsys, str(path), "--json", str(tmp_path / "s.json"))
    assert rc == 0
    assert "safeland: warning:" in err and "truncated" in err
    assert "Traceback" not in err
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["frames"] == len(got)


def test_corrupt_chunk_is_skipped_with_a_warning(
    tmp_path: Path, synthetic_frames: list[Frame]
) -> None:
    rec = record(tmp_path / "plain.mcap", synthetic_frames, compression="none", chunk_size=200_000)
    chunks = _chunks(rec.path)
    assert len(chunks) >= 4
    start, length, _ = chunks[len(chunks) // 2]
    data = bytearray(rec.path.read_bytes())
    data[start + length - 100] ^= 0xFF  # inside the chunk's records: CRC no longer matches
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with open_flight(rec.path) as flight:
        n_all = len(list(flight.frames(images=False)))
    with pytest.warns(SafelandWarning, match=r"1 corrupt chunk\(s\) skipped"):
        flight = open_flight(bad)
    with flight:
        n_bad = len(list(flight.frames(images=False)))
        assert any("CRC mismatch" in p for p in flight.problems)
    assert 0 < n_bad < n_all


@pytest.mark.parametrize("kind", ["empty", "text", "text.mcap", "missing", "folder"])
def test_not_a_recording_one_line_exit_2(
    tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = (
        tmp_path
        / {
            "empty": "e.mcap",
            "text": "t.txt",
            "text.mcap": "t.mcap",
            "missing": "nope.mcap",
            "folder": "dir",
        }[kind]
    )
    if kind == "empty":
        path.write_bytes(b"")
    elif kind.startswith("text"):
        path.write_text("this is not a recording\n")
    elif kind == "folder":
        path.mkdir()
        (path / "notes.txt").write_text("x")
    rc, _out, err = _cli(capsys, str(path))
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("safeland: error: "), err
    assert "Traceback" not in err


def _without(src: Path, dst: Path, drop: tuple[str, ...]) -> Path:
    """Copy a recording without some topics (MCAP writer of the mcap library)."""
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
            w.add_message(ids[channel.topic], message.log_time, message.data, message.publish_time)
        w.finish()
    return dst


def test_no_camera_and_no_pose(
    tmp_path: Path, recorded_flight: Recorded, capsys: pytest.CaptureFixture[str]
) -> None:
    no_cam = _without(recorded_flight.path, tmp_path / "nocam.mcap", ("/camera/image/compressed",))
    no_pose = _without(recorded_flight.path, tmp_path / "nopose.mcap", ("/vehicle/pose",))
    with pytest.raises(RecordingError, match="no camera topic"):
        open_flight(no_cam)
    with pytest.raises(RecordingError, match="no pose topic"):
        open_flight(no_pose)
    for p, word in ((no_cam, "camera"), (no_pose, "pose")):
        rc, _out, err = _cli(capsys, str(p))
        assert rc == 2 and err.count("\n") == 1 and f"no {word} topic" in err


def test_unparsable_and_unknown_schemas_skipped_per_channel(
    tmp_path: Path, recorded_flight: Recorded
) -> None:
    """A service-event schema ('---') and a protobuf channel next to a good flight."""
    path = tmp_path / "mixed.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2")
        sid = w.register_schema(
            "example_interfaces/srv/AddTwoInts_Event",
            "ros2msg",
            b"int64 a\nint64 b\n---\nint64 sum\n",
        )
        cid = w.register_channel("/add_two_ints/_service_event", "cdr", sid)
        psid = w.register_schema("foo.Bar", "protobuf", b"\x00\x01")
        pcid = w.register_channel("/proto", "protobuf", psid)
        with open(recorded_flight.path, "rb") as src:
            reader = make_reader(src)
            ids: dict[str, int] = {}
            for schema, channel, message in reader.iter_messages():
                if channel.topic not in ids:
                    s = w.register_schema(schema.name, schema.encoding, schema.data)
                    ids[channel.topic] = w.register_channel(channel.topic, "cdr", s)
                w.add_message(
                    ids[channel.topic], message.log_time, message.data, message.publish_time
                )
                w.add_message(
                    cid, message.log_time, b"\x00\x01\x00\x00" + bytes(16), message.log_time
                )
                w.add_message(pcid, message.log_time, b"\x08\x01", message.log_time)
        w.finish()
    with pytest.warns(SafelandWarning) as warned:
        flight = open_flight(path)
        with flight:
            frames = list(flight.frames(images=False))
            # decoding a message of the service channel is refused per channel
            assert flight.types["/add_two_ints/_service_event"].endswith("AddTwoInts_Event")
    text = " ".join(str(w.message) for w in warned)
    assert "/proto" in text
    assert len(frames) == len(recorded_flight.frames)
    # the service-event channel: reading it explicitly fails for that channel only
    from safeland.recording.sources import DecodeError, McapSource

    src = McapSource([path], path.name)
    msgs = [m for m in src.scan(lambda t, ty: t == "/add_two_ints/_service_event")]
    assert msgs
    with pytest.raises(DecodeError, match="service"):
        src.decode(msgs[0])
    assert np.isfinite(frames[0].T_world_body).all()


def test_random_damage_never_crashes(tmp_path: Path, recorded_flight: Recorded) -> None:
    """Bit flips, zeroed runs and cuts anywhere: the reader recovers or refuses in one line."""
    import random
    import warnings

    data = recorded_flight.path.read_bytes()
    rng = random.Random(1234)
    outcomes = {"read": 0, "refused": 0}
    for i in range(40):
        b = bytearray(data)
        for _ in range(rng.randint(0, 12)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        if rng.random() < 0.3:
            p = rng.randrange(len(b))
            n = min(rng.randint(1, 4000), len(b) - p)
            b[p : p + n] = bytes(n)
        if rng.random() < 0.5:
            b = b[: rng.randrange(1, len(b))]
        path = tmp_path / f"damaged_{i}.mcap"
        path.write_bytes(bytes(b))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SafelandWarning)
            try:
                with open_flight(path) as flight:
                    for f in flight.frames(images=False):
                        assert np.isfinite(f.T_world_body).all() and f.agl_m > 0
                outcomes["read"] += 1
            except RecordingError as err:
                assert "\n" not in str(err)
                outcomes["refused"] += 1
    assert outcomes["read"] > 0


def test_damaged_chunk_header_skips_just_that_chunk(
    tmp_path: Path, synthetic_frames: list[Frame]
) -> None:
    """A chunk's length field overwritten: the summary's chunk index resynchronises the scan."""
    rec = record(tmp_path / "z.mcap", synthetic_frames, chunk_size=200_000)
    chunks = _chunks(rec.path)
    start, length, _ = chunks[1]
    data = bytearray(rec.path.read_bytes())
    data[start + 1 : start + 9] = (10**12).to_bytes(8, "little")  # absurd record length
    bad = tmp_path / "badlen.mcap"
    bad.write_bytes(bytes(data))
    with open_flight(rec.path) as flight:
        stamps_all = [f.stamp_ns for f in flight.frames(images=False)]
    with pytest.warns(SafelandWarning, match=r"1 corrupt chunk\(s\) skipped"):
        flight = open_flight(bad)
    with flight:
        stamps = [f.stamp_ns for f in flight.frames(images=False)]
        assert not flight.truncated
    assert 0 < len(stamps) < len(stamps_all)
    assert set(stamps) < set(stamps_all)
    assert stamps[-1] == stamps_all[-1]  # chunks after the damaged one were read
