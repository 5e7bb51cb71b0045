"""The landing review of a camera-less telemetry log (ULog, DataFlash, tlog).

`review_log(log)` -> `TelemetryReview` (figures; `to_json()` is `safeland report LOG --json`),
`telemetry_report_html(review, log)` the self-contained page (inline SVG, no external URL).
Link gaps are judged by the live station's own rules (`LinkLimits`: telemetry silent > 0.5 s,
heartbeat silent > 2.5 s). All times are seconds from the log's start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from html import escape
from typing import Any

import numpy as np

from safeland.analysis import svg
from safeland.analysis.html import fmt, page, table
from safeland.mavlink.link import LinkLimits
from safeland.recording.autopilot_log import HEIGHT_HOME, AutopilotLog

__all__ = ["TelemetryReview", "review_log", "telemetry_report_html"]

#: a flight climbs at least this far above where it armed
_FLIGHT_CLIMB_M = 1.0
#: a descent: sinking faster than this (1 s mean), losing at least _DESCENT_DROP_M
_DESCENT_SINK_MPS = 0.3
_DESCENT_DROP_M = 2.0
_MODE_COLORS = (
    "#1f6feb", "#2da44e", "#d4a72c", "#8250df", "#cf222e", "#fb8500", "#bf3989", "#0a8f8f",
    "#6e7781", "#953800",
)  # fmt: skip


@dataclass
class TelemetryReview:
    """What `safeland report LOG` prints, writes as JSON and shows."""

    format: str
    format_name: str
    vehicle: str
    duration_s: float
    height_source: str
    height_sources: dict[str, float]
    modes: list[dict[str, Any]]
    armed: list[dict[str, Any]]
    touchdowns: list[dict[str, Any]]
    descents: list[dict[str, Any]]
    link_gaps: list[dict[str, Any]]
    messages: list[dict[str, Any]]
    failsafes: list[dict[str, Any]]
    bad_packets: int
    flight: bool
    no_flight_reason: str = ""
    start_unix_s: float | None = None
    camera_triggers: int = 0
    problems: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """Plain dict (the `--json` file)."""
        return {
            "format": self.format,
            "format_name": self.format_name,
            "vehicle": self.vehicle,
            "duration_s": round(self.duration_s, 3),
            "start_unix_s": self.start_unix_s,
            "height_source": self.height_source,
            "height_sources": self.height_sources,
            "modes": self.modes,
            "armed": self.armed,
            "touchdowns": self.touchdowns,
            "descents": self.descents,
            "link_gaps": self.link_gaps,
            "messages": self.messages,
            "failsafes": self.failsafes,
            "bad_packets": self.bad_packets,
            "camera_triggers": self.camera_triggers,
            "flight": self.flight,
            "no_flight_reason": self.no_flight_reason,
            "problems": self.problems,
        }

    def summary_line(self) -> str:
        """One line for the terminal."""
        if not self.flight:
            head = f"no flight ({self.no_flight_reason})"
        else:
            head = f"flight, {len(self.touchdowns)} touchdown(s)"
        return (
            f"{self.format_name} ({self.vehicle or 'vehicle unknown'}): {head}, "
            f"{self.duration_s:.1f} s, {len(self.modes)} mode change(s), "
            f"{len(self.link_gaps)} link gap(s), {self.bad_packets} bad packet(s), "
            f"height: {self.height_source or 'none'}"
        )


def _r(x: float | None, nd: int = 3) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), nd)


def _smooth(t: np.ndarray, v: np.ndarray, window_s: float) -> np.ndarray:
    """Mean of v over the preceding `window_s` at each sample (cumulative sums)."""
    if v.size == 0:
        return v
    c = np.concatenate([[0.0], np.cumsum(v)])
    i0 = np.searchsorted(t, t - window_s, side="left")
    n = np.arange(1, v.size + 1) - i0
    return (c[1:] - c[i0]) / np.maximum(n, 1)


def _flight(log: AutopilotLog) -> tuple[bool, str]:
    if not log.armed:
        return False, "never armed"
    if any(e.kind in ("takeoff",) for e in log.land_events):
        return True, ""
    for span in log.armed:
        for t, h in ((log.height_t_s, log.height_above_home_m), (log.height_t_s, log.height_m)):
            sel = (t >= span.t0_s) & (t <= span.t1_s) & np.isfinite(h)
            if sel.sum() >= 2:
                hh = h[sel]
                climb = float(hh.max() - hh[: max(1, hh.size // 20)].min())
                # climbed, or armed already in the air (a log that starts mid-flight)
                if climb >= _FLIGHT_CLIMB_M or float(np.median(hh[:5])) >= _FLIGHT_CLIMB_M:
                    return True, ""
    if log.height_t_s.size == 0 and not log.has_position:
        return False, "armed, but the log has no height or position to show it left the ground"
    return False, f"armed, but never climbed {_FLIGHT_CLIMB_M:.0f} m (never left the ground)"


def _descents(log: AutopilotLog) -> list[dict[str, Any]]:
    if log.pose_t_s.size < 3 or log.height_t_s.size < 2:
        return []
    t = log.pose_t_s
    vz = log.vel_mps[:, 2]
    if not np.isfinite(vz).any():
        return []
    vz = np.where(np.isfinite(vz), vz, 0.0)
    vs = _smooth(t, vz, 1.0)
    down = vs < -_DESCENT_SINK_MPS
    spans: list[list[int]] = []
    idx = np.flatnonzero(down)
    for i in idx:
        if spans and t[i] - t[spans[-1][1]] <= 2.0:
            spans[-1][1] = int(i)
        else:
            spans.append([int(i), int(i)])
    hh = np.interp(t, log.height_t_s, log.height_above_home_m)
    out = []
    for a, b in spans:
        t0, t1 = float(t[a]), float(t[b])
        # the descent began a little before the 1 s mean crossed the threshold
        if hh[a] - hh[b] < _DESCENT_DROP_M:
            continue
        sel = (t >= t0) & (t <= t1)
        sink = -vz[sel]
        end_h = hh[b]
        above = np.flatnonzero(sel & (hh >= end_h + 2.0))
        drift = None
        if above.size:
            j = int(above[-1])
            drift = float(np.hypot(*(log.xyz_m[b, :2] - log.xyz_m[j, :2])))
        out.append(
            {
                "t0_s": _r(t0),
                "t1_s": _r(t1),
                "from_m": _r(log.height_at(t0), 2),
                "to_m": _r(log.height_at(t1), 2),
                "sink_mps_p50": _r(float(np.median(sink)), 3),
                "drift_last_2m_m": _r(drift, 3),
            }
        )
    return out


def _touchdowns(log: AutopilotLog) -> list[dict[str, Any]]:
    out = []
    for e in log.touchdowns:
        row: dict[str, Any] = {"t_s": _r(e.t_s), "source": e.source}
        p = log.position_at(e.t_s)
        row["x_m"] = _r(float(p[0])) if p is not None else None
        row["y_m"] = _r(float(p[1])) if p is not None else None
        vz = None
        if log.pose_t_s.size:
            sel = (log.pose_t_s >= e.t_s - 1.0) & (log.pose_t_s <= e.t_s)
            v = log.vel_mps[sel, 2]
            v = v[np.isfinite(v)]
            if v.size:
                vz = float(v.mean())
        row["vz_mps"] = _r(vz)
        # height once settled (0.5-3 s after): where it says the vehicle stands
        sel = (log.height_t_s >= e.t_s + 0.5) & (log.height_t_s <= e.t_s + 3.0)
        if not sel.any():
            sel = (log.height_t_s >= e.t_s - 1.0) & (log.height_t_s <= e.t_s + 3.0)
        if sel.any():
            src = np.bincount(log.height_src[sel]).argmax()
            from safeland.recording.autopilot_log import HEIGHT_SOURCES

            row["height_m"] = _r(float(np.median(log.height_m[sel])), 2)
            row["height_source"] = HEIGHT_SOURCES[int(src)]
            row["height_above_home_m"] = _r(float(np.median(log.height_above_home_m[sel])), 2)
        out.append(row)
    return out


def _gaps(
    stamps: np.ndarray, limit_s: float, kind: str, action: str, t_end: float
) -> list[dict[str, Any]]:
    if stamps.size < 2:
        return []
    d = np.diff(stamps)
    out = []
    for i in np.flatnonzero(d > limit_s):
        out.append(
            {
                "t_s": _r(float(stamps[i])),
                "duration_s": _r(float(d[i])),
                "kind": kind,
                "station_would": action,
            }
        )
    return out


def _link_gaps(log: AutopilotLog, limits: LinkLimits) -> list[dict[str, Any]]:
    gaps = []
    if log.format == "tlog":
        tl, hl = limits.telemetry_timeout_s, limits.heartbeat_timeout_s
        gaps += _gaps(
            log.telemetry_t_s,
            tl,
            "telemetry",
            f"hold: telemetry silent > {tl:g} s counts as a lost link",
            log.duration_s,
        )
        gaps += _gaps(
            log.heartbeat_t_s,
            hl,
            "heartbeat",
            f"hold: heartbeat silent > {hl:g} s counts as a lost link",
            log.duration_s,
        )
    for t, dur in log.dropouts:
        gaps.append(
            {
                "t_s": _r(t),
                "duration_s": _r(dur),
                "kind": "log dropout",
                "station_would": "n/a: the autopilot's logger lost data, not the link",
            }
        )
    gaps.sort(key=lambda g: g["t_s"] or 0.0)
    return gaps


def review_log(log: AutopilotLog, *, limits: LinkLimits | None = None) -> TelemetryReview:
    """The review's figures from a telemetry log."""
    limits = limits or LinkLimits()
    flight, why = _flight(log)
    problems = list(log.problems)
    if log.format == "tlog" and log.telemetry_t_s.size == 0:
        problems.append(
            "no telemetry the live station uses (LOCAL_POSITION_NED, ATTITUDE, DISTANCE_SENSOR, "
            "...): telemetry gaps not judged"
        )
    if log.height_source == HEIGHT_HOME:
        problems.append("no rangefinder or terrain height: heights are above home, not AGL")
    return TelemetryReview(
        format=log.format,
        format_name=log.format_name,
        vehicle=log.vehicle,
        duration_s=log.duration_s,
        height_source=log.height_source,
        height_sources=log.height_source_fractions(),
        modes=[{"t_s": _r(m.t_s), "mode": m.mode} for m in log.modes],
        armed=[{"t0_s": _r(a.t0_s), "t1_s": _r(a.t1_s)} for a in log.armed],
        touchdowns=_touchdowns(log),
        descents=_descents(log),
        link_gaps=_link_gaps(log, limits),
        messages=[{"t_s": _r(m.t_s), "severity": m.severity, "text": m.text} for m in log.messages],
        failsafes=[
            {"t_s": _r(f.t_s), "kind": f.kind, "text": f.text, "cleared": f.cleared}
            for f in log.failsafes
        ],
        bad_packets=log.bad_packets,
        flight=flight,
        no_flight_reason=why,
        start_unix_s=log.start_unix_s,
        camera_triggers=len(log.camera_triggers_t_s),
        problems=problems,
    )


