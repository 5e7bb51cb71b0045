"""The library page's pure views: the sorted, filtered table and the compare page (HTML strings,
escaped; ids and data attributes for tests and scripts). No server, no viser: unit-testable."""

from __future__ import annotations

from collections.abc import Sequence
from html import escape
from typing import Any

import numpy as np

from safeland.analysis import svg
from safeland.analysis.library import FlightSummary, FlightTrack

__all__ = [
    "ALIGN_CHOICES",
    "COLORS",
    "SORT_KEYS",
    "aligned_xyz",
    "cell",
    "compare_html",
    "compare_map2d",
    "drop_zone_html",
    "iframe",
    "library_table_html",
    "sort_flights",
]

#: column label -> (summary attribute, numeric)
SORT_KEYS: dict[str, tuple[str, bool]] = {
    "needs a look": ("needs_look", True),
    "name": ("name", False),
    "date": ("date", False),
    "format": ("format", False),
    "vehicle": ("vehicle", False),
    "duration": ("duration_s", True),
    "outcome": ("outcome", False),
    "interventions": ("interventions", True),
    "latency p95": ("latency_p95_s", True),
    "false positives": ("false_positives", True),
}
ALIGN_CHOICES = ("touchdown", "first intervention")
#: one colour per compared flight, in order (no red: the 2D map's touchdown crosses are red)
COLORS = ("#1f6feb", "#2da44e", "#8250df", "#d4a72c", "#0a8f8f", "#bf3989", "#fb8500", "#57606a")


def cell(v: Any, nd: int = 2) -> str:
    """A table cell: "-" for a figure that does not apply, floats to `nd` decimals."""
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return str(v)


def sort_flights(
    flights: Sequence[FlightSummary], key: str, *, descending: bool, outcome: str = "all"
) -> list[FlightSummary]:
    """Filter by outcome ("all", "refused" or an outcome) and sort by a `SORT_KEYS` column
    (figures that do not apply sort last either way)."""
    if outcome == "refused":
        rows = [f for f in flights if f.status != "ok"]
    elif outcome != "all":
        rows = [f for f in flights if f.status == "ok" and f.outcome == outcome]
    else:
        rows = list(flights)
    attr, numeric = SORT_KEYS.get(key, SORT_KEYS["needs a look"])
    have = [f for f in rows if getattr(f, attr) not in (None, "")]
    missing = [f for f in rows if getattr(f, attr) in (None, "")]

    def sort_key(f: FlightSummary) -> tuple[Any, str]:
        v = getattr(f, attr)
        return (v if numeric else str(v).lower()), f.name

    have.sort(key=sort_key, reverse=descending)
    return have + sorted(missing, key=lambda f: f.name)


def library_table_html(flights: Sequence[FlightSummary], *, total: int) -> str:
    """The library table (escaped; ids and data attributes for tests and scripts)."""
    head = ["flight", "date", "vehicle", "format", "duration s", "outcome", "interv.",
            "lat. p95 s", "false pos.", "camera", "look"]  # fmt: skip
    rows = []
    for f in flights:
        state = "ok" if f.status == "ok" else "refused"
        outcome = f.outcome if f.status == "ok" else f"refused: {f.message}"
        rows.append(
            f"<tr data-name='{escape(f.name, quote=True)}' data-status='{state}' "
            f"title='{escape(f.message, quote=True)}'>"
            + "".join(
                f"<td>{escape(c)}</td>"
                for c in (
                    f.name,
                    f.date[:16].replace("T", " "),
                    f.vehicle[:28],
                    f.format,
                    cell(f.duration_s, 1),
                    outcome,
                    cell(f.interventions),
                    cell(f.latency_p95_s, 3),
                    cell(f.false_positives),
                    "yes" if f.has_camera else "no",
                    cell(f.needs_look, 1),
                )
            )  # fmt: skip
            + "</tr>"
        )
    style = (
        "<style>#sl-library table{border-collapse:collapse;font-size:11px}"
        "#sl-library td,#sl-library th{border:1px solid #ddd;padding:2px 4px;text-align:left}"
        "#sl-library tr[data-status=refused]{color:#cf222e}</style>"
    )
    ths = "".join(f"<th>{escape(h)}</th>" for h in head)
    empty = "" if rows else "<p>No flights here yet: upload one, or copy files into the folder.</p>"
    return (
        f"{style}<div id='sl-library' data-count='{len(rows)}' data-total='{total}' "
        f"style='overflow-x:auto;max-height:420px;overflow-y:auto'>"
        f"<div>{len(rows)} of {total} flight(s)</div>"
        f"<table><thead><tr>{ths}</tr></thead><tbody>{''.join(rows)}</tbody></table>{empty}</div>"
    )


def _align_t(t: FlightTrack, align: str) -> float | None:
    return t.first_intervention_t_s if align == "first intervention" else t.touchdown_t_s


