"""The landing tree's behaviours: one class each, keys declared with read or write access.

Every behaviour follows the py_trees lifecycle: `__init__` holds its configuration (`Settings`) and
registers the blackboard keys it reads (`reads`) and changes (`writes`; write access also reads),
`setup()` connects (the operator queue), `update()` never blocks. A behaviour decides and writes the
command; the vehicle adapter acts. Which node ran gives the phase (`safeland.behavior.tree`); no
behaviour sets it.

The shared steps (select a spot, abort, pause, fly toward the spot) are functions over a
behaviour's own blackboard client, so each needs the keys it touches registered.
"""

from __future__ import annotations

import math
import queue
from typing import Any, ClassVar

import py_trees
from py_trees.common import Access, Status

from safeland.behavior.blackboard import attach_key_client
from safeland.behavior.choice import choose
from safeland.behavior.state import (
    FIRST_LEG_M,
    NS,
    Settings,
    blocked,
    climb_target,
    search_z_m,
    toward_phase,
    xyz_m,
    z_ground_m,
)
from safeland.behavior.ticking import GatedDecorator
from safeland.core.classes import CLASS_NAMES, UNKNOWN
from safeland.core.decision import Command, CommandKind, Event, Phase
from safeland.core.events import ABORT, PAUSE, REROUTE
from safeland.core.operator import Abort, ClearOverride, OperatorCommand, Pause, Resume, SelectSpot
from safeland.core.spots import LandingSpot, ZoneCheck

__all__ = [
    "AbortOnObstacle",
    "Approach",
    "BudgetSpent",
    "CheckZone",
    "ClimbToSearchAltitude",
    "Commit",
    "Descend",
    "FailsafeHold",
    "HeadForSpot",
    "HoldPause",
    "KeepPaused",
    "Land",
    "Leaf",
    "NoNewEvidence",
    "OperatorHoldLeaf",
    "OperatorQueue",
    "PauseBudget",
    "PauseForPeople",
    "ReachSearchAltitude",
    "ReadTelemetry",
    "ResumeWhenClear",
    "Reroute",
    "SearchAgain",
    "SpotInView",
    "Spiral",
    "WaitForFrame",
    "Watchdogs",
]

#: the keys that selecting a spot changes (and `inp` read)
_SELECT = ("target", "pause", "events")
#: the keys that an abort changes
_ABORT = ("target", "pause", "abort", "events")


def _register(
    client: py_trees.blackboard.Client, reads: tuple[str, ...], writes: tuple[str, ...]
) -> None:
    for key in reads:
        if key not in writes:
            client.register_key(key=key, access=Access.READ)
    for key in writes:
        client.register_key(key=key, access=Access.WRITE)


class Leaf(py_trees.behaviour.Behaviour):
    """A behaviour of one landing tree, with a blackboard client in that tree's namespace."""

    #: keys read; keys changed (write access, also read)
    reads: ClassVar[tuple[str, ...]] = ()
    writes: ClassVar[tuple[str, ...]] = ()

    def __init__(self, name: str, *, namespace: str, settings: Settings) -> None:
        super().__init__(name)
        self.settings = settings
        self.blackboard = attach_key_client(self, name=name, namespace=namespace)
        _register(self.blackboard, self.reads, self.writes)


# -- shared steps (over the caller's client) ----------------------------------------------------
def _emit(bb: Any, kind: str, reason: str = "", **data: Any) -> None:
    bb.events.append(Event(bb.inp.stamp_ns, kind, reason, data))


def _spot_json(spot: LandingSpot | None) -> dict[str, Any] | None:
    return spot.to_json() if spot is not None else None


def _setpoint(x: float, y: float, z: float) -> Command:
    return Command(CommandKind.SETPOINT, x, y, z)