@dataclass(frozen=True, slots=True)
class _TimeOverlay:
    """What every plot over the log's time shows beside its series: the modes as bands (and
    their legend), touchdowns and failsafes as markers, the log's time range."""

    bands: list[svg.Band]
    legend: list[tuple[str, str]]
    markers: list[svg.Marker]
    x_range: tuple[float, float]


def _time_overlay(r: TelemetryReview) -> _TimeOverlay:
    colors: dict[str, str] = {}
    bands = []
    for i, m in enumerate(r.modes):
        c = colors.setdefault(m["mode"], _MODE_COLORS[len(colors) % len(_MODE_COLORS)])
        t1 = r.modes[i + 1]["t_s"] if i + 1 < len(r.modes) else r.duration_s
        bands.append(svg.Band(m["t_s"], t1, c, m["mode"], 0.18))
    markers = [svg.Marker(td["t_s"], "#cf222e", "touchdown") for td in r.touchdowns]
    markers += [svg.Marker(f["t_s"], "#fb8500", f["kind"], dash=True) for f in r.failsafes[:20]]
    return _TimeOverlay(
        bands=bands,
        legend=[(k, v) for k, v in colors.items()],
        markers=markers,
        x_range=(0.0, max(r.duration_s, 1e-3)),
    )


def telemetry_report_html(r: TelemetryReview, log: AutopilotLog) -> str:
    """The review page: cards, plots (height with mode bands, speeds, track), tables."""
    name = log.path.name
    overlay = _time_overlay(r)
    parts = _review_head(r, name)
    parts += _height_section(r, log, overlay)
    parts += _motion_section(r, log, overlay)
    parts += _review_tables(r)
    return page(f"Telemetry review: {name}", "".join(parts))


