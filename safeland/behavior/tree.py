"""The landing behaviour tree (docs/method.md §6) in py_trees, with watchdogs and operator commands.

One `LandingTree` per pipeline: its own py_trees tree and its own blackboard namespace (no state
shared between pipelines). It is ticked once per processed frame and on every telemetry update
(`LandingPipeline.step` / `.tick`) and never blocks. `build_tree` below is the whole tree in one
place; the behaviours are in `safeland.behavior.leaves`, the blackboard's keys and records in
`safeland.behavior.state`, the spot choice in `safeland.behavior.choice`.

The tree, top to bottom: a Sequence of bookkeeping, then a Selector of modes by priority, each mode
behind a guard (py_trees `EternalGuard`: checked on every tick, the branch is stopped when it
fails). The paper's three sequences are Search (at or above 15 m), Toward spot (re-validated on
every frame until 5 m, then only dynamic obstacles, with a 5 s pause budget) and Landing (the
commit at 2 m); the failsafe, operator and abort modes, the guard ring and the spot choice are
this project's.

    SafeLand (Sequence)
      Read telemetry        first tick / last frame (for the watchdog), initial heading
      Operator queue        drain operator commands; accept or refuse each with a reason
      Watchdogs             stale perception (> 1 s), invalid AGL or pose -> failsafe
      Monitor zone          re-validate the selected spot on every frame
        [Spot to check?]    a spot, not committed, no failsafe, no abort in progress
          Check zone        one zone check per frame (with the guard ring below 10 m)
          [pause budget]    timeout: 5 s of pause at this spot and the zone still not clear
            Zone verdict    at or above 5 m any obstacle aborts; descending, a person in the
                            zone or the guard ring pauses; paused, clear frames resume
          Budget spent      -> abort
      Decide (Selector)
        [committed]         Landing: land, no more decisions
        [watchdog tripped]  Failsafe: hold position
        [operator hold]     Operator: hold (pause) or climb to the search altitude and hold
        [aborting]          Abort: climb to the search altitude, then reroute (view, else
                            history); nothing found: a new search spiral (Search takes over)
        [spot selected]     Toward spot: [approach] level flight to the waypoint above it,
                            [paused] hold, [at 2 m] commit, else descend
        Search              climb to the search altitude first; a spot in view (and from the
                            history once the spiral has turned); else fly the square spiral

The phase is derived from the branch that ran (`_phase_of`): the deepest node on the running
path that names one; no behaviour sets it. The status of every node and the phase go into each
Decision.
"""

from __future__ import annotations

import contextlib
import itertools
import queue
import weakref
from collections.abc import Callable, Iterator
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Access, Status

from safeland.behavior import leaves as lv
from safeland.behavior.blackboard import KeyClient
from safeland.behavior.state import MEMORY, PER_TICK, FlightView, Settings
from safeland.behavior.ticking import compile_tick
from safeland.core.config import SafelandConfig
from safeland.core.decision import Phase
from safeland.core.operator import OperatorCommand
from safeland.core.pipeline import BehaviorInput, BehaviorOutput, ZoneChecker

__all__ = ["LandingTree", "build_tree"]

_ids = itertools.count()
#: a node's phase while it runs, and once it succeeded
PhaseMap = dict[Behaviour, tuple[Phase, Phase]]


