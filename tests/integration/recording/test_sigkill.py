"""A recorder killed with SIGKILL mid-run leaves a readable file missing at most the open chunk."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from safeland.core.errors import SafelandWarning
from safeland.recording.reader import open_flight

REPO = Path(__file__).resolve().parents[3]

CHILD = r"""
import sys
from safeland.recording.recorder import Recorder
from safeland.core.pipeline import LandingPipeline
from safeland.segmentation import TruthSegmenter
from tests.integration.recording.flightgen import flight_frames

frames = flight_frames(n=400, size=(160, 120), hz=10.0)
pipe = LandingPipeline(segmenter=TruthSegmenter())
rec = Recorder(sys.argv[1], max_chunk_s=0.5)
for k, f in enumerate(frames):
    rec.write_frame(f)
    rec.write_decision(pipe.step(f))
    print(k + 1, flush=True)   # frames handed to the recorder so far
"""


def test_sigkill_loses_at_most_the_open_chunk(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
        cwd=REPO,
    )
    written = 0
    deadline = time.monotonic() + 120
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            written = int(line)
            if written >= 40 or time.monotonic() > deadline:
                break
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        if proc.stdout is not None:
            proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    assert written >= 40
    with pytest.warns(SafelandWarning, match="truncated"):
        flight = open_flight(path)
    with flight:
        frames = list(flight.frames(images=False))
    # chunks close every 0.5 s of message time (5 frames at 10 Hz): at most that many are lost,
    # plus the one the child may have started after its last report
    assert written - 6 <= len(frames) <= written + 1
    stamps = [f.stamp_ns for f in frames]
    assert stamps == sorted(stamps)
