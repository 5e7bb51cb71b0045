"""The simulator's vehicle (and its people) speaking real MAVLink with an autopilot's rules.

`MavlinkVehicle(uri, autopilot="px4" | "ardupilot").run(stop)` is what `safeland sim-vehicle`
runs: a kinematic vehicle behind the `VehicleModel` protocol, a HEARTBEAT at 1 Hz and telemetry at
realistic rates (changeable with MAV_CMD_SET_MESSAGE_INTERVAL), and the control rules the ground
station has to get right:

- PX4: OFFBOARD is refused (TEMPORARILY_REJECTED) unless a position setpoint stream is already
  arriving; in OFFBOARD, about 1 s without a setpoint drops the vehicle to AUTO.LOITER (hold).
  MAV_CMD_NAV_LAND -> AUTO.LAND. Telemetry: LOCAL_POSITION_NED, ATTITUDE_QUATERNION,
  DISTANCE_SENSOR (down), ALTITUDE, EXTENDED_SYS_STATE.
- ArduPilot (Copter): DO_SET_MODE to GUIDED (4), LOITER (5), LAND (9), BRAKE (17); setpoints
  outside GUIDED are ignored and never ACKed (ArduPilot ACKs no setpoint). Telemetry:
  LOCAL_POSITION_NED, ATTITUDE, DISTANCE_SENSOR, TERRAIN_REPORT, EXTENDED_SYS_STATE.

The vehicle is `safeland.sim.vehicle.KinematicVehicle`, the people a `safeland.sim.people.Crowd`.
The vehicle cannot know which spot the ground station chose, so its intruders walk into the zone it
is being brought down onto: under a descending setpoint (or under the vehicle in land mode).

Simulator truth rides on standard messages the ground station reads only for the `sim:` camera:
people positions (world ENU) as DEBUG_FLOAT_ARRAY "sim_people" [count, x0, y0, ...] (MAVLink 2
only) and the world as NAMED_VALUE_INT "sim_seed" / "sim_scene".
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from safeland.core.decision import Command, CommandKind
from safeland.core.errors import LinkError
from safeland.core.geometry import enu_flu_to_ned_frd, quat_from_rot
from safeland.mavlink.commands import (
    ARDU_GUIDED,
    ARDU_LAND,
    ARDU_LOITER,
    ARDUCOPTER_MODES,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    MAV_CMD,
    MAV_FRAME_LOCAL_NED,
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    Autopilot,
    px4_custom_mode,
    px4_mode_name,
)
from safeland.mavlink.link import open_connection
from safeland.sim.mavlink_truth import SIM_PEOPLE_NAME, SIM_SCENE_NAME, SIM_SEED_NAME
from safeland.sim.people import Crowd
from safeland.sim.vehicle import KinematicVehicle
from safeland.sim.world import SCENES, World

__all__ = ["MavlinkVehicle", "PeopleModel", "VehicleModel", "default_rates_hz"]

MAV_TYPE_QUADROTOR = 2
MAV_STATE_ACTIVE = 4
MAV_STATE_STANDBY = 3
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_LANDING = 4
ARDU_BRAKE = 17
#: PX4 drops out of OFFBOARD after this long without a setpoint (COM_OF_LOSS_T)
PX4_OFFBOARD_LOSS_S = 1.0
#: PX4 accepts OFFBOARD only with a setpoint younger than this
PX4_OFFBOARD_SIGNAL_S = 0.5
RANGE_MIN_CM = 20
RANGE_MAX_CM = 4000


def default_rates_hz(autopilot: Autopilot) -> dict[str, float]:
    """Messages each flavour streams before anyone asks (name -> Hz)."""
    common = {
        "LOCAL_POSITION_NED": 30.0,
        "DISTANCE_SENSOR": 20.0,
        "EXTENDED_SYS_STATE": 2.0,
        "SYS_STATUS": 1.0,
    }
    if autopilot is Autopilot.PX4:
        return {**common, "ATTITUDE_QUATERNION": 30.0, "ALTITUDE": 10.0}
    return {**common, "ATTITUDE": 30.0, "TERRAIN_REPORT": 2.0}


#: messages a flavour can stream at all (others get MAV_RESULT_UNSUPPORTED)
SUPPORTED = {
    Autopilot.PX4: {
        "LOCAL_POSITION_NED",
        "ATTITUDE_QUATERNION",
        "ATTITUDE",
        "DISTANCE_SENSOR",
        "ALTITUDE",
        "EXTENDED_SYS_STATE",
        "SYS_STATUS",
    },
    Autopilot.ARDUPILOT: {
        "LOCAL_POSITION_NED",
        "ATTITUDE_QUATERNION",
        "ATTITUDE",
        "DISTANCE_SENSOR",
        "TERRAIN_REPORT",
        "EXTENDED_SYS_STATE",
        "SYS_STATUS",
    },
}


class VehicleModel(Protocol):
    """The kinematic vehicle behind the MAVLink endpoint (world ENU / body FLU, metres)."""

    @property
    def T_world_body(self) -> npt.NDArray[np.float64]: ...

    @property
    def agl_m(self) -> float: ...

    @property
    def landed(self) -> bool: ...

    def apply(self, command: Command) -> None: ...

    def step(self, dt_s: float) -> None: ...


class PeopleModel(Protocol):
    """People walking in the world (`safeland.sim.people.Crowd`)."""

    @property
    def xy_m(self) -> npt.NDArray[np.float64]: ...

    def step(
        self,
        dt_s: float,
        t_s: float,
        *,
        zone_xy_m: tuple[float, float] | None,
        descending: bool,
        agl_m: float,
        descent_speed_m_s: float = 2.0,
    ) -> None: ...


@dataclass
class _Stream:
    interval_s: float
    next_s: float = 0.0


class MavlinkVehicle:
    """A simulated PX4 or ArduPilot vehicle on a MAVLink connection.

    Args:
        uri: pymavlink URI (the vehicle usually listens: udpin:127.0.0.1:PORT, or udpout:).
        autopilot: which rules and telemetry to follow.
        seed, scene: the simulator world (announced to the ground station).
        start_alt_m: start height above the origin (the vehicle starts airborne, armed, holding).
        n_people, people_spread_m: the default crowd (the first person is an intruder).
        model: the kinematic vehicle; default `KinematicVehicle` at (0, 0, start_alt_m).
        people: the people model; default a `Crowd` around the origin.
        system_id: our MAVLink system id.
        mavlink_version: 1 or 2 on the wire.
        on_state: called after each physics step with the vehicle (for logs and tests).
    """

    def __init__(
        self,
        uri: str,
        *,
        autopilot: Autopilot | str = Autopilot.PX4,
        seed: int = 0,
        scene: str = "industrial",
        start_alt_m: float = 20.0,
        n_people: int = 3,
        people_spread_m: float = 6.0,
        model: VehicleModel | None = None,
        people: PeopleModel | None = None,
        system_id: int = 1,
        mavlink_version: int = 2,
        physics_hz: float = 100.0,
        on_state: Callable[[MavlinkVehicle], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.autopilot = Autopilot(autopilot)
        if mavlink_version not in (1, 2):
            raise LinkError(f"sim-vehicle: MAVLink version must be 1 or 2, got {mavlink_version}")
        self.uri = uri
        self.seed = int(seed)
        self.scene = scene
        if model is None:
            model = KinematicVehicle((0.0, 0.0, start_alt_m), yaw_rad=math.pi / 2)
        if people is None:
            world = World.generate(self.seed, scene)
            people = Crowd(
                n_people,
                np.random.default_rng(self.seed),
                world=world,
                spread_m=people_spread_m,
                keen=True,
            )
        self.model: VehicleModel = model
        self.people: PeopleModel = people
        self._t_s = 0.0
        #: descent speed intruders plan with (the kinematic vehicle's vertical limit, about)
        self.nominal_descent_m_s = 1.8
        self._sp_enu: tuple[float, float, float] | None = None
        self.system_id = system_id
        self.mavlink1 = mavlink_version == 1
        self.physics_dt = 1.0 / physics_hz
        self.on_state = on_state
        self._clock = clock
        self._t0 = clock()
        self.armed = True
        if self.autopilot is Autopilot.PX4:
            self.custom_mode = px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER)
        else:
            self.custom_mode = ARDU_LOITER
        self.streams = {n: _Stream(1.0 / hz) for n, hz in default_rates_hz(self.autopilot).items()}
        self.streams["HEARTBEAT"] = _Stream(1.0)
        self.streams["SIM_PEOPLE"] = _Stream(0.1)
        self.streams["SIM_SEED"] = _Stream(1.0)
        self._setpoint_rx: deque[float] = deque(maxlen=200)
        self.counts = {"setpoints": 0, "setpoints_ignored": 0, "commands": 0, "bad": 0}
        self.modes_seen: list[str] = [self.mode_name]
        #: MAVLink versions of the packets received (1, 2)
        self.rx_versions: set[int] = set()
        self._landed_since: float | None = None
        self._prev_p: npt.NDArray[np.float64] = np.asarray(self.model.T_world_body)[:3, 3].copy()
        self.velocity_enu = np.zeros(3)
        self._conn: Any = None
        self._v: Any = None

    # ----------------------------------------------------------------- state

    @property
    def mode_name(self) -> str:
        """Mode as the ground station names it."""
        if self.autopilot is Autopilot.PX4:
            return px4_mode_name(self.custom_mode)
        return ARDUCOPTER_MODES.get(self.custom_mode, str(self.custom_mode))

    @property
    def external_control(self) -> bool:
        """In OFFBOARD / GUIDED."""
        if self.autopilot is Autopilot.PX4:
            return (self.custom_mode >> 16) & 0xFF == PX4_MAIN_OFFBOARD
        return self.custom_mode == ARDU_GUIDED

    def _set_mode(self, custom_mode: int, now: float) -> None:
        self.custom_mode = custom_mode
        name = self.mode_name
        if self.modes_seen[-1] != name:
            self.modes_seen.append(name)
        if self.autopilot is Autopilot.PX4:
            main = (custom_mode >> 16) & 0xFF
            sub = (custom_mode >> 24) & 0xFF
            if main == PX4_MAIN_AUTO and sub == PX4_AUTO_LAND:
                self.model.apply(Command(CommandKind.LAND))
            elif main != PX4_MAIN_OFFBOARD:
                self.model.apply(Command(CommandKind.HOLD))
        else:
            if custom_mode == ARDU_LAND:
                self.model.apply(Command(CommandKind.LAND))
            elif custom_mode in (ARDU_LOITER, ARDU_BRAKE, ARDU_GUIDED):
                self.model.apply(Command(CommandKind.HOLD))

    # ----------------------------------------------------------------- lifecycle

    def open(self) -> None:
        """Open the MAVLink connection."""
        if self._conn is None:
            self._conn = open_connection(self.uri, source_system=self.system_id, source_component=1)
            from pymavlink.dialects.v20 import ardupilotmega

            self._v = ardupilotmega

    def close(self) -> None:
        """Close the connection."""
        if self._conn is not None:
            try:
                self._conn.close()
            finally:
                self._conn = None

    def run(self, stop: threading.Event | None = None, *, duration_s: float | None = None) -> None:
        """Simulate and talk until `stop` is set (or `duration_s` passed)."""
        self.open()
        stop = stop or threading.Event()
        t_end = math.inf if duration_s is None else self._clock() + duration_s
        last = self._clock()
        next_step = last
        try:
            while not stop.is_set() and self._clock() < t_end:
                now = self._clock()
                wait = max(0.0, next_step - now)
                msg = self._conn.recv_match(blocking=wait > 0, timeout=wait)
                while msg is not None:
                    self._handle(msg, self._clock())
                    msg = self._conn.recv_msg()
                now = self._clock()
                if now >= next_step:
                    self._physics(min(0.1, now - last), now)
                    last = now
                    next_step = now + self.physics_dt
                    self._publish(now)
        finally:
            self.close()

    # ----------------------------------------------------------------- physics

    def _physics(self, dt: float, now: float) -> None:
        if self.autopilot is Autopilot.PX4 and self.external_control:
            last_sp = self._setpoint_rx[-1] if self._setpoint_rx else -math.inf
            if now - last_sp > PX4_OFFBOARD_LOSS_S:
                self._set_mode(px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER), now)
                self._statustext("Failsafe: offboard signal lost, holding position", 4)
        if dt > 0:
            self.model.step(dt)
        T = np.asarray(self.model.T_world_body)
        p = T[:3, 3].copy()
        if dt > 0:
            self.velocity_enu = (p - self._prev_p) / dt
        self._prev_p = p
        self._t_s += dt
        zone, descending = self._zone(p)
        self.people.step(
            dt,
            self._t_s,
            zone_xy_m=zone,
            descending=descending,
            agl_m=float(self.model.agl_m),
            descent_speed_m_s=self.nominal_descent_m_s,
        )
        if self.model.landed and self.armed:
            if self._landed_since is None:
                self._landed_since = now
            elif now - self._landed_since > 1.0:
                self.armed = False  # auto-disarm after touchdown
                self._statustext("Landing detected, disarmed", 6)
        if self.on_state is not None:
            self.on_state(self)

    def _zone(self, p: npt.NDArray[np.float64]) -> tuple[tuple[float, float] | None, bool]:
        """Where the vehicle is being brought down, as intruders see it: under a descending
        setpoint (or under the vehicle in land mode)."""
        if self._landing:
            return (float(p[0]), float(p[1])), True
        sp = self._sp_enu
        if sp is None or not self.external_control:
            return None, False
        near = math.hypot(sp[0] - p[0], sp[1] - p[1]) < 2.0
        if near and sp[2] < p[2] - 0.3:
            return (sp[0], sp[1]), self.velocity_enu[2] < -0.5
        return None, False

    # ----------------------------------------------------------------- receive

    def _handle(self, msg: Any, now: float) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA" or mtype.startswith("UNKNOWN_"):
            self.counts["bad"] += 1
            return
        buf = msg.get_msgbuf()
        self.rx_versions.add(2 if buf and buf[0] == 0xFD else 1)
        if mtype == "SET_POSITION_TARGET_LOCAL_NED":
            self._on_setpoint(msg, now)
        elif mtype == "COMMAND_LONG":
            if msg.target_system in (0, self.system_id):
                self._on_command(msg, now)
        elif mtype == "SET_MODE" and msg.target_system == self.system_id:
            self._on_set_mode(int(msg.base_mode), float(msg.custom_mode), 0.0, now)

    def _on_setpoint(self, msg: Any, now: float) -> None:
        if msg.target_system not in (0, self.system_id):
            return
        if msg.coordinate_frame != MAV_FRAME_LOCAL_NED:
            self.counts["setpoints_ignored"] += 1
            return
        vals = (msg.x, msg.y, msg.z)
        if not all(math.isfinite(v) for v in vals):
            self.counts["setpoints_ignored"] += 1
            return
        self._setpoint_rx.append(now)
        self.counts["setpoints"] += 1
        if not self.external_control or not self.armed:
            self.counts["setpoints_ignored"] += 1  # PX4: counts as offboard signal; Ardu: ignored
            return
        yaw = math.nan
        if not (msg.type_mask & 0x0400) and math.isfinite(msg.yaw):
            yaw = math.atan2(math.cos(msg.yaw), math.sin(msg.yaw))  # NED yaw -> ENU yaw
        self._sp_enu = (float(msg.y), float(msg.x), float(-msg.z))
        self.model.apply(Command(CommandKind.SETPOINT, msg.y, msg.x, -msg.z, yaw))

    def _ack(self, msg: Any, result: int) -> None:
        self._send(
            self._v.MAVLink_command_ack_message(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _on_command(self, msg: Any, now: float) -> None:
        self.counts["commands"] += 1
        cmd = int(msg.command)
        if cmd == MAV_CMD.SET_MESSAGE_INTERVAL:
            self._ack(msg, self._on_interval(int(msg.param1), float(msg.param2)))
        elif cmd == MAV_CMD.DO_SET_MODE:
            self._ack(msg, self._on_set_mode(int(msg.param1), msg.param2, msg.param3, now))
        elif cmd == MAV_CMD.NAV_LAND:
            if not self.armed or self.model.landed:
                self._ack(msg, MAV_RESULT_DENIED)
                return
            mode = (
                px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_LAND)
                if self.autopilot is Autopilot.PX4
                else ARDU_LAND
            )
            self._set_mode(mode, now)
            self._ack(msg, MAV_RESULT_ACCEPTED)
        else:
            self._ack(msg, MAV_RESULT_UNSUPPORTED)

    def _on_interval(self, msg_id: int, interval_us: float) -> int:
        name = None
        for n in SUPPORTED[self.autopilot]:
            if getattr(self._v, f"MAVLINK_MSG_ID_{n}", None) == msg_id:
                name = n
        if name is None:
            return MAV_RESULT_UNSUPPORTED
        if interval_us < 0:
            self.streams.pop(name, None)
        elif interval_us == 0:
            hz = default_rates_hz(self.autopilot).get(name)
            if hz is None:
                self.streams.pop(name, None)
            else:
                self.streams[name] = _Stream(1.0 / hz)
        else:
            self.streams[name] = _Stream(max(interval_us * 1e-6, 0.005))
        return MAV_RESULT_ACCEPTED

    def _on_set_mode(self, base_mode: int, p2: float, p3: float, now: float) -> int:
        if not (base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) or not math.isfinite(p2):
            return MAV_RESULT_UNSUPPORTED
        if not self.armed:
            return MAV_RESULT_DENIED
        if self.autopilot is Autopilot.PX4:
            main, sub = int(p2), int(p3) if math.isfinite(p3) else 0
            if main == PX4_MAIN_OFFBOARD:
                last = self._setpoint_rx[-1] if self._setpoint_rx else -math.inf
                recent = sum(1 for t in self._setpoint_rx if now - t <= 1.0)
                if now - last > PX4_OFFBOARD_SIGNAL_S or recent < 2:
                    self._statustext("Switching to Offboard rejected: no offboard signal", 4)
                    return MAV_RESULT_TEMPORARILY_REJECTED
                self._set_mode(px4_custom_mode(PX4_MAIN_OFFBOARD), now)
                return MAV_RESULT_ACCEPTED
            if main == PX4_MAIN_AUTO and sub in (PX4_AUTO_LOITER, PX4_AUTO_LAND):
                self._set_mode(px4_custom_mode(main, sub), now)
                return MAV_RESULT_ACCEPTED
            return MAV_RESULT_UNSUPPORTED
        mode = int(p2)
        if mode in (ARDU_GUIDED, ARDU_LOITER, ARDU_LAND, ARDU_BRAKE):
            self._set_mode(mode, now)
            return MAV_RESULT_ACCEPTED
        return MAV_RESULT_UNSUPPORTED

    # ----------------------------------------------------------------- send

    def _send(self, msg: Any) -> None:
        if self._conn is None:
            return
        if self.mavlink1 and msg.get_msgId() > 255:
            return  # not expressible in MAVLink 1
        with contextlib.suppress(OSError):
            self._conn.mav.send(msg, force_mavlink1=self.mavlink1)

    def _statustext(self, text: str, severity: int) -> None:
        self._send(self._v.MAVLink_statustext_message(severity, text.encode()[:50]))

    def _publish(self, now: float) -> None:
        boot_ms = int((now - self._t0) * 1000) & 0xFFFFFFFF
        for name, st in list(self.streams.items()):
            if now < st.next_s:
                continue
            st.next_s = max(st.next_s + st.interval_s, now)
            for m in self._message(name, boot_ms):
                self._send(m)

    def _message(self, name: str, boot_ms: int) -> list[Any]:
        v = self._v
        T = np.asarray(self.model.T_world_body)
        p_ned, R_ned_frd = enu_flu_to_ned_frd(T)
        vel = self.velocity_enu
        agl = float(self.model.agl_m)
        if name == "HEARTBEAT":
            base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
            base |= MAV_MODE_FLAG_GUIDED_ENABLED
            if self.armed:
                base |= MAV_MODE_FLAG_SAFETY_ARMED
            ap = (
                MAV_AUTOPILOT_PX4
                if self.autopilot is Autopilot.PX4
                else MAV_AUTOPILOT_ARDUPILOTMEGA
            )
            state = MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY
            return [
                v.MAVLink_heartbeat_message(
                    MAV_TYPE_QUADROTOR, ap, base, self.custom_mode, state, 3
                )
            ]
        if name == "LOCAL_POSITION_NED":
            return [
                v.MAVLink_local_position_ned_message(
                    boot_ms, p_ned[0], p_ned[1], p_ned[2], vel[1], vel[0], -vel[2]
                )
            ]
        if name == "ATTITUDE_QUATERNION":
            w, x, y, z = quat_from_rot(R_ned_frd)
            return [
                v.MAVLink_attitude_quaternion_message(
                    boot_ms, w, x, y, z, 0.0, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0]
                )
            ]
        if name == "ATTITUDE":
            R = R_ned_frd
            roll = math.atan2(R[2, 1], R[2, 2])
            pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
            yaw = math.atan2(R[1, 0], R[0, 0])
            return [v.MAVLink_attitude_message(boot_ms, roll, pitch, yaw, 0.0, 0.0, 0.0)]
        if name == "DISTANCE_SENSOR":
            cos_tilt = max(1e-3, float(R_ned_frd[2, 2]))
            d_cm = int(round(agl / cos_tilt * 100))
            d_cm = max(0, min(d_cm, RANGE_MAX_CM))  # out of range reads as max (invalid)
            return [
                v.MAVLink_distance_sensor_message(
                    boot_ms, RANGE_MIN_CM, RANGE_MAX_CM, d_cm, 0, 0, 25, 255
                )
            ]
        if name == "ALTITUDE":
            z = float(T[2, 3])
            return [v.MAVLink_altitude_message(boot_ms * 1000, z, z, z, z, agl, agl)]
        if name == "TERRAIN_REPORT":
            return [v.MAVLink_terrain_report_message(0, 0, 100, 0.0, agl, 0, 1)]
        if name == "EXTENDED_SYS_STATE":
            if self.model.landed:
                ls = MAV_LANDED_STATE_ON_GROUND
            elif self._landing:
                ls = MAV_LANDED_STATE_LANDING
            else:
                ls = MAV_LANDED_STATE_IN_AIR
            return [v.MAVLink_extended_sys_state_message(0, ls)]
        if name == "SYS_STATUS":
            return [v.MAVLink_sys_status_message(0, 0, 0, 500, 16000, -1, 80, 0, 0, 0, 0, 0, 0)]
        if name == "SIM_PEOPLE":
            return self._people_messages(boot_ms)
        if name == "SIM_SEED":
            scene = SCENES.index(self.scene) if self.scene in SCENES else -1
            return [
                v.MAVLink_named_value_int_message(boot_ms, SIM_SEED_NAME.encode(), self.seed),
                v.MAVLink_named_value_int_message(boot_ms, SIM_SCENE_NAME.encode(), scene),
            ]
        return []

    @property
    def _landing(self) -> bool:
        if self.autopilot is Autopilot.PX4:
            return self.custom_mode == px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_LAND)
        return self.custom_mode == ARDU_LAND

    def _people_messages(self, boot_ms: int) -> list[Any]:
        xy = np.asarray(self.people.xy_m, dtype=np.float64).reshape(-1, 2)
        flat = xy.ravel().tolist()
        per = 28  # 57 floats after the count
        chunks = [flat[i : i + 2 * per] for i in range(0, len(flat), 2 * per)] or [[]]
        out = []
        for i, chunk in enumerate(chunks):
            data = [float(len(xy))] + chunk
            data += [0.0] * (58 - len(data))
            out.append(
                self._v.MAVLink_debug_float_array_message(
                    boot_ms * 1000, SIM_PEOPLE_NAME.encode(), i, data
                )
            )
        return out
