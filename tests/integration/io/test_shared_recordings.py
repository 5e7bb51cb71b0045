"""The real third-party recordings: each read (with its true message count) or refused in one line.

None is a flight, so each is refused for lacking a camera; the refusal line carries the number
of messages the reader actually saw, which proves it read them (the talker-folder pitfall: a
reader that yields 0 messages with no error would say 0).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from safeland.cli import main
from safeland.errors import RecordingError
from safeland.io.reader import open_flight
from safeland.io.sources import open_source

CASES = {
    "rosbag2/rosbag2_tests_mcap_cdr_test": 7,
    "rosbag2/rosbag2_py_mcap_talker": 20,
    "rosbag2/rosbag2_py_mcap_talker/talker.mcap": 20,
    "rosbag2/rosbag2_py_sqlite3_talker": 20,
    "rosbag2/rosbag2_py_mcap_wbag": 6074,
    "ros1/example.bag": 8647,
}


@pytest.mark.parametrize("rel", list(CASES))
def test_real_recordings_read_then_refused(
    recordings_dir: Path, rel: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = recordings_dir / rel
    src = open_source(path)
    n = sum(1 for _ in src.scan(lambda topic, msgtype: True))
    assert n == CASES[rel]
    assert sum(src.counts.values()) == CASES[rel]
    with pytest.raises(RecordingError, match=rf"no camera topic.*; {CASES[rel]} messages"):
        open_flight(path)
    rc = main(["process", "--no-progress", str(path)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and err.startswith("safeland: error: ")


def test_real_messages_decode(recordings_dir: Path) -> None:
    """Messages decode with the file's own schemas (MCAP), Humble types (sqlite3) or ROS 1 defs."""
    for rel, topic in (
        ("rosbag2/rosbag2_py_mcap_talker", "/topic"),
        ("rosbag2/rosbag2_py_sqlite3_talker", "/topic"),
        ("rosbag2/rosbag2_py_mcap_wbag", "AAA"),
        ("ros1/example.bag", "/turtle1/pose"),
    ):
        src = open_source(recordings_dir / rel)
        msgs = [m for m in src.scan(lambda t, ty, topic=topic: t == topic)]
        assert msgs, rel
        decoded = src.decode(msgs[0])
        assert decoded is not None
        if rel.endswith("talker"):
            assert "Hello" in decoded.data  # type: ignore[attr-defined]
        assert src.as_cdr(msgs[0]) is not None


@pytest.mark.parametrize(
    ("rel", "word"),
    [("ros1/empty-file.bag", "empty file"), ("ros1/asci-file.txt", "not a recording")],
)
def test_real_non_recordings_refused(
    recordings_dir: Path, rel: str, word: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(RecordingError, match=word):
        open_flight(recordings_dir / rel)
    rc = main(["process", "--no-progress", str(recordings_dir / rel)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and word in err