def _review_head(r: TelemetryReview, name: str) -> list[str]:
    """Title, the no-flight warning, the cards and the reader's problems."""
    parts = [
        f"<h1>Telemetry review: {escape(name)}</h1>",
        f"<div class='sub'>{escape(r.format_name)} &middot; "
        f"{escape(r.vehicle or 'vehicle unknown')}"
        " &middot; no camera in this log: telemetry review only</div>",
    ]
    if not r.flight:
        parts.append(f"<p class='warn'><b>No flight</b>: {escape(r.no_flight_reason)}.</p>")
    cards = [
        ("duration", f"{r.duration_s:.1f} s"),
        ("flight", "yes" if r.flight else "no flight"),
        ("touchdowns", str(len(r.touchdowns))),
        ("mode changes", str(len(r.modes))),
        ("link gaps", str(len(r.link_gaps))),
        ("bad packets", str(r.bad_packets)),
        ("failsafes / errors", str(len(r.failsafes))),
        ("height source", r.height_source or "none"),
    ]
    parts.append(
        "<div class='cards'>"
        + "".join(
            f"<div class='card'><div class='v'>{escape(v)}</div><div class='k'>{escape(k)}</div>"
            "</div>"
            for k, v in cards
        )
        + "</div>"
    )
    for p in r.problems:
        parts.append(f"<p class='note warn'>{escape(p)}</p>")
    return parts


