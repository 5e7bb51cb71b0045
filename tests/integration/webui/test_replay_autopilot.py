"""`safeland replay FLIGHT --autopilot-log LOG`: a simulated flight (replays/abort_reroute.mcap)
and a tlog written from its own trajectory 3.37 s into it, OFFBOARD then LAND from log t = 12 s,
on a UNIX clock the sim-time recording does not share. The page (viser on a free loopback port)
shows the autopilot's mode at the replay's time, an offboard exit at 15.37 s, the alignment line;
a flat height profile is refused in one line, exit 2, before any page is served."""

from __future__ import annotations

import re
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from safeland.analysis.load import load_flight_streams
from safeland.cli.main import main
from tests.integration.recording.test_align import REPLAY, _tlog_from_track
from webui.replay import ReplayApp, Seek, build_replay

OFFSET_S = 3.37
LAND_AT_LOG_S = 12.0  # the HEARTBEAT from log t = 12 s on says LAND
_OFFBOARD, _LAND = 6 << 16, (4 << 16) | (6 << 24)  # PX4 custom modes


def write_test_tlog(path: Path) -> Path:
    """The tlog of the recording's own trajectory (see the module doc)."""
    s = load_flight_streams(REPLAY, progress=False)
    t = (s.track_ns - s.start_ns) / 1e9
    _tlog_from_track(
        path,
        t,
        s.track_xyz_m,
        start_at_s=OFFSET_S,
        unix0_s=1.7e9,
        custom_mode=lambda tl: _OFFBOARD if tl < LAND_AT_LOG_S - 0.5 else _LAND,
    )
    return path


@pytest.fixture(scope="module")
def tlog(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_test_tlog(tmp_path_factory.mktemp("ap") / "ap.tlog")


@pytest.fixture(scope="module")
def app(tlog: Path) -> Iterator[ReplayApp]:
    from webui.autopilot_panel import AutopilotView

    view = AutopilotView.load(REPLAY, tlog)
    a = build_replay(REPLAY, port=0, progress=False, autopilot=view)
    try:
        yield a
    finally:
        a.stop()


def _wait(cond, timeout_s: float) -> bool:  # type: ignore[no-untyped-def]
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.05)
    return False


def _state_at(app: ReplayApp, index: int) -> tuple[float, str]:
    """Seek the replay to `index`; the panel's (t, mode) once it has drawn that frame."""
    panel = app.station.extra.autopilot
    t_frame = app.session.frames[index].t_s
    app.session.commands.put(Seek(index))
    assert _wait(lambda: f"data-t='{t_frame:.2f}'" in panel.state.content, 10), (
        f"the panel never drew frame {index} (t = {t_frame:.2f} s): {panel.state.content}"
    )
    m = re.search(r"data-mode='([^']*)'", panel.state.content)
    assert m is not None
    return t_frame, m.group(1)


def test_page_shows_the_autopilot_modes_at_their_flight_times(app: ReplayApp) -> None:
    view = app.station.extra.autopilot.view
    al = view.alignment
    assert al.method == "height cross-correlation"  # sim time: no shared UNIX clock
    assert al.offset_s == pytest.approx(OFFSET_S, abs=0.1)
    land_at = OFFSET_S + LAND_AT_LOG_S
    assert [(round(t0, 1), m) for t0, _, m in view.modes] == [
        (pytest.approx(OFFSET_S, abs=0.1), "OFFBOARD"),
        (pytest.approx(land_at, abs=0.1), "LAND"),
    ]
    (exit_ev,) = [e for e in view.events if e["kind"] == "offboard_exit"]
    assert exit_ev["t_s"] == pytest.approx(land_at, abs=0.1)
    assert "OFFBOARD for LAND" in exit_ev["text"]
    frames = app.session.frames
    ts = np.array([f.t_s for f in frames])
    assert ts[-1] > land_at + 2
    # a frame before the log starts, one in OFFBOARD, one after the switch to LAND
    for want_t, want_mode in ((1.0, ""), (9.0, "OFFBOARD"), (land_at + 2.0, "LAND")):
        i = int(np.argmin(np.abs(ts - want_t)))
        t, mode = _state_at(app, i)
        assert mode == want_mode, f"t = {t:.2f} s: autopilot mode {mode!r}, want {want_mode!r}"
    panel = app.station.extra.autopilot
    assert "after the log" not in panel.state.content
    assert "pipeline: <b>" in panel.state.content  # the pipeline's phase beside it
    assert "offset +3.3" in panel.head.content
    # one timeline: the pipeline's phases and the autopilot's modes share the x axis
    svg = panel.timeline.content
    assert "<title>OFFBOARD</title>" in svg and "<title>LAND</title>" in svg
    assert "<title>DESCEND</title>" in svg or "<title>APPROACH</title>" in svg
    ev = panel.events.content
    assert "offboard_exit" in ev and "autopilot" in ev
    with urllib.request.urlopen(app.station.url, timeout=10) as r:
        assert r.status == 200


def test_replay_refuses_a_flat_log_and_a_log_as_flight(
    tmp_path: Path, tlog: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    s = load_flight_streams(REPLAY, progress=False)
    t = (s.track_ns - s.start_ns) / 1e9
    flat = s.track_xyz_m.copy()
    flat[:, 2] = 12.0  # no height profile to align by
    p = tmp_path / "flat.tlog"
    _tlog_from_track(p, t, flat, start_at_s=2.0, unix0_s=1.7e9)
    t0 = time.monotonic()
    rc = main(["replay", str(REPLAY), "--autopilot-log", str(p), "--port", "0", "--no-browser"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "flat correlation peak" in err[0], err
    assert time.monotonic() - t0 < 60  # refused before the pipeline runs over the flight
    rc = main(["replay", str(tlog), "--autopilot-log", str(tlog), "--port", "0", "--no-browser"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "is itself an autopilot log" in err[0], err
