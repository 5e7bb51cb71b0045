"""The review server's pure views: the library table (sorted, filtered, escaped) and the compare
page (descent profiles and latency tables aligned on touchdown or the first intervention)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from safeland.analysis.library import FlightSummary, FlightTrack
from webui.library_store import safe_display_name
from webui.library_views import (
    COLORS,
    aligned_xyz,
    compare_html,
    compare_map2d,
    library_table_html,
    sort_flights,
)


def _flights() -> list[FlightSummary]:
    return [
        FlightSummary("a.mcap", "a.mcap", "mcap", outcome="landed", interventions=2,
                      latency_p95_s=0.41, needs_look=3.0),
        FlightSummary("b.ulg", "b.ulg", "ulog", outcome="landed", duration_s=6.5, needs_look=0.5),
        FlightSummary("c.mcap", "c.mcap", "mcap", outcome="aborted", interventions=5,
                      latency_p95_s=1.2, needs_look=7.0),
        FlightSummary("junk.bin", "junk.bin", "unknown", status="refused",
                      message="junk.bin: not a recording", needs_look=1.5),
    ]  # fmt: skip


def test_sort_by_a_figure_puts_flights_without_it_last_either_way() -> None:
    fl = _flights()
    down = [f.name for f in sort_flights(fl, "latency p95", descending=True)]
    up = [f.name for f in sort_flights(fl, "latency p95", descending=False)]
    assert down[:2] == ["c.mcap", "a.mcap"] and up[:2] == ["a.mcap", "c.mcap"]
    assert sorted(down[2:]) == sorted(up[2:]) == ["b.ulg", "junk.bin"]
    look = [f.name for f in sort_flights(fl, "needs a look", descending=True)]
    assert look == ["c.mcap", "a.mcap", "junk.bin", "b.ulg"]
    assert [f.name for f in sort_flights(fl, "name", descending=False)] == [
        "a.mcap", "b.ulg", "c.mcap", "junk.bin"]  # fmt: skip


def test_filter_by_outcome_and_refused() -> None:
    fl = _flights()
    assert [f.name for f in sort_flights(fl, "name", descending=False, outcome="landed")] == [
        "a.mcap", "b.ulg"]  # fmt: skip
    assert [f.name for f in sort_flights(fl, "name", descending=False, outcome="aborted")] == [
        "c.mcap"
    ]
    assert [f.name for f in sort_flights(fl, "name", descending=False, outcome="refused")] == [
        "junk.bin"
    ]


def test_table_escapes_names_and_marks_refused_rows() -> None:
    evil = FlightSummary("x<script>.mcap", "x<script>.mcap", "mcap", outcome="landed")
    html = library_table_html([evil, *_flights()], total=9)
    assert "<script>" not in html and "x&lt;script&gt;.mcap" in html
    assert "data-count='5' data-total='9'" in html and "5 of 9 flight(s)" in html
    rows = re.findall(r"<tr data-name='([^']*)' data-status='(\w+)'", html)
    assert ("junk.bin", "refused") in rows and ("a.mcap", "ok") in rows
    assert "refused: junk.bin: not a recording" in html
    assert "No flights here yet" in library_table_html([], total=0)


def _track(name: str, touchdown: float, first: float | None, lat: float) -> FlightTrack:
    t = np.linspace(0.0, 20.0, 201)
    h = np.clip(10.0 - 0.5 * t, 0.0, None)
    xyz = np.stack([t, t * 0.0, h], axis=1)
    return FlightTrack(
        name, t, xyz, h, "AGL", touchdown, first, (((first or 0.0) + 1, lat, "pause"),)
    )


def test_compare_aligns_on_the_chosen_point() -> None:
    a = _track("a.mcap", touchdown=20.0, first=5.0, lat=0.25)
    b = _track("b.mcap", touchdown=12.0, first=None, lat=0.5)
    page = compare_html([a, b], align="touchdown")
    assert "aligned on touchdown" in page and "a.mcap" in page and "b.mcap" in page
    # the latency rows' times are from each flight's own touchdown: 6 - 20 and 1 - 12
    assert "<td>-14.00</td><td>0.250</td>" in page and "<td>-11.00</td><td>0.500</td>" in page
    page = compare_html([a, b], align="first intervention")
    assert "<td>+1.00</td><td>0.250</td>" in page
    assert "b.mcap: no first intervention, aligned on its start" in page
    assert page.count("<h3 style='color:") == 2 and "<svg" in page  # one column per flight


def test_display_name_never_carries_a_path() -> None:
    assert safe_display_name("../../etc/passwd") == "passwd"
    assert safe_display_name("C:\\flights\\..\\a b.ulg") == "a b.ulg"
    assert safe_display_name("..") == "upload" and safe_display_name("") == "upload"
    odd = safe_display_name("flug\u00e4<>|*?\x00name;rm -rf.tlog")
    assert re.fullmatch(r"[A-Za-z0-9._ -]+", odd) and odd.endswith(".tlog")
    assert len(safe_display_name("x" * 500)) == 80


def test_tracks_overlay_at_the_alignment_point() -> None:
    a = _track("a.mcap", touchdown=20.0, first=5.0, lat=0.25)  # flies east 1 m/s, x = t
    far = FlightTrack(a.name, a.t_s, a.xyz_m + np.array([500.0, -300.0, 0.0]), a.height_m, "AGL",
                      20.0, 5.0, a.latencies)  # fmt: skip
    for t in (a, far):
        on_td = aligned_xyz(t, "touchdown")
        assert on_td[-1, :2] == pytest.approx([0.0, 0.0]) and on_td[0, 0] == pytest.approx(-20.0)
        on_first = aligned_xyz(t, "first intervention")
        assert on_first[50, :2] == pytest.approx([0.0, 0.0])
        assert on_first[:, 2] == pytest.approx(t.height_m)  # heights kept
    none = FlightTrack("n", a.t_s, a.xyz_m + 7.0, a.height_m, "AGL", None, None, ())
    assert aligned_xyz(none, "touchdown")[0, :2] == pytest.approx([0.0, 0.0])  # its first fix
    holes = a.xyz_m.copy()
    holes[:10] = np.nan
    gappy = FlightTrack("g", a.t_s, holes, a.height_m, "AGL", 20.0, None, ())
    assert len(aligned_xyz(gappy, "touchdown")) == 191
    page = compare_html([a, far], align="touchdown")
    plan = page.split("<div id='sl-compare-plan'>")[1].split("</div>")[0]
    assert "Tracks from above, touchdown at 0, 0" in plan and plan.count("<polyline") >= 2


def _has(img: np.ndarray, hex_color: str) -> np.ndarray:
    rgb = [int(hex_color[k : k + 2], 16) for k in (1, 3, 5)]
    return np.all(np.abs(img.astype(int) - rgb) <= 10, axis=2)


def test_the_2d_map_overlays_the_tracks_at_the_alignment_point() -> None:
    from webui.map2d import TOUCHDOWN_RGB

    a = _track("a.mcap", touchdown=20.0, first=5.0, lat=0.25)  # flies east, lands at x = 20
    # another home 500 m away, flying north and landing 10 m short of its end
    t = a.t_s
    xyz = np.stack([500.0 + 0.0 * t, -300.0 + np.minimum(t, 10.0), a.height_m], axis=1)
    b = FlightTrack("b.mcap", t, xyz, a.height_m, "AGL", 10.0, None, ())
    m = compare_map2d([a, b], "touchdown", size_px=400)
    assert m is not None and m.rgb.shape == (400, 400, 3)
    img = m.rgb
    u0, v0 = (m.A_px_world @ np.array([0.0, 0.0, 1.0])).tolist()  # the origin's pixel
    for color in COLORS[:2]:
        assert _has(img, color).sum() > 50, color  # both flights are drawn
    # both touchdowns are at the origin: one red cross there, none elsewhere
    red = np.argwhere(np.all(img == TOUCHDOWN_RGB, axis=2))
    assert len(red) > 10 and np.abs(red.mean(axis=0) - [v0, u0]).max() < 3
    # flight a comes from the west (left of the origin), flight b from the south (below it)
    ya, xa = np.argwhere(_has(img, COLORS[0])).mean(axis=0)
    yb, xb = np.argwhere(_has(img, COLORS[1])).mean(axis=0)
    assert xa < u0 - 50 and abs(ya - v0) < 10 and yb > v0 + 20 and abs(xb - u0) < 10
    assert m.px_per_m == pytest.approx(10.0)  # a 40 m window: unaligned, 580 m would not fit
    page = compare_html([a, b], align="touchdown")
    assert "id='sl-compare-map2d'" in page and "src='data:image/" in page
    assert compare_map2d([], "touchdown") is None
