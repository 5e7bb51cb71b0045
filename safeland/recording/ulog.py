"""PX4 ULog (`.ulg`) -> `AutopilotLog`, read with pyulog (PX4's own parser).

Pose: `vehicle_local_position` (NED -> ENU) + `vehicle_attitude` (FRD -> NED quaternion ->
FLU -> ENU). Height: `distance_sensor` (down-facing, within its min / max) as rangefinder,
`dist_bottom` when valid as terrain, else height above home (`home_position.z`, else the local
origin). Modes and arming from `vehicle_status`, land detection from `vehicle_land_detected`,
failsafes from `vehicle_status` flags, messages from the logged (and tagged) messages, logger
dropouts as gaps. t_s = 0 is the ULog header's timestamp.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Any

import numpy as np

from safeland.core.errors import RecordingError, one_line
from safeland.recording.autopilot_log import SEVERITY_NAMES, AutopilotLog, LogBuilder
from safeland.recording.ned import enu_from_ned, quat_enu_flu_from_ned_frd

__all__ = ["PX4_NAV_STATES", "read_ulog"]

#: vehicle_status.nav_state -> mode name (pymavlink's PX4 names where it has one)
PX4_NAV_STATES = {
    0: "MANUAL",
    1: "ALTCTL",
    2: "POSCTL",
    3: "MISSION",
    4: "LOITER",
    5: "RTL",
    6: "RC_RECOVER",
    7: "RTGS",
    8: "LAND_ENG_FAIL",
    9: "LAND_GPS_FAIL",
    10: "ACRO",
    11: "UNUSED",
    12: "DESCEND",
    13: "TERMINATION",
    14: "OFFBOARD",
    15: "STABILIZED",
    16: "RATTITUDE",
    17: "TAKEOFF",
    18: "LAND",
    19: "FOLLOWME",
    20: "PRECLAND",
    21: "ORBIT",
    22: "VTOL_TAKEOFF",
}
_ARMING_STATE_ARMED = 2
_ROTATION_DOWNWARD_FACING = 25
_VEHICLE_TYPES = {1: "multicopter", 2: "fixed wing", 3: "rover"}


def _topic(u: Any, name: str) -> dict[str, np.ndarray] | None:
    """The first instance (multi_id 0) of a topic's data, or None."""
    best = None
    for d in u.data_list:
        if d.name == name and (best is None or d.multi_id < best.multi_id):
            best = d
    return None if best is None else best.data


def _edges(t: np.ndarray, flag: np.ndarray) -> list[tuple[float, bool]]:
    """(time, new value) at every change of a boolean series, the first sample included."""
    f = np.asarray(flag).astype(bool)
    if f.size == 0:
        return []
    idx = np.concatenate([[0], np.flatnonzero(f[1:] != f[:-1]) + 1])
    return [(float(t[i]), bool(f[i])) for i in idx]


def _severity(level: int) -> str:
    """A ULog log level (ASCII '0'..'7', or 0..7) as a MAV_SEVERITY name."""
    lvl = int(level) - 48 if int(level) >= 48 else int(level)
    return SEVERITY_NAMES[min(max(lvl, 0), 7)]


class _ReadBudgetError(Exception):
    """The parser read far more bytes than the file holds (it went back over the same bytes)."""


class _BoundedFile(io.FileIO):
    """A file that refuses to hand out more than `budget` bytes in all.

    pyulog seeks back over a record it finds corrupt; on a record whose stated size runs past
    the end of a cut file it seeks back further than it read and loops forever on the same
    bytes. A parse reads each byte a few times at most, so a budget of several times the file
    size bounds it without refusing a good log.
    """

    def __init__(self, path: Path, budget: int) -> None:
        super().__init__(path, "rb")
        self.left = budget

    def read(self, size: int | None = -1, /) -> bytes:
        data = super().read(size)
        self.left -= len(data) + 1  # + 1: an empty read at the end counts too
        if self.left < 0:
            raise _ReadBudgetError("the parser looped over the same bytes")
        return data