def _aligned(t: FlightTrack, align: str) -> tuple[np.ndarray, np.ndarray]:
    """(times, positions) of the fixes, moved as `aligned_xyz` says."""
    xyz = np.asarray(t.xyz_m, dtype=np.float64).reshape(-1, 3)
    ts = np.asarray(t.t_s, dtype=np.float64).reshape(-1)
    n = min(len(xyz), len(ts))
    xyz, ts = xyz[:n], ts[:n]
    ok = np.all(np.isfinite(xyz), axis=1)
    xyz, ts = xyz[ok], ts[ok]
    if len(xyz) == 0:
        return ts, xyz
    t0 = _align_t(t, align)
    i = 0 if t0 is None else int(np.argmin(np.abs(ts - t0)))
    return ts, xyz - np.array([xyz[i, 0], xyz[i, 1], 0.0])


def aligned_xyz(t: FlightTrack, align: str) -> np.ndarray:
    """The track moved so that the vehicle's ground position at the alignment point (touchdown
    or first intervention; its first fix without one) is the origin: flights flown from other
    homes overlay where they matter. Heights are kept. Rows without a fix are dropped."""
    return _aligned(t, align)[1]


def _rgb(hex_color: str) -> tuple[int, int, int]:
    return int(hex_color[1:3], 16), int(hex_color[3:5], 16), int(hex_color[5:7], 16)


def compare_map2d(tracks: Sequence[FlightTrack], align: str, *, size_px: int = 520) -> Any:
    """The tracks on the operator's 2D map (`webui.map2d.render_track2d`: north up, scale bar,
    north arrow), one colour per flight as in `COLORS`, moved as `aligned_xyz` says, each
    touchdown a red cross. Returns the `Map2D` (image and pixel mapping), or None when no
    flight has two fixes."""
    from webui.map2d import render_track2d

    xys: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    tds: list[np.ndarray] = []
    gap = np.full((1, 2), np.nan)
    for i, t in enumerate(tracks):
        ts, xyz = _aligned(t, align)
        if len(xyz) < 2:
            continue
        rgb = np.array(_rgb(COLORS[i % len(COLORS)]), dtype=np.uint8)
        if xys:  # a NaN row between flights: the two segments through it are not drawn
            xys.append(gap)
            cols.append(np.repeat(rgb[None], 2, axis=0))
        xys.append(xyz[:, :2])
        cols.append(np.repeat(rgb[None], len(xyz) - 1, axis=0))
        if t.touchdown_t_s is not None:
            tds.append(xyz[int(np.argmin(np.abs(ts - t.touchdown_t_s))), :2])
    if not xys:
        return None
    m = render_track2d(
        np.concatenate(xys),
        np.concatenate(cols),
        None,
        float("nan"),
        size_px=size_px,
        touchdowns_xy_m=np.array(tds).reshape(-1, 2),
        min_window_m=40.0,
    )
    return m


def _map2d_html(tracks: Sequence[FlightTrack], align: str) -> str:
    import base64

    from webui.map2d import encode_map2d

    m = compare_map2d(tracks, align)
    if m is None:
        return "<p class='note'>no positions for the 2D map</p>"
    rgb = m.rgb
    fmt, data = encode_map2d(rgb, jpeg_quality=90)
    legend = " ".join(
        f"<span style='color:{COLORS[i % len(COLORS)]}'>&#9632; {escape(t.name)}</span>"
        for i, t in enumerate(tracks)
    )
    return (
        f"<div id='sl-compare-map2d'><h3>2D map (north up), the {escape(align)} points "
        f"together</h3><img alt='2D map of the compared tracks' width='{rgb.shape[1]}' "
        f"src='data:image/{fmt};base64,{base64.b64encode(data).decode()}'>"
        f"<div class='note'>{legend}; red crosses: touchdowns</div></div>"
    )