def _select(bb: Any, s: Settings, spot: LandingSpot, source: str, kind: str, reason: str) -> None:
    """Fly to `spot` from now on: a fresh pause budget, approach at the search altitude or above."""
    inp, target, pause = bb.inp, bb.target, bb.pause
    target.spot, target.source, target.above = spot, source, False
    pause.start_ns, pause.used_ns, pause.clear_frames = None, 0, 0
    xyz, zs = xyz_m(inp), search_z_m(inp, s)
    target.approach_z_m = max(xyz[2], zs) if xyz is not None and zs is not None else math.nan
    _emit(bb, kind, reason, spot=spot.to_json(), source=source)


def _abort(bb: Any, s: Settings, reason: str, *, guard: bool = False) -> None:
    """Reject the spot for a while and start the climb to the search altitude."""
    inp, target, pause, abort = bb.inp, bb.target, bb.pause, bb.abort
    spot = target.spot
    if spot is not None:
        inp.history.reject(
            spot.x_m, spot.y_m, inp.stamp_ns, until_ns=inp.stamp_ns + s.reject_ns, reason=reason
        )
    _emit(
        bb,
        ABORT,
        reason,
        spot=_spot_json(spot),
        source="pipeline",
        agl_m=inp.agl_m,
        phase=toward_phase(target, pause).value,
        guard=guard,
    )
    target.clear()
    pause.start_ns, pause.clear_frames = None, 0
    abort.active, abort.target_xyz_m = True, climb_target(inp, s)


def _approach_command(bb: Any, s: Settings) -> Command:
    """Fly level to the waypoint above the spot (climbing first when low)."""
    target, xyz = bb.target, xyz_m(bb.inp)
    spot = target.spot
    assert spot is not None and xyz is not None
    z = target.approach_z_m if math.isfinite(target.approach_z_m) else xyz[2]
    d = math.hypot(spot.x_m - xyz[0], spot.y_m - xyz[1])
    if xyz[2] < z - 0.5 and d > 2.0 * s.behavior.waypoint_tolerance_m:
        return _setpoint(xyz[0], xyz[1], z)
    return _setpoint(spot.x_m, spot.y_m, z)


# -- bookkeeping --------------------------------------------------------------------------------
class ReadTelemetry(Leaf):
    """Note the first tick and the last frame (for the watchdog), and the initial heading."""

    reads = ("inp",)
    writes = ("clock", "search")

    def update(self) -> Status:
        bb = self.blackboard
        inp, clock = bb.inp, bb.clock
        if clock.first_tick_ns is None:
            clock.first_tick_ns = inp.stamp_ns
        if inp.perceived:
            clock.last_frame_ns = inp.stamp_ns
        T = inp.T_world_body
        search = bb.search
        if search.heading_rad is None and T is not None:
            search.heading_rad = math.atan2(float(T[1, 0]), float(T[0, 0]))
        return Status.SUCCESS