def build_tree(namespace: str, settings: Settings) -> tuple[Behaviour, PhaseMap]:
    """The SafeLand tree over the blackboard namespace `namespace`, and the phase each branch
    stands for (see the module docstring for the picture)."""
    s, g = settings, settings.behavior
    phases: PhaseMap = {}

    def leaf(cls: type[lv.Leaf], name: str) -> lv.Leaf:
        return cls(name, namespace=namespace, settings=s)

    def seq(name: str, *children: Behaviour) -> Behaviour:
        return py_trees.composites.Sequence(name, memory=False, children=list(children))

    def sel(name: str, *children: Behaviour) -> Behaviour:
        return py_trees.composites.Selector(name, memory=False, children=list(children))

    def when(
        name: str, child: Behaviour, keys: tuple[str, ...], test: Callable[..., bool]
    ) -> Behaviour:
        return _guard(name, child, namespace=namespace, keys=keys, test=test)

    def phase(node: Behaviour, running: Phase, done: Phase | None = None) -> Behaviour:
        phases[node] = (running, done or running)
        return node

    monitor = sel(
        "Monitor zone",
        when(
            "Spot to check?",
            seq(
                "Re-validate",
                leaf(lv.CheckZone, "Check zone"),
                sel(
                    "Pause budget",
                    lv.PauseBudget(
                        f"Within {g.pause_s:g} s of pause?",
                        sel(
                            "Zone verdict",
                            leaf(lv.NoNewEvidence, "No new frame"),
                            leaf(
                                lv.AbortOnObstacle,
                                f"Obstacle at or above {g.min_radius_altitude_m:g} m: abort",
                            ),
                            leaf(lv.PauseForPeople, "Person near: pause"),
                            leaf(lv.KeepPaused, "Still blocked"),
                            leaf(lv.ResumeWhenClear, "Clear: resume"),
                            py_trees.behaviours.Success("Zone clear"),
                        ),
                        namespace=namespace,
                        settings=s,
                    ),
                    leaf(lv.BudgetSpent, "Pause budget spent: abort"),
                ),
            ),
            ("committed", "watchdog", "target", "abort"),
            lambda committed, watchdog, target, abort: (
                not committed and not watchdog and target.spot is not None and not abort.active
            ),
        ),
        py_trees.behaviours.Success("No spot to check"),
    )
    toward_spot = sel(
        "Fly",
        phase(
            when(
                "Approach",
                leaf(lv.Approach, "Fly level to the spot"),
                ("target",),
                lambda target: not target.above,
            ),
            Phase.APPROACH,
        ),
        phase(
            when("Paused", leaf(lv.HoldPause, "Hold"), ("pause",), lambda pause: pause.running),
            Phase.PAUSED,
        ),
        phase(
            when(
                f"At {g.landing_altitude_m:g} m?",
                leaf(lv.Commit, "Commit"),
                ("inp",),
                lambda inp: inp.agl_m <= g.landing_altitude_m,
            ),
            Phase.LANDING,
        ),
        phase(leaf(lv.Descend, "Descend"), Phase.DESCEND),
    )
    decide = sel(
        "Decide",
        phase(
            when(
                "Landing",
                phase(leaf(lv.Land, "Land"), Phase.LANDING, Phase.LANDED),
                ("committed",),
                bool,
            ),
            Phase.LANDING,
        ),
        phase(
            when("Failsafe", leaf(lv.FailsafeHold, "Failsafe hold"), ("watchdog",), bool),
            Phase.FAILSAFE_HOLD,
        ),
        phase(
            when(
                "Operator",
                leaf(lv.OperatorHoldLeaf, "Operator hold"),
                ("operator",),
                lambda op: op.active,
            ),
            Phase.OPERATOR_HOLD,
        ),
        phase(
            when(
                "Abort",
                seq(
                    "Climb and reroute",
                    leaf(lv.ClimbToSearchAltitude, "Climb to search altitude"),
                    leaf(lv.WaitForFrame, "Wait for a frame"),
                    sel(
                        "Reroute",
                        seq(
                            "To a new spot",
                            leaf(lv.Reroute, "Choose a spot"),
                            phase(leaf(lv.HeadForSpot, "Head for the spot"), Phase.APPROACH),
                        ),
                        leaf(lv.SearchAgain, "Search again from here"),
                    ),
                ),
                ("abort",),
                lambda abort: abort.active,
            ),
            Phase.ABORT_CLIMB,
        ),
        when("Toward spot", toward_spot, ("target",), lambda target: target.spot is not None),
        phase(
            sel(
                "Search",
                leaf(lv.ReachSearchAltitude, "Climb to search altitude first"),
                seq(
                    "Pick a spot",
                    leaf(lv.SpotInView, "Spot in view?"),
                    phase(leaf(lv.HeadForSpot, "Head for the spot"), Phase.APPROACH),
                ),
                leaf(lv.Spiral, "Fly the search spiral"),
            ),
            Phase.SEARCH,
        ),
    )
    root = seq(
        "SafeLand",
        leaf(lv.ReadTelemetry, "Read telemetry"),
        leaf(lv.OperatorQueue, "Operator queue"),
        leaf(lv.Watchdogs, "Watchdogs"),
        monitor,
        decide,
    )
    return root, phases


