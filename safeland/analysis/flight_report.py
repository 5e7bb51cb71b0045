"""The flight report: one self-contained HTML page from `FlightStreams` and `FlightMetrics`."""

from __future__ import annotations

import math
from html import escape

import cv2
import numpy as np
import numpy.typing as npt

from safeland.analysis import svg
from safeland.analysis.html import cards, fmt, page, png_data_uri, table
from safeland.analysis.metrics import FlightMetrics, min_distance_m, zone_dynamic_cells
from safeland.analysis.streams import FlightStreams, GridSample
from safeland.core.classes import CLASS_NAMES, DYNAMIC_CLASSES, PALETTE_RGB, UNKNOWN

__all__ = ["PHASE_COLORS", "flight_report_html", "render_grid"]

PHASE_COLORS: dict[str, str] = {
    "SEARCH": "#8c8c8c",
    "APPROACH": "#1f6feb",
    "DESCEND": "#2da44e",
    "PAUSED": "#d4a72c",
    "ABORT_CLIMB": "#cf222e",
    "LANDING": "#8250df",
    "LANDED": "#24292f",
    "OPERATOR_HOLD": "#bf3989",
    "FAILSAFE_HOLD": "#fb8500",
}
EVENT_COLORS: dict[str, str] = {
    "pause": "#d4a72c",
    "abort": "#cf222e",
    "reroute": "#fb8500",
    "resume": "#2da44e",
    "spot_selected": "#1f6feb",
    "landing": "#8250df",
    "landed": "#24292f",
    "operator": "#bf3989",
    "watchdog": "#fb8500",
}
_UNKNOWN_RGB = (40, 40, 46)


