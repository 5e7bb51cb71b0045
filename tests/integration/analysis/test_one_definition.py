"""One simulated flight through every consumer of `safeland.core.events`: the same intrusions.

A closed-loop flight (real LandingTree, simulator, recorder) in which people walk into the
selected zone: the tree aborts on one of them before their centre crosses r_safe (a pre-empted
intrusion, latency 0) and later on another who is inside. The page's session code (while it
flies), the campaign's truth monitor, `safeland process`, `safeland report` and the Rerun export
must list the same intrusions (count, order, times, pre_empted) with the same latencies.
"""

from __future__ import annotations

import re
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest

from safeland.analysis.load import load_flight_streams
from safeland.analysis.metrics import flight_metrics
from safeland.analysis.rerun_export import export_rerun
from safeland.core.config import SafelandConfig, config_from_dict
from safeland.drive.offline import process_flight
from safeland.recording.recorder import Recorder
from safeland.sim.trial import ClosedLoop
from tests.integration.analysis.test_report import _rerun_cli
from webui.gate import OperatorGate
from webui.session import DemoSettings, Session

#: the campaign samples people at the physics rate (50 Hz), the others at the frame rate (5 Hz)
#: with the entry interpolated between frames: one physics step apart at most, plus rounding
PHYSICS_TOL_S = 0.03
#: the page, process and report run the same scorer on the same frames
FRAME_TOL_S = 2e-3


def _config() -> SafelandConfig:
    # the paper's tree (no guard ring) and the earlier 60-degree simulated camera, so that the
    # seed's walkers enter the zone (a wider view pre-empts them sooner)
    return config_from_dict(
        {
            "camera": {"width_px": 320, "height_px": 240},
            "sim": {"camera_hfov_deg": 60.0},
            "behavior": {"guard_m": 0.0},
        }
    )


def _fly(path: Path, cfg: SafelandConfig) -> tuple[Any, Session]:
    """Fly seed 2 through the page's session (unpaced), recording it; returns (result, session)."""
    rec = Recorder(path)
    loops: list[ClosedLoop] = []

    def make_loop(_: DemoSettings) -> ClosedLoop:
        loop = ClosedLoop(cfg, seed=2, people=4, altitude_m=20.0, perception_hz=5.0, sink=rec)
        loops.append(loop)
        return loop

    session = Session(
        make_loop, DemoSettings(seed=2), config=cfg, gate=OperatorGate("1357"), paced=False
    )
    session.start()
    try:
        t_end = time.monotonic() + 240.0
        while time.monotonic() < t_end:
            snap = session.latest()
            if snap is not None and snap.done:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the flight did not finish")
    finally:
        session.stop()
        rec.close()
        for loop in loops:
            loop.close()
    (loop,) = loops
    assert loop.result is not None
    return loop.result, session


def _rerun_intrusions(path: Path, out: Path, cfg: SafelandConfig) -> list[tuple[bool, float]]:
    """(pre_empted, latency_s) of each intrusion the Rerun export logged, read back with rerun."""
    counts = export_rerun(path, out, config=cfg, progress=False)
    printed = subprocess.run(
        [*_rerun_cli(), "rrd", "print", "-vvv", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert printed.returncode == 0, printed.stderr[-2000:]
    rows = re.findall(
        r"intrusion: response (\w+), latency_s ([\d.]+) s, pre_empted: (true|false)",
        printed.stdout,
    )
    assert len(rows) == counts["intrusions"]
    return [(pre == "true", float(lat)) for _, lat, pre in rows]


def test_one_flight_same_intrusions_everywhere(tmp_path: Path) -> None:
    cfg = _config()
    path = tmp_path / "walk_in.mcap"
    result, session = _fly(path, cfg)

    # the campaign (truth monitor at the physics rate): the reference
    campaign = [
        (i["t_enter_s"], i["pre_empted"], i["latency_s"], i["intervention"])
        for i in result.intrusions
    ]
    assert any(pre for _, pre, _, _ in campaign), "the flight must hold a pre-empted intrusion"
    assert any(not pre and lat is not None and lat > 0 for _, pre, lat, _ in campaign)
    assert all(lat == 0.0 for _, pre, lat, _ in campaign if pre)

    # the page (the session's code, while it flew)
    snap = session.latest()
    assert snap is not None
    page = [
        (i["t_enter_s"], i["pre_empted"], i["latency_s"], i["intervention"])
        for i in snap.extra["intrusions"]
    ]
    # safeland process (the pipeline re-run on the recording)
    summary = process_flight(path, segmenter="truth", config=cfg, progress=False)
    process = [
        (i["t_enter_s"], i["pre_empted"], i["latency_s"], i["intervention"])
        for i in summary["intrusions"]
    ]
    # safeland report
    m = flight_metrics(load_flight_streams(path, progress=False), r_safe_m=cfg.spots.r_safe_m)
    report = [(i.entry_ns / 1e9, i.pre_empted, i.latency_s, i.response) for i in m.intrusions]
    # the Rerun export
    rerun = _rerun_intrusions(path, tmp_path / "walk_in.rrd", cfg)

    for name, got in (("page", page), ("process", process), ("report", report)):
        assert len(got) == len(campaign), (name, got, campaign)
        for (t, pre, lat, kind), (t_c, pre_c, lat_c, kind_c) in zip(got, campaign, strict=True):
            assert pre == pre_c and kind == kind_c, (name, got, campaign)
            assert t == pytest.approx(t_c, abs=PHYSICS_TOL_S), name
            assert (lat is None) == (lat_c is None), name
            if lat is not None:
                assert lat == pytest.approx(lat_c, abs=PHYSICS_TOL_S), name
    # the three frame-rate consumers agree with each other exactly (one scorer, one set of frames)
    for name, got in (("process", process), ("report", report)):
        for (t, _, lat, _), (t_p, _, lat_p, _) in zip(got, page, strict=True):
            assert t == pytest.approx(t_p, abs=FRAME_TOL_S), name
            if lat is not None and lat_p is not None:
                assert lat == pytest.approx(lat_p, abs=FRAME_TOL_S), name
    assert [(pre, lat) for _, pre, lat, _ in report if lat is not None] == [
        (pre, pytest.approx(lat, abs=1e-3)) for pre, lat in rerun
    ]
    assert len(rerun) == len(report)
    # the page's latency plot and interventions table, the report's JSON: the same numbers
    lats_ms = [lat * 1e3 for _, _, lat, _ in page if lat is not None]
    assert list(snap.latencies_ms) == pytest.approx(lats_ms, abs=0.1)  # JSON rounds to 0.1 ms
    assert [i["pre_empted"] for i in m.to_json()["intrusions"]] == [p for _, p, _, _ in campaign]
    assert [i["latency_s"] for i in m.to_json()["intrusions"]] == [
        None if lat is None else pytest.approx(lat, abs=1e-3) for _, _, lat, _ in report
    ]
