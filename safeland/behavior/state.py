"""The landing tree's blackboard: its keys, the small records behind them, and a read-only view.

Each `LandingTree` owns one namespace on the py_trees blackboard. Every behaviour registers the
keys it reads (`Access.READ`) and the keys it changes (`Access.WRITE`); a record under a key is
changed in place only by behaviours that registered write access to that key.

Keys, by lifetime:

- per tick, written by the tree before it ticks: `inp` (`BehaviorInput`), `zone` (`ZoneChecker`);
  reset by the tree: `command` (`Command`), `events` (`list[Event]`); written by "Check zone":
  `zone_check` (`ZoneCheck | None`, this frame's check of the selected spot).
- memory across ticks: `target`, `pause`, `abort`, `operator`, `clock`, `search` (the records
  below), `committed`, `landed` (bool) and `watchdog` (str, the tripped reasons or "").
- written by the tree after a tick: `phase`, derived from the branch that ran (never set by a
  behaviour).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import py_trees

from safeland.core.classes import class_id
from safeland.core.config import BehaviorConfig, SafelandConfig
from safeland.core.decision import Command, Phase
from safeland.core.pipeline import BehaviorInput
from safeland.core.spots import LandingSpot, ZoneCheck

__all__ = [
    "NS",
    "FIRST_LEG_M",
    "AbortClimb",
    "FlightView",
    "FrameClock",
    "OperatorHold",
    "PauseClock",
    "SearchPattern",
    "Settings",
    "Target",
    "MEMORY",
    "PER_TICK",
    "blocked",
    "climb_target",
    "search_z_m",
    "toward_phase",
    "xyz_m",
    "z_ground_m",
]

NS = 1_000_000_000
#: the search spiral's first leg, metres
FIRST_LEG_M = 20.0


@dataclass(frozen=True, slots=True)
class Settings:
    """What every behaviour of one tree is configured with (from `SafelandConfig`)."""

    behavior: BehaviorConfig
    r_safe_m: float
    #: the safe classes in preference order, and each one's rank in it
    safe_classes: tuple[int, ...]
    rank: dict[int, int]
    #: the spot-choice policy (`spots.policy`)
    policy: str
    #: how long an aborted spot stays out of the choice
    reject_ns: int
    #: consecutive clear frames before a pause resumes
    resume_clear_frames: int
    #: AGL at which a committed landing counts as landed
    touchdown_agl_m: float

    @classmethod
    def from_config(
        cls, config: SafelandConfig, *, resume_clear_frames: int, touchdown_agl_m: float
    ) -> Settings:
        safe = tuple(class_id(n) for n in config.spots.safe_classes)
        return cls(
            behavior=config.behavior,
            r_safe_m=config.spots.r_safe_m,
            safe_classes=safe,
            rank={c: i for i, c in enumerate(safe)},
            policy=config.spots.policy,
            reject_ns=int(config.behavior.reject_s * NS),
            resume_clear_frames=max(1, int(resume_clear_frames)),
            touchdown_agl_m=touchdown_agl_m,
        )

    @property
    def pause_ns(self) -> int:
        """The pause budget at one spot."""
        return int(self.behavior.pause_s * NS)


@dataclass(slots=True)
class Target:
    """The spot the drone flies to (key `target`)."""

    spot: LandingSpot | None = None
    #: "view", "history" or "operator"
    source: str = ""
    #: the operator chose it
    override: bool = False
    #: the altitude of the level flight to it (world z)
    approach_z_m: float = math.nan
    #: reached the waypoint above it: descending (or paused)
    above: bool = False

    def clear(self) -> None:
        """No spot any more."""
        self.spot, self.source, self.override, self.above = None, "", False, False


@dataclass(slots=True)
class PauseClock:
    """The pause at the current spot (key `pause`); running while `start_ns` is set."""

    start_ns: int | None = None
    #: pause time spent at the current spot (the 5 s budget covers repeated pauses)
    used_ns: int = 0
    #: the pause is for a person in the guard ring only (nobody seen in the zone itself)
    guard: bool = False
    clear_frames: int = 0

    @property
    def running(self) -> bool:
        return self.start_ns is not None

    def elapsed_ns(self, now_ns: int) -> int:
        """Pause time used at this spot, the running pause included."""
        run = 0 if self.start_ns is None else now_ns - self.start_ns
        return self.used_ns + run


@dataclass(slots=True)
class AbortClimb:
    """An abort in progress: climb to the search altitude, then reroute (key `abort`)."""

    active: bool = False
    target_xyz_m: tuple[float, float, float] | None = None


@dataclass(slots=True)
class OperatorHold:
    """The operator's pause (hold here) or abort (climb and hold) (key `operator`)."""

    pause: bool = False
    hold: bool = False
    hold_xyz_m: tuple[float, float, float] | None = None

    @property
    def active(self) -> bool:
        return self.pause or self.hold