def _plan_view(tracks: Sequence[FlightTrack], align: str) -> str:
    """The tracks from above, east against north on one scale, the alignment point at 0, 0."""
    series = []
    span = 10.0
    for i, t in enumerate(tracks):
        xyz = aligned_xyz(t, align)
        if len(xyz) < 2:
            continue
        step = max(1, len(xyz) // 1500)
        xs, ys = xyz[::step, 0].tolist(), xyz[::step, 1].tolist()
        span = max(span, float(np.abs(xyz[:, :2]).max()) * 1.05)
        series.append(svg.Series(xs, ys, color=COLORS[i % len(COLORS)], label=t.name))
    if not series:
        return "<p class='note'>no positions to draw from above</p>"
    return svg.line_plot(
        series,
        legend=[(s.color, s.label) for s in series],
        x_range=(-span, span),
        y_range=(-span, span),
        width=560,
        height=570,  # a square plot box: one metre is as long east as north
        title=f"Tracks from above, {align} at 0, 0",
        x_label="east m",
        y_label="north m",
    )


def compare_html(tracks: Sequence[FlightTrack], *, align: str) -> str:
    """Descent profiles (height against time from the alignment point), the tracks from above
    (moved so the alignment points coincide) and the latency tables side by side, as one
    offline page."""
    from safeland.analysis.html import page

    series, notes = [], []
    for i, t in enumerate(tracks):
        t0 = _align_t(t, align)
        if t0 is None:
            notes.append(f"{t.name}: no {align}, aligned on its start")
            t0 = 0.0
        ok = np.isfinite(t.height_m)
        step = max(1, int(ok.sum()) // 1500)
        xs = (t.t_s[ok] - t0)[::step].tolist()
        ys = t.height_m[ok][::step].tolist()
        series.append(svg.Series(xs, ys, color=COLORS[i % len(COLORS)], label=t.name))
    legend = [(s.color, s.label) for s in series]
    plot = svg.line_plot(
        series,
        legend=legend,
        markers=[svg.Marker(0.0, "#333", align, dash=True)],
        title=f"Descent profiles, aligned on {align}",
        x_label=f"s from {align}",
        y_label="height m",
    )
    cols = []
    for i, t in enumerate(tracks):
        t0 = _align_t(t, align) or 0.0
        rows = (
            "".join(
                f"<tr><td>{ts - t0:+.2f}</td><td>{cell(lat, 3)}</td><td>{escape(resp)}</td></tr>"
                for ts, lat, resp in t.latencies
            )
            or "<tr><td colspan='3'>no intrusions</td></tr>"
        )
        cols.append(
            f"<div style='flex:1;min-width:220px'><h3 style='color:{COLORS[i % len(COLORS)]}'>"
            f"{escape(t.name)}</h3><div class='note'>height: {escape(t.height_source)}; "
            f"touchdown {cell(t.touchdown_t_s, 1)} s, first intervention "
            f"{cell(t.first_intervention_t_s, 1)} s</div><table><thead><tr><th>t s</th>"
            f"<th>latency s</th><th>response</th></tr></thead><tbody>{rows}</tbody></table></div>"
        )
    body = (
        "<h1>Compare flights</h1>"
        + "".join(f"<p class='note'>{escape(n)}</p>" for n in notes)
        + plot
        + "<div style='display:flex;gap:12px;flex-wrap:wrap;align-items:flex-start'>"
        + "<div id='sl-compare-plan'>"
        + _plan_view(tracks, align)
        + "</div>"
        + _map2d_html(tracks, align)
        + "</div><h2>Response latencies</h2><div id='sl-compare-latency' "
        "style='display:flex;gap:12px;flex-wrap:wrap'>" + "".join(cols) + "</div>"
    )
    return page("SafeLand: compare flights", body)


def iframe(doc: str, *, height: int = 640) -> str:
    """A self-contained page inside the panel (srcdoc: no URL, its CSS kept to itself)."""
    return (
        f"<iframe class='sl-report' sandbox='' srcdoc=\"{escape(doc, quote=True)}\" "
        f"style='width:100%;height:{height}px;border:1px solid #ddd;background:white'></iframe>"
    )


#: a 1x1 GIF: its `onload` runs the drop script (viser inserts HTML as innerHTML, where a
#: `<script>` would not run)
_GIF = "data:image/gif;base64,R0lGODlhAQABAAAAACH5BAEKAAEALAAAAAABAAEAAAICTAEAOw=="
#: a file dropped anywhere on the page goes to viser's upload button (its hidden file input), so
#: it takes the same path as a picked file: the size check, the token, the readers. A drop is
#: always kept from the browser (which would otherwise leave the page to show the file).
_DROP_JS = """(function(){
  if (window.__slDrop) return; window.__slDrop = 1;
  var zone = function(){ return document.getElementById('sl-drop'); };
  var over = function(on){ var z = zone(); if (z) z.dataset.over = on ? '1' : ''; };
  window.addEventListener('dragover', function(e){ e.preventDefault(); over(true); });
  window.addEventListener('dragleave', function(e){ if (!e.relatedTarget) over(false); });
  window.addEventListener('drop', function(e){
    e.preventDefault(); over(false);
    var fs = e.dataTransfer && e.dataTransfer.files;
    var inp = document.querySelector('input[type=file]');
    var z = zone();
    if (!fs || !fs.length || !inp || !z) return;
    var dt = new DataTransfer(); dt.items.add(fs[0]);
    z.dataset.dropped = fs[0].name;
    inp.files = dt.files;
    inp.dispatchEvent(new Event('change', {bubbles: true}));
  });
})();"""


def drop_zone_html() -> str:
    """The drop target: a file dropped on it (or anywhere on the page) is uploaded like a picked
    one, through viser's upload button."""
    return (
        "<style>#sl-drop{border:2px dashed #aaa;border-radius:6px;padding:10px;text-align:center;"
        "font-size:12px;color:#555}#sl-drop[data-over='1']{border-color:#1f6feb;"
        "background:#ddf4ff}</style><div id='sl-drop' data-over='' data-dropped=''>"
        "Drop a flight file here (or anywhere on the page)</div>"
        f"<img alt='' src='{_GIF}' style='display:none' "
        f'onload="{escape(_DROP_JS, quote=True)}">'
    )
