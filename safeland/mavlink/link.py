"""The live MAVLink link (pymavlink): a reader thread, a sender thread, telemetry and commands.

`MavlinkLink(uri).connect()` opens a URI the station parses first (udpin:, udpout:, udp:, tcp:,
tcpin:, a serial device; never a file or a program, see `parse_mavlink_uri`), waits for an
autopilot HEARTBEAT (PX4 or ArduPilot; GCS heartbeats of other ground stations on the same link
are ignored), requests the telemetry it needs with MAV_CMD_SET_MESSAGE_INTERVAL and sends a GCS
HEARTBEAT at 1 Hz.

- Telemetry -> `Telemetry` (ENU pose, AGL) via `TelemetryFuser`: `link.telemetry()`.
- Commands: `link.command(cmd)` with the tree's `Command`; the sender thread streams setpoints at
  20 Hz and sends mode / land commands through `AckTracker` (ACK by command id, timeout, retry).
- Link safety: telemetry silence > 0.5 s or heartbeat silence > 2.5 s -> `LinkState.connected`
  False and a "lost" `LinkEvent`; the setpoint stream stops so the autopilot's own failsafe holds.
- Bad input: bad CRCs, garbage bytes, unknown message ids and messages of other systems are
  counted in `LinkState` and otherwise ignored; MAVLink 1 and 2 are both parsed, and the link
  answers a MAVLink 1 vehicle in MAVLink 1.

The pymavlink v2.0 dialect parses both wire versions, so every connection gets a v2.0 `MAVLink`
object and pymavlink's auto-switching (which mutates `os.environ`) is turned off.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import stat
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from safeland.core.decision import Command, CommandKind
from safeland.core.errors import LinkError
from safeland.mavlink.commands import (
    MAV_CMD,
    MAV_FRAME_LOCAL_NED,
    AckRecord,
    AckTracker,
    Autopilot,
    CommandLong,
    CommandPlanner,
    FlightMode,
    Setpoint,
    autopilot_from_heartbeat,
)
from safeland.mavlink.telemetry import TELEMETRY_TYPES, Telemetry, TelemetryFuser, TelemetryLimits

__all__ = [
    "DEFAULT_STREAM_RATES_HZ",
    "LinkEvent",
    "LinkLimits",
    "LinkState",
    "MavlinkLink",
    "MavlinkUri",
    "MessageHook",
    "open_connection",
    "parse_mavlink_uri",
    "stream_rates_for",
]

MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_MISSIONPLANNER = 190

#: message name -> requested rate (Hz); ids from the common dialect
DEFAULT_STREAM_RATES_HZ: dict[str, float] = {
    "LOCAL_POSITION_NED": 30.0,
    "ATTITUDE_QUATERNION": 30.0,
    "ATTITUDE": 30.0,
    "DISTANCE_SENSOR": 20.0,
    "ALTITUDE": 10.0,
    "TERRAIN_REPORT": 2.0,
    "EXTENDED_SYS_STATE": 2.0,
}

#: what each autopilot family is asked for (the other attitude / AGL message is not needed)
_NOT_FOR = {
    Autopilot.PX4: ("ATTITUDE", "TERRAIN_REPORT"),
    Autopilot.ARDUPILOT: ("ATTITUDE_QUATERNION", "ALTITUDE"),
}


def stream_rates_for(autopilot: Autopilot, rates_hz: dict[str, float]) -> dict[str, float]:
    """The stream-rate requests for one autopilot family (PX4: quaternion + ALTITUDE;
    ArduPilot: ATTITUDE + TERRAIN_REPORT; both LOCAL_POSITION_NED and DISTANCE_SENSOR)."""
    return {k: v for k, v in rates_hz.items() if k not in _NOT_FOR[autopilot]}


#: a plug-in's decoder for messages the link does not consume: (message, receive stamp_ns)
MessageHook = Callable[[Any, int], None]


def _v20() -> Any:
    from pymavlink.dialects.v20 import ardupilotmega

    return ardupilotmega


#: network schemes the station opens (pymavlink's others, files and programs are refused)
_NET_SCHEMES = ("udpin", "udpout", "udp", "tcpin", "tcp")
_HOST_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")
_IPV4 = re.compile(r"^\d{1,3}(\.\d{1,3}){3}$")
#: serial devices: /dev/tty*, /dev/cu.* (macOS), /dev/serial/by-id/* and COM<n> (Windows)
_SERIAL = re.compile(
    r"^(/dev/tty[A-Za-z0-9_]{1,32}|/dev/cu\.[A-Za-z0-9_-]{1,64}"
    r"|/dev/serial/by-id/[A-Za-z0-9_.+-]{1,200}|COM\d{1,3})$"
)
_MAX_BAUD = 20_000_000
_URI_HELP = "udpin:HOST:PORT, udpout:HOST:PORT, udp:, tcp:, tcpin:, /dev/ttyUSB0[,BAUD] or COM3"


@dataclass(frozen=True, slots=True)
class MavlinkUri:
    """A MAVLink URI the station accepts, parsed and checked before pymavlink sees it.

    Attributes:
        scheme: udpin | udpout | udp | tcpin | tcp | serial.
        host, port: the address of a network scheme ("" and 0 for serial).
        device, baud: the serial device and its baud rate ("" and 0 for a network scheme).
    """

    scheme: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"{self.device},{self.baud}"
        return f"{self.scheme}:{self.host}:{self.port}"


def _check_host(uri: str, host: str) -> str:
    if _IPV4.match(host):
        if all(0 <= int(part) <= 255 for part in host.split(".")):
            return host
        raise LinkError(f"mavlink: bad IPv4 address {host!r} in {uri!r}")
    labels = host.rstrip(".").split(".")
    if len(host) > 253 or not all(_HOST_LABEL.match(lb) for lb in labels):
        raise LinkError(f"mavlink: bad host {host!r} in {uri!r} (a name or an IPv4 address)")
    return host


def parse_mavlink_uri(uri: str, *, default_baud: int = 115200) -> MavlinkUri:
    """Parse and check a MAVLink URI; anything but a network link or a serial device is refused.

    pymavlink would open a regular file as a log to replay and run a path containing `bin/` or
    ending in `.elf` as a SITL program, so the URI is checked here, before pymavlink sees it.

    Raises:
        LinkError: one line saying what is wrong and what is accepted.
    """
    if not isinstance(uri, str) or not uri.strip():
        raise LinkError(f"mavlink: empty URI (one of {_URI_HELP})")
    if len(uri) > 300 or any(c.isspace() or not c.isprintable() for c in uri):
        raise LinkError(f"mavlink: bad URI {uri[:60]!r} (spaces or control characters)")
    scheme, sep, rest = uri.partition(":")
    if sep and scheme.lower() in _NET_SCHEMES:
        host, sep2, port_s = rest.rpartition(":")
        if not sep2 or not host or not port_s.isdigit() or len(port_s) > 5:
            raise LinkError(f"mavlink: bad URI {uri!r} (expected {scheme}:HOST:PORT)")
        port = int(port_s)
        if not 1 <= port <= 65535:
            raise LinkError(f"mavlink: port {port} out of range 1-65535 in {uri!r}")
        return MavlinkUri(scheme.lower(), host=_check_host(uri, host), port=port)
    device, comma, baud_s = uri.partition(",")
    if _SERIAL.match(device):
        baud = default_baud
        if comma:
            if not baud_s.isdigit() or not 50 <= int(baud_s) <= _MAX_BAUD:
                raise LinkError(f"mavlink: bad baud rate {baud_s!r} in {uri!r}")
            baud = int(baud_s)
        if device.startswith("/dev/"):
            _check_serial_device(uri, device)
        return MavlinkUri("serial", device=device, baud=baud)
    what = "a file" if os.path.lexists(uri) else "not a MAVLink link"
    raise LinkError(f"mavlink: refusing {uri!r}: {what} (accepted: {_URI_HELP})")


def _check_serial_device(uri: str, device: str) -> None:
    """A serial path must be a character device (or absent: the open then fails in one line)."""
    try:
        st = os.stat(device)
    except FileNotFoundError:
        return
    except OSError as err:
        raise LinkError(f"mavlink: cannot open {uri!r}: {err.strerror or err}") from err
    if not stat.S_ISCHR(st.st_mode):
        raise LinkError(f"mavlink: refusing {uri!r}: not a serial device (a file or a folder)")


def open_connection(uri: str, *, source_system: int, source_component: int, **kwargs: Any) -> Any:
    """A pymavlink connection for `uri` that parses MAVLink 1 and 2 and sends MAVLink 2.

    The URI is parsed by `parse_mavlink_uri` first and the pymavlink transport class is built
    directly, so no file is replayed and no program is run whatever the string holds.

    Raises:
        LinkError: a URI that is not a network link or a serial device, or pymavlink cannot
            open it (port in use, no such device).
    """
    parsed = parse_mavlink_uri(uri)
    from pymavlink import mavutil

    ids = {"source_system": source_system, "source_component": source_component}
    address = f"{parsed.host}:{parsed.port}"
    try:
        if parsed.scheme == "serial":
            conn = mavutil.mavserial(parsed.device, baud=parsed.baud, **ids, **kwargs)
        elif parsed.scheme == "tcp":
            conn = mavutil.mavtcp(address, **ids, **kwargs)
        elif parsed.scheme == "tcpin":
            conn = mavutil.mavtcpin(address, **ids, **kwargs)
        else:  # udpin / udp listen, udpout sends (pymavlink's defaults for these schemes)
            conn = mavutil.mavudp(address, input=parsed.scheme != "udpout", **ids, **kwargs)
    except (OSError, ValueError, TypeError) as err:
        raise LinkError(f"mavlink: cannot open {uri!r}: {err}") from err
    except Exception as err:  # pymavlink raises bare Exceptions for some devices
        raise LinkError(f"mavlink: cannot open {uri!r}: {err}") from err
    mav = _v20().MAVLink(conn, srcSystem=source_system, srcComponent=source_component)
    mav.robust_parsing = True
    conn.mav = mav
    conn.robust_parsing = True
    conn.first_byte = False  # no auto-switching: the v2.0 parser reads both versions
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    return conn


def wire_version(msg: Any) -> int:
    """1 or 2: the MAVLink version a received message came in."""
    buf = msg.get_msgbuf()
    return 2 if buf and buf[0] == 0xFD else 1


@dataclass(frozen=True, slots=True)
class LinkLimits:
    """Timing of the link (seconds unless stated)."""

    telemetry_timeout_s: float = 0.5
    heartbeat_timeout_s: float = 2.5
    gcs_heartbeat_period_s: float = 1.0
    setpoint_rate_hz: float = 20.0
    ack_timeout_s: float = 0.5
    ack_retries: int = 3
    #: a setpoint is never more than this below the vehicle (see CommandPlanner)
    lead_z_m: float = 1.0
    lead_xy_m: float = 3.0

    def __post_init__(self) -> None:
        for name in (
            "telemetry_timeout_s",
            "heartbeat_timeout_s",
            "gcs_heartbeat_period_s",
            "setpoint_rate_hz",
            "ack_timeout_s",
            "lead_z_m",
            "lead_xy_m",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"LinkLimits.{name} must be positive, got {v!r}")
        if self.setpoint_rate_hz < 10.0:
            raise ValueError("LinkLimits.setpoint_rate_hz: PX4 offboard needs >= 10 Hz")


@dataclass(frozen=True, slots=True)
class LinkEvent:
    """Something on the link worth showing and recording.

    Attributes:
        stamp_ns: wall time.
        kind: connected | lost | restored | ack | rejected | no_ack | mode | takeover |
            statustext | autopilot.
        reason: one human-readable line.
        data: JSON-able details (ack record, mode names, counts).
    """

    stamp_ns: int
    kind: str
    reason: str
    data: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """Plain dict for recordings."""
        return {"stamp_ns": self.stamp_ns, "kind": self.kind, "reason": self.reason, **self.data}


@dataclass(frozen=True, slots=True)
class LinkState:
    """A snapshot of the link for the UI and the session (no references into the link).

    Attributes:
        uri: the connection URI.
        status: "connecting", "connected" or "lost".
        lost_reason: why the link counts as lost ("" when connected).
        autopilot: "px4", "ardupilot" or "".
        system_id: the vehicle's MAVLink system id (0 before the first HEARTBEAT).
        mode: the vehicle's mode name; armed: its armed flag.
        mavlink_version: wire version the vehicle speaks (1 or 2; 0 unknown).
        heartbeat_age_s, telemetry_age_s: seconds since the last vehicle HEARTBEAT / telemetry.
        messages: messages received from the vehicle.
        bad_crc, garbage, garbage_bytes, unknown, foreign: counts of bad-CRC packets, other
            unparsable data (and its bytes), unknown message ids and messages of other systems.
        rejected_telemetry: telemetry messages dropped as NaN / out of range.
        losses: how many times the link was lost.
        max_telemetry_gap_s: the longest silence between two telemetry messages so far.
        last_acks: the latest command outcomes, newest last.
        taken_over: someone else took the vehicle out of OFFBOARD / GUIDED.
    """

    uri: str
    status: str = "connecting"
    lost_reason: str = ""
    autopilot: str = ""
    system_id: int = 0
    mode: str = ""
    armed: bool = False
    mavlink_version: int = 0
    heartbeat_age_s: float = math.inf
    telemetry_age_s: float = math.inf
    messages: int = 0
    bad_crc: int = 0
    garbage: int = 0
    garbage_bytes: int = 0
    unknown: int = 0
    foreign: int = 0
    rejected_telemetry: int = 0
    losses: int = 0
    max_telemetry_gap_s: float = 0.0
    last_acks: tuple[AckRecord, ...] = ()
    taken_over: bool = False

    @property
    def connected(self) -> bool:
        """Heartbeat and telemetry fresh."""
        return self.status == "connected"

    def to_json(self) -> dict[str, Any]:
        """Plain dict for the UI and recordings."""
        return {
            "uri": self.uri,
            "status": self.status,
            "lost_reason": self.lost_reason,
            "autopilot": self.autopilot,
            "system_id": self.system_id,
            "mode": self.mode,
            "armed": self.armed,
            "mavlink_version": self.mavlink_version,
            "heartbeat_age_s": _round(self.heartbeat_age_s),
            "telemetry_age_s": _round(self.telemetry_age_s),
            "messages": self.messages,
            "bad_crc": self.bad_crc,
            "garbage": self.garbage,
            "garbage_bytes": self.garbage_bytes,
            "unknown": self.unknown,
            "foreign": self.foreign,
            "rejected_telemetry": self.rejected_telemetry,
            "losses": self.losses,
            "max_telemetry_gap_s": round(self.max_telemetry_gap_s, 3),
            "last_acks": [a.to_json() for a in self.last_acks],
            "taken_over": self.taken_over,
        }


def _round(v: float) -> float | None:
    return round(v, 3) if math.isfinite(v) else None


class MavlinkLink:
    """One ground-station link to one vehicle. Use as a context manager or call `close()`.

    Args:
        uri: pymavlink connection string.
        autopilot: "auto" (from HEARTBEAT), "px4" or "ardupilot" (must match the HEARTBEAT).
        source_system, source_component: our GCS ids.
        target_system: the vehicle's system id; 0 = the first autopilot heard.
        limits: timeouts and rates.
        stream_rates_hz: telemetry rates requested with MAV_CMD_SET_MESSAGE_INTERVAL.
        clock: monotonic seconds (tests may pass their own).
    """

    def __init__(
        self,
        uri: str,
        *,
        autopilot: str = "auto",
        source_system: int = 255,
        source_component: int = MAV_COMP_ID_MISSIONPLANNER,
        target_system: int = 0,
        limits: LinkLimits | None = None,
        telemetry_limits: TelemetryLimits | None = None,
        stream_rates_hz: dict[str, float] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if autopilot not in ("auto", "px4", "ardupilot"):
            raise LinkError(
                f"mavlink: --autopilot must be auto, px4 or ardupilot, got {autopilot!r}"
            )
        self.uri = uri
        self.requested_autopilot = autopilot
        self.source_system = source_system
        self.source_component = source_component
        self.limits = limits or LinkLimits()
        tl = telemetry_limits or TelemetryLimits(pose_timeout_s=self.limits.telemetry_timeout_s)
        self._fuser = TelemetryFuser(tl)
        self._default_rates = stream_rates_hz is None
        self.stream_rates_hz = dict(
            DEFAULT_STREAM_RATES_HZ if stream_rates_hz is None else stream_rates_hz
        )
        self._clock = clock
        self._lock = threading.RLock()
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._threads: list[threading.Thread] = []
        self._conn: Any = None
        self._listeners: list[Callable[[], None]] = []
        # vehicle identity and state
        self._target_system = target_system
        self._target_component = MAV_COMP_ID_AUTOPILOT1
        self._autopilot: Autopilot | None = None
        self._mode: FlightMode | None = None
        self._wire_version = 0
        self._last_hb_s = -math.inf
        self._last_tel_s = -math.inf
        self._max_tel_gap_s = 0.0
        self._status = "connecting"
        self._lost_reason = ""
        self._losses = 0
        self._counts = {
            "messages": 0,
            "bad_crc": 0,
            "garbage": 0,
            "garbage_bytes": 0,
            "unknown": 0,
            "foreign": 0,
        }
        self._acks: deque[AckRecord] = deque(maxlen=8)
        self._events: deque[LinkEvent] = deque(maxlen=1000)
        self._tracker = AckTracker(
            timeout_s=self.limits.ack_timeout_s, retries=self.limits.ack_retries
        )
        self._planner: CommandPlanner | None = None
        self._pending_command: tuple[Command, Any, Any] | None = None
        self._hooks: list[MessageHook] = []
        self._raw_hooks: list[Callable[[bytes, int], None]] = []
        self._sent_setpoints = 0
        self.error: BaseException | None = None

    # ----------------------------------------------------------------- lifecycle

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        """Open the connection and start the reader and sender threads (returns at once)."""
        if self._conn is not None:
            return
        self._conn = open_connection(
            self.uri, source_system=self.source_system, source_component=self.source_component
        )
        for name, target in (("mavlink-reader", self._reader), ("mavlink-sender", self._sender)):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)

    def connect(self, timeout_s: float = 10.0) -> LinkState:
        """Open, then wait for an autopilot HEARTBEAT and pose telemetry.

        Raises:
            LinkError: no autopilot heard, or no telemetry, within `timeout_s`; or the autopilot
                is not the one asked for.
        """
        self.open()
        deadline = self._clock() + timeout_s
        while self._clock() < deadline:
            if self.error is not None:
                self.close()
                raise LinkError(f"mavlink: {self.uri}: {self.error}")
            with self._lock:
                heard = self._autopilot is not None
                tel = self._last_tel_s > -math.inf
            if heard and tel:
                return self.state()
            time.sleep(0.02)
        with self._lock:
            heard = self._autopilot is not None
            bad = self._counts["bad_crc"] + self._counts["garbage"]
        self.close()
        if not heard:
            extra = f" ({bad} unparsable packets)" if bad else ""
            raise LinkError(
                f"mavlink: no autopilot HEARTBEAT on {self.uri} within {timeout_s:g} s{extra}: "
                "is the vehicle running and the URI right?"
            )
        raise LinkError(
            f"mavlink: the vehicle on {self.uri} sends HEARTBEAT but no LOCAL_POSITION_NED within "
            f"{timeout_s:g} s (did it accept MAV_CMD_SET_MESSAGE_INTERVAL?)"
        )

    def close(self) -> None:
        """Stop the threads and close the connection (idempotent)."""
        self._stop.set()
        self._wake.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)
        self._threads.clear()
        if self._conn is not None:
            with contextlib.suppress(Exception):
                self._conn.close()
            self._conn = None

    def add_message_hook(self, hook: MessageHook) -> None:
        """Also hand `hook(msg, stamp_ns)` every message from the vehicle that the link itself
        does not consume (called from the reader thread with the link's lock held: must not
        block). Plug-ins decode their own messages this way (the simulator's truth)."""
        self._hooks.append(hook)

    def add_raw_hook(self, hook: Callable[[bytes, int], None]) -> None:
        """Also hand `hook(frame_bytes, stamp_ns)` every frame received, as received (bad ones
        too), from the reader thread before it is handled: the station's tlog. Must not block."""
        self._raw_hooks.append(hook)

    def add_listener(self, callback: Callable[[], None]) -> None:
        """Call `callback()` (from the reader thread; must not block) on every new valid pose."""
        self._listeners.append(callback)

    # ----------------------------------------------------------------- public snapshots

    @property
    def autopilot(self) -> Autopilot | None:
        """The vehicle's autopilot family, once heard."""
        return self._autopilot

    def telemetry(self) -> Telemetry:
        """The latest telemetry snapshot (stale values count as missing)."""
        with self._lock:
            return self._fuser.snapshot(self._clock())

    def state(self) -> LinkState:
        """A snapshot of the link."""
        with self._lock:
            now = self._clock()
            self._update_status(now)
            mode = self._mode
            return LinkState(
                uri=self.uri,
                status=self._status,
                lost_reason=self._lost_reason,
                autopilot=self._autopilot.value if self._autopilot else "",
                system_id=self._target_system,
                mode=mode.name if mode else "",
                armed=mode.armed if mode else False,
                mavlink_version=self._wire_version,
                heartbeat_age_s=now - self._last_hb_s,
                telemetry_age_s=now - self._last_tel_s,
                rejected_telemetry=self._fuser.rejected_total,
                losses=self._losses,
                max_telemetry_gap_s=self._max_tel_gap_s,
                last_acks=tuple(self._acks),
                taken_over=self._planner.taken_over if self._planner else False,
                **self._counts,
            )

    def drain_events(self) -> list[LinkEvent]:
        """Link events since the last call, oldest first."""
        with self._lock:
            out = list(self._events)
            self._events.clear()
            return out

    @property
    def land_committed(self) -> bool:
        """The vehicle accepted MAV_CMD_NAV_LAND."""
        with self._lock:
            return bool(self._planner and self._planner.land_committed)

    @property
    def setpoints_sent(self) -> int:
        """SET_POSITION_TARGET_LOCAL_NED messages sent so far."""
        return self._sent_setpoints

    # ----------------------------------------------------------------- commands

    def command(
        self,
        cmd: Command,
        xyz_m: tuple[float, float, float] | None = None,
        vel_m_s: tuple[float, float, float] | None = None,
    ) -> None:
        """Hand the tree's latest command to the link (non-blocking; the sender thread acts).

        `xyz_m` / `vel_m_s`: the vehicle's position and velocity (world ENU), for HOLD.
        """
        with self._lock:
            if self._planner is None:
                self._pending_command = (cmd, xyz_m, vel_m_s)
            else:
                self._planner.set_command(cmd, xyz_m, vel_m_s)
        if cmd.kind is not CommandKind.NONE:
            self._wake.set()

    def send_command_long(self, cmd: CommandLong) -> None:
        """Queue any COMMAND_LONG through the ACK tracker (its outcome becomes a LinkEvent)."""
        with self._lock:
            self._tracker.submit(cmd)
        self._wake.set()

    # ----------------------------------------------------------------- internals

    def _event(self, kind: str, reason: str, **data: Any) -> None:
        self._events.append(LinkEvent(time.time_ns(), kind, reason, data))

    def _send(self, msg: Any) -> None:
        conn = self._conn
        if conn is None:
            return
        with self._send_lock:
            try:
                conn.mav.send(msg, force_mavlink1=self._wire_version == 1)
            except (OSError, ValueError) as err:
                self._event("send_error", f"send failed: {err}")

    def _reader(self) -> None:
        conn = self._conn
        while not self._stop.is_set():
            try:
                msg = conn.recv_match(blocking=True, timeout=0.05)
            except Exception as err:  # a serial device unplugged, a TCP peer gone
                self.error = err
                time.sleep(0.1)
                continue
            if msg is None:
                continue
            now = self._clock()
            stamp_ns = time.time_ns()
            for raw in self._raw_hooks:
                raw(bytes(msg.get_msgbuf() or b""), stamp_ns)
            notify = False
            with self._lock:
                notify = self._handle(msg, now, stamp_ns)
            if notify:
                for cb in self._listeners:
                    cb()

    def _handle(self, msg: Any, now: float, stamp_ns: int) -> bool:
        """One received message (lock held). Returns True on a new valid pose."""
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            if "CRC" in reason:
                self._counts["bad_crc"] += 1
            else:
                self._counts["garbage"] += 1
                self._counts["garbage_bytes"] += len(msg.get_msgbuf())
            return False
        if mtype.startswith("UNKNOWN_"):
            self._counts["unknown"] += 1
            return False
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if mtype == "HEARTBEAT":
            return self._on_heartbeat(msg, src, comp, now)
        if self._autopilot is None:
            return False  # before the vehicle's first HEARTBEAT: nothing to match it to
        if src != self._target_system:
            self._counts["foreign"] += 1
            return False
        self._counts["messages"] += 1
        if mtype in TELEMETRY_TYPES:
            if self._last_tel_s > -math.inf:
                self._max_tel_gap_s = max(self._max_tel_gap_s, now - self._last_tel_s)
            self._last_tel_s = now
            return self._fuser.update(msg, now, stamp_ns)
        if mtype == "COMMAND_ACK":
            target = getattr(msg, "target_system", 0)
            target_comp = getattr(msg, "target_component", 0)
            if target not in (0, self.source_system) or target_comp not in (
                0,
                self.source_component,
            ):
                return False  # another GCS's ACK (MAVProxy shares our system id 255)
            rec = self._tracker.on_ack(int(msg.command), int(msg.result), now, stamp_ns)
            if rec is not None:
                self._on_ack(rec, now)
            return False
        if mtype == "STATUSTEXT":
            text = str(msg.text).rstrip("\x00")
            self._event("statustext", text, severity=int(msg.severity))
            return False
        for hook in self._hooks:
            hook(msg, stamp_ns)
        return False

    def _on_heartbeat(self, msg: Any, src: int, comp: int, now: float) -> bool:
        ap = autopilot_from_heartbeat(int(msg.autopilot))
        if msg.type == MAV_TYPE_GCS or ap is None:
            self._counts["foreign"] += 1  # another ground station, a camera, a companion
            return False
        if self._autopilot is None:
            if self._target_system not in (0, src):
                self._counts["foreign"] += 1
                return False
            if self.requested_autopilot != "auto" and ap.value != self.requested_autopilot:
                self.error = LinkError(
                    f"--autopilot {self.requested_autopilot} but the vehicle's HEARTBEAT says "
                    f"{ap.value}"
                )
                return False
            self._target_system, self._target_component = src, comp
            self._autopilot = ap
            self._wire_version = wire_version(msg)
            self._planner = CommandPlanner(
                ap, lead_z_m=self.limits.lead_z_m, lead_xy_m=self.limits.lead_xy_m
            )
            if self._pending_command is not None:
                self._planner.set_command(*self._pending_command)
            self._event(
                "autopilot",
                f"{ap.value} system {src} component {comp} (MAVLink {self._wire_version})",
                autopilot=ap.value,
                system_id=src,
                mavlink_version=self._wire_version,
            )
            self._request_streams()
        elif src != self._target_system or comp != self._target_component:
            self._counts["foreign"] += 1
            return False
        self._counts["messages"] += 1
        self._last_hb_s = now
        mode = FlightMode(ap, int(msg.base_mode), int(msg.custom_mode))
        prev = self._mode
        self._mode = mode
        if prev is None or prev.name != mode.name or prev.armed != mode.armed:
            self._event(
                "mode",
                f"mode {mode.name}{'' if mode.armed else ' (disarmed)'}",
                mode=mode.name,
                armed=mode.armed,
            )
        assert self._planner is not None
        self._planner.on_mode(mode, now)
        self._drain_planner()
        return False

    def _request_streams(self) -> None:
        ids = _v20()
        assert self._autopilot is not None
        rates = self.stream_rates_hz
        if self._default_rates:
            rates = stream_rates_for(self._autopilot, rates)
        for name, hz in rates.items():
            msg_id = getattr(ids, f"MAVLINK_MSG_ID_{name}")
            interval_us = -1.0 if hz <= 0 else 1e6 / hz
            self._tracker.submit(
                CommandLong(
                    MAV_CMD.SET_MESSAGE_INTERVAL,
                    (float(msg_id), interval_us, 0.0, 0.0, 0.0, 0.0, 0.0),
                    label=f"rate {name}",
                )
            )

    def _on_ack(self, rec: AckRecord, now: float) -> None:
        self._acks.append(rec)
        if rec.accepted:
            self._event("ack", f"{rec.name} ({rec.label}): ACCEPTED", ack=rec.to_json())
        elif rec.result is None:
            self._event(
                "no_ack",
                f"{rec.name} ({rec.label}): no ACK after {rec.attempts} tries",
                ack=rec.to_json(),
            )
        else:
            self._event(
                "rejected", f"{rec.name} ({rec.label}): {rec.result_name}", ack=rec.to_json()
            )
        if self._planner is not None:
            self._planner.on_ack(rec, now)
            self._drain_planner()

    def _drain_planner(self) -> None:
        if self._planner is None:
            return
        for ev in self._planner.drain_events():
            self._event(ev.kind, ev.reason)

    def _update_status(self, now: float) -> None:
        if self._autopilot is None:
            return
        hb_age = now - self._last_hb_s
        tel_age = now - self._last_tel_s
        lim = self.limits
        reason = ""
        if tel_age > lim.telemetry_timeout_s:
            reason = f"telemetry silent for {tel_age:.2f} s"
        elif hb_age > lim.heartbeat_timeout_s:
            reason = f"heartbeat silent for {hb_age:.2f} s"
        if reason:
            if self._status == "connected":  # "connecting" stays so until telemetry flows
                self._status, self._lost_reason = "lost", reason
                self._losses += 1
                self._event(
                    "lost",
                    f"link lost: {reason}",
                    telemetry_age_s=_round(tel_age),
                    heartbeat_age_s=_round(hb_age),
                )
                if self._planner is not None:
                    self._planner.link_lost(now)
            elif self._status == "lost":
                self._lost_reason = reason
        elif not reason and self._status != "connected":
            prev = self._status
            self._status, self._lost_reason = "connected", ""
            if prev == "lost":
                self._event("restored", "link restored")
                if self._planner is not None:
                    self._planner.link_restored(now)
                self._request_streams()
            else:
                self._event("connected", f"connected to {self.uri}")

    def _sender(self) -> None:
        period = 1.0 / self.limits.setpoint_rate_hz
        next_hb = 0.0
        mav_v20 = _v20()
        while not self._stop.is_set():
            now = self._clock()
            msgs: list[Any] = []
            if now >= next_hb:
                next_hb = now + self.limits.gcs_heartbeat_period_s
                msgs.append(
                    mav_v20.MAVLink_heartbeat_message(
                        MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE, 3
                    )
                )
            with self._lock:
                self._update_status(now)
                msgs.extend(self._plan(now))
            for m in msgs:
                self._send(m)
            self._wake.wait(period)
            self._wake.clear()

    def _plan(self, now: float) -> list[Any]:
        """Messages to send on this sender tick (lock held)."""
        v = _v20()
        out: list[Any] = []
        stamp_ns = time.time_ns()
        if self._planner is not None:
            tel = self._fuser.snapshot(now)
            sp, cmds = self._planner.poll(now, tel.xyz_m)
            for c in cmds:
                self._tracker.submit(c, replace=True)
            if sp is not None:
                out.append(self._setpoint_msg(v, sp, now))
                self._sent_setpoints += 1
            self._drain_planner()
        if self._autopilot is not None and self._status != "lost":
            for c in self._tracker.due(now):
                out.append(
                    v.MAVLink_command_long_message(
                        self._target_system,
                        self._target_component,
                        c.command,
                        c.confirmation,
                        *c.params,
                    )
                )
        for rec in self._tracker.expire(now, stamp_ns):
            self._on_ack(rec, now)
        return out

    def _setpoint_msg(self, v: Any, sp: Setpoint, now: float) -> Any:
        return v.MAVLink_set_position_target_local_ned_message(
            int(now * 1000) & 0xFFFFFFFF,
            self._target_system,
            self._target_component,
            MAV_FRAME_LOCAL_NED,
            sp.type_mask,
            sp.north_m,
            sp.east_m,
            sp.down_m,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            sp.yaw_rad if math.isfinite(sp.yaw_rad) else 0.0,
            0.0,
        )


def parse_stream_rates(items: Sequence[str]) -> dict[str, float]:
    """["LOCAL_POSITION_NED=50", ...] -> {name: Hz} over the defaults.

    Raises:
        LinkError: an unknown message name or a bad rate.
    """
    rates = dict(DEFAULT_STREAM_RATES_HZ)
    ids = _v20()
    for item in items:
        name, _, value = item.partition("=")
        name = name.strip().upper()
        if not hasattr(ids, f"MAVLINK_MSG_ID_{name}"):
            raise LinkError(f"mavlink: unknown message {name!r} in a stream rate")
        try:
            rates[name] = float(value)
        except ValueError as err:
            raise LinkError(f"mavlink: bad rate {value!r} for {name}") from err
    return rates
