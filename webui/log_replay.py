"""`safeland replay LOG`: the telemetry review of a camera-less autopilot log in the page.

The 3D track coloured by mode with the touchdowns, the vehicle at the timeline's time, a mode
band on the timeline, plots of height and vertical / horizontal speed, the events; the pipeline
panel says "no camera in this log: telemetry review only" instead of standing empty. The 2D
operator map (`webui.map_panel`, the other pages' map and 3D toggle) shows the whole track there
is no semantic map to draw, with the touchdowns and the vehicle at the timeline's time.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from html import escape
from pathlib import Path
from typing import Any

import numpy as np
import viser

from safeland.analysis import svg
from safeland.analysis.telemetry_review import TelemetryReview, review_log
from safeland.core.errors import ConfigError
from safeland.core.geometry import rot_from_quat, yaw_from_rot
from safeland.recording.autopilot_log import AutopilotLog, read_autopilot_log
from webui import guard
from webui.app import check_port_free
from webui.map2d import render_track2d
from webui.map_panel import Map2DPanel
from webui.network import default_policy, serving

__all__ = ["NO_CAMERA", "LogReplayApp", "build_log_replay", "mode_colors"]

NO_CAMERA = "no camera in this log: telemetry review only"
_PALETTE = (
    (31, 111, 235), (45, 164, 78), (212, 167, 44), (130, 80, 223), (207, 34, 46),
    (251, 133, 0), (191, 57, 137), (10, 143, 143), (110, 119, 129), (149, 56, 0),
)  # fmt: skip


def mode_colors(review: TelemetryReview) -> dict[str, tuple[int, int, int]]:
    """Mode name -> RGB, in order of first appearance (the report's colours)."""
    out: dict[str, tuple[int, int, int]] = {}
    for m in review.modes:
        out.setdefault(m["mode"], _PALETTE[len(out) % len(_PALETTE)])
    return out


def _mode_at(review: TelemetryReview, t_s: float) -> str:
    mode = ""
    for m in review.modes:
        if m["t_s"] <= t_s:
            mode = m["mode"]
    return mode


@dataclass
class _Station:
    server: viser.ViserServer
    url: str

    def stop(self) -> None:
        self.server.stop()


@dataclass
class LogReplayApp:
    """A running log review page; `stop()` ends it."""

    #: the served page (`url`, `stop()`), as `serve_forever` takes it
    station: Any
    log: AutopilotLog
    review: TelemetryReview
    handles: dict[str, Any] = field(default_factory=dict)
    _stop: threading.Event = field(default_factory=threading.Event)

    def stop(self) -> None:
        self._stop.set()
        self.station.stop()


def _track_segments(log: AutopilotLog, review: TelemetryReview) -> tuple[np.ndarray, np.ndarray]:
    """(N-1, 2, 3) segments of the ENU track and their (N-1, 2, 3) uint8 colours by mode."""
    p = log.xyz_m
    seg = np.stack([p[:-1], p[1:]], axis=1)
    colors = mode_colors(review)
    col = np.zeros((len(seg), 2, 3), np.uint8)
    col[:] = (17, 17, 17)
    for i, m in enumerate(review.modes):
        t1 = review.modes[i + 1]["t_s"] if i + 1 < len(review.modes) else np.inf
        sel = (log.pose_t_s[:-1] >= m["t_s"]) & (log.pose_t_s[:-1] < t1)
        col[sel] = colors[m["mode"]]
    return seg.astype(np.float32), col


def _timeline_svg(log: AutopilotLog, review: TelemetryReview) -> str:
    colors = {k: "#{:02x}{:02x}{:02x}".format(*v) for k, v in mode_colors(review).items()}
    bands = []
    for i, m in enumerate(review.modes):
        t1 = review.modes[i + 1]["t_s"] if i + 1 < len(review.modes) else review.duration_s
        bands.append(svg.Band(m["t_s"], t1, colors[m["mode"]], m["mode"], 0.35))
    markers = [svg.Marker(td["t_s"], "#cf222e", "touchdown") for td in review.touchdowns]
    series = (
        [svg.Series(log.height_t_s.tolist(), log.height_m.tolist(), "#111", "height")]
        if log.height_t_s.size
        else [svg.Series([0.0], [0.0])]
    )
    return svg.line_plot(
        series,
        bands=bands,
        markers=markers,
        x_range=(0.0, max(review.duration_s, 1e-3)),
        legend=list(colors.items()),
        x_label="t (s)",
        y_label="height (m)",
        title="modes and height",
        width=420,
        height=220,
    )


def build_log_replay(
    path: str | Path, *, host: str = "127.0.0.1", port: int = 8080, speed: float = 1.0
) -> LogReplayApp:
    """Read and review the log, then serve its page (returns once the page is up).

    Raises:
        RecordingError: not a readable log; ConfigError: the port is taken.
    """
    log = read_autopilot_log(path)
    review = review_log(log)
    check_port_free(host, port)
    guard.install()
    with serving(default_policy(), host):
        server = viser.ViserServer(host=host, port=port, label="SafeLand", verbose=False)
    if port and server.get_port() != port:
        server.stop()
        raise ConfigError(f"--port {port}: in use (another process took it); pick another")
    server.gui.configure_theme(control_width="large", dark_mode=False)
    url = f"http://{'localhost' if host in ('0.0.0.0', '127.0.0.1') else host}:{server.get_port()}/"
    app = LogReplayApp(_Station(server, url), log, review)
    h = app.handles
    gui, scene = server.gui, server.scene
    head = (
        f"**{escape(log.path.name)}**: {escape(review.format_name)}, "
        f"{escape(review.vehicle or 'vehicle unknown')}, {review.duration_s:.1f} s, "
        + ("flight" if review.flight else f"**no flight** ({escape(review.no_flight_reason)})")
        + f"; height: {escape(review.height_source or 'none')}"
    )
    gui.add_markdown(head)
    with gui.add_folder("Map", expand_by_default=True):
        h["map2d"] = map2d = Map2DPanel(server)
    with gui.add_folder("Pipeline", expand_by_default=True):
        h["no_camera"] = gui.add_markdown(f"*{NO_CAMERA}*")
    with gui.add_folder("Timeline", expand_by_default=True):
        h["t"] = gui.add_slider("t (s)", 0.0, max(review.duration_s, 0.1), 0.1, 0.0)
        h["play"] = gui.add_button("Play / pause")
        h["now"] = gui.add_markdown("")
        h["band"] = gui.add_html(_timeline_svg(log, review))
    if log.has_position:
        seg, col = _track_segments(log, review)
        h["track"] = scene.add_line_segments("/track", seg, col, thickness=2.0,
                                             thickness_units="screen")  # fmt: skip
        for i, td in enumerate(review.touchdowns):
            if td["x_m"] is not None:
                z = float(np.interp(td["t_s"], log.pose_t_s, log.xyz_m[:, 2]))
                scene.add_icosphere(f"/touchdowns/{i}", radius=0.5, color=(207, 34, 46),
                                    position=(td["x_m"], td["y_m"], z))  # fmt: skip
        h["vehicle"] = scene.add_frame("/vehicle", axes_length=2.0, axes_radius=0.1)
        vh = np.hypot(log.vel_mps[:, 0], log.vel_mps[:, 1])
        with gui.add_folder("Plots", expand_by_default=True):
            gui.add_uplot(
                data=(log.pose_t_s, log.vel_mps[:, 2], vh),
                series=(
                    {"label": "t s"},
                    {"label": "vertical m/s", "stroke": "#1f6feb", "width": 1},
                    {"label": "horizontal m/s", "stroke": "#2da44e", "width": 1},
                ),
                title="speed (m/s)",
                aspect=2.0,
            )
    if log.height_t_s.size:
        with gui.add_folder("Height", expand_by_default=False):
            gui.add_uplot(
                data=(log.height_t_s, log.height_m),
                series=({"label": "t s"}, {"label": "height m", "stroke": "#111", "width": 1}),
                title=f"height ({review.height_source})",
                aspect=2.0,
            )
    rows = [(m["t_s"], "mode", m["mode"]) for m in review.modes]
    rows += [(d["t_s"], "touchdown", d["source"]) for d in review.touchdowns]
    rows += [(f["t_s"], f["kind"], f["text"]) for f in review.failsafes]
    rows += [(m["t_s"], m["severity"], m["text"]) for m in review.messages]
    rows += [(g["t_s"], f"link gap {g['kind']}", f"{g['duration_s']} s") for g in review.link_gaps]
    rows.sort(key=lambda r: r[0] or 0.0)
    with gui.add_folder("Events", expand_by_default=True):
        h["events"] = gui.add_html(
            "<table style='font-size:12px'>"
            + "".join(
                f"<tr><td>{t:.2f}</td><td>{escape(k)}</td><td>{escape(str(x))}</td></tr>"
                for t, k, x in rows[:300]
            )
            + "</table>"
        )

    # the 2D map: the whole track in its mode colours, the touchdowns, the vehicle at t
    track_xy = log.xyz_m[:, :2] if log.has_position else np.zeros((0, 2))
    seg_rgb = _track_segments(log, review)[1][:, 0] if len(track_xy) >= 2 else None
    tds = [(td["x_m"], td["y_m"]) for td in review.touchdowns if td["x_m"] is not None]
    td_xy = np.asarray(tds, dtype=np.float64).reshape(-1, 2)
    now_t = [0.0]

    def draw_map(t_s: float) -> None:
        xy: tuple[float, float] | None = None
        yaw = float("nan")
        if log.has_position:
            p = log.position_at(t_s)
            if p is not None:
                xy = (float(p[0]), float(p[1]))
            i = int(np.clip(np.searchsorted(log.pose_t_s, t_s), 0, log.pose_t_s.size - 1))
            q = log.quat_wxyz[i] if log.quat_wxyz.size else np.full(4, np.nan)
            if np.all(np.isfinite(q)):
                yaw = yaw_from_rot(rot_from_quat(*(float(v) for v in q)))
        m = render_track2d(
            track_xy,
            seg_rgb,
            xy,
            yaw,
            orientation=map2d.up,
            size_px=map2d.size_px,
            touchdowns_xy_m=td_xy,
        )
        map2d.last_map = m
        map2d.publish(m.rgb)

    map2d.on_orientation = lambda: draw_map(now_t[0])

    def show(t_s: float) -> None:
        now_t[0] = t_s
        draw_map(t_s)
        mode = _mode_at(review, t_s)
        hh = log.height_at(t_s)
        h["now"].content = f"mode **{mode or '-'}**, height {hh:.1f} m" if hh == hh else mode
        if log.has_position and "vehicle" in h:
            p = log.position_at(t_s)
            if p is not None:
                h["vehicle"].position = tuple(float(v) for v in p)
                i = int(np.clip(np.searchsorted(log.pose_t_s, t_s), 0, log.pose_t_s.size - 1))
                q = log.quat_wxyz[i]
                if np.all(np.isfinite(q)):
                    h["vehicle"].wxyz = tuple(float(v) for v in q)

    playing = threading.Event()

    @h["t"].on_update
    def _(_ev: Any) -> None:
        show(float(h["t"].value))

    @h["play"].on_click
    def _(_ev: Any) -> None:
        if playing.is_set():
            playing.clear()
        else:
            playing.set()

    def run() -> None:
        while not app._stop.wait(0.1):
            if playing.is_set():
                t = float(h["t"].value) + 0.1 * speed
                if t >= review.duration_s:
                    t = review.duration_s
                    playing.clear()
                h["t"].value = t

    threading.Thread(target=run, name="log-replay", daemon=True).start()
    show(0.0)
    return app
