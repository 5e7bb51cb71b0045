"""GUI panels: phase and tree, camera with segmentation overlay, latencies, interventions,
timings and rates, event log, class legend. Pure `*_html` functions render; `Panels` updates the
handles only when their content changed (each update costs bandwidth for every client).
"""

from __future__ import annotations

import html
import math
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import viser

from safeland.core.classes import CLASS_NAMES, PALETTE_RGB, colorize
from safeland.core.decision import Phase
from webui.map_panel import Map2DPanel
from webui.snapshot import Snapshot

__all__ = [
    "Panels",
    "camera_overlay",
    "events_html",
    "interventions_html",
    "legend_html",
    "status_html",
    "timings_html",
]

PHASE_COLORS = {
    Phase.SEARCH: "#1c7ed6",
    Phase.APPROACH: "#1098ad",
    Phase.DESCEND: "#2f9e44",
    Phase.PAUSED: "#f08c00",
    Phase.ABORT_CLIMB: "#e03131",
    Phase.LANDING: "#5f3dc4",
    Phase.LANDED: "#2b8a3e",
    Phase.OPERATOR_HOLD: "#d6336c",
    Phase.FAILSAFE_HOLD: "#c92a2a",
}
_STATUS_COLORS = {"SUCCESS": "#2f9e44", "FAILURE": "#e03131", "RUNNING": "#1c7ed6"}
_TABLE = 'style="width:100%;border-collapse:collapse;font-size:0.8em"'


def status_html(s: Snapshot) -> str:
    """Phase banner, behaviour-tree node statuses and the latency stamp the tests read."""
    color = PHASE_COLORS.get(s.phase, "#495057")
    # the tree as compact chips, two per row: the node name coloured by its status
    chips = "".join(
        f'<span title="{st}" style="color:{_STATUS_COLORS.get(st, "#adb5bd")};'
        f'white-space:nowrap;overflow:hidden;text-overflow:ellipsis">'
        f"{'●' if st == 'RUNNING' else '○'} {html.escape(name)}</span>"
        for name, st in s.tree_status
    )
    legend = (
        '<div style="font-size:0.68em;color:#868e96">tree: '
        f'<span style="color:{_STATUS_COLORS["RUNNING"]}">running</span> · '
        f'<span style="color:{_STATUS_COLORS["SUCCESS"]}">success</span> · '
        f'<span style="color:{_STATUS_COLORS["FAILURE"]}">failure</span> · '
        '<span style="color:#adb5bd">not ticked</span></div>'
    )
    extra = ""
    if s.done:
        extra = f"<div>flight over: <b>{html.escape(str(s.outcome))}</b></div>"
    err = s.extra.get("error")
    if err:
        extra += f'<div style="color:#e03131">{html.escape(str(err))}</div>'
    return (
        f'<div id="sl-phase" data-phase="{s.phase.value}" style="font-size:1.35em;'
        f'font-weight:700;color:{color}">{s.phase.value}</div>'
        f'<div style="font-size:0.8em;color:#666">t = {s.t_s:6.1f} s · frame '
        f'<span id="sl-stamp" data-seq="{s.seq}" data-wall-ns="{s.wall_ns}">{s.seq}</span>'
        f"</div>{extra}{legend}"
        '<div style="display:grid;grid-template-columns:1fr 1fr;column-gap:6px;'
        f'font-size:0.72em">{chips}</div>'
    )


def interventions_html(s: Snapshot) -> str:
    """Interventions with their reasons and ground-truth response latency."""
    if not s.interventions:
        return '<div style="font-size:0.8em;color:#888">no interventions yet</div>'
    rows = "".join(
        f"<tr><td>{t:.1f} s</td><td><b>{html.escape(k)}</b></td><td>{html.escape(r)}</td>"
        f'<td style="text-align:right">{"" if lat is None else f"{lat:.0f} ms"}</td></tr>'
        for t, k, r, lat in reversed(s.interventions[-10:])
    )
    head = "<tr><th>t</th><th>kind</th><th>reason</th><th>latency</th></tr>"
    return f"<table {_TABLE}>{head}{rows}</table>"


