"""One timeline for a camera recording and an autopilot log (`report` / `replay FLIGHT
--autopilot-log LOG`).

The offset maps log time to flight time: `t_flight_s = t_log_s + offset_s`, both in seconds from
their own starts. By the clock both carry when they share one (UNIX time: the recording's log
times and the log's UNIX start, overlapping); otherwise by cross-correlating the height and
vertical-speed tracks (each z-scored, 20 Hz, normalised by the overlap), with the peak's height
and its sharpness (peak minus the best value more than 2 s away) reported; a flat peak is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from html import escape
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from safeland.analysis import svg
from safeland.analysis.html import fmt, table
from safeland.analysis.streams import FlightStreams
from safeland.core.errors import SafelandError
from safeland.recording.autopilot_log import AutopilotLog
from safeland.recording.timesync import ncc, smooth, zscore

if TYPE_CHECKING:
    from safeland.recording.reader import Flight

__all__ = [
    "OFFBOARD_MODES",
    "Alignment",
    "align_flight",
    "align_log",
    "align_tracks",
    "autopilot_events",
    "autopilot_section_html",
]

FloatArray = npt.NDArray[np.float64]
#: a peak lower than this, or less than _MIN_SHARPNESS above the best value 2 s away, is refused
_MIN_PEAK = 0.5
_MIN_SHARPNESS = 0.05
_AWAY_S = 2.0
#: UNIX times (s) after 2001 count as a wall clock
_UNIX_MIN_S = 1e9
#: the modes in which a companion computer steers (PX4 offboard, ArduPilot guided): leaving one
#: while armed is where the pipeline lost control of the vehicle
OFFBOARD_MODES = frozenset({"OFFBOARD", "GUIDED", "GUIDED_NOGPS"})


@dataclass(frozen=True, slots=True)
class Alignment:
    """How the log was put on the flight's timeline.

    Attributes:
        offset_s: t_flight_s = t_log_s + offset_s.
        method: "clock" (shared UNIX time) or "height cross-correlation".
        peak: the normalised correlation at the peak (1 for "clock").
        sharpness: the peak minus the best correlation more than 2 s from it (NaN for "clock").
    """

    offset_s: float
    method: str
    peak: float = 1.0
    sharpness: float = math.nan

    def line(self) -> str:
        """One line for the terminal."""
        if self.method == "clock":
            return f"offset {self.offset_s:+.3f} s by the shared UNIX clock"
        return (
            f"offset {self.offset_s:+.3f} s by {self.method} "
            f"(peak {self.peak:.3f}, sharpness {self.sharpness:.3f})"
        )

    def to_json(self) -> dict[str, Any]:
        """Plain dict."""
        return {
            "offset_s": round(self.offset_s, 4),
            "method": self.method,
            "peak": round(self.peak, 4),
            "sharpness": None if math.isnan(self.sharpness) else round(self.sharpness, 4),
        }


def align_tracks(
    flight_t_s: FloatArray,
    flight_z_m: FloatArray,
    log_t_s: FloatArray,
    log_z_m: FloatArray,
    *,
    hz: float = 20.0,
    min_overlap_s: float = 5.0,
) -> Alignment:
    """The offset (t_flight = t_log + offset) maximising height + vertical-speed correlation.

    Raises:
        SafelandError: a track too short, or a flat peak (the tracks do not overlap or lack
            the height changes to align them by).
    """
    ft, fz = np.asarray(flight_t_s, float), np.asarray(flight_z_m, float)
    lt, lz = np.asarray(log_t_s, float), np.asarray(log_z_m, float)
    okf, okl = np.isfinite(ft) & np.isfinite(fz), np.isfinite(lt) & np.isfinite(lz)
    ft, fz, lt, lz = ft[okf], fz[okf], lt[okl], lz[okl]
    if ft.size < 4 or lt.size < 4:
        raise SafelandError("autopilot log alignment: a height track has fewer than 4 samples")
    dt = 1.0 / hz
    gf = np.arange(ft[0], ft[-1], dt)
    gl = np.arange(lt[0], lt[-1], dt)
    shorter = min(gf.size, gl.size)
    min_overlap = max(int(min_overlap_s * hz), shorter // 2)
    if shorter < int(min_overlap_s * hz):
        raise SafelandError(
            f"autopilot log alignment: under {min_overlap_s:g} s of height to align by"
        )
    hf, hl = np.interp(gf, ft, fz), np.interp(gl, lt, lz)
    if min(float(np.ptp(hf)), float(np.ptp(hl))) < 0.2:
        raise SafelandError(
            "autopilot log alignment: flat correlation peak (a height track changes by under "
            "0.2 m): the flight and the log share no clock and no height profile to align by"
        )
    k = max(1, int(round(0.5 * hz)))  # vertical speed over half a second
    vf = np.gradient(smooth(hf, k), dt)
    vl = np.gradient(smooth(hl, k), dt)
    ch = ncc(zscore(hf), zscore(hl), min_overlap)
    cv = ncc(zscore(vf), zscore(vl), min_overlap)
    c = 0.5 * (ch + cv)
    i = int(np.argmax(c))
    peak = float(c[i])
    if not math.isfinite(peak):
        raise SafelandError("autopilot log alignment: the tracks never overlap enough")
    frac = 0.0
    if 0 < i < c.size - 1 and math.isfinite(c[i - 1]) and math.isfinite(c[i + 1]):
        den = c[i - 1] - 2 * c[i] + c[i + 1]
        if den < 0:
            frac = float(0.5 * (c[i - 1] - c[i + 1]) / den)
    away = int(round(_AWAY_S * hz))
    rest = np.concatenate([c[: max(0, i - away)], c[i + away + 1 :]])
    rest = rest[np.isfinite(rest)]
    sharp = peak - float(rest.max()) if rest.size else peak
    lag = (i + frac) - (gl.size - 1)  # a[j + lag] with b[j]
    offset = float(gf[0] + lag * dt - gl[0])
    if peak < _MIN_PEAK or sharp < _MIN_SHARPNESS:
        raise SafelandError(
            f"autopilot log alignment: flat correlation peak (peak {peak:.2f}, "
            f"sharpness {sharp:.3f} at {offset:+.2f} s): the flight and the log share no "
            "clock and no height profile to align them by"
        )
    return Alignment(offset, "height cross-correlation", peak, sharp)


def align_log(streams: FlightStreams, log: AutopilotLog) -> Alignment:
    """Put `log` on the flight's timeline: the shared UNIX clock, else height correlation."""
    flight_start_s = streams.start_ns / 1e9
    flight_dur = (streams.end_ns - streams.start_ns) / 1e9
    if log.start_unix_s is not None and flight_start_s > _UNIX_MIN_S:
        offset = log.start_unix_s - flight_start_s
        if -log.duration_s <= offset <= flight_dur:  # the two spans overlap
            return Alignment(offset, "clock")
    ft = (streams.track_ns - streams.start_ns) / 1e9
    fz = streams.track_xyz_m[:, 2] if streams.track_xyz_m.size else np.zeros(0)
    if log.height_t_s.size:
        lt, lz = log.height_t_s, log.height_above_home_m
    else:
        lt, lz = log.pose_t_s, log.xyz_m[:, 2] if log.xyz_m.size else np.zeros(0)
    return align_tracks(ft, fz, lt, lz)


