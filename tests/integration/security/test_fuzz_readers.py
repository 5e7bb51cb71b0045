"""Every reader on seeded mutations of real files: read or refused in one line, no hang, bounded
memory. `SAFELAND_FUZZ_CASES=10000` runs the long campaign (README: Damaged files)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]
#: 8 formats (MCAP, our flight MCAP, rosbag2 folders, a bare .db3, ROS 1, ULog, DataFlash, tlog),
#: 200 cases each by default
CASES = int(os.environ.get("SAFELAND_FUZZ_CASES", "1600"))
SEED = int(os.environ.get("SAFELAND_FUZZ_SEED", "0"))
#: workers side by side (each its own process: its peak memory is its own)
JOBS = max(1, min(2, os.cpu_count() or 1))
#: CPU seconds one case may take, and a worker's peak RSS
CASE_LIMIT_S = 5.0
PEAK_RSS_MIB = 1024
FORMATS = {"mcap", "flight", "rosbag2", "sqlite3", "ros1", "ulog", "dataflash", "tlog"}


def test_readers_survive_mutated_files(tmp_path: Path) -> None:
    procs = []
    for j in range(JOBS):
        out = tmp_path / f"fuzz{j}.json"
        cmd = [sys.executable, "-m", "tests.integration.security.fuzz_readers"]
        cmd += ["--cases", str(CASES), "--seed", str(SEED), "--limit-s", str(CASE_LIMIT_S)]
        cmd += ["--part", f"{j}/{JOBS}", "--out", str(out)]
        procs.append(
            (
                out,
                subprocess.Popen(
                    cmd,
                    cwd=REPO,
                    stdout=subprocess.DEVNULL,  # pyulog prints a line per bad header it skips
                    stderr=subprocess.PIPE,
                    text=True,
                ),
            )
        )
    results = []
    try:
        for out, proc in procs:
            _, err = proc.communicate(timeout=max(600, CASES))
            assert proc.returncode == 0, err[-2000:]
            results.append(json.loads(out.read_text()))
    finally:
        for _, proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    counts: dict[str, dict[str, int]] = {}
    for r in results:
        for fmt, c in r["counts"].items():
            for k, v in c.items():
                counts.setdefault(fmt, {}).setdefault(k, 0)
                counts[fmt][k] += v
        assert r["seeds"] >= 10  # MCAP x3, our flight, rosbag2 x2, .db3, ROS 1 x4, logs x5
    failures = [f for r in results for f in r["failures"]]
    assert not failures, json.dumps(failures[:10], indent=1)
    assert set(counts) == FORMATS, sorted(counts)
    assert sum(sum(c.values()) for c in counts.values()) == CASES
    per_format = CASES // len(FORMATS)
    assert all(sum(c.values()) >= per_format for c in counts.values()), counts
    assert max(r["slowest_case_cpu_s"] for r in results) < CASE_LIMIT_S
    assert max(r["peak_rss_mib"] for r in results) < PEAK_RSS_MIB
    refused = sum(c["refused"] for c in counts.values())
    assert refused > 0  # the mutations do reach the refusal paths
