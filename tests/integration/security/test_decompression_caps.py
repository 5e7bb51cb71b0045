"""Decompression is capped: by each chunk's stated size and by a configured maximum per chunk."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from safeland.core.errors import RecordingError
from safeland.recording.mcap_scan import DEFAULT_MAX_CHUNK_BYTES, McapScanner, max_chunk_bytes
from safeland.recording.reader import open_flight
from safeland.recording.ros1_scan import Ros1Scanner
from tests.integration.security.bombs import (
    GIB,
    bz2_zeros,
    lz4_zeros,
    mcap_with_chunk,
    ros1_with_chunk,
    zstd_zeros,
)

REPO = Path(__file__).resolve().parents[3]
ROS1_BAG = REPO.parent / "shared" / "data" / "recordings" / "ros1" / "example.bag"
#: runs a command and prints its peak RSS (KiB) as the last stderr line: VmHWM, the high-water
#: mark of this process's own memory since exec (ru_maxrss also keeps the RSS of the parent it
#: was forked from: a test suite of 1.2 GB made every child "peak" at 1.2 GB)
_RSS = (
    "import sys\n"
    "from safeland.cli.main import main\n"
    "rc = main(sys.argv[1:])\n"
    "hwm = [ln.split()[1] for ln in open('/proc/self/status') if ln.startswith('VmHWM:')]\n"
    "print(hwm[0], file=sys.stderr)\n"
    "sys.exit(rc)\n"
)


@pytest.fixture(scope="module")
def zstd_gib() -> bytes:
    return zstd_zeros(GIB)


def _cli(*args: str, env: dict[str, str] | None = None) -> tuple[int, list[str], float, int]:
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-c", _RSS, *args], capture_output=True, text=True, timeout=120, env=env
    )
    lines = proc.stderr.strip().splitlines()
    return proc.returncode, lines[:-1], time.monotonic() - t0, int(lines[-1])


def test_default_limit_is_256_mib(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("SAFELAND_MAX_CHUNK_MIB", raising=False)
    assert max_chunk_bytes() == DEFAULT_MAX_CHUNK_BYTES == 256 << 20
    monkeypatch.setenv("SAFELAND_MAX_CHUNK_MIB", "1024")
    assert max_chunk_bytes() == GIB
    monkeypatch.setenv("SAFELAND_MAX_CHUNK_MIB", "-3")
    with pytest.raises(RecordingError, match="SAFELAND_MAX_CHUNK_MIB"):
        max_chunk_bytes()


def test_small_mcap_claiming_a_gib_chunk_fails_fast_in_one_line(
    tmp_path: Path, zstd_gib: bytes
) -> None:
    bomb = mcap_with_chunk(
        tmp_path / "bomb.mcap", compression="zstd", data=zstd_gib, stated_size=GIB
    )
    assert bomb.stat().st_size < 40_000
    t0 = time.monotonic()
    with pytest.raises(RecordingError, match="over the 256 MiB limit"):
        list(McapScanner(bomb).scan())
    assert time.monotonic() - t0 < 1.0
    rc, lines, wall_s, rss_kib = _cli("process", str(bomb))
    assert rc == 2
    assert len(lines) == 1 and "over the 256 MiB limit" in lines[0], lines
    assert wall_s < 30  # the issue measured 67 s; what is left is interpreter start and imports
    assert rss_kib < 600_000  # the issue measured 1.15 GB


def test_chunk_lying_about_a_small_size_is_skipped_without_inflating(
    tmp_path: Path, zstd_gib: bytes
) -> None:
    for comp, data in (("zstd", zstd_gib), ("lz4", lz4_zeros(64 << 20))):
        liar = mcap_with_chunk(
            tmp_path / f"{comp}.mcap", compression=comp, data=data, stated_size=4096
        )
        sc = McapScanner(liar)
        t0 = time.monotonic()
        assert list(sc.scan()) == []
        assert time.monotonic() - t0 < 1.0
        assert sc.report.bad_chunks == 1
        assert any("past its stated" in p for p in sc.report.problems), sc.report.problems


def test_a_cut_zstd_bomb_is_bounded_too(tmp_path: Path, zstd_gib: bytes) -> None:
    # cut inside the chunk: the recovery path decompresses a prefix, still within its stated size
    full = mcap_with_chunk(
        tmp_path / "c.mcap", compression="zstd", data=zstd_gib, stated_size=1 << 20
    )
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[:20_000])
    sc = McapScanner(cut)
    t0 = time.monotonic()
    assert list(sc.scan()) == []
    assert time.monotonic() - t0 < 2.0
    assert sc.report.truncated


def test_limit_is_configurable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    replay = REPO / "replays" / "clean_landing.mcap"
    with open_flight(replay) as flight:
        assert flight is not None  # opens at the default limit
    monkeypatch.setenv("SAFELAND_MAX_CHUNK_MIB", "0.01")
    with pytest.raises(RecordingError, match="limit"):
        list(McapScanner(replay).scan())
    assert McapScanner(replay, max_chunk_bytes=GIB).max_chunk_bytes == GIB


def test_ros1_scanner_caps_chunks(tmp_path: Path) -> None:
    bomb = ros1_with_chunk(
        tmp_path / "b.bag", compression="bz2", data=b"BZh9", stated_size=2**32 - 1
    )
    with pytest.raises(RecordingError, match="over the 256 MiB limit"):
        list(Ros1Scanner(bomb).scan())
    liar = ros1_with_chunk(
        tmp_path / "l.bag", compression="bz2", data=bz2_zeros(64 << 20), stated_size=1000
    )
    sc = Ros1Scanner(liar)
    assert list(sc.scan()) == []
    assert any("past its stated size" in p for p in sc.problems), sc.problems
    liar4 = ros1_with_chunk(
        tmp_path / "l4.bag", compression="lz4", data=lz4_zeros(64 << 20), stated_size=1000
    )
    sc = Ros1Scanner(liar4)
    assert list(sc.scan()) == []
    assert any("past its stated size" in p for p in sc.problems), sc.problems


@pytest.mark.skipif(not ROS1_BAG.exists(), reason="shared ROS 1 recording not present")
def test_ros1_bag_read_by_rosbags_is_capped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    bag = tmp_path / "example.bag"
    shutil.copy(ROS1_BAG, bag)
    from safeland.recording.sources import open_source

    with open_source(bag) as src:  # the real bag still reads at the default limit
        n = sum(1 for _ in src.scan(lambda topic, msgtype: True))
    assert n > 8000
    monkeypatch.setenv("SAFELAND_MAX_CHUNK_MIB", "0.001")
    with pytest.raises(RecordingError, match="limit"):
        open_source(bag)