class OperatorQueue(Leaf):
    """Drain the operator's commands; accept or refuse each, with a reason, in an event.

    `setup(commands=queue)` connects it to the tree's thread-safe command queue.
    """

    reads = ("inp", "zone", "committed", "landed", "watchdog")
    writes = ("target", "pause", "abort", "operator", "events")

    def __init__(self, name: str, *, namespace: str, settings: Settings) -> None:
        super().__init__(name, namespace=namespace, settings=settings)
        self.commands: queue.Queue[OperatorCommand] | None = None

    def setup(self, **kwargs: Any) -> None:
        commands = kwargs.get("commands")
        if commands is None:
            raise KeyError(f"{self.name}: setup needs commands=<queue.Queue of operator commands>")
        self.commands = commands

    def update(self) -> Status:
        assert self.commands is not None, "OperatorQueue used before setup()"
        while True:
            try:
                cmd = self.commands.get_nowait()
            except queue.Empty:
                break
            ok, reason = self._apply(cmd)
            data: dict[str, Any] = {
                "command": type(cmd).__name__,
                "client_id": cmd.client_id,
                "cmd_stamp_ns": cmd.stamp_ns,
                "accepted": ok,
            }
            if isinstance(cmd, SelectSpot):
                data.update(x_m=cmd.x_m, y_m=cmd.y_m)
            _emit(self.blackboard, "operator", reason, **data)
        return Status.SUCCESS

    def _apply(self, cmd: OperatorCommand) -> tuple[bool, str]:
        bb, s = self.blackboard, self.settings
        if bb.landed:
            return False, "landed"
        if bb.committed:
            return False, "committed to landing below the landing altitude; no more decisions"
        inp, target, pause, op = bb.inp, bb.target, bb.pause, bb.operator
        if isinstance(cmd, Abort):
            spot = target.spot
            if spot is not None:
                inp.history.reject(
                    spot.x_m,
                    spot.y_m,
                    inp.stamp_ns,
                    until_ns=inp.stamp_ns + s.reject_ns,
                    reason="operator abort",
                )
            _emit(
                bb,
                ABORT,
                "operator abort",
                spot=_spot_json(spot),
                source="operator",
                client_id=cmd.client_id,
            )
            target.clear()
            bb.abort.active, op.pause = False, False
            pause.start_ns, pause.clear_frames = None, 0
            op.hold, op.hold_xyz_m = True, climb_target(inp, s)
            return True, "abort: climbing to the search altitude and holding"
        if isinstance(cmd, Pause):
            if op.pause:
                return False, "already paused by the operator"
            op.pause = True
            _emit(bb, PAUSE, "operator pause", source="operator", client_id=cmd.client_id)
            return True, "holding position until resume"
        if isinstance(cmd, Resume):
            if op.pause:
                op.pause = False
                _emit(bb, "resume", "operator resume", source="operator")
                return True, "resumed"
            if op.hold:
                op.hold, op.hold_xyz_m = False, None
                return True, "resumed: searching for a spot"
            return False, "nothing to resume"
        if isinstance(cmd, SelectSpot):
            return self._select_spot(cmd)
        if isinstance(cmd, ClearOverride):
            if not target.override:
                return False, "no operator spot to clear"
            target.clear()
            pause.start_ns, pause.clear_frames = None, 0
            return True, "operator spot cleared; choosing automatically"
        return False, f"unknown command {type(cmd).__name__}"

    def _select_spot(self, cmd: SelectSpot) -> tuple[bool, str]:
        """Validate an operator's spot like any spot: in the map, observed, safe, no obstacle."""
        bb, s = self.blackboard, self.settings
        if bb.watchdog:
            return False, f"failsafe hold ({bb.watchdog})"
        snap = bb.inp.snapshot
        if snap is None:
            return False, "no map yet"
        zc = bb.zone(cmd.x_m, cmd.y_m)
        if not zc.in_map:
            return False, "spot outside the map"
        if zc.has_dynamic or zc.has_unsafe:
            return False, zc.reason()
        total = math.pi * (s.r_safe_m / snap.cell_m) ** 2
        unknown = zc.unknown_cells / max(total, 1.0)
        if unknown > 0.2:
            return False, f"landing zone not observed ({unknown:.0%} unknown)"
        r, c = snap.cell_of(cmd.x_m, cmd.y_m)
        cls = (
            int(snap.classes[r, c])
            if 0 <= r < snap.classes.shape[0] and 0 <= c < snap.classes.shape[1]
            else UNKNOWN
        )
        if cls not in s.safe_classes:
            cls = s.safe_classes[0]
        spot = LandingSpot(cmd.x_m, cmd.y_m, s.r_safe_m, cls)
        bb.target.override = True
        op = bb.operator
        bb.abort.active, op.hold, op.pause, op.hold_xyz_m = False, False, False, None
        _select(bb, s, spot, "operator", "spot_selected", f"operator spot ({CLASS_NAMES[cls]})")
        return True, "spot accepted"


