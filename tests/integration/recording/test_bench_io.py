"""`safeland bench io` runs end to end (on a sample replay instead of the 60 s bench flight)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from safeland.cli.main import main

REPLAY = Path(__file__).resolve().parents[3] / "replays" / "clean_landing.mcap"


def test_bench_io_on_a_replay(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("SAFELAND_BENCH_FLIGHT", str(REPLAY))
    out = tmp_path / "bench.json"
    assert main(["bench", "io", "--json", str(out)]) == 0
    capsys.readouterr()
    io = json.loads(out.read_text())["io"]
    assert io["frames"] > 0 and io["reader"]["index_pass_mb_s"] > 0
    assert io["process_truth"]["realtime_factor_cpu"] > 0
    assert set(io["process_truth"]["pipeline_ms_per_frame"]) >= {"segment", "fuse", "total"}
