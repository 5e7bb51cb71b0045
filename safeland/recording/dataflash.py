"""ArduPilot DataFlash (`.bin`, text `.log`) -> `AutopilotLog`, read with pymavlink's DFReader.

Pose: the EKF's position and velocity (XKF1 core 0, else NKF1, else EKF1; NED -> ENU) with ATT
attitude. Height: RFND (rangefinder, good status) within its range, else TERR.CHeight (terrain),
else height above home (POS.RelHomeAlt, else CTUN.Alt, else -PD). Modes from MODE records named
with pymavlink's mode maps for the vehicle the log names; arming from ARM, else EV
ARMED / DISARMED; LAND_COMPLETE events as touchdowns; ERR records as failsafes and errors; MSG
as messages. t_s = 0 is the first timestamped record; times are pymavlink's (GPS-based UNIX
time when the log has a GPS clock).
"""

from __future__ import annotations

import contextlib
import functools
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from safeland.core.errors import RecordingError, one_line
from safeland.recording.autopilot_log import AutopilotLog, LogBuilder
from safeland.recording.ned import enu_from_ned, quat_enu_flu_from_euler_ned

__all__ = ["ERR_SUBSYSTEMS", "read_dataflash"]

#: ArduPilot LogErrorSubsystem
ERR_SUBSYSTEMS = {
    1: "MAIN",
    2: "RADIO",
    3: "COMPASS",
    4: "OPTFLOW",
    5: "FAILSAFE_RADIO",
    6: "FAILSAFE_BATT",
    7: "FAILSAFE_GPS",
    8: "FAILSAFE_GCS",
    9: "FAILSAFE_FENCE",
    10: "FLIGHT_MODE",
    11: "GPS",
    12: "CRASH_CHECK",
    13: "FLIP",
    14: "AUTOTUNE",
    15: "PARACHUTES",
    16: "EKFCHECK",
    17: "FAILSAFE_EKFINAV",
    18: "BARO",
    19: "CPU",
    20: "FAILSAFE_ADSB",
    21: "TERRAIN",
    22: "NAVIGATION",
    23: "FAILSAFE_TERRAIN",
    24: "EKF_PRIMARY",
    25: "THRUST_LOSS_CHECK",
    26: "FAILSAFE_SENSORS",
    27: "FAILSAFE_LEAK",
    28: "PILOT_INPUT",
    29: "FAILSAFE_VIBE",
}
#: ArduPilot LogEvent ids used here
_EV_ARMED, _EV_DISARMED, _EV_LAND_MAYBE, _EV_LAND_COMPLETE, _EV_NOT_LANDED = 10, 11, 17, 18, 28
_TYPES = {
    "ATT", "XKF1", "NKF1", "EKF1", "CTUN", "POS", "RFND", "TERR", "MODE", "MSG", "EV", "ERR",
    "ARM", "CAM", "TRIG", "RAD", "STAT", "VER",
}  # fmt: skip
_RFND_GOOD = 4


def _first_stamp(r: Any) -> float | None:
    """pymavlink's timestamp of the first record carrying TimeUS / TimeMS."""
    while True:
        m = r.recv_msg()
        if m is None:
            return None
        names = m.get_fieldnames()
        if "TimeUS" in names or "TimeMS" in names:
            return float(m._timestamp)


class _BadFormatError(Exception):
    """A format definition (FMT) pymavlink would loop on."""


class _CheckedFormats(dict[Any, Any]):
    """DFReader's table of formats, refusing a record length under 3 bytes (the header): with
    one, DFReader steps back to the same record and reads it forever."""

    def __setitem__(self, key: Any, fmt: Any) -> None:
        if int(getattr(fmt, "len", 3)) < 3:
            name = str(getattr(fmt, "name", key))
            raise _BadFormatError(f"format {name!r} declares a record of {fmt.len} bytes")
        super().__setitem__(key, fmt)


@functools.cache
def _binary_reader() -> type:
    """DFReader_binary whose formats table is a `_CheckedFormats`."""
    from pymavlink import DFReader

    class Reader(DFReader.DFReader_binary):  # type: ignore[misc]
        @property
        def formats(self) -> _CheckedFormats:
            return self.__dict__["_checked_formats"]  # type: ignore[no-any-return]

        @formats.setter
        def formats(self, value: dict[Any, Any]) -> None:
            table = _CheckedFormats()
            for k, v in value.items():
                table[k] = v
            self.__dict__["_checked_formats"] = table

    return Reader