class Watchdogs(Leaf):
    """Stale perception (no frame for `stale_perception_s`), invalid AGL or pose: trip the
    failsafe (events when it trips and clears). Not checked once committed."""

    reads = ("inp", "committed", "clock")
    writes = ("watchdog", "events")

    def update(self) -> Status:
        bb, s = self.blackboard, self.settings
        if bb.committed:
            return Status.SUCCESS
        inp, clock = bb.inp, bb.clock
        reasons: list[str] = []
        if inp.T_world_body is None:
            reasons.append("pose invalid")
        if inp.agl_m is None:
            reasons.append("AGL invalid")
        stale_ns = int(s.behavior.stale_perception_s * NS)
        ref = clock.last_frame_ns if clock.last_frame_ns is not None else clock.first_tick_ns
        if ref is not None and inp.stamp_ns - ref > stale_ns:
            what = "no frame yet" if clock.last_frame_ns is None else "perception stale"
            reasons.append(f"{what} ({(inp.stamp_ns - ref) / NS:.2f} s)")
        reason = "; ".join(reasons)
        if reasons and inp.warnings:
            reason += " [" + "; ".join(inp.warnings) + "]"
        was = bb.watchdog
        bb.watchdog = reason
        if reason and not was:
            _emit(bb, "watchdog", reason, tripped=True)
        elif was and not reason:
            _emit(bb, "watchdog", "cleared", tripped=False)
        return Status.SUCCESS


# -- monitor zone: re-validate the selected spot on every frame ---------------------------------
class CheckZone(Leaf):
    """One zone check of the selected spot per frame (none on telemetry ticks: the map only
    changes with a frame); during the descent below the guard altitude it covers the guard ring."""

    reads = ("inp", "zone", "target", "pause")
    writes = ("zone_check",)

    def update(self) -> Status:
        bb, g = self.blackboard, self.settings.behavior
        inp, target = bb.inp, bb.target
        agl = inp.agl_m
        assert agl is not None and target.spot is not None  # the watchdog trips without an AGL
        guard = (
            toward_phase(target, bb.pause) in (Phase.DESCEND, Phase.PAUSED)
            and g.guard_m > 0.0
            and agl < g.guard_altitude_m
        )
        spot = target.spot
        bb.zone_check = bb.zone(spot.x_m, spot.y_m, guard=guard) if inp.perceived else None
        return Status.SUCCESS


class PauseBudget(GatedDecorator):
    """A timeout on the pause at one spot (`behavior.pause_s`, in frame time, over all pauses
    there): FAILURE without ticking the child once the budget is spent and this frame did not
    clear the zone; else the child's status."""

    def __init__(
        self, name: str, child: py_trees.behaviour.Behaviour, *, namespace: str, settings: Settings
    ) -> None:
        super().__init__(name=name, child=child)
        self.settings = settings
        self.blackboard = attach_key_client(self, name=name, namespace=namespace)
        _register(self.blackboard, ("inp", "pause", "zone_check"), ())

    def spent(self) -> bool:
        bb = self.blackboard
        pause = bb.pause
        if not pause.running or pause.elapsed_ns(bb.inp.stamp_ns) < self.settings.pause_ns:
            return False
        zc: ZoneCheck | None = bb.zone_check
        return not (zc is not None and not blocked(zc))  # cleared on this very frame: resume

    def gate(self) -> bool:
        return not self.spent()

    def update(self) -> Status:
        return self.decorated.status


class BudgetSpent(Leaf):
    """The pause budget is spent and the zone is not clear: abort."""

    reads = ("inp",)
    writes = _ABORT

    def update(self) -> Status:
        bb, s = self.blackboard, self.settings
        _abort(bb, s, f"zone not clear after {s.behavior.pause_s:g} s", guard=bb.pause.guard)
        return Status.SUCCESS


