"""Autopilot dialects of vehicle control and COMMAND_ACK bookkeeping. Pure: time is passed in.

- `Autopilot`, `FlightMode`: which autopilot (from HEARTBEAT.autopilot) and its custom mode.
- `AckTracker`: COMMAND_LONGs matched to COMMAND_ACK by command id, one in flight per id (later
  ones queue), resent with an incremented `confirmation` on timeout, given up after the retries.
- `CommandPlanner`: turns the tree's `Command` (world ENU) into what goes on the wire for PX4
  offboard (a position setpoint stream >= 10 Hz before and during OFFBOARD, then DO_SET_MODE) or
  ArduPilot GUIDED (DO_SET_MODE first; SET_POSITION_TARGET_LOCAL_NED only while in GUIDED).
  Setpoints are "carrots": never more than `lead_z_m` below / `lead_xy_m` away from the vehicle,
  so a vehicle that loses the link stops within about a second instead of flying on to the ground.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import Enum

from safeland.core.decision import Command, CommandKind

__all__ = [
    "MAV_CMD",
    "MAV_RESULT_NAMES",
    "AckRecord",
    "AckTracker",
    "Autopilot",
    "CommandLong",
    "CommandPlanner",
    "FlightMode",
    "Setpoint",
    "ardupilot_mode_name",
    "autopilot_from_heartbeat",
    "px4_custom_mode",
    "px4_mode_name",
]


class MAV_CMD:  # noqa: N801 - MAVLink's own name
    """The MAV_CMD ids this package sends."""

    NAV_LAND = 21
    DO_SET_MODE = 176
    COMPONENT_ARM_DISARM = 400
    SET_MESSAGE_INTERVAL = 511


MAV_CMD_NAMES = {
    21: "MAV_CMD_NAV_LAND",
    176: "MAV_CMD_DO_SET_MODE",
    400: "MAV_CMD_COMPONENT_ARM_DISARM",
    511: "MAV_CMD_SET_MESSAGE_INTERVAL",
}

MAV_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

#: PX4 main modes (custom_mode bits 16..23) and AUTO sub modes (bits 24..31)
PX4_MAIN = {
    1: "MANUAL",
    2: "ALTCTL",
    3: "POSCTL",
    4: "AUTO",
    5: "ACRO",
    6: "OFFBOARD",
    7: "STABILIZED",
    8: "RATTITUDE",
}
PX4_AUTO_SUB = {
    1: "READY",
    2: "TAKEOFF",
    3: "LOITER",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    8: "FOLLOW_TARGET",
    9: "PRECLAND",
}
PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6
PX4_AUTO_LOITER = 3
PX4_AUTO_LAND = 6

#: ArduCopter custom modes
ARDUCOPTER_MODES = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    16: "POSHOLD",
    17: "BRAKE",
    21: "SMART_RTL",
}
ARDU_GUIDED = 4
ARDU_LOITER = 5
ARDU_LAND = 9

#: SET_POSITION_TARGET_LOCAL_NED type_mask: use position (+ yaw), ignore velocity/accel/yaw rate
TYPE_MASK_POSITION_YAW = 0x0008 | 0x0010 | 0x0020 | 0x0040 | 0x0080 | 0x0100 | 0x0800
TYPE_MASK_POSITION = TYPE_MASK_POSITION_YAW | 0x0400
MAV_FRAME_LOCAL_NED = 1


class Autopilot(str, Enum):
    """Autopilot families with their own control rules."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"


def autopilot_from_heartbeat(autopilot_field: int) -> Autopilot | None:
    """HEARTBEAT.autopilot -> `Autopilot`, None for anything else (GCS, generic, invalid)."""
    if autopilot_field == MAV_AUTOPILOT_PX4:
        return Autopilot.PX4
    if autopilot_field == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return Autopilot.ARDUPILOT
    return None


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode from main and sub mode."""
    return (main << 16) | (sub << 24)


def px4_mode_name(custom_mode: int) -> str:
    """PX4 custom_mode -> "OFFBOARD", "AUTO.LOITER", ..."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    name = PX4_MAIN.get(main, f"MAIN{main}")
    if main == PX4_MAIN_AUTO:
        name += "." + PX4_AUTO_SUB.get(sub, f"SUB{sub}")
    return name


