"""The one offline loop: `process` and the replay page run a recording through `OfflineLoop`."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from safeland.core.config import SafelandConfig
from safeland.core.geometry import make_T
from safeland.drive.offline import OfflineLoop, process_flight, recording_pipeline
from safeland.recording.reader import open_flight
from safeland.recording.recorder import Recorder
from tests.integration.recording.flightgen import World, flight_frames
from webui.replay import run_flight

N = 16


@pytest.fixture(scope="module")
def dense_flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A descent with a pose and AGL halfway between every two frames (live-like telemetry)."""
    path = tmp_path_factory.mktemp("offline") / "dense.mcap"
    frames = flight_frames(n=N, world=World(people_xy_m=[(3.0, 4.0)]))
    with Recorder(path) as rec:
        for a, b in zip(frames, frames[1:] + [None], strict=True):
            rec.write_frame(a)
            rec.write_people(a.stamp_ns, a.people_xy_m)
            if b is not None:
                mid = (a.stamp_ns + b.stamp_ns) // 2
                xyz = (np.asarray(a.xyz_m) + np.asarray(b.xyz_m)) / 2
                rec.write_pose(mid, make_T(np.asarray(a.T_world_body)[:3, :3], xyz))
                rec.write_agl(mid, float(xyz[2]))
    return path


def test_the_loop_ticks_every_pose_between_frames(dense_flight: Path) -> None:
    cfg = SafelandConfig()
    with open_flight(dense_flight, config=cfg) as flight:
        mode, pipe = recording_pipeline(flight, cfg, "auto")
        assert mode == "truth"
        with OfflineLoop(flight, pipe, mode=mode) as loop:
            steps = list(loop)
    assert len(steps) == N and loop.frames == N
    assert [len(s.telemetry) for s in steps] == [0] + [1] * (N - 1)
    assert loop.telemetry_ticks == N - 1
    for s in steps[1:]:
        prev_frame_ns = steps[steps.index(s) - 1].frame.stamp_ns
        assert prev_frame_ns < s.telemetry[0].stamp_ns < s.frame.stamp_ns
        assert s.events == s.telemetry[0].events + s.decision.events
    assert loop.segment_s > 0  # segmented ahead in the reader thread
    assert all(s.frame.softmax is not None for s in steps)


def test_process_and_replay_see_the_same_decisions(dense_flight: Path) -> None:
    cfg = SafelandConfig()
    page = run_flight(open_flight(dense_flight, config=cfg), cfg, progress=False)
    summary = process_flight(dense_flight, config=cfg, progress=False)
    assert summary["frames"] == len(page) == N
    assert summary["diagnostics"]["telemetry_ticks"] == N - 1
    with open_flight(dense_flight, config=cfg) as flight:
        mode, pipe = recording_pipeline(flight, cfg, "auto")
        with OfflineLoop(flight, pipe, mode=mode) as loop:
            steps = list(loop)
    # the page shows each frame's decision, with the events of the ticks before it
    assert [f.phase for f in page] == [s.decision.phase for s in steps]
    assert [f.selected for f in page] == [s.decision.selected for s in steps]
    assert [f.events for f in page] == [s.events for s in steps]
    assert any(f.events for f in page)  # the tree decided something: not a vacuous comparison
    # process lists a phase change wherever a frame or a tick changed it
    phases = [s.decision.phase for s in steps]
    assert summary["phases"][-1]["phase"] == phases[-1].value


def test_cancel_stops_the_loop_and_its_reader(dense_flight: Path) -> None:
    cfg = SafelandConfig()
    cancel = threading.Event()
    with open_flight(dense_flight, config=cfg) as flight:
        mode, pipe = recording_pipeline(flight, cfg, "auto")
        loop = OfflineLoop(flight, pipe, mode=mode, cancel=cancel)
        seen = 0
        for _ in loop:
            seen += 1
            if seen == 3:
                cancel.set()
        loop.close()
    assert seen == 3 and loop.frames == 3
    assert not loop._prefetch._thread.is_alive()


def test_a_segmenter_the_recording_cannot_feed_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from safeland.cli.main import main

    path = tmp_path / "no_truth.mcap"
    with Recorder(path) as rec:
        for f in flight_frames(n=3):
            rec.write_frame(f, write_truth=False)
    for mode, words in (("truth", "no simulator truth"), ("recorded", "no recorded segmentation")):
        assert main(["process", "--no-progress", str(path), "--segmenter", mode]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(path) in err and words in err
