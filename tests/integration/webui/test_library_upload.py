"""Uploads to the review server's library, on real logs: a good one is stored whole under a
generated name and indexed; garbage, empty, header-only, oversize uploads are refused in one line
and leave nothing in DIR; a client's name (`../`, odd characters) is never a path; two uploads at
once (two threads, while the folder is rescanned) are both stored whole."""

from __future__ import annotations

import re
import threading
from pathlib import Path

import pytest

from safeland.analysis.library import INDEX_NAME, FlightIndex
from webui.library_store import TMP_DIR, UPLOAD_DIR, UploadResult, UploadStore

STORED = re.compile(r"uploads/\d{8}T\d{6}Z-[0-9a-f]{10}\.(ulg|bin|tlog|mcap|json)")


@pytest.fixture(scope="module")
def logs(shared_dir: Path) -> Path:
    return shared_dir / "data" / "logs"


def _store(tmp_path: Path, max_bytes: int = 512_000_000) -> UploadStore:
    d = tmp_path / "lib"
    d.mkdir()
    return UploadStore(FlightIndex(d), max_bytes=max_bytes)


def _files(root: Path) -> list[str]:
    """Everything under DIR except the index itself (its -wal / -shm too)."""
    return sorted(
        p.relative_to(root).as_posix()
        for p in root.rglob("*")
        if p.is_file() and not p.name.startswith(INDEX_NAME)
    )


def test_a_real_log_is_stored_whole_under_a_generated_name(tmp_path: Path, logs: Path) -> None:
    st = _store(tmp_path)
    data = (logs / "ardupilot_vtol.tlog").read_bytes()
    r = st.accept("../../../etc/vtol <1>.tlog", data)
    assert r.ok, r.message
    assert STORED.fullmatch(r.rel) and r.rel.endswith(".tlog")
    assert _files(st.root) == [r.rel]  # nothing beside it, no temp file left
    assert (st.root / r.rel).read_bytes() == data
    assert not (tmp_path / "etc").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["lib"]
    s = st.index.get(r.rel)
    assert s is not None and (s.status, s.format, s.outcome) == ("ok", "tlog", "landed")
    assert s.message.startswith("uploaded as vtol _1_.tlog")
    # the next scan finds it unchanged: it is not read again
    ch = st.index.update(workers=1)
    assert ch.read == [] and ch.unchanged == 1
    # the content decides the extension, not the client's name
    r2 = st.accept("flight.tlog", (logs / "px4_sample_log_small.ulg").read_bytes())
    assert r2.ok and r2.rel.endswith(".ulg") and r2.rel != r.rel


def _refused(st: UploadStore, r: UploadResult, *words: str) -> None:
    assert not r.ok and r.rel == "" and "\n" not in r.message, r
    for w in words:
        assert w in r.message, r.message
    assert _files(st.root) == []
    assert st.index.summaries() == []


def test_garbage_is_refused_with_the_readers_line(tmp_path: Path) -> None:
    st = _store(tmp_path)
    r = st.accept("holiday.ulg", b"\x00garbage\xff" * 400)
    _refused(st, r, "holiday.ulg: not a recording (first bytes 00 67 61 72", "PX4 ULog (.ulg)")


def test_empty_and_header_only_uploads_are_refused(tmp_path: Path, logs: Path) -> None:
    st = _store(tmp_path)
    _refused(st, st.accept("empty.tlog", b""), "empty.tlog: empty file, nothing was stored")
    head = (logs / "px4_sample_log_small.ulg").read_bytes()[:4096]
    _refused(st, st.accept("head.ulg", head), "head.ulg: no flight data to review",
             "ULog without data records", "nothing was stored")  # fmt: skip


def test_a_log_cut_mid_flight_keeps_what_came_before_the_cut(tmp_path: Path, logs: Path) -> None:
    st = _store(tmp_path)
    data = (logs / "arducopter_log171.bin").read_bytes()
    cut = data[: len(data) // 2]
    r = st.accept("cut.bin", cut)
    assert r.ok and r.rel.endswith(".bin")
    assert (st.root / r.rel).read_bytes() == cut  # stored whole, as sent
    assert r.summary is not None and "cut mid-record" in r.summary.message
    assert (r.summary.duration_s or 0) > 60


def test_oversize_is_refused_with_the_limit(tmp_path: Path, logs: Path) -> None:
    st = _store(tmp_path, max_bytes=500_000)
    data = (logs / "ardupilot_vtol.tlog").read_bytes()
    assert st.too_big(len(data), "vtol.tlog").startswith("vtol.tlog: 1.0 MB is over")
    assert st.too_big(400_000, "small.tlog") == ""
    _refused(st, st.accept("vtol.tlog", data), "over this server's upload limit of 0.5 MB",
             "--max-upload-mb", "nothing was stored")  # fmt: skip


def test_odd_names_are_only_ever_displayed(tmp_path: Path, logs: Path) -> None:
    st = _store(tmp_path)
    data = (logs / "px4_sample_log_small.ulg").read_bytes()
    names = ["../x.ulg", "/abs/path.ulg", "..\\..\\win.ulg", ".hidden", "a\x00b.ulg", "\u202e.ulg",
             INDEX_NAME, f"{UPLOAD_DIR}/../../y.ulg"]  # fmt: skip
    rels = []
    for n in names:
        r = st.accept(n, data)
        assert r.ok and STORED.fullmatch(r.rel), (n, r)
        rels.append(r.rel)
    assert len(set(rels)) == len(names)
    assert _files(st.root) == sorted(rels)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lib"]


def test_two_uploads_at_once_while_the_folder_is_rescanned(tmp_path: Path, logs: Path) -> None:
    st = _store(tmp_path)
    payloads = {
        "a.ulg": (logs / "px4_sample_log_small.ulg").read_bytes(),
        "b.tlog": (logs / "ardupilot_vtol.tlog").read_bytes(),
    }
    start = threading.Barrier(3)
    results: dict[str, UploadResult] = {}
    errors: list[BaseException] = []

    def upload(name: str) -> None:
        try:
            start.wait(10)
            results[name] = st.accept(name, payloads[name])
        except BaseException as err:  # reported below, not lost in the thread
            errors.append(err)

    def rescan() -> None:
        try:
            start.wait(10)
            for _ in range(5):
                st.index.update(workers=1)
        except BaseException as err:
            errors.append(err)

    threads = [threading.Thread(target=upload, args=(n,)) for n in payloads]
    threads.append(threading.Thread(target=rescan))
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not any(t.is_alive() for t in threads) and errors == []
    assert all(r.ok for r in results.values()), results
    rels = {n: r.rel for n, r in results.items()}
    assert rels["a.ulg"] != rels["b.tlog"]
    for n, rel in rels.items():
        assert (st.root / rel).read_bytes() == payloads[n]
    assert _files(st.root) == sorted(rels.values())
    listed = {s.path: s for s in st.index.summaries()}
    assert set(listed) == set(rels.values()) and all(s.status == "ok" for s in listed.values())
    assert st.index.update(workers=1).read == []


def test_a_temp_file_left_by_a_crash_is_never_listed_and_is_cleaned(
    tmp_path: Path, logs: Path
) -> None:
    st = _store(tmp_path)
    (st.root / TMP_DIR).mkdir()
    half = st.root / TMP_DIR / "20260101T000000Z-0123456789.part"
    half.write_bytes((logs / "ardupilot_vtol.tlog").read_bytes()[:5000])
    assert st.index.update(workers=1).added == []
    assert st.clean_tmp() == 1 and not half.exists()
