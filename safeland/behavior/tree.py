"""The landing behaviour tree (DESIGN step 6), in py_trees, with watchdogs and operator commands.

One `LandingTree` per pipeline: its own py_trees tree and one blackboard client in a namespace of
its own (no state shared between pipelines). It is ticked once per processed frame and on every
telemetry update (`LandingPipeline.step` / `.tick`) and never blocks.

The tree, top to bottom (a Sequence of bookkeeping nodes, then a Selector of modes by priority):

    SafeLand (Sequence)
      Read telemetry       latest pose / AGL / frame time into the blackboard
      Operator queue       drain operator commands; accept or refuse each with a reason
      Watchdogs            stale perception (> 1 s), invalid AGL or pose -> failsafe
      Monitor zone         every new frame: re-validate the spot (abort / pause / resume);
                           below the guard altitude a person in the guard ring pauses too
      Decide (Selector)
        Landing            committed at 2 m: land, no more decisions
        Failsafe           hold position while a watchdog trips
        Operator           operator pause (hold) or abort (climb to search altitude, hold)
        Abort              climb to the search altitude, then reroute (view, else history)
        Toward spot        approach (level flight), descend, paused
        Search             select the best spot in view, else fly along the heading

Transitions happen in "Monitor zone" and in the actions; the status of every node and the phase
go into each Decision.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import queue
import weakref
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import py_trees
from py_trees.common import Access, Status

from safeland.core.classes import CLASS_NAMES, UNKNOWN, class_id
from safeland.core.config import SafelandConfig
from safeland.core.decision import Command, CommandKind, Event, Phase
from safeland.core.operator import Abort, ClearOverride, OperatorCommand, Pause, Resume, SelectSpot
from safeland.core.pipeline import BehaviorInput, BehaviorOutput, ZoneChecker
from safeland.core.spots import LandingSpot, ZoneCheck, select_spot

__all__ = ["FlightState", "LandingTree", "INTERVENTION_KINDS"]

#: event kinds that are safety interventions (response latency is measured to the first)
INTERVENTION_KINDS: tuple[str, ...] = ("pause", "abort", "reroute")

_NS = 1_000_000_000
#: the search spiral's first leg, metres
_FIRST_LEG_M = 20.0
_ids = itertools.count()


@dataclass(slots=True)
class FlightState:
    """The tree's memory across ticks (lives on the tree's blackboard, one per tree)."""

    phase: Phase = Phase.SEARCH
    spot: LandingSpot | None = None
    #: "view", "history" or "operator"
    spot_source: str = ""
    override: bool = False
    approach_z_m: float = math.nan
    pause_start_ns: int | None = None
    #: pause time spent at the current spot (the 5 s budget covers repeated pauses)
    pause_used_ns: int = 0
    #: the pause is for a person in the guard ring only (nobody seen in the zone itself)
    pause_guard: bool = False
    clear_frames: int = 0
    aborting: bool = False
    abort_target: tuple[float, float, float] | None = None
    op_pause: bool = False
    op_hold: bool = False
    op_hold_target: tuple[float, float, float] | None = None
    committed: bool = False
    landed: bool = False
    first_tick_ns: int | None = None
    last_frame_ns: int | None = None
    watchdog: str = ""
    heading_rad: float | None = None
    #: search pattern: a square spiral (legs 20, 20, 40, 40, ... m) from where the search began
    #: (a reroute that finds no spot starts a new one)
    leg_start_xy: tuple[float, float] | None = None
    leg_m: float = _FIRST_LEG_M
    legs: int = 0


@dataclass(slots=True)
class _Tick:
    """What one tick sees and produces."""

    inp: BehaviorInput
    zone: ZoneChecker
    phase: Phase = Phase.SEARCH
    command: Command = field(default_factory=Command)
    events: list[Event] = field(default_factory=list)

    @property
    def stamp_ns(self) -> int:
        return self.inp.stamp_ns

    @property
    def xyz_m(self) -> tuple[float, float, float] | None:
        T = self.inp.T_world_body
        if T is None:
            return None
        return (float(T[0, 3]), float(T[1, 3]), float(T[2, 3]))

    @property
    def z_ground_m(self) -> float | None:
        xyz = self.xyz_m
        if xyz is None or self.inp.agl_m is None:
            return None
        return xyz[2] - self.inp.agl_m


class _Node(py_trees.behaviour.Behaviour):
    """A leaf with access to its tree's blackboard client and configuration."""

    def __init__(self, name: str, tree: LandingTree) -> None:
        super().__init__(name)
        self.tree = tree

    @property
    def st(self) -> FlightState:
        return self.tree.state

    @property
    def tk(self) -> _Tick:
        return self.tree._tick_ctx