def align_flight(flight: Flight, log: AutopilotLog) -> Alignment:
    """`align_log` on an open recording's pose track and span: the same inputs `report` gives
    it (`load_flight_streams` takes both from the flight), so `replay` finds the same offset."""
    track = flight.pose_track
    streams = FlightStreams(
        name=flight.path.name,
        start_ns=int(flight.start_ns),
        end_ns=int(flight.end_ns),
        track_ns=np.asarray(track.stamps_ns, dtype=np.int64),
        track_xyz_m=np.asarray(track.xyz_m, dtype=np.float64).reshape(-1, 3),
    )
    return align_log(streams, log)


def _armed_at(log: AutopilotLog, t_s: float) -> bool:
    return any(a.t0_s <= t_s <= a.t1_s for a in log.armed)


def autopilot_events(log: AutopilotLog, offset_s: float) -> list[dict[str, Any]]:
    """The autopilot's view on the flight's timeline: modes, offboard exits (an offboard /
    guided mode left while armed; an "offboard ... lost" message), arming, land detection,
    failsafes and messages, sorted by flight time."""
    ev: list[dict[str, Any]] = []

    def add(t: float, kind: str, text: str) -> None:
        ev.append(
            {"t_s": round(t + offset_s, 3), "log_t_s": round(t, 3), "kind": kind, "text": text}
        )

    prev = ""
    for m in log.modes:
        add(m.t_s, "mode", m.mode)
        if prev in OFFBOARD_MODES and m.mode not in OFFBOARD_MODES and _armed_at(log, m.t_s):
            add(m.t_s, "offboard_exit", f"left {prev} for {m.mode} while armed")
        prev = m.mode
    for a in log.armed:
        add(a.t0_s, "armed", "armed")
        if a.t1_s < log.duration_s:
            add(a.t1_s, "disarmed", "disarmed")
    for e in log.land_events:
        add(e.t_s, e.kind, e.source)
    for f in log.failsafes:
        add(f.t_s, f.kind, f.text)
    for msg in log.messages:
        add(msg.t_s, f"message ({msg.severity})", msg.text)
        low = msg.text.lower()
        if "offboard" in low and ("lost" in low or "loss" in low):
            add(msg.t_s, "offboard_lost", msg.text)
    ev.sort(key=lambda d: d["t_s"])
    return ev


def autopilot_section_html(
    streams: FlightStreams, log: AutopilotLog, al: Alignment, events: list[dict[str, Any]]
) -> str:
    """The autopilot log's section of the flight report (height overlay and its events)."""
    ft = ((streams.track_ns - streams.start_ns) / 1e9).tolist()
    fz = streams.track_xyz_m[:, 2].tolist() if streams.track_xyz_m.size else []
    lt = (log.height_t_s + al.offset_s).tolist()
    lz = log.height_above_home_m.tolist()
    t_end = max((streams.end_ns - streams.start_ns) / 1e9, 1e-3)
    markers = [
        svg.Marker(e["t_s"], "#8250df", e["text"][:14])
        for e in events
        if e["kind"] in ("mode", "touchdown", "failsafe", "offboard_exit", "offboard_lost")
    ]
    plot = svg.line_plot(
        [
            svg.Series(ft, fz, "#111", "recording"),
            svg.Series(lt, lz, "#fb8500", "autopilot log (above home)", width=1.2),
        ],
        markers=markers[:30],
        x_range=(0.0, t_end),
        legend=[("recording height (m)", "#111"), ("autopilot log, above home (m)", "#fb8500")],
        x_label="time since start of recording (s)",
        y_label="height (m)",
        title="The autopilot's view on the recording's timeline",
        height=260,
    )
    rows = [[fmt(e["t_s"]), fmt(e["log_t_s"]), e["kind"], e["text"]] for e in events[:300]]
    return (
        f"<h2>Autopilot log: {escape(log.path.name)}</h2>"
        f"<p class='note'>{escape(log.format_name)} ({escape(log.vehicle or 'vehicle unknown')}); "
        f"{escape(al.line())}</p>"
        + plot
        + table(["flight t (s)", "log t (s)", "kind", "text"], rows, numeric=(0, 1))
    )