def timings_html(s: Snapshot, draw_hz: float, clients: int) -> str:
    """Per-stage timings of this frame and the measured rates."""
    rows = "".join(
        f'<tr><td>{html.escape(k)}</td><td style="text-align:right">{v:.1f} ms</td></tr>'
        for k, v in s.timings_ms.items()
    )
    rates = "".join(
        f'<tr><td>{html.escape(k)} rate</td><td style="text-align:right">{v:.1f} Hz</td></tr>'
        for k, v in s.rates_hz.items()
    )
    return (
        f"<table {_TABLE}>{rows}{rates}"
        f'<tr><td>draw rate</td><td style="text-align:right">{draw_hz:.1f} Hz</td></tr>'
        f'<tr><td>browsers</td><td style="text-align:right">{clients}</td></tr></table>'
    )


def events_html(s: Snapshot, n: int = 14) -> str:
    """The newest `n` log lines, newest first."""
    if not s.log:
        return '<div style="font-size:0.8em;color:#888">no events yet</div>'
    lines = []
    for line in reversed(s.log[-n:]):
        wall = time.strftime("%H:%M:%S", time.localtime(line.wall_ns / 1e9))
        color = "#e03131" if line.kind in ("refused", "abort", "error", "unlock_failed") else "#333"
        lines.append(
            f'<div class="sl-log" data-kind="{html.escape(line.kind)}" style="color:{color}">'
            f"{wall} · {line.t_s:5.1f} s · {html.escape(line.text)}</div>"
        )
    return f'<div style="font-size:0.75em;font-family:monospace">{"".join(lines)}</div>'


def legend_html() -> str:
    """Class colours as swatches (the exact palette of the map)."""
    items = "".join(
        f'<span style="display:inline-block;margin:1px 6px 1px 0;white-space:nowrap">'
        f'<span style="display:inline-block;width:10px;height:10px;'
        f"background:rgb({int(rgb[0])},{int(rgb[1])},{int(rgb[2])});"
        f'border:1px solid #999;margin-right:3px"></span>{name}</span>'
        for name, rgb in zip(CLASS_NAMES, PALETTE_RGB)
    )
    rings = (
        '<div style="margin-top:4px">rings (r_safe): '
        '<b style="color:#d4a800">selected</b> · <b style="color:#888">candidate</b> · '
        '<b style="color:#00a0dd">history</b> · <b style="color:#e61e1e">rejected</b>; '
        "drone frustum, blue trajectory, orange setpoint, red people</div>"
    )
    return f'<div style="font-size:0.72em">{items}<span>unknown = transparent</span>{rings}</div>'


def camera_overlay(
    image_rgb: npt.NDArray[np.uint8] | None,
    seg_classes: npt.NDArray[np.uint8] | None,
    *,
    width_px: int = 320,
    alpha: float = 0.45,
) -> npt.NDArray[np.uint8] | None:
    """Camera image with the segmentation blended on top, resized to `width_px`."""
    if image_rgb is None and seg_classes is None:
        return None
    if image_rgb is None:
        assert seg_classes is not None
        base = colorize(seg_classes)
    else:
        base = image_rgb
    h, w = base.shape[:2]
    out_h = max(1, int(round(h * width_px / w)))
    img = cv2.resize(base, (width_px, out_h), interpolation=cv2.INTER_AREA)
    if seg_classes is not None and image_rgb is not None:
        seg = cv2.resize(colorize(seg_classes), (width_px, out_h), interpolation=cv2.INTER_NEAREST)
        img = cv2.addWeighted(img, 1.0 - alpha, seg, alpha, 0.0)
    return np.ascontiguousarray(img)


class _Html:
    """An html handle that is only sent when its content changes."""

    def __init__(self, gui: Any, content: str = "") -> None:
        self.handle = gui.add_html(content)
        self.content = content

    def set(self, content: str) -> None:
        if content != self.content:
            self.content = content
            self.handle.content = content