class _Fn(_Node):
    """A leaf whose update is a method of the tree (keeps the logic in one readable place)."""

    def __init__(self, name: str, tree: LandingTree, fn: Callable[[], Status]) -> None:
        super().__init__(name, tree)
        self._fn = fn

    def update(self) -> Status:
        return self._fn()


class LandingTree:
    """The SafeLand behaviour tree; implements `safeland.core.pipeline.Behavior`.

    Args:
        config: the effective configuration (behavior, spots sections).
        resume_clear_frames: consecutive clear frames before a pause resumes.
        touchdown_agl_m: AGL at which a committed landing counts as landed.
    """

    def __init__(
        self,
        config: SafelandConfig | None = None,
        *,
        resume_clear_frames: int = 2,
        touchdown_agl_m: float = 0.1,
    ) -> None:
        self.config = config or SafelandConfig()
        self.bcfg = self.config.behavior
        self.r_safe_m = self.config.spots.r_safe_m
        self.safe_classes = tuple(class_id(n) for n in self.config.spots.safe_classes)
        self._rank = {c: i for i, c in enumerate(self.safe_classes)}
        self.reject_ns = int(self.bcfg.reject_s * _NS)
        self.resume_clear_frames = max(1, int(resume_clear_frames))
        self.touchdown_agl_m = touchdown_agl_m
        #: operator commands enter here (thread-safe); drained at the start of every tick
        self.commands: queue.Queue[OperatorCommand] = queue.Queue()
        self.namespace = f"/safeland/tree_{next(_ids)}_{id(self):x}"
        self.blackboard = py_trees.blackboard.Client(name="LandingTree", namespace=self.namespace)
        self.blackboard.register_key(key="state", access=Access.WRITE)
        self.blackboard.register_key(key="tick", access=Access.WRITE)
        self.blackboard.state = FlightState()
        self._finalizer = weakref.finalize(self, _release, self.blackboard)
        self.root = self._build()
        self.root.setup_with_descendants()

    # -- plumbing ----------------------------------------------------------------------------
    @property
    def state(self) -> FlightState:
        """The tree's memory (phase, spot, pause, holds); read it, do not modify it."""
        st: FlightState = self.blackboard.state
        return st

    @property
    def _tick_ctx(self) -> _Tick:
        tk: _Tick = self.blackboard.tick
        return tk

    def close(self) -> None:
        """Release the blackboard keys (also done when the tree is garbage collected)."""
        self._finalizer()

    def submit(self, cmd: OperatorCommand) -> None:
        """Queue an operator command for the next tick (safe from any thread)."""
        self.commands.put(cmd)

    def _build(self) -> py_trees.behaviour.Behaviour:
        def leaf(name: str, fn: Callable[[], Status]) -> _Fn:
            return _Fn(name, self, fn)

        seq = py_trees.composites.Sequence
        sel = py_trees.composites.Selector
        decide = sel(
            "Decide",
            memory=False,
            children=[
                seq(
                    "Landing",
                    memory=False,
                    children=[leaf("Committed?", self._is_committed), leaf("Land", self._land)],
                ),
                seq(
                    "Failsafe",
                    memory=False,
                    children=[
                        leaf("Watchdog tripped?", self._watchdog_tripped),
                        leaf("Failsafe hold", self._failsafe_hold),
                    ],
                ),
                seq(
                    "Operator",
                    memory=False,
                    children=[
                        leaf("Operator hold?", self._operator_active),
                        leaf("Operator hold", self._operator_hold),
                    ],
                ),
                seq(
                    "Abort",
                    memory=False,
                    children=[
                        leaf("Aborting?", self._is_aborting),
                        leaf("Climb to search altitude", self._climb),
                        leaf("Reroute", self._reroute),
                    ],
                ),
                seq(
                    "Toward spot",
                    memory=False,
                    children=[
                        leaf("Spot selected?", self._has_spot),
                        sel(
                            "Fly",
                            memory=False,
                            children=[
                                leaf("Approach", self._approach),
                                leaf("Paused", self._paused),
                                leaf("Descend", self._descend),
                            ],
                        ),
                    ],
                ),
                leaf("Search", self._search),
            ],
        )
        return seq(
            "SafeLand",
            memory=False,
            children=[
                leaf("Read telemetry", self._read),
                leaf("Operator queue", self._operator_queue),
                leaf("Watchdogs", self._watchdogs),
                leaf("Monitor zone", self._monitor),
                decide,
            ],
        )

    # -- the Behavior protocol ---------------------------------------------------------------
    def tick(self, inp: BehaviorInput, zone: ZoneChecker) -> BehaviorOutput:
        """Tick the tree once on a frame or telemetry update."""
        st = self.state
        self.blackboard.tick = _Tick(inp=inp, zone=zone, phase=st.phase)
        self.root.tick_once()
        tk = self._tick_ctx
        status = tuple((n.name, n.status.value) for n in _preorder(self.root))
        self.blackboard.tick = None
        return BehaviorOutput(
            phase=tk.phase,
            command=tk.command,
            selected=st.spot,
            tree_status=status,
            events=tuple(tk.events),
        )

    # -- helpers -----------------------------------------------------------------------------
    def _event(self, kind: str, reason: str = "", **data: Any) -> None:
        tk = self._tick_ctx
        tk.events.append(Event(tk.stamp_ns, kind, reason, data))

    def _set_phase(self, phase: Phase) -> None:
        self.state.phase = phase
        self._tick_ctx.phase = phase

    def _setpoint(self, x: float, y: float, z: float) -> None:
        self._tick_ctx.command = Command(CommandKind.SETPOINT, x, y, z)

    def _hold(self) -> None:
        self._tick_ctx.command = Command(CommandKind.HOLD)

    def _search_z(self) -> float | None:
        """World z of the search altitude above the current ground."""
        zg = self._tick_ctx.z_ground_m
        return None if zg is None else zg + self.bcfg.search_altitude_m

    def _climb_target(self) -> tuple[float, float, float] | None:
        """Hold xy, climb to the search altitude (or stay higher if already above it)."""
        tk = self._tick_ctx
        xyz, zs = tk.xyz_m, self._search_z()
        if xyz is None or zs is None:
            return None
        return (xyz[0], xyz[1], max(xyz[2], zs))

    def _spot_json(self, spot: LandingSpot | None) -> dict[str, Any] | None:
        return spot.to_json() if spot is not None else None

    def _select(self, spot: LandingSpot, source: str, kind: str, reason: str) -> None:
        st = self.state
        st.spot, st.spot_source = spot, source
        st.pause_start_ns, st.pause_used_ns, st.clear_frames = None, 0, 0
        xyz, zs = self._tick_ctx.xyz_m, self._search_z()
        st.approach_z_m = max(xyz[2], zs) if xyz is not None and zs is not None else math.nan
        self._set_phase(Phase.APPROACH)
        self._event(kind, reason, spot=spot.to_json(), source=source)

    def _abort(self, reason: str, *, source: str = "pipeline", guard: bool = False) -> None:
        st, tk = self.state, self._tick_ctx
        spot = st.spot
        if spot is not None:
            tk.inp.history.reject(
                spot.x_m,
                spot.y_m,
                tk.stamp_ns,
                until_ns=tk.stamp_ns + self.reject_ns,
                reason=reason,
            )
        self._event(
            "abort",
            reason,
            spot=self._spot_json(spot),
            source=source,
            agl_m=tk.inp.agl_m,
            phase=st.phase.value,
            guard=guard,
        )
        st.spot, st.spot_source, st.override = None, "", False
        st.pause_start_ns, st.clear_frames = None, 0
        st.aborting = True
        st.abort_target = self._climb_target()
        self._set_phase(Phase.ABORT_CLIMB)

    def _pause(self, zc: ZoneCheck) -> None:
        st = self.state
        st.pause_start_ns = self._tick_ctx.stamp_ns
        st.clear_frames = 0
        st.pause_guard = not zc.has_dynamic
        self._set_phase(Phase.PAUSED)
        self._event(
            "pause",
            zc.reason(),
            spot=self._spot_json(st.spot),
            source="pipeline",
            agl_m=self._tick_ctx.inp.agl_m,
            guard=st.pause_guard,
            nearest_m=None if zc.nearest_dynamic_m is None else round(zc.nearest_dynamic_m, 2),
        )

    def _pause_elapsed_ns(self) -> int:
        st = self.state
        now = self._tick_ctx.stamp_ns
        run = 0 if st.pause_start_ns is None else now - st.pause_start_ns
        return st.pause_used_ns + run

    # -- bookkeeping leaves ------------------------------------------------------------------
    def _read(self) -> Status:
        st, tk = self.state, self._tick_ctx
        if st.first_tick_ns is None:
            st.first_tick_ns = tk.stamp_ns
        if tk.inp.perceived:
            st.last_frame_ns = tk.stamp_ns
        T = tk.inp.T_world_body
        if st.heading_rad is None and T is not None:
            st.heading_rad = math.atan2(float(T[1, 0]), float(T[0, 0]))
        return Status.SUCCESS

    def _watchdogs(self) -> Status:
        st, tk = self.state, self._tick_ctx
        if st.committed:
            return Status.SUCCESS
        reasons: list[str] = []
        if tk.inp.T_world_body is None:
            reasons.append("pose invalid")
        if tk.inp.agl_m is None:
            reasons.append("AGL invalid")
        stale_ns = int(self.bcfg.stale_perception_s * _NS)
        ref = st.last_frame_ns if st.last_frame_ns is not None else st.first_tick_ns
        if ref is not None and tk.stamp_ns - ref > stale_ns:
            what = "no frame yet" if st.last_frame_ns is None else "perception stale"
            reasons.append(f"{what} ({(tk.stamp_ns - ref) / _NS:.2f} s)")
        reason = "; ".join(reasons)
        if reasons and tk.inp.warnings:
            reason += " [" + "; ".join(tk.inp.warnings) + "]"
        was = st.watchdog
        st.watchdog = reason
        if reason and not was:
            self._event("watchdog", reason, tripped=True)
        elif was and not reason:
            self._event("watchdog", "cleared", tripped=False)
        return Status.SUCCESS

    def _monitor(self) -> Status:
        """Re-validate the selected spot on every new frame; time the pause."""
        st, tk = self.state, self._tick_ctx
        if st.committed or st.watchdog or st.spot is None or st.aborting:
            return Status.SUCCESS
        agl = tk.inp.agl_m
        assert agl is not None  # the watchdog trips without it
        guard = (
            st.phase in (Phase.DESCEND, Phase.PAUSED)
            and self.bcfg.guard_m > 0.0
            and agl < self.bcfg.guard_altitude_m
        )
        # one zone check per frame (none on telemetry ticks: the map only changes with a frame)
        zc = tk.zone(st.spot.x_m, st.spot.y_m, guard=guard) if tk.inp.perceived else None
        if st.phase is Phase.PAUSED and self._pause_elapsed_ns() >= int(self.bcfg.pause_s * _NS):
            if zc is not None and not _blocked(zc):
                pass  # cleared on this very frame: resume below
            else:
                self._abort(f"zone not clear after {self.bcfg.pause_s:g} s", guard=st.pause_guard)
                return Status.SUCCESS
        if zc is None or st.op_pause:
            return Status.SUCCESS
        if not zc.in_map:
            return Status.SUCCESS
        high = agl >= self.bcfg.min_radius_altitude_m
        if st.phase in (Phase.APPROACH, Phase.DESCEND):
            if high and (zc.has_dynamic or zc.has_unsafe):
                self._abort(zc.reason())
            elif st.phase is Phase.DESCEND and _blocked(zc):
                self._pause(zc)
        elif st.phase is Phase.PAUSED:
            if high and (zc.has_dynamic or zc.has_unsafe):
                self._abort(zc.reason())  # the guard paused high up; now it is in the zone
            elif _blocked(zc):
                st.clear_frames = 0
                st.pause_guard = st.pause_guard and not zc.has_dynamic
            else:
                st.clear_frames += 1
                if st.clear_frames >= self.resume_clear_frames:
                    st.pause_used_ns = self._pause_elapsed_ns()
                    st.pause_start_ns = None
                    self._set_phase(Phase.DESCEND)
                    self._event(
                        "resume",
                        "landing zone clear",
                        spot=self._spot_json(st.spot),
                        paused_s=round(st.pause_used_ns / _NS, 3),
                    )
        return Status.SUCCESS

    # -- operator ----------------------------------------------------------------------------
    def _operator_queue(self) -> Status:
        while True:
            try:
                cmd = self.commands.get_nowait()
            except queue.Empty:
                break
            ok, reason = self._apply_operator(cmd)
            data: dict[str, Any] = {
                "command": type(cmd).__name__,
                "client_id": cmd.client_id,
                "cmd_stamp_ns": cmd.stamp_ns,
                "accepted": ok,
            }
            if isinstance(cmd, SelectSpot):
                data.update(x_m=cmd.x_m, y_m=cmd.y_m)
            self._event("operator", reason, **data)
        return Status.SUCCESS

    def _apply_operator(self, cmd: OperatorCommand) -> tuple[bool, str]:
        st, tk = self.state, self._tick_ctx
        if st.landed:
            return False, "landed"
        if st.committed:
            return False, "committed to landing below the landing altitude; no more decisions"
        if isinstance(cmd, Abort):
            if st.spot is not None:
                tk.inp.history.reject(
                    st.spot.x_m,
                    st.spot.y_m,
                    tk.stamp_ns,
                    until_ns=tk.stamp_ns + self.reject_ns,
                    reason="operator abort",
                )
            self._event(
                "abort",
                "operator abort",
                spot=self._spot_json(st.spot),
                source="operator",
                client_id=cmd.client_id,
            )
            st.spot, st.spot_source, st.override = None, "", False
            st.aborting, st.op_pause = False, False
            st.pause_start_ns, st.clear_frames = None, 0
            st.op_hold = True
            st.op_hold_target = self._climb_target()
            self._set_phase(Phase.SEARCH)
            return True, "abort: climbing to the search altitude and holding"
        if isinstance(cmd, Pause):
            if st.op_pause:
                return False, "already paused by the operator"
            st.op_pause = True
            self._event("pause", "operator pause", source="operator", client_id=cmd.client_id)
            return True, "holding position until resume"
        if isinstance(cmd, Resume):
            if st.op_pause:
                st.op_pause = False
                self._event("resume", "operator resume", source="operator")
                return True, "resumed"
            if st.op_hold:
                st.op_hold, st.op_hold_target = False, None
                self._set_phase(Phase.SEARCH)
                return True, "resumed: searching for a spot"
            return False, "nothing to resume"
        if isinstance(cmd, SelectSpot):
            return self._operator_spot(cmd)
        if isinstance(cmd, ClearOverride):
            if not st.override:
                return False, "no operator spot to clear"
            st.override, st.spot, st.spot_source = False, None, ""
            st.pause_start_ns, st.clear_frames = None, 0
            self._set_phase(Phase.SEARCH)
            return True, "operator spot cleared; choosing automatically"
        return False, f"unknown command {type(cmd).__name__}"

    def _operator_spot(self, cmd: SelectSpot) -> tuple[bool, str]:
        """Validate an operator's spot like any spot: in the map, observed, safe, no obstacle."""
        st, tk = self.state, self._tick_ctx
        if st.watchdog:
            return False, f"failsafe hold ({st.watchdog})"
        snap = tk.inp.snapshot
        if snap is None:
            return False, "no map yet"
        zc = tk.zone(cmd.x_m, cmd.y_m)
        if not zc.in_map:
            return False, "spot outside the map"
        if zc.has_dynamic or zc.has_unsafe:
            return False, zc.reason()
        total = math.pi * (self.r_safe_m / snap.cell_m) ** 2
        unknown = zc.unknown_cells / max(total, 1.0)
        if unknown > 0.2:
            return False, f"landing zone not observed ({unknown:.0%} unknown)"
        r, c = snap.cell_of(cmd.x_m, cmd.y_m)
        cls = (
            int(snap.classes[r, c])
            if 0 <= r < snap.classes.shape[0] and 0 <= c < snap.classes.shape[1]
            else UNKNOWN
        )
        if cls not in self.safe_classes:
            cls = self.safe_classes[0]
        spot = LandingSpot(cmd.x_m, cmd.y_m, self.r_safe_m, cls)
        st.override = True
        st.aborting, st.op_hold, st.op_pause, st.op_hold_target = False, False, False, None
        self._select(spot, "operator", "spot_selected", f"operator spot ({CLASS_NAMES[cls]})")
        return True, "spot accepted"

    # -- decision leaves ---------------------------------------------------------------------
    def _is_committed(self) -> Status:
        return Status.SUCCESS if self.state.committed else Status.FAILURE

    def _land(self) -> Status:
        st, tk = self.state, self._tick_ctx
        tk.command = Command(CommandKind.LAND)
        agl = tk.inp.agl_m
        if not st.landed and agl is not None and agl <= self.touchdown_agl_m:
            st.landed = True
            self._set_phase(Phase.LANDED)
            self._event("landed", "touchdown", spot=self._spot_json(st.spot))
        tk.phase = st.phase
        return Status.SUCCESS if st.landed else Status.RUNNING

    def _watchdog_tripped(self) -> Status:
        return Status.SUCCESS if self.state.watchdog else Status.FAILURE

    def _failsafe_hold(self) -> Status:
        self._hold()
        self._tick_ctx.phase = Phase.FAILSAFE_HOLD
        return Status.RUNNING

    def _operator_active(self) -> Status:
        st = self.state
        return Status.SUCCESS if (st.op_pause or st.op_hold) else Status.FAILURE

    def _operator_hold(self) -> Status:
        st = self.state
        if st.op_hold and st.op_hold_target is not None:
            self._setpoint(*st.op_hold_target)
        else:
            self._hold()
        self._tick_ctx.phase = Phase.OPERATOR_HOLD
        return Status.RUNNING

    def _is_aborting(self) -> Status:
        return Status.SUCCESS if self.state.aborting else Status.FAILURE

    def _climb(self) -> Status:
        st, tk = self.state, self._tick_ctx
        if st.abort_target is None:
            st.abort_target = self._climb_target()
        tgt = st.abort_target
        xyz = tk.xyz_m
        assert tgt is not None and xyz is not None
        self._setpoint(*tgt)
        tk.phase = Phase.ABORT_CLIMB
        if abs(xyz[2] - tgt[2]) > 0.5:
            return Status.RUNNING
        return Status.SUCCESS

    def _usable(self, spot: LandingSpot, *, from_history: bool) -> bool | None:
        """None when the map rules the spot out, else whether its guard ring is clear.

        Ruled out: someone in its zone within the last second (a missed detection turns the
        cells under a person standing on a spot back to grass for a frame, and that spot then
        tops the distance transform again: choosing it aborts on the next frame) or, for a
        history entry, an obstacle or unsafe cell in its zone (seen before a person stopped
        there). A candidate of this frame has a clear zone on this map by construction
        (clearance >= r_safe). A person in the guard ring does not rule a spot out: it only
        ranks below spots with a clear ring (in a crowd every spot may have someone within
        r_safe + guard_m, and by the time the drone is down at the guard altitude they may have
        moved; if not, the guard pauses the descent there)."""
        zc = self._tick_ctx.zone(spot.x_m, spot.y_m, guard=self.bcfg.guard_m > 0.0)
        if zc.had_dynamic or (from_history and (zc.has_dynamic or zc.has_unsafe)):
            return None
        return not zc.has_dynamic_near

    def _in_view(self) -> tuple[list[LandingSpot], list[LandingSpot]]:
        """This frame's usable candidates: (guard ring clear, someone in the ring)."""
        tk = self._tick_ctx
        clear: list[LandingSpot] = []
        ringed: list[LandingSpot] = []
        for c in tk.inp.candidates:
            if tk.inp.history.is_rejected(c.x_m, c.y_m, tk.stamp_ns):
                continue
            ok = self._usable(c, from_history=False)
            if ok is not None:
                (clear if ok else ringed).append(c)
        return clear, ringed

    def _best_of_view(self, spots: list[LandingSpot]) -> LandingSpot | None:
        xyz = self._tick_ctx.xyz_m
        return select_spot(
            spots,
            safe_classes=self.safe_classes,
            policy=self.config.spots.policy,
            uav_xy_m=(xyz[0], xyz[1]) if xyz is not None else None,
        )

    def _in_history(self) -> tuple[LandingSpot | None, LandingSpot | None]:
        """The history's best usable spot with a clear guard ring, else (None, its best with
        someone in the ring); zone checks stop at the first clear one."""
        tk = self._tick_ctx
        xyz = tk.xyz_m
        near = (xyz[0], xyz[1]) if xyz is not None else None
        ringed: LandingSpot | None = None
        for s in tk.inp.history.ranked(tk.stamp_ns, rank=self._rank, near_xy_m=near):
            ok = self._usable(s, from_history=True)
            if ok:
                return s, None
            if ok is not None and ringed is None:
                ringed = s
        return None, ringed

    def _choose(self, *, history: bool) -> tuple[LandingSpot, str] | None:
        """The spot to fly to and its source: a clear-ring spot in view, then one from the
        history (when `history`), then the same two with someone in the ring."""
        clear, ringed = self._in_view()
        best = self._best_of_view(clear)
        if best is not None:
            return best, "view"  # the usual case: no history zone checks on this frame
        h_clear, h_ringed = self._in_history() if history else (None, None)
        for spot, source in (
            (h_clear, "history"),
            (self._best_of_view(ringed), "view"),
            (h_ringed, "history"),
        ):
            if spot is not None:
                return spot, source
        return None

    def _reroute(self) -> Status:
        st, tk = self.state, self._tick_ctx
        if not tk.inp.perceived:
            return Status.RUNNING  # wait for a frame at this altitude
        st.aborting, st.abort_target = False, None
        pick = self._choose(history=True)
        if pick is not None:
            spot, source = pick
            why = "new spot in view" if source == "view" else "spot from the landing history"
            self._select(spot, source, "reroute", why)
            return self._approach_command()
        self._set_phase(Phase.SEARCH)
        self._event("reroute", "no spot in view or history: searching", source="none")
        # a new spiral from here: the one of an earlier search, grown to 60-80 m legs, took the
        # drone out of the map (100 m around it) and away from the history's spots, which come
        # back once their rejection runs out or the person walks off
        st.leg_start_xy, st.leg_m, st.legs = None, _FIRST_LEG_M, 0
        return self._search()

    def _has_spot(self) -> Status:
        return Status.SUCCESS if self.state.spot is not None else Status.FAILURE

    def _approach_command(self) -> Status:
        """Fly level to the waypoint above the spot (climbing first when low)."""
        st, tk = self.state, self._tick_ctx
        spot, xyz = st.spot, tk.xyz_m
        assert spot is not None and xyz is not None
        z = st.approach_z_m if math.isfinite(st.approach_z_m) else xyz[2]
        d = math.hypot(spot.x_m - xyz[0], spot.y_m - xyz[1])
        if xyz[2] < z - 0.5 and d > 2.0 * self.bcfg.waypoint_tolerance_m:
            self._setpoint(xyz[0], xyz[1], z)
        else:
            self._setpoint(spot.x_m, spot.y_m, z)
        return Status.RUNNING

    def _approach(self) -> Status:
        st, tk = self.state, self._tick_ctx
        if st.phase is not Phase.APPROACH:
            return Status.FAILURE
        spot, xyz = st.spot, tk.xyz_m
        assert spot is not None and xyz is not None
        d = math.hypot(spot.x_m - xyz[0], spot.y_m - xyz[1])
        if d > self.bcfg.waypoint_tolerance_m:
            return self._approach_command()
        self._set_phase(Phase.DESCEND)
        self._event("descend", "above the spot", spot=spot.to_json())
        return Status.FAILURE  # hand over to Descend on this tick

    def _paused(self) -> Status:
        if self.state.phase is not Phase.PAUSED:
            return Status.FAILURE
        self._hold()
        return Status.RUNNING

    def _descend(self) -> Status:
        st, tk = self.state, self._tick_ctx
        if st.phase is not Phase.DESCEND:
            return Status.FAILURE
        spot, agl, zg = st.spot, tk.inp.agl_m, tk.z_ground_m
        assert spot is not None and agl is not None and zg is not None
        if agl <= self.bcfg.landing_altitude_m:
            st.committed = True
            self._set_phase(Phase.LANDING)
            tk.command = Command(CommandKind.LAND)
            self._event(
                "landing", "committed at the landing altitude", spot=spot.to_json(), agl_m=agl
            )
            return Status.RUNNING
        # aim below the commit altitude so the descent passes it at speed
        self._setpoint(spot.x_m, spot.y_m, zg + self.bcfg.landing_altitude_m - 0.5)
        return Status.RUNNING

    def _search(self) -> Status:
        st, tk = self.state, self._tick_ctx
        self._set_phase(Phase.SEARCH)
        xyz, zs = tk.xyz_m, self._search_z()
        assert xyz is not None and zs is not None
        if xyz[2] < zs - 0.5:
            self._setpoint(xyz[0], xyz[1], zs)  # climb to the search altitude first
            return Status.RUNNING
        if tk.inp.perceived:
            pick = self._choose(history=st.legs > 0)
            if pick is not None:
                spot, source = pick
                why = "best spot in view" if source == "view" else "spot from the landing history"
                self._select(spot, source, "spot_selected", why)
                return self._approach_command()
        # a square spiral, so a long search stays around where it began
        if st.leg_start_xy is None:
            st.leg_start_xy = (xyz[0], xyz[1])
        if math.hypot(xyz[0] - st.leg_start_xy[0], xyz[1] - st.leg_start_xy[1]) >= st.leg_m:
            st.heading_rad = (st.heading_rad or 0.0) + math.pi / 2
            st.leg_start_xy = (xyz[0], xyz[1])
            st.legs += 1
            if st.legs % 2 == 0:
                st.leg_m += _FIRST_LEG_M  # legs 20, 20, 40, 40, 60, ... m
        heading = st.heading_rad or 0.0
        lead = self.bcfg.search_speed_m_s * 1.0  # a carrot one second ahead
        self._setpoint(
            xyz[0] + lead * math.cos(heading), xyz[1] + lead * math.sin(heading), max(xyz[2], zs)
        )
        return Status.RUNNING


def _blocked(zc: ZoneCheck) -> bool:
    """A dynamic obstacle in the zone, or a person in the guard ring (when it was checked)."""
    return zc.has_dynamic or zc.has_dynamic_near


def _preorder(node: py_trees.behaviour.Behaviour) -> Iterator[py_trees.behaviour.Behaviour]:
    """Nodes in tree order (parent before children), as the tree reads top to bottom."""
    yield node
    for child in node.children:
        yield from _preorder(child)


def _release(client: py_trees.blackboard.Client) -> None:
    with contextlib.suppress(Exception):  # interpreter shutdown
        client.unregister(clear=True)
