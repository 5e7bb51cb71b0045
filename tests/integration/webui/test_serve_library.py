"""The review server's library on a real folder, served on 127.0.0.1: every flight read once into
the SQLite index under DIR, nothing read again after a restart, a changed file read again, a
deleted one dropped, a temp file left by a crash removed at start; the page is served throughout."""

from __future__ import annotations

import os
import shutil
import sqlite3
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest

from safeland.analysis.library import INDEX_NAME
from tests.conftest import REPO
from webui.library import LibraryApp, build_library
from webui.library_store import TMP_DIR

pytestmark = pytest.mark.timeout(300)


def _wait(cond: object, timeout_s: float, what: str) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if callable(cond) and cond():
            return
        time.sleep(0.1)
    pytest.fail(f"timed out after {timeout_s:.0f} s waiting for {what}")


def _indexed_at(d: Path) -> dict[str, float]:
    with sqlite3.connect(d / INDEX_NAME) as db:
        return {p: float(t) for p, t in db.execute("SELECT path, indexed_at FROM flights")}


class _Server:
    """Starts and always stops LibraryApps on a folder, keeping their log lines."""

    def __init__(self, d: Path) -> None:
        self.d = d
        self.lines: list[str] = []
        self.apps: list[LibraryApp] = []

    def start(self) -> LibraryApp:
        app = build_library(self.d, port=0, rescan_s=0, log=self.lines.append)
        self.apps.append(app)
        _wait(lambda: not app._scanner.is_alive(), 120, "the first scan")
        return app

    def stop_all(self) -> None:
        for app in self.apps:
            app.stop()


@pytest.fixture
def server(tmp_path: Path, shared_dir: Path) -> Iterator[_Server]:
    d = tmp_path / "lib"
    (d / TMP_DIR).mkdir(parents=True)
    shutil.copy(shared_dir / "data" / "logs" / "px4_sample_log_small.ulg", d / "px4.ulg")
    shutil.copy(REPO / "replays" / "clean_landing.mcap", d / "flight.mcap")
    (d / "junk.dat").write_bytes(b"\x00junk\xff" * 64)
    (d / TMP_DIR / "20260101T000000Z-0123456789.part").write_bytes(b"half an upload")
    s = _Server(d)
    try:
        yield s
    finally:
        s.stop_all()


def _get(url: str) -> int:
    with urllib.request.urlopen(url, timeout=10) as r:
        return int(r.status)


def test_index_is_incremental_and_survives_a_restart(server: _Server) -> None:
    d = server.d
    app = server.start()
    assert app.url.startswith("http://127.0.0.1:") and _get(app.url) == 200
    assert not (d / TMP_DIR / "20260101T000000Z-0123456789.part").exists()
    assert server.lines == ["safeland: library: 3 new, 0 changed, 0 removed, 0 unchanged"]
    by = {s.path: s for s in app.index.summaries()}
    assert set(by) == {"px4.ulg", "flight.mcap", "junk.dat"}
    assert by["junk.dat"].status == "refused" and by["junk.dat"].message.startswith("junk.dat: ")
    assert by["flight.mcap"].duration_s == pytest.approx(16.4, abs=0.2)
    first = _indexed_at(d)
    app.stop()
    server.apps.remove(app)

    # a restart reads nothing again: the index under DIR still holds every flight
    server.lines.clear()
    app = server.start()
    assert server.lines == [] and _indexed_at(d) == first
    assert {s.path for s in app.index.summaries()} == set(by)

    # the same name, other content: read again; a deleted flight drops out
    shutil.copy(REPO / "replays" / "pause_resume.mcap", d / "flight.mcap")
    os.remove(d / "px4.ulg")
    app.rescan()
    assert server.lines == ["safeland: library: 0 new, 1 changed, 1 removed, 1 unchanged"]
    now = {s.path: s for s in app.index.summaries()}
    assert set(now) == {"flight.mcap", "junk.dat"}
    assert now["flight.mcap"].duration_s == pytest.approx(41.6, abs=0.2)
    assert (now["flight.mcap"].interventions or 0) >= 1
    after = _indexed_at(d)
    assert after["junk.dat"] == first["junk.dat"] and after["flight.mcap"] > first["flight.mcap"]
    assert _get(app.url) == 200


def test_uploads_through_the_server_are_listed_and_bad_ones_are_not(
    server: _Server, shared_dir: Path
) -> None:
    app = server.start()
    ok = app.store.accept("vtol.tlog", (shared_dir / "data/logs/ardupilot_vtol.tlog").read_bytes())
    bad = app.store.accept("vtol2.tlog", b"\xfe\x00" * 10)
    assert ok.ok and not bad.ok
    app.rescan()
    paths = {s.path for s in app.index.summaries()}
    assert ok.rel in paths and len(paths) == 4
    assert sorted(p.name for p in (server.d / "uploads").iterdir()) == [ok.rel.split("/")[1]]
    assert _get(app.url) == 200