def _height_section(r: TelemetryReview, log: AutopilotLog, overlay: _TimeOverlay) -> list[str]:
    """Height over time with the modes as bands, touchdowns and failsafes as markers."""
    not_agl = r.height_source == HEIGHT_HOME
    parts: list[str] = []
    parts.append("<h2>Height, modes and events</h2>")
    if log.height_t_s.size:
        ylab = "height above home (m), not AGL" if not_agl else "height above ground (m)"
        series = [svg.Series(log.height_t_s.tolist(), log.height_m.tolist(), "#111", "height")]
        if not not_agl:
            series.append(
                svg.Series(
                    log.height_t_s.tolist(),
                    log.height_above_home_m.tolist(),
                    "#999",
                    "above home (not AGL)",
                    width=1.0,
                )
            )
        parts.append(
            svg.line_plot(
                series,
                bands=overlay.bands,
                markers=overlay.markers,
                x_range=overlay.x_range,
                legend=overlay.legend,
                x_label="time since the log's start (s)",
                y_label=ylab,
                title=f"Height ({r.height_source}) with the autopilot's modes",
            )
        )
        if r.height_sources and len(r.height_sources) > 1:
            parts.append(
                "<p class='note'>height sources: "
                + escape(", ".join(f"{k} {v:.0%}" for k, v in r.height_sources.items()))
                + "</p>"
            )
    else:
        parts.append("<p class='note warn'>no height in this log</p>")
    return parts