class NoNewEvidence(Leaf):
    """Nothing to decide: no frame on this tick, an operator pause, or the spot off the map."""

    reads = ("zone_check", "operator")

    def update(self) -> Status:
        bb = self.blackboard
        zc = bb.zone_check
        if zc is None or bb.operator.pause or not zc.in_map:
            return Status.SUCCESS
        return Status.FAILURE


class AbortOnObstacle(Leaf):
    """At or above the minimum-radius altitude (5 m) any dynamic obstacle or observed unsafe cell
    in the zone invalidates the spot: abort."""

    reads = ("inp", "zone_check")
    writes = _ABORT

    def update(self) -> Status:
        bb, s = self.blackboard, self.settings
        zc = bb.zone_check
        agl = bb.inp.agl_m
        if agl >= s.behavior.min_radius_altitude_m and (zc.has_dynamic or zc.has_unsafe):
            _abort(bb, s, zc.reason())
            return Status.SUCCESS
        return Status.FAILURE


class PauseForPeople(Leaf):
    """Descending, a dynamic obstacle in the zone (or a person in the guard ring): pause."""

    reads = ("inp", "zone_check", "target")
    writes = ("pause", "events")

    def update(self) -> Status:
        bb = self.blackboard
        zc, target, pause = bb.zone_check, bb.target, bb.pause
        if toward_phase(target, pause) is not Phase.DESCEND or not blocked(zc):
            return Status.FAILURE
        pause.start_ns = bb.inp.stamp_ns
        pause.clear_frames = 0
        pause.guard = not zc.has_dynamic
        _emit(
            bb,
            PAUSE,
            zc.reason(),
            spot=_spot_json(target.spot),
            source="pipeline",
            agl_m=bb.inp.agl_m,
            guard=pause.guard,
            nearest_m=None if zc.nearest_dynamic_m is None else round(zc.nearest_dynamic_m, 2),
        )
        return Status.SUCCESS


class KeepPaused(Leaf):
    """Paused and still blocked: the clear-frame count starts over; the pause stays a guard-ring
    pause only while nobody is seen in the zone itself."""

    reads = ("zone_check",)
    writes = ("pause",)

    def update(self) -> Status:
        bb = self.blackboard
        zc, pause = bb.zone_check, bb.pause
        if not pause.running or not blocked(zc):
            return Status.FAILURE
        pause.clear_frames = 0
        pause.guard = pause.guard and not zc.has_dynamic
        return Status.SUCCESS


class ResumeWhenClear(Leaf):
    """Paused and the zone clear: after `resume_clear_frames` clear frames in a row, resume the
    descent (the time paused counts against the spot's budget)."""

    reads = ("inp", "target")
    writes = ("pause", "events")

    def update(self) -> Status:
        bb = self.blackboard
        pause = bb.pause
        if not pause.running:
            return Status.FAILURE
        pause.clear_frames += 1
        if pause.clear_frames >= self.settings.resume_clear_frames:
            pause.used_ns = pause.elapsed_ns(bb.inp.stamp_ns)
            pause.start_ns = None
            _emit(
                bb,
                "resume",
                "landing zone clear",
                spot=_spot_json(bb.target.spot),
                paused_s=round(pause.used_ns / NS, 3),
            )
        return Status.SUCCESS


# -- decide: landing, failsafe, operator ---------------------------------------------------------
class Land(Leaf):
    """Committed: land, no more decisions; RUNNING until touchdown, then SUCCESS (LANDED)."""

    reads = ("inp", "target")
    writes = ("command", "landed", "events")

    def update(self) -> Status:
        bb = self.blackboard
        bb.command = Command(CommandKind.LAND)
        agl = bb.inp.agl_m
        if not bb.landed and agl is not None and agl <= self.settings.touchdown_agl_m:
            bb.landed = True
            _emit(bb, "landed", "touchdown", spot=_spot_json(bb.target.spot))
        return Status.SUCCESS if bb.landed else Status.RUNNING


