"""MAVLink telemetry logs (`.tlog`) -> `AutopilotLog`, read with pymavlink's `mavlogfile`.

A tlog is what a ground station received: 8-byte big-endian UNIX microseconds before each
MAVLink 1 or 2 frame (QGroundControl, Mission Planner, MAVProxy, `safeland live --record`).
Only the vehicle's own messages count (the first autopilot HEARTBEAT's system; other ground
stations are ignored). Pose: LOCAL_POSITION_NED (NED -> ENU) with ATTITUDE_QUATERNION or
ATTITUDE. Height: down-facing DISTANCE_SENSOR within its range (rangefinder), else
ALTITUDE.bottom_clearance or TERRAIN_REPORT.current_height (terrain), else height above home
(GLOBAL_POSITION_INT.relative_alt, else -z). Modes and arming from HEARTBEAT (pymavlink's mode
maps), land state from EXTENDED_SYS_STATE, else STATUSTEXT "Land complete"; STATUSTEXT with
severity; bad CRCs counted and skipped. t_s = 0 is the first record's timestamp.
"""

from __future__ import annotations

import contextlib
import math
import os
import struct
import threading
import time
from pathlib import Path
from typing import Any

from safeland.core.errors import RecordingError, one_line
from safeland.recording.autopilot_log import SEVERITY_NAMES, AutopilotLog, LogBuilder
from safeland.recording.ned import quat_enu_flu_from_euler_ned, quat_enu_flu_from_ned_frd

__all__ = ["TELEMETRY_TYPES", "TlogWriter", "open_tlog", "read_tlog"]

#: what the live station counts as telemetry (the same set as `safeland.mavlink.telemetry`)
TELEMETRY_TYPES = frozenset(
    {
        "LOCAL_POSITION_NED",
        "ATTITUDE_QUATERNION",
        "ATTITUDE",
        "DISTANCE_SENSOR",
        "ALTITUDE",
        "TERRAIN_REPORT",
        "EXTENDED_SYS_STATE",
    }
)
_MAV_TYPE_GCS = 6
_MAV_AUTOPILOT_INVALID = 8
_MAV_AUTOPILOT_PX4 = 12
_ARMED_FLAG = 128
_SENSOR_ROTATION_PITCH_270 = 25  # down-facing
_LANDED = {1: "on_ground", 2: "in_air", 3: "takeoff", 4: "landing"}
_MAV_STATE = {5: "CRITICAL", 6: "EMERGENCY"}


