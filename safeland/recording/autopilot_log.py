"""One typed model for autopilot and ground-station telemetry logs (ULog, DataFlash, tlog).

```python
log = read_autopilot_log("flight.ulg")      # chosen by content (sniff), never by extension
log.xyz_m, log.height_m, log.height_source, log.modes, log.armed, log.touchdowns
```

Every time is seconds from the log's start (`t_s`): the ULog header's timestamp, the first
timestamped record of a DataFlash log or a tlog. Poses are ENU / FLU (NED converted at the reader
with `safeland.core.geometry`). Height above ground names its source per sample: rangefinder
within its range, else terrain, else height above home ("not AGL").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from safeland.core.errors import RecordingError

__all__ = [
    "HEIGHT_HOME",
    "HEIGHT_RANGEFINDER",
    "HEIGHT_SOURCES",
    "HEIGHT_TERRAIN",
    "ArmedSpan",
    "AutopilotLog",
    "Failsafe",
    "LandEvent",
    "LogBuilder",
    "LogMessage",
    "ModeChange",
    "read_autopilot_log",
    "robust_end",
]

HEIGHT_RANGEFINDER = "rangefinder"
HEIGHT_TERRAIN = "terrain"
HEIGHT_HOME = "not AGL: height above home"
#: code -> name for `AutopilotLog.height_src`
HEIGHT_SOURCES = (HEIGHT_RANGEFINDER, HEIGHT_TERRAIN, HEIGHT_HOME)

#: MAV_SEVERITY names, 0..7 (ULog log levels use the same scale)
SEVERITY_NAMES = ("emergency", "alert", "critical", "error", "warning", "notice", "info", "debug")

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ModeChange:
    """The autopilot entered `mode` at `t_s`."""

    t_s: float
    mode: str


@dataclass(frozen=True, slots=True)
class ArmedSpan:
    """Armed from `t0_s` to `t1_s` (the log's end when it never disarmed)."""

    t0_s: float
    t1_s: float


@dataclass(frozen=True, slots=True)
class LandEvent:
    """A land-detector state or touchdown report.

    Attributes:
        kind: touchdown | maybe_landed | ground_contact | takeoff | disarm.
        source: what said so (vehicle_land_detected, EXTENDED_SYS_STATE, LAND_COMPLETE, ...).
    """

    t_s: float
    kind: str
    source: str


@dataclass(frozen=True, slots=True)
class Failsafe:
    """A failsafe or error the autopilot raised (`cleared` when it reported it resolved)."""

    t_s: float
    kind: str
    text: str
    cleared: bool = False


@dataclass(frozen=True, slots=True)
class LogMessage:
    """A text message the autopilot logged or sent, with its severity name."""

    t_s: float
    severity: str
    text: str


def robust_end(times: FloatArray, *, gap_s: float = 30.0, tail_fraction: float = 0.005) -> float:
    """The data's last time, ignoring a few stray samples far after the rest.

    A tail after a silence longer than `gap_s` that holds at most `tail_fraction` of the
    samples (and at most 10) is a stray timestamp, not data.
    """
    t = np.sort(np.asarray(times, dtype=np.float64))
    t = t[np.isfinite(t)]
    if t.size == 0:
        return math.nan
    n = t.size
    limit = max(1, min(10, int(tail_fraction * n)))
    lo = max(1, n - limit)
    big = np.flatnonzero(np.diff(t[lo - 1 :]) > gap_s)
    end = lo + int(big[0]) if big.size else n
    return float(t[end - 1])


@dataclass
class AutopilotLog:
    """A telemetry log mapped onto the flight model.

    Attributes:
        path: the file; format: ulog | dataflash | tlog; format_name: in words.
        vehicle: autopilot, firmware and airframe as far as the log says.
        autopilot: px4 | ardupilot | "".
        start_unix_s: UNIX time of t_s = 0 when the log carries it, else None.
        duration_s: from the start to the data's last sample (stray late stamps ignored).
        pose_t_s (N,), xyz_m (N, 3) ENU, quat_wxyz (N, 4) FLU -> ENU (NaN without attitude),
            vel_mps (N, 3) ENU velocity (NaN where the log gave none).
        height_t_s (M,), height_m (M,), height_src (M,) codes into HEIGHT_SOURCES.
        height_above_home_m: (M,) height above home on the same stamps (NaN when unknown).
        modes, armed, land_events, failsafes, messages: over time.
        camera_triggers_t_s: camera trigger / capture stamps.
        telemetry_t_s, heartbeat_t_s: vehicle telemetry / HEARTBEAT receive stamps (tlogs).
        dropouts: (t_s, duration_s) the logger itself lost (ULog).
        radio: (t_s, rssi, remrssi, rxerrors) from RADIO_STATUS / RAD.
        bad_packets: frames with a bad CRC or undecodable data; counts: records per type.
        problems: what was cut, missing or skipped, one line each.
    """

    path: Path
    format: str
    format_name: str
    vehicle: str = ""
    autopilot: str = ""
    start_unix_s: float | None = None
    duration_s: float = 0.0
    pose_t_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    xyz_m: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    quat_wxyz: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    vel_mps: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    height_t_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    height_m: FloatArray = field(default_factory=lambda: np.zeros(0))
    height_src: npt.NDArray[np.uint8] = field(default_factory=lambda: np.zeros(0, np.uint8))
    height_above_home_m: FloatArray = field(default_factory=lambda: np.zeros(0))
    modes: list[ModeChange] = field(default_factory=list)
    armed: list[ArmedSpan] = field(default_factory=list)
    land_events: list[LandEvent] = field(default_factory=list)
    failsafes: list[Failsafe] = field(default_factory=list)
    messages: list[LogMessage] = field(default_factory=list)
    camera_triggers_t_s: list[float] = field(default_factory=list)
    telemetry_t_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    heartbeat_t_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    dropouts: list[tuple[float, float]] = field(default_factory=list)
    radio: list[tuple[float, float, float, float]] = field(default_factory=list)
    bad_packets: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    @property
    def has_position(self) -> bool:
        """The log has at least two position samples."""
        return len(self.pose_t_s) >= 2

    @property
    def height_source(self) -> str:
        """The source of most height samples ("" without height)."""
        if self.height_src.size == 0:
            return ""
        n = np.bincount(self.height_src, minlength=len(HEIGHT_SOURCES))
        return HEIGHT_SOURCES[int(np.argmax(n))]

    def height_source_fractions(self) -> dict[str, float]:
        """Source name -> fraction of the height samples."""
        if self.height_src.size == 0:
            return {}
        n = np.bincount(self.height_src, minlength=len(HEIGHT_SOURCES))
        return {
            HEIGHT_SOURCES[i]: round(float(c) / self.height_src.size, 4)
            for i, c in enumerate(n)
            if c
        }

    @property
    def touchdowns(self) -> list[LandEvent]:
        """Touchdown events (land detector, LAND_COMPLETE, else disarm after flying)."""
        return [e for e in self.land_events if e.kind == "touchdown"]

    def height_at(self, t_s: float) -> float:
        """Height (its own source) interpolated at `t_s`; NaN outside the samples."""
        if self.height_t_s.size == 0 or not (self.height_t_s[0] <= t_s <= self.height_t_s[-1]):
            return math.nan
        return float(np.interp(t_s, self.height_t_s, self.height_m))

    def position_at(self, t_s: float) -> FloatArray | None:
        """ENU position interpolated at `t_s` (clamped to the ends), None without position."""
        if self.pose_t_s.size == 0:
            return None
        return np.array([np.interp(t_s, self.pose_t_s, self.xyz_m[:, k]) for k in range(3)])


def _sorted_unique(t: FloatArray, *arrays: FloatArray) -> tuple[FloatArray, ...]:
    """Sort by t, drop non-finite t and duplicates (first kept)."""
    t = np.asarray(t, dtype=np.float64)
    ok = np.isfinite(t)
    order = np.argsort(t[ok], kind="stable")
    t2 = t[ok][order]
    keep = np.ones(t2.size, bool)
    keep[1:] = np.diff(t2) > 0
    out = [t2[keep]]
    for a in arrays:
        out.append(np.asarray(a, dtype=np.float64)[ok][order][keep])
    return tuple(out)


class LogBuilder:
    """What a reader collects, in the log's own clock (seconds); `build()` makes the model.

    Readers append raw samples in any order; `build()` sorts, converts to `t_s` from `t0`,
    fuses the height sources and closes open armed spans at the data's end.
    """

    def __init__(self, path: Path, fmt: str, format_name: str) -> None:
        self.log = AutopilotLog(path=path, format=fmt, format_name=format_name)
        self.t0: float | None = None
        self.all_t: list[FloatArray] = []
        self.pose: list[tuple[float, float, float, float]] = []  # t, e, n, u
        self.vel: list[tuple[float, float, float, float]] = []  # t, ve, vn, vu
        self.att: list[tuple[float, float, float, float, float]] = []  # t, w, x, y, z (FLU->ENU)
        self.h_range: list[tuple[float, float]] = []
        self.h_terrain: list[tuple[float, float]] = []
        self.h_home: list[tuple[float, float]] = []
        self.modes: list[tuple[float, str]] = []
        self.arming: list[tuple[float, bool]] = []
        self.land: list[tuple[float, str, str]] = []
        self.failsafes: list[tuple[float, str, str, bool]] = []
        self.messages: list[tuple[float, str, str]] = []
        self.triggers: list[float] = []
        self.telemetry: list[float] = []
        self.heartbeats: list[float] = []
        self.dropouts: list[tuple[float, float]] = []
        self.radio: list[tuple[float, float, float, float]] = []

    # -- helpers for readers ------------------------------------------------------------------
    def add_pose_arrays(self, t: FloatArray, e: FloatArray, n: FloatArray, u: FloatArray) -> None:
        """Many ENU positions at once."""
        self.pose.extend(zip(t.tolist(), e.tolist(), n.tolist(), u.tolist()))

    def add_vel_arrays(self, t: FloatArray, e: FloatArray, n: FloatArray, u: FloatArray) -> None:
        """Many ENU velocities at once."""
        self.vel.extend(zip(t.tolist(), e.tolist(), n.tolist(), u.tolist()))

    # -- build --------------------------------------------------------------------------------
    def build(self) -> AutopilotLog:
        """The model, times from `t0` (the first timestamp seen when no reader set it)."""
        log = self.log
        all_t = np.concatenate(self.all_t) if self.all_t else np.zeros(0)
        all_t = all_t[np.isfinite(all_t)]
        if self.t0 is None:
            self.t0 = float(all_t.min()) if all_t.size else 0.0
        t0 = self.t0
        end = robust_end(all_t) if all_t.size else t0
        log.duration_s = max(0.0, float(end - t0)) if math.isfinite(end) else 0.0
        end_s = log.duration_s

        def rel(x: float) -> float:  # records a little before the start count as at it
            return max(0.0, round(float(x) - t0, 6))

        # pose (within the span: stray late samples dropped)
        if self.pose:
            p = np.asarray(self.pose, dtype=np.float64)
            p = p[np.all(np.isfinite(p), axis=1)]
            t, e, n, u = _sorted_unique(p[:, 0] - t0, p[:, 1], p[:, 2], p[:, 3])
            keep = t <= end_s + 1e-6
            log.pose_t_s = t[keep]
            log.xyz_m = np.stack([e[keep], n[keep], u[keep]], axis=1)
        nP = log.pose_t_s.size
        log.vel_mps = np.full((nP, 3), np.nan)
        if self.vel and nP:
            v = np.asarray(self.vel, dtype=np.float64)
            v = v[np.all(np.isfinite(v), axis=1)]
            if v.size:
                tv, ve, vn, vu = _sorted_unique(v[:, 0] - t0, v[:, 1], v[:, 2], v[:, 3])
                for k, comp in enumerate((ve, vn, vu)):
                    log.vel_mps[:, k] = np.interp(log.pose_t_s, tv, comp)
        elif nP >= 2:
            for k in range(3):
                log.vel_mps[:, k] = np.gradient(log.xyz_m[:, k], log.pose_t_s)
        log.quat_wxyz = np.full((nP, 4), np.nan)
        if self.att and nP:
            a = np.asarray(self.att, dtype=np.float64)
            a = a[np.all(np.isfinite(a), axis=1)]
            if a.size:
                ta, *q = _sorted_unique(a[:, 0] - t0, a[:, 1], a[:, 2], a[:, 3], a[:, 4])
                idx = np.clip(np.searchsorted(ta, log.pose_t_s), 0, ta.size - 1)
                log.quat_wxyz = np.stack([c[idx] for c in q], axis=1)
        self._fuse_height(t0, end_s)
        log.modes = []
        for tm, m in sorted(self.modes, key=lambda x: x[0]):
            if log.modes and log.modes[-1].mode == m:
                continue
            if rel(tm) <= end_s + 1e-6:
                log.modes.append(ModeChange(rel(tm), m))
        log.armed = []
        start: float | None = None
        for tm, armed in sorted(self.arming, key=lambda x: x[0]):
            ts = rel(tm)
            if ts > end_s + 1e-6:
                continue
            if armed and start is None:
                start = max(0.0, ts)
            elif not armed and start is not None:
                log.armed.append(ArmedSpan(start, ts))
                start = None
        if start is not None:
            log.armed.append(ArmedSpan(start, end_s))
        log.land_events = [
            LandEvent(rel(t), k, s)
            for t, k, s in sorted(self.land, key=lambda x: x[0])
            if rel(t) <= end_s + 1e-6
        ]
        log.failsafes = [
            Failsafe(rel(t), k, s, c)
            for t, k, s, c in sorted(self.failsafes, key=lambda x: x[0])
            if rel(t) <= end_s + 1e-6
        ]
        log.messages = [
            LogMessage(rel(t), sev, txt)
            for t, sev, txt in sorted(self.messages, key=lambda x: x[0])
            if rel(t) <= end_s + 1e-6
        ]
        log.camera_triggers_t_s = sorted(rel(t) for t in self.triggers)
        log.telemetry_t_s = np.sort(np.asarray(self.telemetry, dtype=np.float64) - t0)
        log.heartbeat_t_s = np.sort(np.asarray(self.heartbeats, dtype=np.float64) - t0)
        log.dropouts = [(rel(t), d) for t, d in self.dropouts if rel(t) <= end_s + 1e-6]
        log.radio = [(rel(t), a, b, c) for t, a, b, c in self.radio]
        self._disarm_touchdowns(end_s)
        if nP == 0:
            log.problems.append(
                "no position in this log: tracks, touchdown places and drift omitted"
            )
        return log

    def _disarm_touchdowns(self, end_s: float, *, climb_m: float = 1.0) -> None:
        """A disarm after the vehicle climbed `climb_m` is a touchdown when no detector said so."""
        log = self.log
        told = [e.t_s for e in log.land_events if e.kind == "touchdown"]
        added = False
        for span in log.armed:
            if span.t1_s >= end_s - 1e-6 and span.t1_s > span.t0_s:
                continue  # still armed at the end of the log
            if any(span.t0_s <= t <= span.t1_s + 2.0 for t in told):
                continue
            sel = (log.height_t_s >= span.t0_s) & (log.height_t_s <= span.t1_s)
            h = log.height_m[sel]
            if h.size and float(h.max() - h[: max(1, h.size // 20)].min()) >= climb_m:
                log.land_events.append(LandEvent(span.t1_s, "touchdown", "disarm"))
                added = True
        if added:
            log.land_events.sort(key=lambda e: e.t_s)

    def _fuse_height(self, t0: float, end_s: float) -> None:
        """Per sample: rangefinder within 0.3 s, else terrain within 1.5 s, else above home."""
        log = self.log

        def arr(xs: list[tuple[float, float]]) -> tuple[FloatArray, FloatArray]:
            if not xs:
                return np.zeros(0), np.zeros(0)
            a = np.asarray(xs, dtype=np.float64)
            a = a[np.all(np.isfinite(a), axis=1)]
            t, v = _sorted_unique(a[:, 0] - t0, a[:, 1])
            keep = t <= end_s + 1e-6
            return t[keep], v[keep]

        tr, vr = arr(self.h_range)
        tt, vt = arr(self.h_terrain)
        th, vh = arr(self.h_home)
        if th.size == 0 and log.pose_t_s.size:
            th, vh = log.pose_t_s, log.xyz_m[:, 2].copy()
        base = th if th.size else np.union1d(tr, tt)
        if base.size == 0:
            return
        h = np.full(base.size, np.nan)
        src = np.full(base.size, 2, np.uint8)
        home = np.interp(base, th, vh) if th.size else np.full(base.size, np.nan)
        h[:] = home

        def nearest(
            ts: FloatArray, vs: FloatArray, tol: float
        ) -> tuple[npt.NDArray[np.bool_], FloatArray]:
            if ts.size == 0:
                return np.zeros(base.size, bool), np.zeros(base.size)
            i = np.clip(np.searchsorted(ts, base), 1, max(ts.size - 1, 1))
            i0 = np.clip(i - 1, 0, ts.size - 1)
            i1 = np.clip(i, 0, ts.size - 1)
            j = np.where(np.abs(ts[i0] - base) <= np.abs(ts[i1] - base), i0, i1)
            return np.abs(ts[j] - base) <= tol, vs[j]

        ok_t, val_t = nearest(tt, vt, 1.5)
        h[ok_t] = val_t[ok_t]
        src[ok_t] = 1
        ok_r, val_r = nearest(tr, vr, 0.3)
        h[ok_r] = val_r[ok_r]
        src[ok_r] = 0
        good = np.isfinite(h)
        log.height_t_s = base[good]
        log.height_m = h[good]
        log.height_src = src[good]
        log.height_above_home_m = home[good]


def read_autopilot_log(path: str | Path) -> AutopilotLog:
    """Read a PX4 ULog, ArduPilot DataFlash or MAVLink tlog, chosen by content.

    Raises:
        RecordingError: missing, empty, or not a telemetry log (one line naming what it is).
    """
    from safeland.recording.sniff import not_a_recording_message, sniff

    p = Path(path)
    seen = sniff(p)
    if seen.kind == "missing":
        raise RecordingError(f"{p}: no such file or folder")
    if seen.kind == "ulog":
        from safeland.recording.ulog import read_ulog

        return read_ulog(p)
    if seen.kind in ("dataflash", "dataflash_text"):
        from safeland.recording.dataflash import read_dataflash

        return read_dataflash(p, text=seen.kind == "dataflash_text")
    if seen.kind == "tlog":
        from safeland.recording.tlog import read_tlog

        return read_tlog(p)
    if seen.kind == "empty":
        raise RecordingError(f"{p}: empty file, not a telemetry log")
    raise RecordingError(not_a_recording_message(p, seen))
