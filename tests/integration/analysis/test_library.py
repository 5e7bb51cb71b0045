"""The flight library index: every flight under a folder summarised once, in SQLite (WAL), kept
up to date incrementally (new, changed, deleted), surviving a restart, bad files refused in one
line, two writers at once."""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from safeland.analysis.library import INDEX_NAME, FlightIndex, flight_track, list_flights, summarise
from tests.conftest import REPO


@pytest.fixture(scope="module")
def logs(shared_dir: Path) -> Path:
    return shared_dir / "data" / "logs"


def _lib(tmp_path: Path, logs: Path) -> Path:
    d = tmp_path / "lib"
    d.mkdir()
    shutil.copy(logs / "px4_sample_log_small.ulg", d / "a.ulg")
    shutil.copy(REPO / "tests/unit/analysis/data/truth_excerpt_results.json", d / "RESULTS.json")
    (d / "junk.bin").write_bytes(b"not a flight at all\x00\x01")
    (d / "empty.tlog").write_bytes(b"")
    (d / "sub").mkdir()
    shutil.copy(REPO / "replays/clean_landing.mcap", d / "sub" / "clean.mcap")
    return d


def test_index_summarises_every_flight_once_and_survives_a_restart(
    tmp_path: Path, logs: Path
) -> None:
    d = _lib(tmp_path, logs)
    ix = FlightIndex(d)
    ch = ix.update(workers=1)
    assert sorted(ch.added) == ["RESULTS.json", "a.ulg", "empty.tlog", "junk.bin", "sub/clean.mcap"]
    by = {s.path: s for s in ix.summaries()}
    # the index file is under DIR, in WAL mode, and is not itself listed as a flight
    assert (d / INDEX_NAME).is_file() and INDEX_NAME not in by
    with sqlite3.connect(d / INDEX_NAME) as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    ulg = by["a.ulg"]
    assert (ulg.status, ulg.format, ulg.outcome, ulg.has_camera) == ("ok", "ulog", "landed", False)
    assert ulg.vehicle.startswith("PX4") and ulg.date.startswith("2021-04-21")
    assert ulg.duration_s == pytest.approx(6.5, abs=0.1)
    mcap = by["sub/clean.mcap"]
    assert (mcap.format, mcap.outcome, mcap.has_camera, mcap.interventions) == (
        "mcap",
        "landed",
        True,
        0,
    )
    res = by["RESULTS.json"]
    assert res.format == "results" and res.outcome == "8/8 landed"
    assert res.false_positives == 6 and res.late_intrusions == 1
    assert res.needs_look > 0 and "1 late intrusion" in res.look_reasons
    for bad in ("junk.bin", "empty.tlog"):
        s = by[bad]
        assert s.status == "refused" and "\n" not in s.message and s.message.startswith(bad)
    assert "empty file" in by["empty.tlog"].message
    assert "first bytes" in by["junk.bin"].message
    # nothing is read again: neither by the same object nor after a restart
    assert ix.update(workers=1).read == []
    again = FlightIndex(d)
    ch2 = again.update(workers=1)
    assert ch2.read == [] and ch2.unchanged == 5
    assert [s.to_json() for s in again.summaries()] == [s.to_json() for s in ix.summaries()]


def test_changed_files_are_read_again_and_deleted_ones_drop_out(tmp_path: Path, logs: Path) -> None:
    d = tmp_path / "lib"
    d.mkdir()
    shutil.copy(logs / "px4_sample_log_small.ulg", d / "a.ulg")
    (d / "b.bin").write_bytes(b"garbage" * 10)
    ix = FlightIndex(d)
    ix.update(workers=1)
    assert ix.get("b.bin") is not None and ix.get("b.bin").status == "refused"  # type: ignore[union-attr]
    # the same size and mtime, other content: the head hash catches it
    st = (d / "b.bin").stat()
    (d / "b.bin").write_bytes(b"GARBAGE" * 10)
    os.utime(d / "b.bin", ns=(st.st_atime_ns, st.st_mtime_ns))
    assert ix.update(workers=1).changed == ["b.bin"]
    # replaced by a real log: now it is a flight
    shutil.copy(logs / "px4_tagged_default_params.ulg", d / "b.bin")
    assert ix.update(workers=1).changed == ["b.bin"]
    assert ix.get("b.bin").status == "ok"  # type: ignore[union-attr]
    (d / "a.ulg").unlink()
    ch = ix.update(workers=1)
    assert ch.removed == ["a.ulg"] and ix.get("a.ulg") is None
    assert [s.path for s in FlightIndex(d).summaries()] == ["b.bin"]


def test_truncated_and_corrupt_logs_are_indexed_not_crashed(tmp_path: Path, logs: Path) -> None:
    d = tmp_path / "lib"
    d.mkdir()
    for name in ("px4_sample_log_small.ulg", "arducopter_log171.bin", "ardupilot_vtol.tlog"):
        data = (logs / name).read_bytes()
        (d / f"cut_{name}").write_bytes(data[: len(data) // 7])
    head = (logs / "px4_sample_log_small.ulg").read_bytes()[:4096]
    (d / "header_only.ulg").write_bytes(head)
    ix = FlightIndex(d)
    ix.update(workers=1)
    got = ix.summaries()
    assert len(got) == 4
    for s in got:
        assert s.status in ("ok", "refused") and "\n" not in s.message
        if s.status == "refused":
            assert s.message.startswith(s.name)


def test_rosbag2_folder_is_one_flight_and_hidden_files_are_skipped(tmp_path: Path) -> None:
    d = tmp_path / "lib"
    bag = d / "bag1"
    bag.mkdir(parents=True)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (bag / "bag1_0.db3").write_bytes(b"")
    (d / ".upload-tmp").mkdir()
    (d / ".upload-tmp" / "x.part").write_bytes(b"half")
    (d / ".hidden.ulg").write_bytes(b"x")
    assert list_flights(d) == ["bag1"]
    s = summarise(bag, name="bag1")
    assert s.format == "rosbag2" and s.status == "refused" and s.message.startswith("bag1")


_WRITER = """
import sys
from safeland.analysis.library import FlightIndex
ix = FlightIndex(sys.argv[1])
for _ in range(3):
    ix.update(workers=1)
print(len(ix.summaries()))
"""


def test_two_writers_at_once_share_the_index(tmp_path: Path, logs: Path) -> None:
    d = tmp_path / "lib"
    d.mkdir()
    for i in range(6):
        shutil.copy(logs / "px4_tagged_default_params.ulg", d / f"f{i}.ulg")
    (d / "junk.txt").write_text("hello")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _WRITER, str(d)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=240) for p in procs]
    for p, (out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
        assert out.strip() == "7"
    got = FlightIndex(d).summaries()
    assert [s.path for s in got] == [f"f{i}.ulg" for i in range(6)] + ["junk.txt"]
    assert all(s.status == "ok" for s in got[:6])


def test_flight_track_of_a_log_and_a_recording(logs: Path) -> None:
    t = flight_track(logs / "px4_sample_log_small.ulg")
    assert t.xyz_m.shape == (t.t_s.size, 3) and t.height_m.shape == t.t_s.shape
    assert t.touchdown_t_s is not None and 0 < t.touchdown_t_s <= t.t_s[-1] + 1
    r = flight_track(REPO / "replays/pause_resume.mcap")
    assert r.first_intervention_t_s is not None and r.latencies
    assert r.touchdown_t_s is not None and r.touchdown_t_s > r.first_intervention_t_s
