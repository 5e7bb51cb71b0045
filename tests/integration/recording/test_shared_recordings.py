"""The real third-party recordings: each read (with its true message count) or refused in one line.

None is a flight, so each is refused for lacking a camera; the refusal line carries the number
of messages the reader actually saw, which proves it read them (the talker-folder pitfall: a
reader that yields 0 messages with no error would say 0).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from safeland.cli.main import main
from safeland.core.errors import RecordingError
from safeland.recording.reader import open_flight
from safeland.recording.sources import open_source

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
    with open_source(path) as src:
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
        with open_source(recordings_dir / rel) as src:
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


def test_refused_recording_leaves_no_open_file(recordings_dir: Path) -> None:
    """A recording refused while indexing closes its file (CI once printed a ResourceWarning from
    a leaked handle as a second `safeland: warning:` line under the error)."""
    import gc
    import warnings

    bag = recordings_dir / "ros1" / "example.bag"
    gc.collect()  # what earlier tests left for the collector is not this test's leak
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always", ResourceWarning)
        with pytest.raises(RecordingError, match="no camera topic"):
            open_flight(bag)
        gc.collect()
    leaks = [str(w.message) for w in seen if issubclass(w.category, ResourceWarning)]
    assert not [m for m in leaks if bag.name in m], leaks  # "unclosed file <... name='...'>"


def test_cli_prints_only_recording_warnings(capsys: pytest.CaptureFixture[str]) -> None:
    """`safeland: warning:` is for SafelandWarning; any other kind goes to the previous printer."""
    from safeland.cli.commands.process_cmd import warning_printer
    from safeland.core.errors import SafelandWarning

    others: list[tuple[str, type]] = []
    show = warning_printer(lambda message, category, *rest: others.append((message, category)))
    show("cut short", SafelandWarning, "x.py", 1)
    show("unclosed file", ResourceWarning, "x.py", 1)
    assert capsys.readouterr().err == "safeland: warning: cut short\n"
    assert others == [("unclosed file", ResourceWarning)]