class FailsafeHold(Leaf):
    """A watchdog tripped: hold position (never continue descending blind)."""

    writes = ("command",)

    def update(self) -> Status:
        self.blackboard.command = Command(CommandKind.HOLD)
        return Status.RUNNING


class OperatorHoldLeaf(Leaf):
    """The operator paused (hold here) or aborted (climb to the search altitude and hold)."""

    reads = ("operator",)
    writes = ("command",)

    def update(self) -> Status:
        bb = self.blackboard
        op = bb.operator
        if op.hold and op.hold_xyz_m is not None:
            bb.command = _setpoint(*op.hold_xyz_m)
        else:
            bb.command = Command(CommandKind.HOLD)
        return Status.RUNNING


# -- decide: abort ---------------------------------------------------------------------------------
class ClimbToSearchAltitude(Leaf):
    """Hold xy and climb to the search altitude; SUCCESS within 0.5 m of it."""

    reads = ("inp",)
    writes = ("abort", "command")

    def update(self) -> Status:
        bb = self.blackboard
        abort = bb.abort
        if abort.target_xyz_m is None:
            abort.target_xyz_m = climb_target(bb.inp, self.settings)
        tgt, xyz = abort.target_xyz_m, xyz_m(bb.inp)
        assert tgt is not None and xyz is not None
        bb.command = _setpoint(*tgt)
        if abs(xyz[2] - tgt[2]) > 0.5:
            return Status.RUNNING
        return Status.SUCCESS


class WaitForFrame(Leaf):
    """Reroute on a frame seen from the search altitude (RUNNING on telemetry ticks)."""

    reads = ("inp",)

    def update(self) -> Status:
        return Status.SUCCESS if self.blackboard.inp.perceived else Status.RUNNING


class Reroute(Leaf):
    """The abort ends here: pick a new spot in view, else one from the landing history."""

    reads = ("inp", "zone")
    writes = ("abort", *_SELECT)

    def update(self) -> Status:
        bb, s = self.blackboard, self.settings
        abort = bb.abort
        abort.active, abort.target_xyz_m = False, None
        pick = choose(bb.inp, bb.zone, s, history=True)
        if pick is None:
            return Status.FAILURE
        spot, source = pick
        why = "new spot in view" if source == "view" else "spot from the landing history"
        _select(bb, s, spot, source, REROUTE, why)
        return Status.SUCCESS


class SearchAgain(Leaf):
    """No spot in view or history: start a new search spiral here and hand over to Search
    (FAILURE). The spiral of an earlier search, grown to 60-80 m legs, took the drone out of the
    map (100 m around it) and away from the history's spots, which come back once their
    rejection runs out or the person walks off."""

    reads = ("inp",)
    writes = ("search", "events")

    def update(self) -> Status:
        bb = self.blackboard
        _emit(bb, REROUTE, "no spot in view or history: searching", source="none")
        bb.search.restart()
        return Status.FAILURE


class HeadForSpot(Leaf):
    """Fly level toward the spot just chosen (the descent starts on a later tick)."""

    reads = ("inp", "target")
    writes = ("command",)

    def update(self) -> Status:
        self.blackboard.command = _approach_command(self.blackboard, self.settings)
        return Status.RUNNING


# -- decide: toward the spot ---------------------------------------------------------------------
class Approach(Leaf):
    """Level flight to the waypoint above the spot; there, hand over to the descent on this very
    tick (a "descend" event, then FAILURE)."""

    reads = ("inp",)
    writes = ("target", "command", "events")

    def update(self) -> Status:
        bb, s = self.blackboard, self.settings
        target, xyz = bb.target, xyz_m(bb.inp)
        spot = target.spot
        assert spot is not None and xyz is not None
        d = math.hypot(spot.x_m - xyz[0], spot.y_m - xyz[1])
        if d > s.behavior.waypoint_tolerance_m:
            bb.command = _approach_command(bb, s)
            return Status.RUNNING
        target.above = True
        _emit(bb, "descend", "above the spot", spot=spot.to_json())
        return Status.FAILURE