@dataclass(slots=True)
class FrameClock:
    """When the tree first ticked and last saw a frame (key `clock`), for the watchdog."""

    first_tick_ns: int | None = None
    last_frame_ns: int | None = None


@dataclass(slots=True)
class SearchPattern:
    """A square spiral (legs 20, 20, 40, 40, ... m) from where the search began (key `search`);
    a reroute that finds no spot starts a new one."""

    heading_rad: float | None = None
    leg_start_xy: tuple[float, float] | None = None
    leg_m: float = FIRST_LEG_M
    legs: int = 0

    def restart(self) -> None:
        """A new spiral from wherever the drone is next."""
        self.leg_start_xy, self.leg_m, self.legs = None, FIRST_LEG_M, 0


#: the tree's memory keys and their initial values
MEMORY: dict[str, Callable[[], Any]] = {
    "target": Target,
    "pause": PauseClock,
    "abort": AbortClimb,
    "operator": OperatorHold,
    "clock": FrameClock,
    "search": SearchPattern,
    "committed": lambda: False,
    "landed": lambda: False,
    "watchdog": str,
    "phase": lambda: Phase.SEARCH,
}
#: the keys that live for one tick
PER_TICK: dict[str, Callable[[], Any]] = {
    "inp": lambda: None,
    "zone": lambda: None,
    "zone_check": lambda: None,
    "command": Command,
    "events": list,
}


def toward_phase(target: Target, pause: PauseClock) -> Phase:
    """The phase of a flight toward a selected spot: approach, then descend, paused while the
    pause clock runs (a pause only starts during the descent)."""
    if pause.running:
        return Phase.PAUSED
    return Phase.DESCEND if target.above else Phase.APPROACH


def blocked(zc: ZoneCheck) -> bool:
    """A dynamic obstacle in the zone, or a person in the guard ring (when it was checked)."""
    return zc.has_dynamic or zc.has_dynamic_near


def xyz_m(inp: BehaviorInput) -> tuple[float, float, float] | None:
    """The body position in the world frame, if the pose is valid."""
    T = inp.T_world_body
    if T is None:
        return None
    return (float(T[0, 3]), float(T[1, 3]), float(T[2, 3]))


def z_ground_m(inp: BehaviorInput) -> float | None:
    """World z of the ground under the drone (from the AGL)."""
    xyz = xyz_m(inp)
    if xyz is None or inp.agl_m is None:
        return None
    return xyz[2] - inp.agl_m


def search_z_m(inp: BehaviorInput, s: Settings) -> float | None:
    """World z of the search altitude above the current ground."""
    zg = z_ground_m(inp)
    return None if zg is None else zg + s.behavior.search_altitude_m


def climb_target(inp: BehaviorInput, s: Settings) -> tuple[float, float, float] | None:
    """Hold xy, climb to the search altitude (or stay higher if already above it)."""
    xyz, zs = xyz_m(inp), search_z_m(inp, s)
    if xyz is None or zs is None:
        return None
    return (xyz[0], xyz[1], max(xyz[2], zs))


class FlightView:
    """A read-only view of one tree's memory under the names callers use (`LandingTree.state`)."""

    __slots__ = ("_bb",)

    def __init__(self, blackboard: py_trees.blackboard.Client) -> None:
        self._bb = blackboard

    @property
    def phase(self) -> Phase:
        """The phase of the last tick (SEARCH before the first)."""
        phase: Phase = self._bb.phase
        return phase

    @property
    def spot(self) -> LandingSpot | None:
        spot: LandingSpot | None = self._bb.target.spot
        return spot

    @property
    def spot_source(self) -> str:
        return str(self._bb.target.source)

    @property
    def override(self) -> bool:
        return bool(self._bb.target.override)

    @property
    def committed(self) -> bool:
        return bool(self._bb.committed)

    @property
    def landed(self) -> bool:
        return bool(self._bb.landed)

    @property
    def watchdog(self) -> str:
        return str(self._bb.watchdog)

    @property
    def aborting(self) -> bool:
        return bool(self._bb.abort.active)

    @property
    def paused(self) -> bool:
        return bool(self._bb.pause.running)

    @property
    def op_pause(self) -> bool:
        return bool(self._bb.operator.pause)

    @property
    def op_hold(self) -> bool:
        return bool(self._bb.operator.hold)

    @property
    def leg_m(self) -> float:
        return float(self._bb.search.leg_m)

    @property
    def legs(self) -> int:
        return int(self._bb.search.legs)
