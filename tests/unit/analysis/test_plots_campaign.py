"""SVG plots are well-formed and offline; campaign figures from a RESULTS.json."""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from safeland.analysis import svg
from safeland.analysis.campaign import campaign_metrics, campaign_report_html, load_results
from safeland.core.errors import InvalidInputError

SVG_NS = "{http://www.w3.org/2000/svg}"


def _parse(s: str) -> ET.Element:
    root = ET.fromstring(s)
    assert root.tag == f"{SVG_NS}svg"
    return root


def test_nice_ticks_cover_the_range() -> None:
    for lo, hi in ((0.0, 1.0), (0.0, 18.6), (-3.2, 7.7), (100.0, 100.0), (0.001, 0.004)):
        t = svg.nice_ticks(lo, hi)
        assert t == sorted(t) and len(t) >= 2
        assert t[0] >= lo - 1e-9 and t[-1] <= max(hi, lo + 1.0) + 1e-9
    assert svg.nice_ticks(math.nan, 1.0) == [0.0]


def test_plots_are_valid_svg_and_skip_nan() -> None:
    xs = list(np.linspace(0, 10, 50))
    ys = [math.sin(x) if i != 7 else math.nan for i, x in enumerate(xs)]
    plots = [
        svg.line_plot(
            [svg.Series(xs, ys)],
            bands=[svg.Band(1, 2, "#f00", "a")],
            markers=[svg.Marker(3, "#00f", "pause & <x>")],
            legend=[("a", "#f00")],
            title="t",
        ),
        svg.histogram([0.1, 0.2, 0.2, 5.0], bins=5),
        svg.cdf_plot([0.3, 0.1, 0.2], markers=[svg.Marker(1.0, "#f00", "1 s")]),
        svg.scatter_plot([1, 2, 3], [0.1, 0.5, 0.2]),
        svg.bar_chart(["fuse", "segment"], [3.0, 1.5], unit="ms"),
        svg.histogram([], bins=3),
        svg.cdf_plot([]),
    ]
    for p in plots:
        _parse(p)
        assert "nan" not in p
        assert not re.search(r"(href|src)\s*=", p)
    line = _parse(plots[0])
    pts = line.find(f".//{SVG_NS}polyline").get("points").split()
    assert len(pts) == 49  # the NaN sample is skipped
    assert "pause &amp; &lt;x&gt;" in plots[0]
    hist = _parse(plots[1])
    assert len(hist.findall(f".//{SVG_NS}rect")) >= 3  # background, bars, frame


def _trial(
    seed: int, people: int, outcome: str, lat: list[float], ttl: float | None, fp: int
) -> dict:
    return {
        "seed": seed,
        "scene": "industrial",
        "people": people,
        "segmenter": "noisy",
        "perception_hz": 10.0,
        "altitude_m": 50.0,
        "outcome": outcome,
        "success": outcome == "landed",
        "time_to_land_s": ttl,
        "sim_time_s": 60.0,
        "frames": 600,
        "interventions": [
            {"t_s": 3.0, "kind": "pause", "reason": "r", "cause": "person", "agl_m": 4.0}
        ],
        "latencies_s": lat,
        "intrusions": [],
        "false_negatives": 0,
        "false_positive_interventions": fp,
        "unsafe_landing": outcome == "unsafe",
        "timings_ms": {"total": 25.0, "segment": 10.0},
        "wall_s": 2.0,
    }


def _results(tmp_path: Path) -> Path:
    trials = [
        _trial(0, 1, "landed", [0.31, 0.52], 41.0, 0),
        _trial(1, 5, "landed", [0.9], 55.5, 1),
        _trial(2, 10, "unsafe", [1.4], 60.0, 0),
        _trial(3, 3, "timeout", [], None, 2),
    ]
    trials[1]["interventions"].append(
        {"t_s": 9.0, "kind": "pause", "reason": "g", "cause": "guard", "agl_m": 9.9}
    )
    agg = {
        "trials": 4,
        "success_rate": 0.5,
        "unsafe_landings": 1,
        "false_negatives": 0,
        "false_positive_interventions": 3,
        "response_latency_s": {"n": 4, "p50": 0.7, "p95": 1.3, "max": 1.4},
        "time_to_land_s": {"p50": 48.0, "p95": 55.0},
        "wall_s": 12.0,
    }
    p = tmp_path / "RESULTS.json"
    p.write_text(json.dumps({"aggregate": agg, "trials": trials}))
    return p