def ardupilot_mode_name(custom_mode: int) -> str:
    """ArduCopter custom_mode -> "GUIDED", "LAND", ..."""
    return ARDUCOPTER_MODES.get(custom_mode, f"MODE{custom_mode}")


@dataclass(frozen=True, slots=True)
class FlightMode:
    """The vehicle's mode from its HEARTBEAT."""

    autopilot: Autopilot
    base_mode: int
    custom_mode: int

    @property
    def armed(self) -> bool:
        """MAV_MODE_FLAG_SAFETY_ARMED."""
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def name(self) -> str:
        """Human-readable mode name."""
        if self.autopilot is Autopilot.PX4:
            return px4_mode_name(self.custom_mode)
        return ardupilot_mode_name(self.custom_mode)

    @property
    def external_control(self) -> bool:
        """True in the mode that follows our setpoints (PX4 OFFBOARD, ArduPilot GUIDED)."""
        if self.autopilot is Autopilot.PX4:
            return (self.custom_mode >> 16) & 0xFF == PX4_MAIN_OFFBOARD
        return self.custom_mode == ARDU_GUIDED

    @property
    def holding(self) -> bool:
        """True in a mode that holds position (PX4 AUTO.LOITER; ArduPilot LOITER, BRAKE,
        POSHOLD): a failsafe the station may take the vehicle back from."""
        if self.autopilot is Autopilot.PX4:
            return self.custom_mode == px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER)
        return self.custom_mode in (ARDU_LOITER, 16, 17)

    @property
    def landing(self) -> bool:
        """True in the autopilot's land mode."""
        if self.autopilot is Autopilot.PX4:
            return self.custom_mode == px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_LAND)
        return self.custom_mode == ARDU_LAND


