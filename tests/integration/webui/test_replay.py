"""Replay without a browser: loading a sample, bad input, and re-runs that differ or not."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from safeland.core.config import SafelandConfig
from safeland.core.errors import SafelandError
from tests.conftest import REPO, need
from webui.replay import ReplaySession, Rerun, Seek, Step, decisions_differ, load_flight

SAMPLE = REPO / "replays" / "clean_landing.mcap"


def test_replay_rejects_a_file_that_is_not_a_recording(tmp_path: Path) -> None:
    bad = tmp_path / "not_a_flight.mcap"
    bad.write_text("hello")
    with pytest.raises(SafelandError):
        load_flight(bad, SafelandConfig(), progress=False)


@pytest.fixture(scope="module")
def frames():  # type: ignore[no-untyped-def]
    need(SAMPLE.exists(), f"sample flight missing: {SAMPLE}")
    return load_flight(SAMPLE, SafelandConfig(), progress=False)


def _wait(cond, timeout_s: float) -> bool:  # type: ignore[no-untyped-def]
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.05)
    return False


def test_seek_and_step(frames) -> None:  # type: ignore[no-untyped-def]
    rs = ReplaySession(frames, SafelandConfig(), flight_path=SAMPLE)
    rs.start()
    try:
        rs.commands.put(Seek(10))
        assert _wait(lambda: rs.latest() is not None and rs.latest().extra["index"] == 10, 5)
        rs.commands.put(Step(+1))
        assert _wait(lambda: rs.latest().extra["index"] == 11, 5)  # type: ignore[union-attr]
        snap = rs.latest()
        assert snap is not None and snap.phase is frames[11].phase
        rs.commands.put(Seek(10_000))  # clamped
        assert _wait(lambda: rs.latest().extra["index"] == len(frames) - 1, 5)  # type: ignore[union-attr]
    finally:
        rs.stop()


def test_rerun_same_parameters_same_decisions_other_parameters_differ(frames) -> None:  # type: ignore[no-untyped-def]
    cfg = SafelandConfig()
    rs = ReplaySession(frames, cfg, flight_path=SAMPLE)
    rs.start()
    try:
        rs.commands.put(Rerun({"fusion.alpha": cfg.fusion.alpha}))
        assert _wait(lambda: "re-run done" in rs.rerun_status, 120), rs.rerun_status
        assert rs.diff_indices == [], "a re-run with the same parameters must decide the same"
        rs.commands.put(Rerun({"spots.r_safe_m": 9.0, "spots.safe_classes": ["gravel"]}))
        assert _wait(lambda: rs.rerun_overrides.get("spots.r_safe_m") == 9.0, 120), rs.rerun_status
        assert rs.diff_indices, rs.rerun_status
        assert rs.rerun_frames is not None
        i = rs.diff_indices[0]
        assert decisions_differ(frames[i], rs.rerun_frames[i])
        rs.commands.put(Rerun({"spots.r_safe_m": -1.0}))
        assert _wait(lambda: "bad parameters" in rs.rerun_status, 10)
    finally:
        rs.stop()