class Panels:
    """The right-hand panels (server-scoped, shared by every browser)."""

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        title: str,
        top: Callable[[], None] | None = None,
        camera_hz: float = 5.0,
    ) -> None:
        gui = server.gui
        self.server = server
        gui.add_markdown(f"**SafeLand** · {title}")
        if top is not None:  # controls above the live panels, so they do not move as those grow
            top()
        with gui.add_folder("Map", expand_by_default=True):
            #: the 2D operator map (an image, not WebGL) and each browser's "3D view" toggle
            self.map2d = Map2DPanel(server)
        with gui.add_folder("Status", expand_by_default=True):
            self.status = _Html(gui, '<div id="sl-phase" data-phase="">waiting for frames</div>')
        with gui.add_folder("Camera", expand_by_default=True):
            self.camera = gui.add_image(
                np.zeros((240, 320, 3), dtype=np.uint8), format="jpeg", jpeg_quality=70
            )
        with gui.add_folder("Latency", expand_by_default=False):
            self.latency_plot = gui.add_uplot(
                data=(np.zeros(0), np.zeros(0)),
                series=(
                    {"label": "intervention"},
                    {"label": "response ms", "stroke": "#e03131", "width": 2},
                ),
                title="response latency (ms)",
                aspect=2.0,
            )
            self.frame_plot = gui.add_uplot(
                data=(np.zeros(0), np.zeros(0)),
                series=({"label": "t s"}, {"label": "frame ms", "stroke": "#1c7ed6", "width": 1}),
                title="pipeline time per frame (ms)",
                aspect=2.0,
            )
            self.interventions = _Html(gui, interventions_html_empty())
        with gui.add_folder("Timings", expand_by_default=False):
            self.timings = _Html(gui)
        with gui.add_folder("Event log", expand_by_default=True):
            self.events = _Html(gui)
        with gui.add_folder("Legend", expand_by_default=False):
            gui.add_html(legend_html())
        self._frame_t: list[float] = []
        self._frame_ms: list[float] = []
        self._lat_n = -1
        #: the camera panel's rate: a new overlay at most this often (JPEG, ~25 kB each)
        self.camera_hz = camera_hz
        self._camera_t = -math.inf
        self._rgb_t = -math.inf

    def draw(
        self,
        s: Snapshot,
        *,
        heavy: bool,
        draw_hz: float,
        clients: int,
        force_camera: bool = False,
    ) -> None:
        """Fast panels every snapshot; the camera at `camera_hz`; plots and timings when
        `heavy`. `force_camera`: draw this snapshot's camera now (the last frame of a pause)."""
        self.status.set(status_html(s))
        self.map2d.draw(s)
        self.events.set(events_html(s))
        self.interventions.set(interventions_html(s))
        total = s.timings_ms.get("total")
        if total is not None:
            self._frame_t.append(s.t_s)
            self._frame_ms.append(total)
            if len(self._frame_t) > 300:
                del self._frame_t[:-300]
                del self._frame_ms[:-300]
        self._draw_camera(s, force=force_camera)
        if not heavy:
            return
        self.timings.set(timings_html(s, draw_hz, clients))
        if len(s.latencies_ms) != self._lat_n:
            self._lat_n = len(s.latencies_ms)
            n = len(s.latencies_ms)
            self.latency_plot.data = (
                np.arange(1, n + 1, dtype=np.float64),
                np.asarray(s.latencies_ms, dtype=np.float64),
            )
        if self._frame_t:
            self.frame_plot.data = (
                np.asarray(self._frame_t, dtype=np.float64),
                np.asarray(self._frame_ms, dtype=np.float64),
            )

    def _draw_camera(self, s: Snapshot, *, force: bool = False) -> None:
        """The overlay of the newest camera image, at most `camera_hz`. A snapshot without an
        image (the demo renders the camera only as often as this panel shows it) keeps the last
        overlay; with no image for a second the segmentation alone is shown."""
        now = time.monotonic()
        if s.image_rgb is not None:
            self._rgb_t = now
        elif s.seg_classes is None or now - self._rgb_t < 1.0:
            return
        if not force and now - self._camera_t < 0.75 / self.camera_hz:  # a late one not skipped
            return
        img = camera_overlay(s.image_rgb, s.seg_classes)
        if img is not None:
            self.camera.image = img
            self._camera_t = now

    def reset_series(self) -> None:
        """Forget the per-frame series (new landing, seek)."""
        self._frame_t.clear()
        self._frame_ms.clear()
        self._lat_n = -1


def interventions_html_empty() -> str:
    """Placeholder before the first frame."""
    return '<div style="font-size:0.8em;color:#888">no interventions yet</div>'
