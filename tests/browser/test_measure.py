"""`python -m tools.measure_page` in a real browser: the figures it reports are there and coherent
(no timing thresholds: how fast this machine draws is what the tool measures)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import need
from tools.measure_page import measure
from webui.demo import demo_choices
from webui.session import DemoSettings

from .conftest import CHROMIUM

pytestmark = pytest.mark.browser


def test_measure_reports_rates_latency_bandwidth_and_the_main_thread() -> None:
    need(Path(CHROMIUM).exists(), f"chromium not found at {CHROMIUM} (apt-get install chromium)")
    settings = DemoSettings(seed=1, scene=demo_choices()["scene"][0], people=2, segmenter="truth")
    out = measure(
        browsers=1,
        seconds=3.0,  # enough frames for every figure; the tool defaults to longer
        settings=settings,
        chromium=CHROMIUM,
        stalled=1,
        view=("auto", "3d"),
        viewport=(640, 480),  # fewer pixels for the software-rendered 3D view
        warmup_s=1.0,
    )
    assert out["pipeline_hz_no_browser"] > 0 and out["pipeline_hz_with_browsers"] > 0
    assert out["pipeline_hz_with_stalled_clients"] > 0
    assert out["stalled_clients_connected"] >= 1  # the never-reading client was a viser client
    # one page per view, one after the other: the software-rendered page chose the 2D map,
    # ?view=3d drew the 3D view
    c, c3 = out["clients"]
    assert (c["view_asked"], c["view"]) == ("auto", "2d")
    assert (c3["view_asked"], c3["view"]) == ("3d", "3d")
    assert "swiftshader" in str(c["webgl_renderer"]).lower()
    assert c["webgl_draws_per_s"] == 0 and c3["webgl_draws_per_s"] > 0
    # the 2D map: its images arrived and were painted, after the decision they show
    assert c["map2d_updates"] > 0 and c["map2d_hz"] > 0
    assert 0 < c["map2d_ms_p50"] <= c["map2d_ms_p95"] <= c["map2d_ms_max"]
    assert set(out["by_view"]) == {"auto", "3d"}
    assert out["by_view"]["auto"]["view"] == ["2d"] and out["by_view"]["auto"]["pages"] == 1
    assert c["updates"] > 0 and c["update_hz"] > 0
    # arrival minus the pipeline's wall clock, on the same machine clock: positive
    assert c["latency_ms_p50"] > 0 and c["latency_ms_p95"] >= c["latency_ms_p50"]
    assert c3["map_decoded"] > 0 and c3["map_decoded_ms_p50"] > 0  # the 3D view's map texture
    assert c["mbit_s"] is not None and c["mbit_s"] > 0
    # long tasks are the ones over 50 ms; none at all only on a page that draws fast
    assert c["long_tasks"] == 0 or c["long_task_ms_p50"] > 50
    assert (c["long_tasks"] == 0) == (c["main_thread_long_task_frac"] == 0)
    w, h = c3["canvas_px"]
    assert w > 0 and h > 0
