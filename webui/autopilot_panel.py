"""`safeland replay FLIGHT --autopilot-log LOG`: the autopilot's view beside the pipeline's.

The log is put on the recording's timeline by `safeland.analysis.align.align_flight`, the rule
`report --autopilot-log` uses (the shared UNIX clock, else cross-correlating height and vertical
speed; a flat peak is refused). The panel shows, on one time axis with a cursor at the replay's
time, the pipeline's phases and interventions over the recording's height and the autopilot's
modes and events over the log's height; beside it the autopilot's mode, arming and last event at
that time, and one table of the autopilot's events (modes, offboard exits, arming, land
detection, failsafes, messages) and the pipeline's interventions, in flight time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from html import escape
from pathlib import Path
from typing import Any

import viser

from safeland.analysis import svg
from safeland.analysis.align import Alignment, align_flight, autopilot_events
from safeland.analysis.flight_report import PHASE_COLORS
from safeland.core.config import SafelandConfig
from safeland.recording.autopilot_log import AutopilotLog, read_autopilot_log
from safeland.recording.reader import open_flight
from webui.snapshot import Snapshot

__all__ = ["AutopilotPanel", "AutopilotView", "PipelineTrack"]

_PALETTE = (
    "#1f6feb", "#2da44e", "#d4a72c", "#8250df", "#cf222e",
    "#fb8500", "#bf3989", "#0a8f8f", "#6e7781", "#953800",
)  # fmt: skip
#: autopilot event kinds drawn as markers on its band (the table lists every kind)
_MARKED = {
    "offboard_exit": "#cf222e",
    "offboard_lost": "#cf222e",
    "failsafe": "#fb8500",
    "touchdown": "#24292f",
    "maybe_landed": "#6e7781",
    "ground_contact": "#6e7781",
    "armed": "#2da44e",
    "disarmed": "#6e7781",
}
_WIDTH, _HEIGHT = 420, 150


@dataclass(frozen=True)
class AutopilotView:
    """An autopilot log on a recording's timeline (t_flight_s = t_log_s + offset_s).

    Attributes:
        log: the log as read.
        alignment: how it was aligned (offset, method, peak, sharpness).
        events: `autopilot_events` in flight time (t_s), sorted.
        modes: (t0_s, t1_s, mode) spans in flight time, the last one to the log's end.
    """

    log: AutopilotLog
    alignment: Alignment
    events: tuple[dict[str, Any], ...]
    modes: tuple[tuple[float, float, str], ...]

    @classmethod
    def load(
        cls,
        flight_path: str | Path,
        log_path: str | Path,
        config: SafelandConfig | None = None,
    ) -> AutopilotView:
        """Read the log and align it with the recording.

        Raises:
            RecordingError: the log or the recording cannot be read; SafelandError: no shared
                clock and a flat correlation peak (one line each).
        """
        log = read_autopilot_log(log_path)
        with open_flight(flight_path, config=config, require=()) as flight:
            al = align_flight(flight, log)
        events = tuple(autopilot_events(log, al.offset_s))
        spans = []
        for i, m in enumerate(log.modes):
            t1 = log.modes[i + 1].t_s if i + 1 < len(log.modes) else log.duration_s
            spans.append((m.t_s + al.offset_s, t1 + al.offset_s, m.mode))
        return cls(log, al, events, tuple(spans))

    @property
    def start_s(self) -> float:
        """The log's first record in flight time."""
        return self.alignment.offset_s

    @property
    def end_s(self) -> float:
        """The log's last sample in flight time."""
        return self.alignment.offset_s + self.log.duration_s

    def mode_at(self, t_s: float) -> str:
        """The autopilot's mode at flight time t ("" outside the log or before its first mode)."""
        if not self.start_s <= t_s <= self.end_s:
            return ""
        mode = ""
        for t0, _t1, m in self.modes:
            if t0 <= t_s:
                mode = m
        return mode

    def armed_at(self, t_s: float) -> bool | None:
        """Armed at flight time t (None outside the log)."""
        if not self.start_s <= t_s <= self.end_s:
            return None
        t_log = t_s - self.alignment.offset_s
        return any(a.t0_s <= t_log <= a.t1_s for a in self.log.armed)

    def last_event(self, t_s: float) -> dict[str, Any] | None:
        """The latest autopilot event at or before flight time t."""
        last = None
        for e in self.events:
            if e["t_s"] > t_s:
                break
            last = e
        return last

    def mode_colors(self) -> dict[str, str]:
        """Mode -> colour, in order of first appearance."""
        out: dict[str, str] = {}
        for _, _, m in self.modes:
            out.setdefault(m, _PALETTE[len(out) % len(_PALETTE)])
        return out


@dataclass(frozen=True)
class PipelineTrack:
    """What the panel draws of the pipeline: per-frame time, phase and height, interventions."""

    t_s: Sequence[float]
    phases: Sequence[str]
    height_m: Sequence[float]
    #: (t_s, kind, reason)
    interventions: Sequence[tuple[float, str, str]]

    def phase_spans(self) -> list[tuple[float, float, str]]:
        """(t0_s, t1_s, phase) runs of equal phase."""
        out: list[tuple[float, float, str]] = []
        for i, p in enumerate(self.phases):
            t = float(self.t_s[i])
            if out and out[-1][2] == p:
                out[-1] = (out[-1][0], t, p)
            else:
                if out:
                    out[-1] = (out[-1][0], t, out[-1][2])
                out.append((t, t, p))
        return out


