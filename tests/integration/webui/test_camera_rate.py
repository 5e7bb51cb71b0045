"""The demo renders the simulated camera only as often as the page shows it, unless something
else needs every image (a recording, a segmenter that reads the image)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from safeland.core.config import SafelandConfig
from webui.demo import camera_every, demo_choices, loop_factory
from webui.gate import OperatorGate
from webui.session import DemoSettings, Session
from webui.snapshot import Snapshot


def _snapshots(session: Session, n: int, timeout_s: float = 60.0) -> list[Snapshot]:
    out: list[Snapshot] = []
    seq = -1
    t_end = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < t_end:
        s = session.wait_new(seq, 1.0)
        if s is not None and s.seq != seq:
            if s.seq != seq + 1 and seq >= 0:
                pytest.fail(f"missed snapshot {seq + 1} (got {s.seq}): the test reads too slowly")
            out.append(s)
            seq = s.seq
    assert len(out) == n, f"only {len(out)} snapshots in {timeout_s} s"
    return out


def _session(tmp_path: Path | None) -> Session:
    cfg = SafelandConfig()
    rec = None
    if tmp_path is not None:
        pytest.importorskip("safeland.recording.recorder")
        from webui.recording import recorder_factory

        rec = recorder_factory(tmp_path / "cam.mcap")
    s = Session(
        loop_factory(cfg),
        DemoSettings(scene=demo_choices()["scene"][0], people=1, segmenter="truth"),
        config=cfg,
        gate=OperatorGate(""),
        perception_hz=10.0,
        recorder_factory=rec,
        camera_every=lambda st: camera_every(st, 10.0),
    )
    s.start()
    return s


def test_camera_every_follows_the_segmenter() -> None:
    assert camera_every(DemoSettings(segmenter="truth"), 10.0) == 2
    assert camera_every(DemoSettings(segmenter="noisy"), 10.0) == 2
    assert camera_every(DemoSettings(segmenter="model"), 10.0) == 1
    assert camera_every(DemoSettings(segmenter="truth"), 4.0) == 1


def test_without_a_recording_every_other_frame_has_the_image() -> None:
    s = _session(None)
    try:
        snaps = _snapshots(s, 12)
    finally:
        s.stop()
    has = [x.image_rgb is not None for x in snaps]
    assert sum(has) == 6, has
    assert all(a != b for a, b in zip(has, has[1:])), has  # alternating: one every 0.2 s
    assert all(x.seg_classes is not None and x.map_classes is not None for x in snaps)


def test_a_recording_gets_every_image(tmp_path: Path) -> None:
    s = _session(tmp_path)
    try:
        snaps = _snapshots(s, 8)
    finally:
        s.stop()
    assert all(x.image_rgb is not None for x in snaps)
