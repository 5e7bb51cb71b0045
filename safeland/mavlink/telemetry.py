"""MAVLink telemetry -> the pipeline's state: pose in ENU / FLU and height above ground.

Pure: messages (pymavlink message objects) and a monotonic receive time in, a `Telemetry` snapshot
out. NED / FRD is converted here, at the input edge, with
`safeland.core.geometry.ned_frd_to_enu_flu`.

AGL sources, in order of preference (each only while fresh):
1. DISTANCE_SENSOR facing down (orientation 25, MAV_SENSOR_ROTATION_PITCH_270) with a reading
   inside its own [min_distance, max_distance), tilt-corrected with the attitude;
2. ALTITUDE.bottom_clearance (negative means "not available");
3. TERRAIN_REPORT.current_height.
Without any of them the AGL is None and the live session never descends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from safeland.core.errors import InvalidInputError
from safeland.core.geometry import ned_frd_to_enu_flu, rot_from_euler, rot_from_quat

__all__ = [
    "AGL_SOURCES",
    "MAV_SENSOR_ROTATION_PITCH_270",
    "Telemetry",
    "TelemetryFuser",
    "TelemetryLimits",
]

#: DISTANCE_SENSOR orientation of a downward-facing range finder
MAV_SENSOR_ROTATION_PITCH_270 = 25
#: AGL sources in order of preference
AGL_SOURCES = ("distance_sensor", "altitude", "terrain_report")

#: message types this module reads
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

#: MAV_LANDED_STATE values
LANDED_STATE_NAMES = {0: "undefined", 1: "on_ground", 2: "in_air", 3: "takeoff", 4: "landing"}


@dataclass(frozen=True, slots=True)
class TelemetryLimits:
    """Plausibility limits and freshness (seconds) of each telemetry input."""

    max_abs_position_m: float = 100_000.0
    max_speed_m_s: float = 100.0
    max_agl_m: float = 10_000.0
    #: a pose older than this is stale (the link's telemetry-silence limit)
    pose_timeout_s: float = 0.5
    range_timeout_s: float = 0.5
    altitude_timeout_s: float = 0.5
    terrain_timeout_s: float = 1.5
    #: a quaternion whose norm is off 1 by more than this is rejected, not renormalised
    quat_norm_tolerance: float = 0.1


@dataclass(frozen=True, slots=True)
class Telemetry:
    """The vehicle's latest state as the pipeline needs it.

    Attributes:
        stamp_ns: host wall time (time.time_ns) at which the newest pose message arrived; 0 = none.
        T_world_body: 4x4 body pose in the world (ENU / FLU), None when missing, stale or invalid.
        agl_m: height above ground of the body, None when no fresh valid source.
        agl_source: which source gave `agl_m` (one of AGL_SOURCES) or "".
        velocity_enu_m_s: (vx, vy, vz) in ENU, None when unknown.
        landed_state: MAV_LANDED_STATE name ("on_ground", "in_air", ...) or "undefined".
        pose_rx_s: monotonic receive time of the newest pose message (for latency figures).
    """

    stamp_ns: int = 0
    T_world_body: npt.NDArray[np.float64] | None = None
    agl_m: float | None = None
    agl_source: str = ""
    velocity_enu_m_s: tuple[float, float, float] | None = None
    landed_state: str = "undefined"
    pose_rx_s: float = 0.0

    @property
    def xyz_m(self) -> tuple[float, float, float] | None:
        """Body position in the world, or None."""
        if self.T_world_body is None:
            return None
        t = self.T_world_body[:3, 3]
        return (float(t[0]), float(t[1]), float(t[2]))


def _finite(*vals: float) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals)


@dataclass(slots=True)
class _Timed:
    value: Any
    rx_s: float
    stamp_ns: int


@dataclass
class TelemetryFuser:
    """Keeps the newest valid value of each telemetry input and builds `Telemetry` snapshots.

    Invalid messages (NaN, out of range, wrong orientation) are dropped and counted in `rejected`
    by "TYPE: reason"; they never overwrite a previous valid value, which then ages out.
    """

    limits: TelemetryLimits = field(default_factory=TelemetryLimits)
    rejected: dict[str, int] = field(default_factory=dict)
    _pos: _Timed | None = None
    _quat: _Timed | None = None
    _euler: _Timed | None = None
    _range: _Timed | None = None
    _altitude: _Timed | None = None
    _terrain: _Timed | None = None
    _landed: str = "undefined"

    def _reject(self, mtype: str, reason: str) -> bool:
        key = f"{mtype}: {reason}"
        self.rejected[key] = self.rejected.get(key, 0) + 1
        return False

    @property
    def rejected_total(self) -> int:
        """Number of telemetry messages dropped as invalid."""
        return sum(self.rejected.values())

    def update(self, msg: Any, rx_s: float, stamp_ns: int) -> bool:
        """Take one message. Returns True when it was a valid pose-bearing message (position).

        Args:
            msg: a pymavlink message; types other than TELEMETRY_TYPES are ignored.
            rx_s: monotonic receive time, seconds.
            stamp_ns: host wall-clock receive time, nanoseconds.
        """
        mtype = msg.get_type()
        lim = self.limits
        if mtype == "LOCAL_POSITION_NED":
            p = (msg.x, msg.y, msg.z)
            v = (msg.vx, msg.vy, msg.vz)
            if not _finite(*p, *v):
                return self._reject(mtype, "non-finite")
            if max(abs(c) for c in p) > lim.max_abs_position_m:
                return self._reject(mtype, "position out of range")
            if math.sqrt(sum(c * c for c in v)) > lim.max_speed_m_s:
                return self._reject(mtype, "velocity out of range")
            self._pos = _Timed((p, v), rx_s, stamp_ns)
            return True
        if mtype == "ATTITUDE_QUATERNION":
            q = (msg.q1, msg.q2, msg.q3, msg.q4)
            if not _finite(*q):
                return self._reject(mtype, "non-finite")
            n = math.sqrt(sum(c * c for c in q))
            if abs(n - 1.0) > lim.quat_norm_tolerance:
                return self._reject(mtype, "quaternion norm out of range")
            try:
                R = rot_from_quat(*q)
            except InvalidInputError:
                return self._reject(mtype, "invalid quaternion")
            self._quat = _Timed(R, rx_s, stamp_ns)
            return False
        if mtype == "ATTITUDE":
            e = (msg.roll, msg.pitch, msg.yaw)
            if not _finite(*e):
                return self._reject(mtype, "non-finite")
            tol = 1e-3
            if abs(msg.roll) > math.pi + tol or abs(msg.yaw) > 2 * math.pi + tol:
                return self._reject(mtype, "angle out of range")
            if abs(msg.pitch) > math.pi / 2 + tol:
                return self._reject(mtype, "angle out of range")
            self._euler = _Timed(rot_from_euler(*e), rx_s, stamp_ns)
            return False
        if mtype == "DISTANCE_SENSOR":
            if msg.orientation != MAV_SENSOR_ROTATION_PITCH_270:
                return False  # another range finder (forward, up): not an AGL source, not an error
            d, lo, hi = msg.current_distance, msg.min_distance, msg.max_distance
            if not (hi > lo >= 0) or not (lo <= d < hi) or d <= 0:
                return self._reject(mtype, "reading outside the sensor's min/max")
            self._range = _Timed(d / 100.0, rx_s, stamp_ns)
            return False
        if mtype == "ALTITUDE":
            c = msg.bottom_clearance
            if not _finite(c):
                return self._reject(mtype, "non-finite bottom_clearance")
            if c < 0:
                return False  # documented "not available"
            if c > lim.max_agl_m:
                return self._reject(mtype, "bottom_clearance out of range")
            self._altitude = _Timed(float(c), rx_s, stamp_ns)
            return False
        if mtype == "TERRAIN_REPORT":
            h = msg.current_height
            if not _finite(h):
                return self._reject(mtype, "non-finite current_height")
            if not (0.0 <= h <= lim.max_agl_m):
                return self._reject(mtype, "current_height out of range")
            self._terrain = _Timed(float(h), rx_s, stamp_ns)
            return False
        if mtype == "EXTENDED_SYS_STATE":
            self._landed = LANDED_STATE_NAMES.get(int(msg.landed_state), "undefined")
            return False
        return False

    def _attitude(self, now_s: float) -> npt.NDArray[np.float64] | None:
        """FRD -> NED rotation: the quaternion when fresh, else the Euler angles."""
        t = self.limits.pose_timeout_s
        if self._quat is not None and now_s - self._quat.rx_s <= t:
            return np.asarray(self._quat.value)
        if self._euler is not None and now_s - self._euler.rx_s <= t:
            return np.asarray(self._euler.value)
        return None

    def snapshot(self, now_s: float) -> Telemetry:
        """The state at monotonic time `now_s`; stale inputs count as missing."""
        lim = self.limits
        T = None
        vel = None
        stamp_ns = 0
        pose_rx_s = 0.0
        R = self._attitude(now_s)
        if self._pos is not None:
            stamp_ns = self._pos.stamp_ns
            pose_rx_s = self._pos.rx_s
            if now_s - self._pos.rx_s <= lim.pose_timeout_s and R is not None:
                p_ned, v_ned = self._pos.value
                T = ned_frd_to_enu_flu(p_ned, R)
                vel = (float(v_ned[1]), float(v_ned[0]), float(-v_ned[2]))
        agl: float | None = None
        source = ""
        if self._range is not None and now_s - self._range.rx_s <= lim.range_timeout_s:
            agl = float(self._range.value)
            if R is not None:
                # the range is measured along the body's down axis: project it on the vertical
                cos_tilt = float(R[2, 2])
                if cos_tilt < 0.5:  # tilted over 60 degrees: the beam hits far off; do not trust
                    agl = None
                else:
                    agl *= cos_tilt
            source = "distance_sensor" if agl is not None else ""
        alt, ter = self._altitude, self._terrain
        if agl is None and alt is not None and now_s - alt.rx_s <= lim.altitude_timeout_s:
            agl, source = float(alt.value), "altitude"
        if agl is None and ter is not None and now_s - ter.rx_s <= lim.terrain_timeout_s:
            agl, source = float(ter.value), "terrain_report"
        return Telemetry(
            stamp_ns=stamp_ns,
            T_world_body=T,
            agl_m=agl,
            agl_source=source,
            velocity_enu_m_s=vel,
            landed_state=self._landed,
            pose_rx_s=pose_rx_s,
        )
