"""`safeland replay LOG`: the telemetry review page for a real tlog (viser on a free port)."""

from __future__ import annotations

import urllib.request

import numpy as np

from safeland.recording.sniff import sniff
from tests.conftest import SHARED, need


def test_log_replay_page_serves_the_review() -> None:
    from webui.log_replay import NO_CAMERA, build_log_replay, mode_colors

    path = SHARED / "data" / "logs" / "ardupilot_vtol.tlog"
    need(path.is_file(), f"{path} not found")
    assert sniff(path).is_log
    app = build_log_replay(path, port=0)
    try:
        h = app.handles
        assert NO_CAMERA in h["no_camera"].content
        # the track is coloured by mode: every mode flown has its colour (grey: before the
        # first HEARTBEAT, mode unknown)
        colors = {tuple(c) for c in np.asarray(h["track"].colors).reshape(-1, 3).tolist()}
        assert colors - {(17, 17, 17)} == {tuple(v) for v in mode_colors(app.review).values()}
        h["t"].value = 100.0  # into GUIDED (85 s .. 123 s)
        assert "GUIDED" in h["now"].content
        expect = app.log.position_at(100.0)
        np.testing.assert_allclose(h["vehicle"].position, expect, atol=1e-3)
        assert "Land complete" in h["events"].content
        with urllib.request.urlopen(app.station.url, timeout=10) as r:
            assert r.status == 200
    finally:
        app.stop()