def _motion_section(r: TelemetryReview, log: AutopilotLog, overlay: _TimeOverlay) -> list[str]:
    """Vertical and horizontal speed, and the track coloured by mode."""
    parts: list[str] = []
    if log.has_position:
        t = log.pose_t_s.tolist()
        vz = log.vel_mps[:, 2]
        vh = np.hypot(log.vel_mps[:, 0], log.vel_mps[:, 1])
        parts.append(
            svg.line_plot(
                [
                    svg.Series(t, vz.tolist(), "#1f6feb", "vertical (up +)"),
                    svg.Series(t, vh.tolist(), "#2da44e", "horizontal"),
                ],
                bands=overlay.bands,
                markers=overlay.markers,
                x_range=overlay.x_range,
                legend=[("vertical (up +)", "#1f6feb"), ("horizontal", "#2da44e")],
                x_label="time since the log's start (s)",
                y_label="speed (m/s)",
                title="Vertical and horizontal speed",
                height=240,
            )
        )
        # track, coloured by mode
        track = []
        mode_t = [m["t_s"] for m in r.modes]
        colors = dict(overlay.legend)
        for i, m in enumerate(r.modes or [{"t_s": 0.0, "mode": ""}]):
            t1 = mode_t[i + 1] if i + 1 < len(mode_t) else math.inf
            sel = (log.pose_t_s >= m["t_s"]) & (log.pose_t_s <= t1)
            if sel.sum() >= 1:
                track.append(
                    svg.Series(
                        log.xyz_m[sel, 0].tolist(),
                        log.xyz_m[sel, 1].tolist(),
                        colors.get(m["mode"], "#111"),
                        m["mode"],
                    )
                )
        xs = log.xyz_m[:, 0]
        ys = log.xyz_m[:, 1]
        half = max(float(np.ptp(xs)), float(np.ptp(ys)), 1.0) / 2 * 1.1
        cx, cy = float(np.mean([xs.min(), xs.max()])), float(np.mean([ys.min(), ys.max()]))
        tds = [svg.Series([td["x_m"]], [td["y_m"]], "#cf222e", "touchdown", points=True)
               for td in r.touchdowns if td["x_m"] is not None]  # fmt: skip
        parts.append(
            svg.line_plot(
                track + tds,
                x_range=(cx - half, cx + half),
                y_range=(cy - half, cy + half),
                legend=overlay.legend,
                x_label="east (m)",
                y_label="north (m)",
                title="Track (ENU), coloured by mode; red: touchdowns",
                width=560,
                height=520,
            )
        )
    else:
        parts.append("<p class='note warn'>no position in this log: no track or speeds</p>")

    return parts


def _review_tables(r: TelemetryReview) -> list[str]:
    """Modes, arming, touchdowns, descents, link gaps, failsafes and messages as tables."""
    parts: list[str] = []

    def sect(title: str, headers: list[str], rows: list[list[Any]], limit: int = 200) -> None:
        parts.append(f"<h2>{escape(title)}</h2>")
        if not rows:
            parts.append("<p class='note'>none</p>")
            return
        parts.append(table(headers, rows[:limit], numeric=(0,)))
        if len(rows) > limit:
            parts.append(f"<p class='note'>... and {len(rows) - limit} more (in the JSON)</p>")

    sect("Modes", ["t (s)", "mode"], [[fmt(m["t_s"]), m["mode"]] for m in r.modes])
    sect("Armed", ["from (s)", "to (s)"], [[fmt(a["t0_s"]), fmt(a["t1_s"])] for a in r.armed])
    sect(
        "Touchdowns",
        ["t (s)", "x (m)", "y (m)", "vz (m/s)", "height after (m)", "height source", "said by"],
        [
            [
                fmt(d["t_s"]),
                fmt(d["x_m"]),
                fmt(d["y_m"]),
                fmt(d["vz_mps"]),
                fmt(d.get("height_m")),
                d.get("height_source", "-"),
                d["source"],
            ]
            for d in r.touchdowns
        ],
    )
    sect(
        "Descents",
        ["from t (s)", "to t (s)", "from (m)", "sink p50 (m/s)", "drift last 2 m (m)"],
        [
            [
                fmt(d["t0_s"]),
                fmt(d["t1_s"]),
                fmt(d["from_m"]),
                fmt(d["sink_mps_p50"]),
                fmt(d["drift_last_2m_m"]),
            ]
            for d in r.descents
        ],  # fmt: skip
    )
    sect(
        "Link gaps (the live station's rules)",
        ["t (s)", "silent (s)", "kind", "the station would"],
        [[fmt(g["t_s"]), fmt(g["duration_s"]), g["kind"], g["station_would"]] for g in r.link_gaps],
        limit=100,
    )
    sect(
        "Failsafes and errors",
        ["t (s)", "kind", "text"],
        [[fmt(f["t_s"]), f["kind"], f["text"]] for f in r.failsafes],
    )
    sect(
        "Messages",
        ["t (s)", "severity", "text"],
        [[fmt(m["t_s"]), m["severity"], m["text"]] for m in r.messages],
        limit=300,
    )
    return parts