class HoldPause(Leaf):
    """Paused: hold position while the monitor times the pause."""

    writes = ("command",)

    def update(self) -> Status:
        self.blackboard.command = Command(CommandKind.HOLD)
        return Status.RUNNING


class Commit(Leaf):
    """At the landing altitude (2 m): commit to the landing; from the next tick Land decides."""

    reads = ("inp", "target")
    writes = ("committed", "command", "events")

    def update(self) -> Status:
        bb = self.blackboard
        spot, agl = bb.target.spot, bb.inp.agl_m
        assert spot is not None and agl is not None
        bb.committed = True
        bb.command = Command(CommandKind.LAND)
        _emit(bb, "landing", "committed at the landing altitude", spot=spot.to_json(), agl_m=agl)
        return Status.RUNNING


class Descend(Leaf):
    """Descend over the spot, aiming below the commit altitude so the descent passes it at
    speed."""

    reads = ("inp", "target")
    writes = ("command",)

    def update(self) -> Status:
        bb = self.blackboard
        spot, zg = bb.target.spot, z_ground_m(bb.inp)
        assert spot is not None and zg is not None
        bb.command = _setpoint(
            spot.x_m, spot.y_m, zg + self.settings.behavior.landing_altitude_m - 0.5
        )
        return Status.RUNNING


# -- decide: search ------------------------------------------------------------------------------
class ReachSearchAltitude(Leaf):
    """Below the search altitude: climb to it first (RUNNING), else FAILURE."""

    reads = ("inp",)
    writes = ("command",)

    def update(self) -> Status:
        bb = self.blackboard
        xyz, zs = xyz_m(bb.inp), search_z_m(bb.inp, self.settings)
        assert xyz is not None and zs is not None
        if xyz[2] < zs - 0.5:
            bb.command = _setpoint(xyz[0], xyz[1], zs)
            return Status.RUNNING
        return Status.FAILURE


class SpotInView(Leaf):
    """On a frame, choose a spot (the history too once the spiral has turned): SUCCESS."""

    reads = ("inp", "zone", "search")
    writes = _SELECT

    def update(self) -> Status:
        bb, s = self.blackboard, self.settings
        if not bb.inp.perceived:
            return Status.FAILURE
        pick = choose(bb.inp, bb.zone, s, history=bb.search.legs > 0)
        if pick is None:
            return Status.FAILURE
        spot, source = pick
        why = "best spot in view" if source == "view" else "spot from the landing history"
        _select(bb, s, spot, source, "spot_selected", why)
        return Status.SUCCESS


class Spiral(Leaf):
    """Nothing to land on: fly a square spiral, so a long search stays around where it began."""

    reads = ("inp",)
    writes = ("search", "command")

    def update(self) -> Status:
        bb, s = self.blackboard, self.settings
        xyz, zs = xyz_m(bb.inp), search_z_m(bb.inp, s)
        assert xyz is not None and zs is not None
        sp = bb.search
        if sp.leg_start_xy is None:
            sp.leg_start_xy = (xyz[0], xyz[1])
        if math.hypot(xyz[0] - sp.leg_start_xy[0], xyz[1] - sp.leg_start_xy[1]) >= sp.leg_m:
            sp.heading_rad = (sp.heading_rad or 0.0) + math.pi / 2
            sp.leg_start_xy = (xyz[0], xyz[1])
            sp.legs += 1
            if sp.legs % 2 == 0:
                sp.leg_m += FIRST_LEG_M  # legs 20, 20, 40, 40, 60, ... m
        heading = sp.heading_rad or 0.0
        lead = s.behavior.search_speed_m_s * 1.0  # a carrot one second ahead
        bb.command = _setpoint(
            xyz[0] + lead * math.cos(heading), xyz[1] + lead * math.sin(heading), max(xyz[2], zs)
        )
        return Status.RUNNING