@dataclass(frozen=True, slots=True)
class CommandLong:
    """A COMMAND_LONG to send: command id, 7 params, the resend count in `confirmation`."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    confirmation: int = 0
    label: str = ""

    @property
    def name(self) -> str:
        """MAV_CMD name."""
        return MAV_CMD_NAMES.get(self.command, f"MAV_CMD_{self.command}")


@dataclass(frozen=True, slots=True)
class AckRecord:
    """How one command ended.

    Attributes:
        command: MAV_CMD id; `name` its name; `label` what it was for ("offboard", "land", ...).
        result: MAV_RESULT, or None when the vehicle never answered (timeout after the retries).
        attempts: how many times it was sent.
        latency_ms: first send to the final ACK (or to giving up).
        stamp_ns: wall time of the outcome.
    """

    command: int
    name: str
    label: str
    result: int | None
    attempts: int
    latency_ms: float
    stamp_ns: int

    @property
    def result_name(self) -> str:
        """ACCEPTED / DENIED / ... or NO_ACK."""
        return (
            "NO_ACK" if self.result is None else MAV_RESULT_NAMES.get(self.result, str(self.result))
        )

    @property
    def accepted(self) -> bool:
        """The vehicle accepted the command."""
        return self.result == MAV_RESULT_ACCEPTED

    def to_json(self) -> dict[str, object]:
        """Plain dict for logs and recordings."""
        return {
            "command": self.command,
            "name": self.name,
            "label": self.label,
            "result": self.result_name,
            "attempts": self.attempts,
            "latency_ms": round(self.latency_ms, 2),
        }


@dataclass(slots=True)
class _Pending:
    cmd: CommandLong
    attempts: int = 0
    first_sent_s: float = math.nan
    last_sent_s: float = math.nan


@dataclass
class AckTracker:
    """COMMAND_LONG -> COMMAND_ACK by command id, with timeout and retry.

    Args:
        timeout_s: wait this long for an ACK before resending.
        retries: resends after the first try; then the command fails with result None.
    """

    timeout_s: float = 0.5
    retries: int = 3
    _queues: dict[int, deque[_Pending]] = field(default_factory=dict)

    def submit(self, cmd: CommandLong, *, replace: bool = False) -> None:
        """Queue a command. With `replace`, drop queued (unsent) commands of the same id first."""
        q = self._queues.setdefault(cmd.command, deque())
        if replace:
            while len(q) > 1 or (q and q[-1].attempts == 0):
                q.pop()
        q.append(_Pending(cmd))

    def pending(self, command: int | None = None) -> int:
        """Commands queued or in flight (of one id, or all)."""
        if command is not None:
            return len(self._queues.get(command, ()))
        return sum(len(q) for q in self._queues.values())

    def pending_labels(self) -> list[str]:
        """Labels of everything queued or in flight."""
        return [p.cmd.label for q in self._queues.values() for p in q]

    def due(self, now_s: float) -> list[CommandLong]:
        """What to send now: unsent queue heads, or heads whose ACK timed out (confirmation+1)."""
        out: list[CommandLong] = []
        for q in self._queues.values():
            if not q:
                continue
            head = q[0]
            if head.attempts == 0 or (
                head.attempts <= self.retries and now_s - head.last_sent_s >= self.timeout_s
            ):
                if head.attempts == 0:
                    head.first_sent_s = now_s
                head.last_sent_s = now_s
                out.append(
                    CommandLong(head.cmd.command, head.cmd.params, head.attempts, head.cmd.label)
                )
                head.attempts += 1
        return out

    def expire(self, now_s: float, stamp_ns: int) -> list[AckRecord]:
        """Commands whose last try timed out: dropped, reported with result None."""
        out: list[AckRecord] = []
        for q in self._queues.values():
            if q and q[0].attempts > self.retries and now_s - q[0].last_sent_s >= self.timeout_s:
                head = q.popleft()
                out.append(
                    AckRecord(
                        head.cmd.command,
                        head.cmd.name,
                        head.cmd.label,
                        None,
                        head.attempts,
                        (now_s - head.first_sent_s) * 1e3,
                        stamp_ns,
                    )
                )
        return out

    def on_ack(self, command: int, result: int, now_s: float, stamp_ns: int) -> AckRecord | None:
        """Match a COMMAND_ACK to the command in flight with that id.

        IN_PROGRESS keeps the command in flight (its timeout restarts). An ACK for a command
        that is not in flight (another GCS's, or a late duplicate) returns None.
        """
        q = self._queues.get(command)
        if not q or q[0].attempts == 0:
            return None
        head = q[0]
        if result == MAV_RESULT_IN_PROGRESS:
            head.last_sent_s = now_s
            return None
        q.popleft()
        return AckRecord(
            command,
            head.cmd.name,
            head.cmd.label,
            int(result),
            head.attempts,
            (now_s - head.first_sent_s) * 1e3,
            stamp_ns,
        )


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A SET_POSITION_TARGET_LOCAL_NED: position NED metres, yaw radians (NaN = keep)."""

    north_m: float
    east_m: float
    down_m: float
    yaw_rad: float = math.nan

    @classmethod
    def from_enu(cls, x_m: float, y_m: float, z_m: float, yaw_rad: float = math.nan) -> Setpoint:
        """From world ENU (yaw CCW from east) to NED (yaw CW from north)."""
        yaw_ned = math.nan
        if math.isfinite(yaw_rad):
            yaw_ned = math.atan2(math.cos(yaw_rad), math.sin(yaw_rad))  # pi/2 - yaw, wrapped
        return cls(y_m, x_m, -z_m, yaw_ned)

    @property
    def type_mask(self) -> int:
        """Position with yaw, or position only when yaw is NaN."""
        return TYPE_MASK_POSITION_YAW if math.isfinite(self.yaw_rad) else TYPE_MASK_POSITION


def _stopping_point(
    xyz_m: tuple[float, float, float] | None,
    vel_m_s: tuple[float, float, float] | None,
    brake_m_s2: float,
) -> tuple[float, float, float] | None:
    """Where a vehicle at `xyz_m` moving at `vel_m_s` stops braking at `brake_m_s2`."""
    if xyz_m is None or vel_m_s is None or not all(math.isfinite(v) for v in vel_m_s):
        return xyz_m
    speed = math.sqrt(sum(v * v for v in vel_m_s))
    k = speed / (2.0 * brake_m_s2)
    return (xyz_m[0] + vel_m_s[0] * k, xyz_m[1] + vel_m_s[1] * k, xyz_m[2] + vel_m_s[2] * k)


@dataclass(frozen=True, slots=True)
class PlanEvent:
    """Something the planner decided that the operator should see."""

    kind: str
    reason: str


@dataclass
class CommandPlanner:
    """The tree's commands -> setpoints and mode changes for one autopilot family.

    Call `set_command` when the tree decides, `poll` at the stream rate, `on_ack` with every
    `AckRecord`, and `on_mode` with every HEARTBEAT mode; `link_lost` / `link_restored` around
    link losses. It never sends setpoints while the vehicle is disarmed, and it stops
    commanding when someone else (a pilot, another GCS) takes the vehicle out of OFFBOARD / GUIDED
    while the link was up: that is a takeover, not something to fight.

    Args:
        autopilot: PX4 (offboard) or ArduPilot (GUIDED).
        lead_z_m: a setpoint is never more than this below the vehicle.
        lead_xy_m: nor farther than this horizontally.
        prestream_s: PX4: stream setpoints this long before asking for OFFBOARD.
        mode_retry_s: wait this long after a rejected mode change before asking again.
        mode_confirm_s: after an accepted mode change, wait this long for the HEARTBEAT to show it.
        brake_m_s2: deceleration assumed for the stopping point of a HOLD.
    """

    autopilot: Autopilot
    lead_z_m: float = 1.0
    lead_xy_m: float = 3.0
    prestream_s: float = 0.5
    mode_retry_s: float = 1.0
    mode_confirm_s: float = 1.5
    brake_m_s2: float = 2.0
    command: Command = field(default_factory=Command)
    _mode: FlightMode | None = None
    _stream_since_s: float | None = None
    _mode_requested: bool = False
    _mode_retry_at_s: float = 0.0
    _hold_xyz: tuple[float, float, float] | None = None
    _land_sent: bool = False
    _land_accepted: bool = False
    _engaged: bool = False
    _taken_over: bool = False
    _link_lost_at_s: float | None = None
    _restored_at_s: float = -math.inf
    _events: list[PlanEvent] = field(default_factory=list)

    @property
    def taken_over(self) -> bool:
        """Someone else took the vehicle out of our control mode; we no longer command it."""
        return self._taken_over

    @property
    def land_committed(self) -> bool:
        """The land command was accepted."""
        return self._land_accepted

    def drain_events(self) -> list[PlanEvent]:
        """Events raised since the last call."""
        out, self._events = self._events, []
        return out

    def set_command(
        self,
        cmd: Command,
        xyz_m: tuple[float, float, float] | None,
        vel_m_s: tuple[float, float, float] | None = None,
    ) -> None:
        """The tree's latest command (world ENU) and the vehicle's position and velocity.

        HOLD holds where the vehicle comes to rest braking at `brake_m_s2` from its velocity, so it
        stops instead of overshooting the point where the hold began and flying back to it.
        """
        if cmd.kind is CommandKind.NONE:
            return
        if cmd.kind is CommandKind.HOLD:
            if self.command.kind is not CommandKind.HOLD or self._hold_xyz is None:
                self._hold_xyz = _stopping_point(xyz_m, vel_m_s, self.brake_m_s2)
        else:
            self._hold_xyz = None
        self.command = cmd

    def link_lost(self, now_s: float) -> None:
        """The link went silent: stop the setpoint stream (the vehicle holds on its own)."""
        self._link_lost_at_s = now_s

    def link_restored(self, now_s: float) -> None:
        """The link is back: a mode change during the loss was a failsafe, not a takeover."""
        self._link_lost_at_s = None
        self._restored_at_s = now_s
        self._stream_since_s = None
        self._mode_requested = False

    def on_mode(self, mode: FlightMode, now_s: float) -> None:
        """HEARTBEAT mode of the vehicle."""
        prev = self._mode
        self._mode = mode
        if mode.external_control:
            self._engaged = True
            self._mode_requested = False
            return
        if prev is not None and prev.external_control and self._engaged and not self._land_sent:
            # the first HEARTBEAT after a loss may show the failsafe mode entered during it
            failsafe = self._link_lost_at_s is not None or now_s - self._restored_at_s < 3.0
            if failsafe and mode.holding:
                self._engaged = False
                self._events.append(
                    PlanEvent("mode", f"vehicle left {prev.name} for {mode.name} during link loss")
                )
            elif failsafe:
                # its own failsafe chose to land or return: never take the vehicle back from that
                self._taken_over = True
                self._events.append(
                    PlanEvent(
                        "takeover",
                        f"vehicle left {prev.name} for {mode.name} during link loss (its "
                        "failsafe): the ground station stops commanding",
                    )
                )
            else:
                self._taken_over = True
                self._events.append(
                    PlanEvent(
                        "takeover",
                        f"vehicle left {prev.name} for {mode.name}: someone else has control; "
                        "the ground station stops commanding",
                    )
                )

    def on_ack(self, rec: AckRecord, now_s: float) -> None:
        """Outcome of a command this planner asked for."""
        if rec.label == "land":
            if rec.accepted:
                self._land_accepted = True
            else:
                self._land_sent = False
                self._events.append(PlanEvent("rejected", f"land: {rec.result_name}"))
        elif rec.label == "mode":
            self._mode_requested = False
            if rec.accepted:
                # the new mode shows in the next HEARTBEAT (1 Hz): do not ask again before
                self._mode_retry_at_s = now_s + self.mode_confirm_s
            else:
                self._mode_retry_at_s = now_s + self.mode_retry_s
                self._events.append(PlanEvent("rejected", f"mode change: {rec.result_name}"))

    def _target(self, xyz_m: tuple[float, float, float] | None) -> Setpoint | None:
        cmd = self.command
        if cmd.kind is CommandKind.HOLD:
            hold = self._hold_xyz or xyz_m
            if hold is None:
                return None
            return Setpoint.from_enu(*hold)
        if cmd.kind is not CommandKind.SETPOINT:
            return None
        x, y, z = cmd.x_m, cmd.y_m, cmd.z_m
        if xyz_m is not None:
            cx, cy, cz = xyz_m
            z = max(z, cz - self.lead_z_m)
            dx, dy = x - cx, y - cy
            d = math.hypot(dx, dy)
            if d > self.lead_xy_m:
                x, y = cx + dx * self.lead_xy_m / d, cy + dy * self.lead_xy_m / d
        return Setpoint.from_enu(x, y, z, cmd.yaw_rad)

    def poll(
        self, now_s: float, xyz_m: tuple[float, float, float] | None
    ) -> tuple[Setpoint | None, list[CommandLong]]:
        """What to send now: a setpoint (or None) and new commands for the AckTracker."""
        cmds: list[CommandLong] = []
        mode = self._mode
        if self._taken_over or self._link_lost_at_s is not None or mode is None or not mode.armed:
            self._stream_since_s = None
            return None, cmds
        if self.command.kind is CommandKind.LAND:
            if not self._land_sent and not mode.landing:
                self._land_sent = True
                nan = math.nan
                cmds.append(
                    CommandLong(MAV_CMD.NAV_LAND, (0.0, 0.0, 0.0, nan, nan, nan, 0.0), label="land")
                )
            if self._land_accepted or mode.landing:
                return None, cmds
            # until the land is accepted keep the vehicle where it is
            sp = Setpoint.from_enu(*xyz_m) if xyz_m is not None else None
            return (sp if mode.external_control else None), cmds
        sp = self._target(xyz_m)
        if sp is None:
            return None, cmds
        if self.autopilot is Autopilot.PX4:
            if self._stream_since_s is None:
                self._stream_since_s = now_s
            wants_offboard = self.command.kind is CommandKind.SETPOINT
            if (
                wants_offboard
                and not mode.external_control
                and not self._mode_requested
                and now_s >= self._mode_retry_at_s
                and now_s - self._stream_since_s >= self.prestream_s
            ):
                self._mode_requested = True
                cmds.append(self._set_mode_cmd())
            return sp, cmds
        # ArduPilot: setpoints only in GUIDED; ask for GUIDED first
        if not mode.external_control:
            if (
                self.command.kind is CommandKind.SETPOINT
                and not self._mode_requested
                and now_s >= self._mode_retry_at_s
            ):
                self._mode_requested = True
                cmds.append(self._set_mode_cmd())
            return None, cmds
        return sp, cmds

    def _set_mode_cmd(self) -> CommandLong:
        if self.autopilot is Autopilot.PX4:
            params = (
                float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                float(PX4_MAIN_OFFBOARD),
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            )
        else:
            params = (
                float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                float(ARDU_GUIDED),
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            )
        return CommandLong(MAV_CMD.DO_SET_MODE, params, label="mode")