def render_grid(
    g: GridSample,
    *,
    spot_xy_m: tuple[float, float] | None = None,
    r_safe_m: float = 3.0,
    drone_xy_m: tuple[float, float] | None = None,
    people_xy_m: npt.NDArray[np.float64] | None = None,
    candidates: tuple[tuple[float, float, float], ...] = (),
    view_m: float = 30.0,
    size_px: int = 280,
) -> npt.NDArray[np.uint8]:
    """A map grid in class colours (north up), `view_m` across around the spot (else the drone).

    Overlays: the selected zone (white ring of r_safe), candidates (yellow), the drone (black
    cross), truth people (red dots), dynamic-class cells (magenta rings).
    """
    centre = spot_xy_m or drone_xy_m
    if centre is None:
        h, w = g.classes.shape
        centre = (g.origin_xy_m[0] + w * g.cell_m / 2, g.origin_xy_m[1] + h * g.cell_m / 2)
    n = max(int(round(view_m / g.cell_m)), 8)
    x0, y0 = centre[0] - view_m / 2, centre[1] - view_m / 2
    # the view's cell (r, c) holds grid cell (r + dr, c + dc)
    dc = int(math.floor((x0 - g.origin_xy_m[0]) / g.cell_m))
    dr = int(math.floor((y0 - g.origin_xy_m[1]) / g.cell_m))
    view = np.full((n, n), UNKNOWN, dtype=np.uint8)
    h, w = g.classes.shape
    r_a, r_b = max(dr, 0), min(dr + n, h)
    c_a, c_b = max(dc, 0), min(dc + n, w)
    if r_b > r_a and c_b > c_a:
        view[r_a - dr : r_b - dr, c_a - dc : c_b - dc] = g.classes[r_a:r_b, c_a:c_b]
    pal = np.zeros((256, 3), dtype=np.uint8)
    pal[:] = _UNKNOWN_RGB
    pal[: len(PALETTE_RGB)] = np.asarray(PALETTE_RGB, dtype=np.uint8)
    rgb = pal[view][::-1]  # north up
    img = cv2.resize(rgb, (size_px, size_px), interpolation=cv2.INTER_NEAREST)
    scale = size_px / n
    ox, oy = g.origin_xy_m[0] + dc * g.cell_m, g.origin_xy_m[1] + dr * g.cell_m

    def px(x: float, y: float) -> tuple[int, int]:
        return (
            int(round((x - ox) / g.cell_m * scale)),
            int(round(size_px - (y - oy) / g.cell_m * scale)),
        )

    rad = max(int(round(r_safe_m / g.cell_m * scale)), 2)
    for cx, cy, _ in candidates:
        cv2.circle(img, px(cx, cy), 4, (255, 215, 0), -1, cv2.LINE_AA)
    if spot_xy_m is not None:
        cv2.circle(img, px(*spot_xy_m), rad, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.circle(img, px(*spot_xy_m), rad, (255, 255, 255), 1, cv2.LINE_AA)
    if people_xy_m is not None:
        for x, y in people_xy_m:
            cv2.circle(img, px(x, y), 5, (0, 0, 0), -1, cv2.LINE_AA)
            cv2.circle(img, px(x, y), 3, (255, 40, 40), -1, cv2.LINE_AA)
    if drone_xy_m is not None:
        p = px(*drone_xy_m)
        cv2.drawMarker(img, p, (0, 0, 0), cv2.MARKER_CROSS, 14, 3)
        cv2.drawMarker(img, p, (255, 255, 255), cv2.MARKER_CROSS, 12, 1)
    # dynamic-class cells are a few pixels at this scale: ring them (on top) so they show
    dyn_r, dyn_c = np.nonzero(np.isin(view, np.asarray(DYNAMIC_CLASSES, dtype=np.uint8)))
    for r, c in list(zip(dyn_r, dyn_c))[:200]:
        centre_px = (int((c + 0.5) * scale), int(size_px - (r + 0.5) * scale))
        cv2.circle(img, centre_px, max(int(scale), 6), (255, 0, 255), 2, cv2.LINE_AA)
    return np.asarray(img, dtype=np.uint8)


def _grid_period_s(s: FlightStreams) -> float:
    d = np.diff([g.stamp_ns for g in s.grids]) / 1e9
    return float(np.median(d)) if len(d) else 0.0


def _css_rgb(c: tuple[int, ...] | npt.ArrayLike) -> str:
    r, g, b = (int(v) for v in np.asarray(c).reshape(-1)[:3])
    return f"rgb({r},{g},{b})"


def _nearest_grid(s: FlightStreams, stamp_ns: int) -> GridSample | None:
    """The first grid at or after a stamp (the map the decision saw), else the last before."""
    after = [g for g in s.grids if g.stamp_ns >= stamp_ns]
    if after and after[0].stamp_ns - stamp_ns <= int(1.5e9):
        return after[0]
    before = [g for g in s.grids if g.stamp_ns <= stamp_ns]
    return before[-1] if before else (after[0] if after else None)


def _t(s: FlightStreams, ns: int | None) -> str:
    return "-" if ns is None else f"{s.t_s(ns):.2f}"


def _summary(s: FlightStreams, m: FlightMetrics) -> str:
    cls = {"landed": "ok", "unsafe_landing": "bad"}.get(m.outcome, "warn")
    lat = [i.latency_s for i in m.intrusions if i.latency_s is not None]
    items = [
        ("outcome", f"<span class='{cls}'>{escape(m.outcome.replace('_', ' '))}</span>"),
        ("duration", f"{m.duration_s:.1f} s"),
        ("frames", str(len(s.frames) or m.counts.get("camera", 0))),
        ("perception", f"{m.rates_hz.get('perception', 0):.1f} Hz"),
        ("end to end (compute)", f"{m.rates_hz.get('end_to_end', 0):.1f} Hz"),
        ("intrusions", str(len(m.intrusions))),
        ("max latency", f"{max(lat):.2f} s" if lat else "-"),
        ("false positives", str(len(m.false_positives))),
        ("false negatives", str(len(m.false_negatives))),
    ]
    html = cards(items)
    td = (
        f"touchdown at {m.touchdown_ns and s.t_s(m.touchdown_ns):.2f} s"
        if m.touchdown_ns
        else "no touchdown"
    )
    truth = "simulator truth (/sim/people) present" if s.has_truth else "no simulator truth"
    seg = "recorded segmentation present" if s.has_segmentation else "no recorded segmentation"
    html += (
        f"<p class='note'>Final phase {escape(m.final_phase)}; {td}; {truth}; {seg}; "
        f"r_safe = {m.r_safe_m:g} m.</p>"
    )
    if m.unsafe_people:
        html += f"<p class='bad'>Unsafe landing: {m.unsafe_people} person(s) within r_safe.</p>"
    rates = [(k, fmt(v, "Hz", 2)) for k, v in m.rates_hz.items()]
    counts = [(k, str(v)) for k, v in sorted(m.counts.items())]
    html += "<details><summary>rates and message counts</summary>"
    html += table(["stream", "rate"], rates, numeric=(1,))
    html += table(["role", "messages"], counts, numeric=(1,)) + "</details>"
    for n in m.notes + s.problems:
        html += f"<p class='note warn'>{escape(n)}</p>"
    return html


def _altitude_series(s: FlightStreams) -> tuple[list[float], list[float]]:
    """(t_s, agl_m) from the pose track, else from the frames."""
    if len(s.track_ns):
        return [s.t_s(int(t)) for t in s.track_ns], [float(a) for a in s.track_agl_m]
    return [s.t_s(f.stamp_ns) for f in s.frames], [f.agl_m for f in s.frames]


def _timeline_bands(s: FlightStreams, m: FlightMetrics) -> list[svg.Band]:
    """Phases, then intrusions and false positives as thinner bands below them."""
    bands = [svg.Band(s.t_s(a), s.t_s(b), PHASE_COLORS.get(p, "#999"), p) for p, a, b in m.phases]
    for i in m.intrusions:
        bands.append(
            svg.Band(s.t_s(i.entry_ns), s.t_s(i.end_ns), "#e8590c", "intrusion", 0.55, 0.08)
        )
    for f in m.false_positives:
        bands.append(
            svg.Band(
                f.t_s, f.t_s + max(f.duration_s, 0.05), "#d63384", "false positive", 0.55, 0.16
            )
        )
    return bands


_MARKED_EVENTS = (
    "pause",
    "abort",
    "reroute",
    "resume",
    "operator",
    "watchdog",
    "spot_selected",
    "landed",
)


def _timeline_markers(s: FlightStreams) -> list[svg.Marker]:
    markers = []
    for e in s.events:
        if e.kind in _MARKED_EVENTS:
            label = e.kind if e.kind != "operator" else f"operator: {e.data.get('command', '')}"
            markers.append(
                svg.Marker(
                    s.t_s(e.stamp_ns),
                    EVENT_COLORS.get(e.kind, "#555"),
                    label,
                    dash=e.kind in ("resume", "spot_selected"),
                )
            )
    return markers


def _timeline_legend(m: FlightMetrics) -> list[tuple[str, str]]:
    used = []
    for p, _, _ in m.phases:
        if p not in used:
            used.append(p)
    legend = [(p, PHASE_COLORS.get(p, "#999")) for p in used]
    if m.intrusions:
        legend.append(("intrusion", "#e8590c"))
    if m.false_positives:
        legend.append(("false positive", "#d63384"))
    return legend


def _nearest_person_plot(s: FlightStreams, m: FlightMetrics, t_end: float) -> str:
    """The nearest real person to the selected spot against r_safe (truth only)."""
    if not s.has_truth:
        return ""
    if not any(f.people_xy_m is not None and len(f.people_xy_m) for f in s.frames):
        return "<p class='note'>No real people in the scene (truth).</p>"
    xs, ds = [], []
    for fr in s.frames:
        st = s.state_before(fr.stamp_ns)
        if st is None or st.selected_xy_m is None:
            continue
        xs.append(s.t_s(fr.stamp_ns))
        d = min_distance_m(fr.people_xy_m, st.selected_xy_m)
        ds.append(min(d, 15.0))
    return svg.line_plot(
        [
            svg.Series(xs, ds, color="#e8590c", label="nearest person"),
            svg.Series([0.0, t_end], [m.r_safe_m, m.r_safe_m], color="#cf222e", width=1.0),
        ],
        x_range=(0.0, max(t_end, 1e-3)),
        y_range=(0.0, 15.0),
        legend=[("nearest real person to the spot (m)", "#e8590c"), ("r_safe", "#cf222e")],
        x_label="time (s)",
        y_label="distance (m)",
        title="Landing zone: the nearest real person",
        height=200,
    )


def _zone_cells_plot(s: FlightStreams, m: FlightMetrics, t_end: float) -> str:
    """Dynamic-class cells in the selected zone of each recorded map grid."""
    dyn_x, dyn_y = [], []
    for g in s.grids:
        st = s.state_before(g.stamp_ns) or s.state_at(g.stamp_ns)
        if st is None or st.selected_xy_m is None:
            continue
        dyn_x.append(s.t_s(g.stamp_ns))
        dyn_y.append(float(zone_dynamic_cells(g, st.selected_xy_m, m.r_safe_m)))
    if not dyn_x:
        return ""
    return svg.line_plot(
        [svg.Series(dyn_x, dyn_y, color="#8250df", step=True)],
        x_range=(0.0, max(t_end, 1e-3)),
        x_label="time (s)",
        y_label="cells",
        title="Landing zone: dynamic-class cells in the recorded map grids"
        + (f" (one every {_grid_period_s(s):.1f} s)" if len(s.grids) > 1 else ""),
        height=180,
    )


def _timeline(s: FlightStreams, m: FlightMetrics) -> str:
    t_end = s.t_s(s.end_ns)
    ts, agl = _altitude_series(s)
    html = svg.line_plot(
        [svg.Series(ts, agl, color="#111", label="AGL")],
        bands=_timeline_bands(s, m),
        markers=_timeline_markers(s)[:40],
        x_range=(0.0, max(t_end, 1e-3)),
        legend=_timeline_legend(m),
        x_label="time since start of recording (s)",
        y_label="height above ground (m)",
        title="Altitude, phases and interventions",
    )
    # zone occupancy: nearest real person and map dynamic cells, against r_safe
    return html + _nearest_person_plot(s, m, t_end) + _zone_cells_plot(s, m, t_end)


def _no_intrusions(m: FlightMetrics) -> str:
    pre = sum(1 for c in m.intervention_causes if c.endswith("(pre-emptive)"))
    extra = (
        f" {pre} intervention(s) pre-empted a person at the zone's edge (their map cells were "
        "inside r_safe before their centre): see the interventions above."
        if pre
        else ""
    )
    return (
        "<p class='note'>No obstacle entered the selected landing zone while it was "
        f"guarded.{extra}</p>"
    )


def _intrusion_table(s: FlightStreams, m: FlightMetrics) -> str:
    rows = []
    for i in m.intrusions:
        rows.append(
            [
                f"{i.t_s:.2f}",
                i.response,
                fmt(i.latency_s, "s", 3),
                fmt(i.detection_delay_s, "s", 3),
                fmt(i.processing_delay_s, "s", 3),
                f"{i.detected_by or '-'}",
                _t(s, i.response_ns),
                fmt(i.compute_ms, "ms", 1),
                str(i.people),
                i.response_reason or "-",
            ]
        )
    return table(
        [
            "entry (s)",
            "response",
            "latency",
            "detection delay",
            "processing delay",
            "first seen in",
            "response at (s)",
            "compute",
            "people",
            "reason",
        ],
        rows,
        numeric=(0, 2, 3, 4, 6, 7, 8),
    )


def _latency_bars(m: FlightMetrics) -> str:
    """Detection and processing delay of each answered intrusion, as stacked bars."""
    answered = [i for i in m.intrusions if i.latency_s is not None]
    if not answered:
        return ""
    vmax = max(i.latency_s or 0 for i in answered) * 1.6 or 1.0
    ax = svg.Axes(
        (0.0, vmax),
        (0.0, len(answered)),
        height=84 + 30 * len(answered),
        y_ticks=False,
        x_label="seconds from entry",
        title="Response latency per intrusion",
    )
    for k, i in enumerate(answered):
        y0, y1 = len(answered) - k - 0.8, len(answered) - k - 0.2
        d = i.detection_delay_s or 0.0
        ax.rect(0.0, d, y0, y1, "#1f6feb", f"detection {d:.3f} s")
        ax.rect(
            d,
            d + (i.processing_delay_s or 0.0),
            y0,
            y1,
            "#fb8500",
            f"processing {i.processing_delay_s or 0:.3f} s",
        )
        lat = i.latency_s or 0.0
        label = f"  {i.response} {lat:.2f} s (entry t={i.t_s:.1f} s)"
        ax.text(lat, (y0 + y1) / 2 - 0.12, label, size=10)
    return ax.render([("detection delay", "#1f6feb"), ("processing delay", "#fb8500")])


def _intrusions(s: FlightStreams, m: FlightMetrics) -> str:
    if not m.intrusions:
        return _no_intrusions(m)
    return (
        _intrusion_table(s, m)
        + _latency_bars(m)
        + "<p class='note'>Latency = detection delay (entry to the first frame whose segmentation "
        "shows the obstacle in the zone) + processing delay (that frame's stamp to the "
        "intervention's stamp, plus the intervention tick's compute time). Entry "
        + (
            "from simulator truth: a person's centre within r_safe"
            + (f" + {m.person_radius_m:g} m" if m.person_radius_m else "")
            + " of the spot, interpolated between frames."
            if s.has_truth
            else "from our own segmentation (no truth in this recording)."
        )
        + "</p>"
    )


def _false(s: FlightStreams, m: FlightMetrics) -> str:
    html = "<h3>False positives</h3>"
    if not s.has_truth:
        html += (
            "<p class='note'>Without simulator truth an intervention cannot be checked against "
            "reality; listed are interventions our own segmentation never explained.</p>"
        )
    if m.false_positives:
        rows = []
        for f in m.false_positives:
            how = f.cleared_by
            if f.kind == "intervention":
                what = f"{f.response}: {f.reason}" if f.reason else f.response
                effect = f"delayed the landing by {f.duration_s:.2f} s" + (
                    " (until the next intervention)"
                    if f.cut_by_next
                    else ("" if f.recovered else " (never recovered before the end)")
                )
            else:
                what = "person cells in the zone, no intervention"
                effect = f"cells stayed {f.duration_s:.2f} s"
            seen = (
                f"on {f.seg_frames} frames over {f.seg_span_s:.2f} s"
                if f.seg_frames > 1
                else f"on {f.seg_frames} frame"
            )
            if f.map_s is None:
                held = "no map grids recorded"
            elif f.map_s > 0:
                held = f"the recorded map held it {f.map_s:.2f} s"
            else:
                held = (
                    f"in no recorded map grid (one every {_grid_period_s(s):.1f} s): "
                    "gone from the map within a grid period"
                )
            filt = f"segmentation showed a dynamic class in the zone {seen}; {held}"
            rows.append(
                [f"{f.t_s:.2f}", f.kind, what, effect, how, filt, fmt(f.nearest_person_m, "m", 1)]
            )
        html += table(
            ["t (s)", "kind", "what", "effect", "then", "filter", "nearest person"],
            rows,
            numeric=(0,),
        )
    else:
        html += "<p class='note'>None.</p>"
    html += "<h3>False negatives</h3>"
    if m.false_negatives:
        html += table(
            ["entry (s)", "in zone for", "phase", "closest to the spot"],
            [
                [f"{f.t_s:.2f}", fmt(f.duration_s, "s"), f.phase, fmt(f.min_distance_m, "m")]
                for f in m.false_negatives
            ],
            numeric=(0, 1, 3),
        )
    else:
        html += "<p class='note'>None: every intrusion got an intervention.</p>"
    if m.late_intrusions:
        html += (
            "<h3>Late intrusions</h3><p class='note'>People in the zone after the commit at the "
            "landing altitude, when the tree makes no more decisions (by design; not false "
            "negatives).</p>"
        )
        html += table(
            ["entry (s)", "in zone for", "closest to the spot"],
            [[f"{t:.2f}", fmt(d, "s"), fmt(c, "m")] for t, d, c in m.late_intrusions],
            numeric=(0, 1, 2),
        )
    return html


def _stages(m: FlightMetrics) -> str:
    if not m.stage_ms:
        return "<p class='note'>No perceived frames with timings.</p>"
    order = sorted(m.stage_ms, key=lambda k: (k == "total", -m.stage_ms[k]["mean"]))
    rows = [
        [
            k,
            int(v["n"]),
            fmt(v["mean"], "", 2),
            fmt(v["p50"], "", 2),
            fmt(v["p95"], "", 2),
            fmt(v["max"], "", 2),
        ]
        for k, v in ((k, m.stage_ms[k]) for k in order)
    ]
    html = table(
        ["stage", "frames", "mean ms", "p50 ms", "p95 ms", "max ms"], rows, numeric=(1, 2, 3, 4, 5)
    )
    bars = [k for k in order if k != "total"]
    html += svg.bar_chart(
        bars,
        [m.stage_ms[k]["mean"] for k in bars],
        unit="ms",
        title="Mean time per stage (wall clock of the run that recorded it)",
    )
    return html


def _snapshots(s: FlightStreams, m: FlightMetrics) -> str:
    if not s.grids:
        return "<p class='note'>The recording has no /safeland/map grids.</p>"
    cards = []
    seen: set[int] = set()
    for label, stamp, spot in m.key_moments[:10]:
        g = _nearest_grid(s, stamp)
        if g is None or (g.stamp_ns in seen and label != "touchdown"):
            continue
        seen.add(g.stamp_ns)
        st = s.state_at(g.stamp_ns)
        f = s.frame_at(g.stamp_ns)
        if spot is None and st is not None:
            spot = st.selected_xy_m
        img = render_grid(
            g,
            spot_xy_m=spot,
            r_safe_m=m.r_safe_m,
            drone_xy_m=(f.xyz_m[0], f.xyz_m[1]) if f else None,
            people_xy_m=f.people_xy_m if f is not None else None,
            candidates=st.candidates_xy_m if st else (),
        )
        phase = st.phase if st else "?"
        agl = f"{f.agl_m:.1f} m AGL" if f else ""
        cards.append(
            f"<div class='snap'><img alt='map at {escape(label)}' src='{png_data_uri(img)}'>"
            f"<div><b>{escape(label)}</b><br>map at {s.t_s(g.stamp_ns):.2f} s, {escape(phase)}, "
            f"{agl}</div></div>"
        )
    present = sorted({int(c) for g in s.grids for c in np.unique(g.classes)})
    legend = "".join(
        f"<span><i style='background:{_css_rgb(PALETTE_RGB[c])}'></i>{CLASS_NAMES[c]}</span>"
        for c in present
        if c < len(CLASS_NAMES)
    )
    legend += f"<span><i style='background:{_css_rgb(_UNKNOWN_RGB)}'></i>unknown</span>"
    return (
        f"<div class='snaps'>{''.join(cards)}</div><div class='legend'>{legend}</div>"
        "<p class='note'>30 m around the selected spot, north up; white ring: the landing zone "
        "(r_safe); cross: the drone; red dots: real people (truth); magenta rings: map cells of a "
        "dynamic class; yellow: candidate spots. "
        f"Dynamic classes: {', '.join(CLASS_NAMES[c] for c in DYNAMIC_CLASSES)}.</p>"
    )


def _events(s: FlightStreams) -> str:
    if not s.events:
        return "<p class='note'>No events.</p>"
    rows = []
    for e in s.events:
        extra = ", ".join(
            f"{k}={round(v, 3) if isinstance(v, float) else v}"
            for k, v in e.data.items()
            if k not in ("spot",)
        )
        rows.append([f"{s.t_s(e.stamp_ns):.2f}", e.kind, e.reason, extra])
    return table(["t (s)", "kind", "reason", "data"], rows, numeric=(0,))


def _interventions(s: FlightStreams, m: FlightMetrics) -> str:
    if not m.interventions:
        return "<p class='note'>No safety interventions (pause / abort).</p>"
    rows = []
    for e, cause in zip(m.interventions, m.intervention_causes):
        agl = e.data.get("agl_m")
        rows.append([f"{s.t_s(e.stamp_ns):.2f}", e.kind, e.reason, cause, fmt(agl, "m", 1)])
    return table(["t (s)", "kind", "reason", "cause (analysis)", "AGL"], rows, numeric=(0, 4))


def _operator_actions(s: FlightStreams, m: FlightMetrics) -> str:
    if not m.operator_actions:
        return "<p class='note'>No operator actions.</p>"
    rows = []
    for e in m.operator_actions:
        accepted = e.data.get("accepted")
        rows.append(
            [
                f"{s.t_s(e.stamp_ns):.2f}",
                e.kind,
                str(e.data.get("command", "")),
                str(e.data.get("client_id", e.data.get("client", ""))),
                "-" if accepted is None else ("yes" if accepted else "refused"),
                e.reason,
            ]
        )
    return "<h3>Operator actions</h3>" + table(
        ["t (s)", "event", "command", "client", "accepted", "reason"], rows, numeric=(0,)
    )


def flight_report_html(s: FlightStreams, m: FlightMetrics) -> str:
    """The whole flight report page."""
    body = (
        f"<h1>SafeLand flight report</h1><div class='sub'>{escape(s.name)}</div>"
        + _summary(s, m)
        + "<h2>Timeline</h2>"
        + _timeline(s, m)
        + "<h2>Interventions and operator actions</h2>"
        + _interventions(s, m)
        + _operator_actions(s, m)
        + "<h2>Response latency per intrusion</h2>"
        + _intrusions(s, m)
        + "<h2>False positives and false negatives</h2>"
        + _false(s, m)
        + "<h2>Stage timings</h2>"
        + _stages(m)
        + "<h2>Map at key moments</h2>"
        + _snapshots(s, m)
        + "<h2>Event log</h2>"
        + _events(s)
    )
    return page(f"SafeLand report: {s.name}", body)