class TlogWriter:
    """Writes received MAVLink frames as a tlog (QGroundControl's format: 8-byte big-endian UNIX
    microseconds before each frame), flushed to the OS every `flush_s` or `flush_bytes`, so a
    crash loses at most the last chunk. `write(frame, stamp_ns)` is a `MavlinkLink` raw hook.

    Raises:
        RecordingError: the file cannot be created.
    """

    def __init__(
        self, path: str | Path, *, flush_s: float = 0.5, flush_bytes: int = 64 * 1024
    ) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as err:
            raise RecordingError(f"{self.path}: cannot write ({err.strerror or err})") from err
        self._lock = threading.Lock()
        self._pending = 0
        self._last_flush = time.monotonic()
        self._flush_s = flush_s
        self._flush_bytes = flush_bytes
        self.frames = 0
        self.closed = False

    def write(self, frame: bytes, stamp_ns: int) -> None:
        """One frame with its receive time (UNIX ns)."""
        if not frame:
            return
        with self._lock:
            if self.closed:
                return
            self._f.write(struct.pack(">Q", stamp_ns // 1000) + frame)
            self.frames += 1
            self._pending += 8 + len(frame)
            now = time.monotonic()
            if self._pending >= self._flush_bytes or now - self._last_flush >= self._flush_s:
                self._f.flush()
                self._pending = 0
                self._last_flush = now

    def close(self) -> None:
        """Flush, fsync and close (idempotent)."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            self._f.flush()
            with contextlib.suppress(OSError):
                os.fsync(self._f.fileno())
            self._f.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_tlog(path: str | Path) -> Any:
    """A pymavlink `mavlogfile` on a tlog whose parser reads MAVLink 1 and 2 (v2.0 dialect)."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega

    conn = mavutil.mavlogfile(str(path), robust_parsing=True)
    mav = ardupilotmega.MAVLink(conn, srcSystem=255, srcComponent=0)
    mav.robust_parsing = True
    conn.mav = mav
    conn.first_byte = False  # no auto-switching (it mutates os.environ)
    return conn


def _vehicle_name(hb: Any) -> str:
    from pymavlink import mavutil

    ap = mavutil.mavlink.enums["MAV_AUTOPILOT"].get(hb.autopilot)
    ty = mavutil.mavlink.enums["MAV_TYPE"].get(hb.type)
    parts = [
        (ap.name if ap else f"autopilot {hb.autopilot}").replace("MAV_AUTOPILOT_", ""),
        (ty.name if ty else f"type {hb.type}").replace("MAV_TYPE_", "").lower(),
    ]
    return " ".join(parts)


def read_tlog(path: str | Path) -> AutopilotLog:
    """Read a tlog with pymavlink.

    Raises:
        RecordingError: pymavlink cannot open the file (one line).
    """
    from pymavlink import mavutil

    p = Path(path)
    try:
        conn = open_tlog(p)
    except Exception as err:
        raise RecordingError(f"{p}: MAVLink tlog unreadable ({one_line(err)})") from err
    b = LogBuilder(p, "tlog", "MAVLink telemetry log")
    log = b.log
    stamps: list[float] = []
    counts: dict[str, int] = {}
    sysid: int | None = None
    last_mode: str | None = None
    last_armed: bool | None = None
    last_landed: int | None = None
    last_state: int | None = None
    pos_home: list[tuple[float, float]] = []
    local_home: list[tuple[float, float]] = []
    quat: list[tuple[float, ...]] = []
    euler: list[tuple[float, ...]] = []
    bad = 0
    firmware = ""
    try:
        while True:
            try:
                m = conn.recv_msg()
            except Exception as err:  # pymavlink raises on some garbage: count and go on
                bad += 1
                if bad > 100_000:
                    log.problems.append(f"{p.name}: reading stopped ({err})")
                    break
                continue
            if m is None:
                if conn.f.tell() >= conn.filesize:
                    break
                continue
            mt = m.get_type()
            t = float(getattr(m, "_timestamp", math.nan))
            if mt == "BAD_DATA":
                reason = str(getattr(m, "reason", ""))
                if "crc" in reason.lower() or "invalid" in reason.lower():
                    bad += 1
                continue
            counts[mt] = counts.get(mt, 0) + 1
            stamps.append(t)
            if mt == "HEARTBEAT":
                if m.type == _MAV_TYPE_GCS or m.autopilot == _MAV_AUTOPILOT_INVALID:
                    continue
                if sysid is None:
                    sysid = m.get_srcSystem()
                    log.autopilot = "px4" if m.autopilot == _MAV_AUTOPILOT_PX4 else "ardupilot"
                    log.vehicle = _vehicle_name(m)
                if m.get_srcSystem() != sysid or m.get_srcComponent() != 1:
                    continue
                b.heartbeats.append(t)
                mode = mavutil.mode_string_v10(m)
                if mode != last_mode:
                    b.modes.append((t, str(mode)))
                    last_mode = mode
                armed = bool(m.base_mode & _ARMED_FLAG)
                if armed != last_armed:
                    b.arming.append((t, armed))
                    last_armed = armed
                if m.system_status != last_state:
                    if m.system_status in _MAV_STATE:
                        b.failsafes.append(
                            (t, "system_status", f"MAV_STATE_{_MAV_STATE[m.system_status]}", False)
                        )
                    elif last_state in _MAV_STATE:
                        b.failsafes.append((t, "system_status", "system status normal", True))
                    last_state = m.system_status
                continue
            if sysid is not None and m.get_srcSystem() != sysid:
                continue  # another system on the link
            if mt in TELEMETRY_TYPES:
                b.telemetry.append(t)
            if mt == "LOCAL_POSITION_NED":
                b.pose.append((t, m.y, m.x, -m.z))
                b.vel.append((t, m.vy, m.vx, -m.vz))
                local_home.append((t, -m.z))
            elif mt == "ATTITUDE_QUATERNION":
                quat.append((t, m.q1, m.q2, m.q3, m.q4))
            elif mt == "ATTITUDE":
                euler.append((t, m.roll, m.pitch, m.yaw))
            elif mt == "GLOBAL_POSITION_INT":
                pos_home.append((t, m.relative_alt / 1000.0))
            elif mt == "DISTANCE_SENSOR":
                d = m.current_distance / 100.0
                if (
                    m.orientation == _SENSOR_ROTATION_PITCH_270
                    and m.min_distance <= m.current_distance <= m.max_distance
                ):
                    b.h_range.append((t, d))
            elif mt == "ALTITUDE":
                if math.isfinite(m.bottom_clearance) and m.bottom_clearance >= 0:
                    b.h_terrain.append((t, float(m.bottom_clearance)))
            elif mt == "TERRAIN_REPORT":
                if m.spacing != 0 and math.isfinite(m.current_height):
                    b.h_terrain.append((t, float(m.current_height)))
            elif mt == "EXTENDED_SYS_STATE":
                ls = int(m.landed_state)
                if ls != last_landed:
                    if ls == 1 and last_landed in (2, 4):
                        b.land.append((t, "touchdown", "EXTENDED_SYS_STATE"))
                    elif ls in (2, 3) and last_landed == 1:
                        b.land.append((t, "takeoff", "EXTENDED_SYS_STATE"))
                    last_landed = ls
            elif mt == "STATUSTEXT":
                txt = str(m.text).rstrip("\x00")
                sev = SEVERITY_NAMES[min(int(m.severity), 7)]
                b.messages.append((t, sev, txt))
                low = txt.lower()
                if not firmware and any(k in txt for k in ("Copter", "Plane", "Rover", "PX4")):
                    firmware = txt
                if "failsafe" in low:
                    b.failsafes.append((t, "failsafe", txt, "clear" in low or "off" in low))
                if low.startswith("land complete") or low == "landed":
                    b.land.append((t, "touchdown_text", "STATUSTEXT"))
            elif mt in ("CAMERA_FEEDBACK", "CAMERA_IMAGE_CAPTURED"):
                b.triggers.append(t)
            elif mt == "RADIO_STATUS":
                b.radio.append((t, float(m.rssi), float(m.remrssi), float(m.rxerrors)))
    finally:
        conn.close()
    log.counts = counts
    log.bad_packets = bad
    if bad:
        log.problems.append(f"{p.name}: {bad} frame(s) with a bad CRC or undecodable, skipped")
    if firmware:
        log.vehicle = f"{log.vehicle} ({firmware})" if log.vehicle else firmware
    if sysid is None:
        log.problems.append("no autopilot HEARTBEAT: modes and arming unknown")
    finite = [s for s in stamps if math.isfinite(s)]
    b.t0 = finite[0] if finite else None
    import numpy as np

    b.all_t.append(np.asarray(finite, dtype=np.float64))
    if b.t0 is not None:
        log.start_unix_s = b.t0
    # touchdowns: the land detector when it reported, else the "Land complete" text
    if not any(k == "touchdown" for _, k, _ in b.land):
        b.land = [(t, "touchdown" if k == "touchdown_text" else k, s) for t, k, s in b.land]
    else:
        b.land = [x for x in b.land if x[1] != "touchdown_text"]
    if quat:
        a = np.asarray(quat, dtype=np.float64)
        q = quat_enu_flu_from_ned_frd(a[:, 1:5])
        b.att.extend(zip(a[:, 0].tolist(), *(q[:, k].tolist() for k in range(4))))
    elif euler:
        a = np.asarray(euler, dtype=np.float64)
        q = quat_enu_flu_from_euler_ned(a[:, 1], a[:, 2], a[:, 3])
        b.att.extend(zip(a[:, 0].tolist(), *(q[:, k].tolist() for k in range(4))))
    b.h_home = pos_home or local_home
    if not b.pose:
        log.problems.append("no LOCAL_POSITION_NED from the vehicle: no position")
    return b.build()