def state_html(view: AutopilotView, t_s: float, phase: str) -> str:
    """The autopilot's state at flight time t, with the pipeline's phase beside it."""
    mode = view.mode_at(t_s)
    if t_s < view.start_s:
        where = f"before the log starts (at {view.start_s:.2f} s)"
    elif t_s > view.end_s:
        where = f"after the log ends (at {view.end_s:.2f} s)"
    else:
        armed = view.armed_at(t_s)
        where = f"mode <b>{escape(mode or 'unknown')}</b>, {'armed' if armed else 'disarmed'}"
    last = view.last_event(t_s)
    last_txt = (
        ""
        if last is None
        else f"<br>last: {last['t_s']:.2f} s {escape(last['kind'])}: {escape(last['text'][:60])}"
    )
    t_log = t_s - view.alignment.offset_s
    return (
        f"<div id='sl-autopilot' data-mode='{escape(mode)}' data-t='{t_s:.2f}' "
        f"style='font-size:13px'><b>autopilot</b> at t = {t_s:.2f} s (log t = {t_log:.2f} s): "
        f"{where} · pipeline: <b>{escape(phase)}</b>{last_txt}</div>"
    )


def timeline_svg(view: AutopilotView, track: PipelineTrack, t_s: float | None) -> str:
    """The pipeline's phases (top) and the autopilot's modes (below) on one time axis."""
    t_end = max(float(track.t_s[-1]) if len(track.t_s) else 0.0, 1e-3)
    x_range = (0.0, t_end)
    cursor = [] if t_s is None else [svg.Marker(t_s, "#111", "", dash=True)]
    phase_bands = [
        svg.Band(a, b, PHASE_COLORS.get(p, "#999"), p, 0.35) for a, b, p in track.phase_spans()
    ]
    used = list(dict.fromkeys(p for _, _, p in track.phase_spans()))
    top = svg.line_plot(
        [svg.Series(list(track.t_s), list(track.height_m), "#111", "height")],
        bands=phase_bands,
        markers=[svg.Marker(t, "#cf222e", k) for t, k, _ in track.interventions][:30] + cursor,
        x_range=x_range,
        legend=[(p, PHASE_COLORS.get(p, "#999")) for p in used],
        y_label="height (m)",
        title="pipeline: phases, interventions",
        width=_WIDTH,
        height=_HEIGHT,
    )
    colors = view.mode_colors()
    mode_bands = [svg.Band(a, b, colors[m], m, 0.35) for a, b, m in view.modes]
    log = view.log
    lt = (log.height_t_s + view.alignment.offset_s).tolist()
    series = [svg.Series(lt, log.height_above_home_m.tolist(), "#fb8500", "above home", 1.2)]
    marks = [
        svg.Marker(e["t_s"], _MARKED[e["kind"]], e["kind"].replace("_", " "))
        for e in view.events
        if e["kind"] in _MARKED
    ]
    bottom = svg.line_plot(
        series if lt else [svg.Series([0.0], [0.0])],
        bands=mode_bands,
        markers=marks[:30] + cursor,
        x_range=x_range,
        legend=list(colors.items()),
        x_label="flight time (s)",
        y_label="above home (m)",
        title=f"autopilot ({log.format_name}): modes, events",
        width=_WIDTH,
        height=_HEIGHT + 20,
    )
    fit = "<svg style='max-width:100%;height:auto' "  # the panel's width, not the plot's
    return f"<div id='sl-autopilot-timeline'>{(top + bottom).replace('<svg ', fit)}</div>"


def events_html(view: AutopilotView, track: PipelineTrack) -> str:
    """The autopilot's events and the pipeline's interventions, in flight time."""
    rows = [(e["t_s"], "autopilot", e["kind"], e["text"]) for e in view.events]
    rows += [(t, "pipeline", k, r) for t, k, r in track.interventions]
    rows.sort(key=lambda r: r[0])
    body = "".join(
        f"<tr><td>{t:.2f}</td><td>{src}</td><td>{escape(k)}</td><td>{escape(x[:80])}</td></tr>"
        for t, src, k, x in rows[:400]
    )
    return (
        "<table id='sl-autopilot-events' style='font-size:12px'>"
        f"<tr><th>t (s)</th><th>from</th><th>kind</th><th>text</th></tr>{body}</table>"
    )


class AutopilotPanel:
    """The "Autopilot log" folder of the replay page (server-scoped, shared by every browser)."""

    def __init__(self, server: viser.ViserServer, view: AutopilotView, track: PipelineTrack):
        self.view = view
        self.track = track
        gui = server.gui
        al = view.alignment
        log = view.log
        with gui.add_folder("Autopilot log", expand_by_default=True):
            self.head = gui.add_markdown(
                f"**{escape(log.path.name)}**: {escape(log.format_name)}, "
                f"{escape(log.vehicle or 'vehicle unknown')}; {escape(al.line())}"
            )
            self.state = gui.add_html(state_html(view, 0.0, ""))
            self.timeline = gui.add_html(timeline_svg(view, track, 0.0))
            self.events = gui.add_html(events_html(view, track))
        self._last_t: float | None = None

    def draw(self, s: Snapshot) -> None:
        """Move the cursor and the state to the snapshot's time (only when it changed)."""
        t = float(s.t_s)
        if t == self._last_t:
            return
        self._last_t = t
        self.state.content = state_html(self.view, t, s.phase.value)
        self.timeline.content = timeline_svg(self.view, self.track, t)