def read_dataflash(path: str | Path, *, text: bool = False) -> AutopilotLog:
    """Read a DataFlash log with DFReader (binary, or text with `text=True`).

    Raises:
        RecordingError: DFReader cannot open it at all (one line).
    """
    from pymavlink import DFReader, mavutil

    p = Path(path)
    chatter = io.StringIO()
    try:
        with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
            r = DFReader.DFReader_text(str(p)) if text else _binary_reader()(str(p))
            t0 = _first_stamp(r)
            r.rewind()
    except Exception as err:
        raise RecordingError(f"{p}: ArduPilot DataFlash log unreadable ({one_line(err)})") from err
    b = LogBuilder(p, "dataflash", "ArduPilot DataFlash")
    log = b.log
    log.autopilot = "ardupilot"
    b.t0 = t0
    stamps: list[float] = []
    ekf: dict[str, list[tuple[float, ...]]] = {"XKF1": [], "NKF1": [], "EKF1": []}
    att: list[tuple[float, float, float, float]] = []
    home: dict[str, list[tuple[float, float]]] = {"POS": [], "CTUN": []}
    mode_nums: list[tuple[float, int | str]] = []
    arm_records: list[tuple[float, bool]] = []
    ev_arming: list[tuple[float, bool]] = []
    stat_arming: list[tuple[float, bool]] = []
    firmware = ""
    counts: dict[str, int] = {}
    malformed: dict[str, int] = {}
    n = 0
    with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
        while True:
            try:
                # every record, not recv_match(type=...): records without a time field (EV)
                # take the clock of the records before them, as in pymavlink's own reading
                m = r.recv_msg()
            except Exception as err:  # a record DFReader cannot unpack: stop, keep what came
                log.problems.append(f"{p.name}: reading stopped at a bad record ({err})")
                break
            if m is None:
                break
            n += 1
            mt = m.get_type()
            counts[mt] = counts.get(mt, 0) + 1
            t = float(m._timestamp)
            stamps.append(t)
            if mt not in _TYPES:
                continue
            try:  # a field missing or of another type: its FMT record is corrupt
                if mt == "ATT":
                    att.append(
                        (t, math.radians(m.Roll), math.radians(m.Pitch), math.radians(m.Yaw))
                    )
                elif mt in ekf:
                    if mt == "XKF1" and getattr(m, "C", 0) != 0:
                        continue
                    ekf[mt].append((t, m.PN, m.PE, m.PD, m.VN, m.VE, m.VD))
                elif mt == "POS":
                    rel = getattr(m, "RelHomeAlt", None)
                    if rel is not None:
                        home["POS"].append((t, float(rel)))
                elif mt == "CTUN":
                    if hasattr(m, "Alt") and hasattr(m, "BarAlt"):  # copter: Alt above home, m
                        home["CTUN"].append((t, float(m.Alt)))
                elif mt == "RFND":
                    if hasattr(m, "Dist"):
                        stat = getattr(m, "Stat", _RFND_GOOD)
                        orient = getattr(m, "Orient", 25)
                        if stat == _RFND_GOOD and orient == 25:
                            b.h_range.append((t, float(m.Dist)))
                    elif hasattr(m, "Dist1") and m.Dist1 > 0:  # older logs: centimetres
                        b.h_range.append((t, float(m.Dist1) / 100.0))
                elif mt == "TERR":
                    if getattr(m, "Status", 2) == 2:
                        b.h_terrain.append((t, float(m.CHeight)))
                elif mt == "MODE":
                    mode_nums.append((t, m.Mode if isinstance(m.Mode, str) else int(m.ModeNum)))
                elif mt == "MSG":
                    txt = str(m.Message)
                    if not firmware and any(k in txt for k in ("Copter", "Plane", "Rover", "Sub")):
                        firmware = txt
                    sev = (
                        "warning" if "failsafe" in txt.lower() or "error" in txt.lower() else "info"
                    )
                    b.messages.append((t, sev, txt))
                    if "failsafe" in txt.lower():
                        b.failsafes.append((t, "failsafe", txt, "clear" in txt.lower()))
                elif mt == "EV":
                    ev = int(m.Id)
                    if ev in (_EV_ARMED, _EV_DISARMED):
                        ev_arming.append((t, ev == _EV_ARMED))
                    elif ev == _EV_LAND_COMPLETE:
                        b.land.append((t, "touchdown", "LAND_COMPLETE"))
                    elif ev == _EV_LAND_MAYBE:
                        b.land.append((t, "maybe_landed", "LAND_COMPLETE_MAYBE"))
                    elif ev == _EV_NOT_LANDED:
                        b.land.append((t, "takeoff", "NOT_LANDED"))
                elif mt == "ARM":
                    arm_records.append((t, bool(m.ArmState)))
                elif mt == "STAT" and hasattr(m, "Armed"):
                    stat_arming.append((t, bool(m.Armed)))
                elif mt == "ERR":
                    sub = ERR_SUBSYSTEMS.get(int(m.Subsys), f"SUBSYS_{int(m.Subsys)}")
                    code = int(m.ECode)
                    kind = "failsafe" if sub.startswith("FAILSAFE") else "error"
                    b.failsafes.append(
                        (
                            t,
                            kind,
                            f"{sub} {'resolved' if code == 0 else f'error {code}'}",
                            code == 0,
                        )
                    )
                elif mt in ("CAM", "TRIG"):
                    b.triggers.append(t)
                elif mt == "RAD":
                    b.radio.append((t, float(m.RSSI), float(m.RemRSSI), float(m.RxErrors)))
            except (AttributeError, TypeError, ValueError):
                malformed[mt] = malformed.get(mt, 0) + 1
    log.counts = counts
    if malformed:
        log.problems.append(
            f"{p.name}: {sum(malformed.values())} record(s) without the fields of their type "
            f"skipped ({', '.join(sorted(malformed))}; a format definition is corrupt)"
        )
    said = chatter.getvalue()
    skipped = said.count("Skipped")
    if skipped:
        b.log.bad_packets = skipped
        log.problems.append(f"{p.name}: {skipped} run(s) of bad bytes skipped")
    data_len = int(getattr(r, "data_len", 0) or 0)
    offset = int(getattr(r, "offset", data_len) or 0)
    if not text and data_len and data_len - offset >= 3:
        log.problems.append(
            f"{p.name}: cut mid-record ({data_len - offset} bytes at the end unreadable); "
            "everything before the cut is kept"
        )
    if n == 0 and t0 is None:
        log.problems.append(f"{p.name}: no timestamped records")
    b.all_t.append(np.asarray(stamps, dtype=np.float64))
    if t0 is not None and t0 > 1e9:
        log.start_unix_s = t0
    # pose: the best EKF present
    src = next((k for k in ("XKF1", "NKF1", "EKF1") if ekf[k]), None)
    if src is not None:
        a = np.asarray(ekf[src], dtype=np.float64)
        enu = enu_from_ned(a[:, 1:4])
        venu = enu_from_ned(a[:, 4:7])
        b.add_pose_arrays(a[:, 0], enu[:, 0], enu[:, 1], enu[:, 2])
        b.add_vel_arrays(a[:, 0], venu[:, 0], venu[:, 1], venu[:, 2])
    else:
        log.problems.append("no EKF position records (XKF1 / NKF1 / EKF1): no position")
    if att:
        a = np.asarray(att, dtype=np.float64)
        q = quat_enu_flu_from_euler_ned(a[:, 1], a[:, 2], a[:, 3])
        b.att.extend(zip(a[:, 0].tolist(), *(q[:, k].tolist() for k in range(4))))
    if home["POS"]:
        b.h_home = home["POS"]
    elif home["CTUN"]:
        b.h_home = home["CTUN"]
    elif src is not None:
        a = np.asarray(ekf[src], dtype=np.float64)
        b.h_home = list(zip(a[:, 0].tolist(), (-a[:, 3]).tolist()))
    # modes named with the final vehicle type (MSG may come after the first MODE)
    mapping = mavutil.mode_mapping_bynumber(r.mav_type) or {}
    for t, mode in mode_nums:
        name = mode if isinstance(mode, str) else mapping.get(mode, f"MODE_{mode}")
        b.modes.append((t, str(name).upper()))
    b.arming = arm_records or ev_arming or stat_arming
    log.vehicle = firmware or {1: "ArduPlane", 2: "ArduCopter", 10: "ArduRover"}.get(
        int(r.mav_type), "ArduPilot"
    )
    return b.build()