def _guard(
    name: str,
    child: Behaviour,
    *,
    namespace: str,
    keys: tuple[str, ...],
    test: Callable[..., bool],
) -> py_trees.decorators.EternalGuard:
    """py_trees' EternalGuard over this tree's keys (read access): `test(*values)`.

    The guard registers the keys on its own client (py_trees' introspection shows them); the
    condition reads them through a `KeyClient` of the guard's (cheaper per tick).
    """
    full = [f"{namespace}/{k}" for k in keys]

    reader = KeyClient(name=f"{name} (condition)", namespace=namespace)
    for key in keys:
        reader.register_key(key=key, access=Access.READ)

    def condition() -> bool:
        return bool(test(*(getattr(reader, k) for k in keys)))

    guard = py_trees.decorators.EternalGuard(
        name=name, child=child, condition=condition, blackboard_keys=full
    )
    guard.blackboards.append(reader)  # released with the tree's other clients
    return guard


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
        self.settings = Settings.from_config(
            self.config, resume_clear_frames=resume_clear_frames, touchdown_agl_m=touchdown_agl_m
        )
        #: operator commands enter here (thread-safe); drained at the start of every tick
        self.commands: queue.Queue[OperatorCommand] = queue.Queue()
        self.namespace = f"/safeland/tree_{next(_ids)}_{id(self):x}"
        #: the tree's own client: writes the per-tick inputs, resets the outputs, reads them back
        self.blackboard = KeyClient(name="LandingTree", namespace=self.namespace)
        for key, initial in {**MEMORY, **PER_TICK}.items():
            self.blackboard.register_key(key=key, access=Access.WRITE)
            self.blackboard.set(key, initial())
        self.root, self._phases = build_tree(self.namespace, self.settings)
        py_trees.trees.setup(self.root, commands=self.commands)
        self._nodes = tuple(_preorder(self.root))
        self._names = tuple(n.name for n in self._nodes)
        #: `root.tick_once()` without py_trees' generators (safeland.behavior.ticking)
        self._tick_root = compile_tick(self.root)
        clients = [self.blackboard, *(c for n in self._nodes for c in n.blackboards)]
        self._finalizer = weakref.finalize(self, _release, clients)
        self._view = FlightView(self.blackboard)

    @property
    def state(self) -> FlightView:
        """The tree's memory (phase, spot, pause, holds), read-only."""
        return self._view

    def close(self) -> None:
        """Release the blackboard keys (also done when the tree is garbage collected)."""
        self._finalizer()

    def submit(self, cmd: OperatorCommand) -> None:
        """Queue an operator command for the next tick (safe from any thread)."""
        self.commands.put(cmd)

    def tick(self, inp: BehaviorInput, zone: ZoneChecker) -> BehaviorOutput:
        """Tick the tree once on a frame or telemetry update."""
        bb = self.blackboard
        bb.inp, bb.zone, bb.zone_check = inp, zone, None
        bb.command, bb.events = PER_TICK["command"](), []
        self._tick_root()
        phase = _phase_of(self.root, self._phases)
        bb.phase = phase
        # `_value_` is the Enum member's stored value (`.value` goes through a descriptor)
        out = BehaviorOutput(
            phase=phase,
            command=bb.command,
            selected=bb.target.spot,
            tree_status=tuple(zip(self._names, [n.status._value_ for n in self._nodes])),
            events=tuple(bb.events),
        )
        bb.inp, bb.zone, bb.zone_check = None, None, None
        return out


def _phase_of(root: Behaviour, phases: PhaseMap) -> Phase:
    """The phase of the branch that ran: the deepest node on the path of running (or, at the
    end, successful) nodes that names one."""
    phase = Phase.SEARCH
    node: Behaviour | None = root
    while node is not None:
        named = phases.get(node)
        if named is not None:
            phase = named[1] if node.status is Status.SUCCESS else named[0]
        node = _ran(node)
    return phase


def _ran(node: Behaviour) -> Behaviour | None:
    """The child that ran to RUNNING or SUCCESS on this tick, if any."""
    child: Behaviour | None
    if isinstance(node, py_trees.composites.Composite):
        child = node.current_child
    elif isinstance(node, py_trees.decorators.Decorator):
        child = node.decorated
    else:
        return None
    if child is None or child.status not in (Status.RUNNING, Status.SUCCESS):
        return None
    return child


def _preorder(node: Behaviour) -> Iterator[Behaviour]:
    """Nodes in tree order (parent before children), as the tree reads top to bottom."""
    yield node
    for child in node.children:
        yield from _preorder(child)


def _release(clients: list[Any]) -> None:
    for client in clients:
        with contextlib.suppress(Exception):  # interpreter shutdown
            client.unregister(clear=True)
