"""`safeland replay LOG`: the telemetry review page for a real tlog (viser on a free port)."""

from __future__ import annotations

import urllib.request

import numpy as np

from safeland.recording.sniff import sniff
from tests.conftest import SHARED, need


def test_log_replay_page_serves_the_review() -> None:
    from webui.log_replay import NO_CAMERA, build_log_replay, mode_colors
    from webui.map2d import DRONE_RGB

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
        # the 2D map: the vehicle's arrow where the log puts it at t, the whole track in view
        m = h["map2d"].last_map
        assert m is not None and h["map2d"].sent >= 1
        u, v = m.to_px(float(expect[0]), float(expect[1]))
        arrow = np.abs(m.rgb.astype(np.int16) - np.array(DRONE_RGB)).max(axis=2) <= 10
        vs, us = np.nonzero(arrow)
        assert len(us) > 10
        assert abs(us.mean() - u) < 6 and abs(vs.mean() - v) < 6
        xy = app.log.xyz_m[:, :2]
        uv = np.array([m.to_px(*p) for p in xy[np.isfinite(xy).all(axis=1)]])
        assert (uv >= 0).all() and (uv <= m.rgb.shape[0] - 1).all()
        h["t"].value = 30.0  # the arrow moves with the timeline
        m2 = h["map2d"].last_map
        assert m2 is not None and not np.array_equal(m2.rgb, m.rgb)
        with urllib.request.urlopen(app.station.url, timeout=10) as r:
            assert r.status == 200
    finally:
        app.stop()