def read_ulog(path: str | Path) -> AutopilotLog:
    """Read a ULog with pyulog.

    Raises:
        RecordingError: pyulog cannot read even the header, or loops on a corrupt record
            (one line).
    """
    from pyulog import ULog

    p = Path(path)
    chatter = io.StringIO()
    try:
        size = p.stat().st_size
        with contextlib.redirect_stdout(chatter), _BoundedFile(p, 8 * size + (1 << 20)) as f:
            u = ULog(f)
    except _ReadBudgetError as err:
        raise RecordingError(f"{p}: PX4 ULog unreadable ({err}); a record is corrupt") from err
    except Exception as err:  # ULogException, struct errors on a cut header
        raise RecordingError(
            f"{p}: PX4 ULog unreadable ({one_line(err)}); the header is cut or corrupt"
        ) from err
    try:
        return _extract(u, p, chatter.getvalue())
    except KeyError as err:  # a corrupt format definition renamed a field the topic needs
        raise RecordingError(
            f"{p}: PX4 ULog unreadable (a topic lacks its field {one_line(err)}); "
            "a format definition is corrupt"
        ) from err


def _extract(u: Any, p: Path, chatter: str) -> AutopilotLog:
    """Modes, arming, poses, heights, land detection, messages of a parsed ULog."""
    b = LogBuilder(p, "ulog", "PX4 ULog")
    log = b.log
    log.autopilot = "px4"
    b.t0 = u.start_timestamp / 1e6
    info = u.msg_info_dict
    for d in u.data_list:
        ts = d.data.get("timestamp")
        if ts is not None and len(ts):
            tsf = ts.astype(np.float64) / 1e6
            b.all_t.append(tsf[ts > 0])
            key = d.name if d.multi_id == 0 else f"{d.name}[{d.multi_id}]"
            log.counts[key] = int(len(ts))
    if getattr(u, "file_corruption", False) or "corrupt" in chatter.lower():
        log.problems.append(f"{p.name}: corruption found by pyulog; the readable parts are kept")
    if not log.counts:
        log.problems.append(f"{p.name}: ULog without data records (header and definitions only)")

    status = _topic(u, "vehicle_status")
    vtype = ""
    if status is not None:
        t = status["timestamp"] / 1e6
        for ti, ns in zip(t, status["nav_state"]):
            b.modes.append((float(ti), PX4_NAV_STATES.get(int(ns), f"NAV_STATE_{int(ns)}")))
        b.arming.extend(_edges(t, status["arming_state"] == _ARMING_STATE_ARMED))
        for fld, kind in (
            ("failsafe", "failsafe"),
            ("rc_signal_lost", "rc_signal_lost"),
            ("data_link_lost", "data_link_lost"),
            ("engine_failure", "engine_failure"),
            ("mission_failure", "mission_failure"),
            ("geofence_violated", "geofence_violated"),
        ):
            if fld in status:
                for ti, on in _edges(t, status[fld]):
                    if on or any(f[1] == kind for f in b.failsafes):
                        b.failsafes.append(
                            (ti, kind, f"vehicle_status.{fld} {'set' if on else 'cleared'}", not on)
                        )
        vt = int(status["vehicle_type"][0]) if "vehicle_type" in status else 0
        vtype = _VEHICLE_TYPES.get(vt, "")
        if "is_vtol" in status and bool(status["is_vtol"][0]):
            vtype = "VTOL"
    else:
        log.problems.append("no vehicle_status: modes and arming unknown")
    log.vehicle = " ".join(
        x for x in (str(info.get("sys_name", "PX4")), str(info.get("ver_hw", "")), vtype) if x
    )
    if status is None:
        armed = _topic(u, "actuator_armed")
        if armed is not None:
            b.arming.extend(_edges(armed["timestamp"] / 1e6, armed["armed"]))

    lp = _topic(u, "vehicle_local_position")
    if lp is not None and len(lp["timestamp"]):
        t = lp["timestamp"] / 1e6
        ok = lp["xy_valid"].astype(bool) if "xy_valid" in lp else np.ones(len(t), bool)
        if not ok.any():
            log.problems.append(
                "vehicle_local_position never xy_valid (no GPS / position fix): "
                "positions are the estimator's dead reckoning"
            )
            ok[:] = True
        elif not ok.all():
            log.problems.append(f"{int((~ok).sum())} vehicle_local_position samples not xy_valid")
        ned = np.stack([lp["x"], lp["y"], lp["z"]], axis=1).astype(np.float64)
        enu = enu_from_ned(ned)
        b.add_pose_arrays(t[ok], enu[ok, 0], enu[ok, 1], enu[ok, 2])
        vned = np.stack([lp["vx"], lp["vy"], lp["vz"]], axis=1).astype(np.float64)
        venu = enu_from_ned(vned)
        b.add_vel_arrays(t, venu[:, 0], venu[:, 1], venu[:, 2])
        home_z = 0.0
        home = _topic(u, "home_position")
        if home is not None and len(home["timestamp"]) and "z" in home:
            home_z = float(home["z"][-1])
        b.h_home.extend(zip(t.tolist(), (-(lp["z"] - home_z)).astype(np.float64).tolist()))
        if "dist_bottom" in lp and "dist_bottom_valid" in lp:
            v = lp["dist_bottom_valid"].astype(bool)
            b.h_terrain.extend(zip(t[v].tolist(), lp["dist_bottom"][v].astype(float).tolist()))
    att = _topic(u, "vehicle_attitude")
    if att is not None and len(att["timestamp"]):
        q = np.stack([att[f"q[{i}]"] for i in range(4)], axis=1).astype(np.float64)
        qe = quat_enu_flu_from_ned_frd(q)
        ta = att["timestamp"] / 1e6
        b.att.extend(zip(ta.tolist(), *(qe[:, k].tolist() for k in range(4))))
    ds = _topic(u, "distance_sensor")
    if ds is not None and len(ds["timestamp"]):
        d = ds["current_distance"].astype(np.float64)
        ok = (d >= ds["min_distance"]) & (d <= ds["max_distance"])
        if "orientation" in ds:
            ok &= ds["orientation"] == _ROTATION_DOWNWARD_FACING
        if "signal_quality" in ds:
            ok &= ds["signal_quality"] != 0
        b.h_range.extend(zip((ds["timestamp"][ok] / 1e6).tolist(), d[ok].tolist()))

    ld = _topic(u, "vehicle_land_detected")
    if ld is not None and len(ld["timestamp"]):
        t = ld["timestamp"] / 1e6
        for ti, landed in _edges(t, ld["landed"])[1:]:
            b.land.append((ti, "touchdown" if landed else "takeoff", "vehicle_land_detected"))
        for fld in ("maybe_landed", "ground_contact"):
            if fld in ld:
                for ti, on in _edges(t, ld[fld])[1:]:
                    if on:
                        b.land.append((ti, fld, "vehicle_land_detected"))

    for m in u.logged_messages:
        b.messages.append((m.timestamp / 1e6, _severity(m.log_level), str(m.message)))
    for _tag, msgs in getattr(u, "logged_messages_tagged", {}).items():
        for m in msgs:
            b.messages.append((m.timestamp / 1e6, _severity(m.log_level), str(m.message)))
    ev = _topic(u, "event")
    if ev is not None and len(ev["timestamp"]):
        log.problems.append(
            f"{len(ev['timestamp'])} PX4 events not decoded (their text needs PX4's event metadata)"
        )
    for name in ("camera_capture", "camera_trigger"):
        cam = _topic(u, name)
        if cam is not None:
            b.triggers.extend((cam["timestamp"] / 1e6).tolist())
            break
    for dr in u.dropouts:
        b.dropouts.append((dr.timestamp / 1e6, dr.duration / 1e3))
    gps = _topic(u, "vehicle_gps_position") or _topic(u, "sensor_gps")
    if gps is not None and "time_utc_usec" in gps:
        ok = np.flatnonzero(gps["time_utc_usec"] > 0)
        if ok.size:
            i = int(ok[0])
            log.start_unix_s = float(
                gps["time_utc_usec"][i] / 1e6 - (gps["timestamp"][i] / 1e6 - b.t0)
            )
    if lp is None:
        log.problems.append("no vehicle_local_position: no position")
    return b.build()