def test_campaign_figures_from_trials(tmp_path: Path) -> None:
    c = campaign_metrics(load_results(_results(tmp_path)))
    a = c.aggregate
    assert (a.trials, a.successes, a.unsafe_landings) == (4, 2, 1)
    assert a.success_rate == pytest.approx(0.5) and a.success_rate_strict == pytest.approx(0.5)
    assert sorted(c.latencies_s) == [0.31, 0.52, 0.9, 1.4]
    assert (10, 1.4) in c.latency_people
    assert c.time_to_land_s == [41.0, 55.5]  # successful trials only
    assert a.false_positive_interventions == 3
    assert a.guard_interventions == 1  # trial 1's second intervention
    st = a.response_latency_s
    assert st.max == pytest.approx(1.4) and st.under_1s == pytest.approx(0.75)
    assert c.end_to_end_hz == pytest.approx(40.0)
    d = c.to_json()
    assert d["response_latency_s"]["n"] == 4 and d["outcomes"]["timeout"] == 1
    assert d["guard_interventions"] == 1 and d["success_rate_strict"] == 0.5
    assert [(f["seed"], f["count"]) for f in d["false_positive_trials"]] == [(1, 1), (3, 2)]
    html = campaign_report_html("RESULTS.json", c)
    assert "200/200" in html and "95%" in html and "1.3-3.2 Hz" in html
    assert "2/4 (50.0%)" in html
    assert re.search(r"<div class='v'>1</div><div class='k'>guard-ring interventions</div>", html)
    assert re.search(r"<div class='v'>1</div><div class='k'>timeouts</div>", html)
    assert re.search(r"<div class='v'>0</div><div class='k'>late intrusions</div>", html)
    assert html.count("<svg") >= 4
    assert not re.search(r"(src|href)\s*=\s*['\"]?https?:", html)


def test_campaign_bad_input(tmp_path: Path) -> None:
    bad = tmp_path / "x.json"
    bad.write_text("{not json")
    with pytest.raises(InvalidInputError, match="invalid JSON"):
        load_results(bad)
    bad.write_text(json.dumps({"trials": 3}))
    with pytest.raises(InvalidInputError, match="not a campaign"):
        load_results(bad)


def test_preempted_latencies_are_counted_apart(tmp_path: Path) -> None:
    t = _trial(0, 3, "landed", [0.0, 0.0, 0.42], 40.0, 0)
    t["latencies_entered_s"] = [0.42]
    p = tmp_path / "R.json"
    p.write_text(json.dumps({"aggregate": {"stage_ms_mean": {"total": 20.0}}, "trials": [t]}))
    c = campaign_metrics(load_results(p))
    a = c.aggregate
    assert a.response_latency_s.n - a.response_latency_entered_s.n == 2
    assert a.response_latency_s.n == 3 and a.response_latency_entered_s.max == pytest.approx(0.42)
    # figures come from the trials (25 ms a frame), not from a stored aggregate that disagrees
    assert c.end_to_end_hz == pytest.approx(40.0)
    html = campaign_report_html("R.json", c)
    assert "2 pre-empted" in html


def test_late_intrusions_count_as_landed_and_are_listed(tmp_path: Path) -> None:
    late = _trial(7, 2, "late_intrusion", [], 44.0, 0)
    late["late_intrusions"] = 1
    late["intrusions"] = [
        {"person": 1, "t_enter_s": 43.9, "phase": "LANDING", "agl_m": 0.2, "late": True}
    ]
    p = tmp_path / "R.json"
    p.write_text(json.dumps({"trials": [_trial(0, 3, "landed", [0.2], 40.0, 1), late]}))
    c = campaign_metrics(load_results(p))
    html = campaign_report_html("R.json", c)
    assert "2/2 (100.0%)" in html and "1/2 (50.0%)" in html  # decided, then strict
    assert re.search(r"<div class='v'>1/2</div><div class='k'>success, strict</div>", html)
    late_section = html[html.index("<h2>Late intrusions</h2>") : html.index("<h2>Outcomes</h2>")]
    assert "<td class='num'>7</td>" in late_section and "43.90" in late_section
    fp_section = html[html.index("<h2>False-positive") : html.index("<h2>Late intrusions</h2>")]
    assert "<td class='num'>0</td>" in fp_section  # seed 0 has the false positive
    d = c.to_json()
    assert (d["successes"], d["successes_strict"]) == (2, 1)
    assert d["late_intrusion_trials"] == [
        {
            "seed": 7,
            "scene": "industrial",
            "people": 2,
            "outcome": "late_intrusion",
            "count": 1,
            "t_s": [43.9],
        }
    ]
