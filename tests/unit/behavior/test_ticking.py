"""The generator-free tick (`safeland.behavior.ticking`) against py_trees' own `tick_once`.

Two closed loops with the same seed fly in lockstep, one tree ticked by `compile_tick`, the
other by py_trees; after every frame and telemetry tick every node's status and every
composite's current child must agree, and so must the decisions. The flights cover pauses, guard
pauses, aborts and reroutes (the seeds), operator commands and a watchdog trip (injected).
"""

from __future__ import annotations

import math

import py_trees
from py_trees.common import Status

from safeland.behavior.ticking import GatedDecorator, compile_tick
from safeland.core.config import SafelandConfig
from safeland.core.decision import Decision, Event
from safeland.core.operator import (
    Abort,
    ClearOverride,
    OperatorCommand,
    Pause,
    Resume,
    SelectSpot,
)
from safeland.sim.trial import ClosedLoop


def _nodes_state(loop: ClosedLoop) -> list[tuple[str, Status, int | None]]:
    out = []
    for node in loop.tree._nodes:
        cur = getattr(node, "current_child", None)
        idx = None if cur is None else node.children.index(cur)
        out.append((node.name, node.status, idx))
    return out


def _decision(d: Decision) -> tuple:
    return (d.stamp_ns, d.phase, d.command, d.selected, d.events, d.tree_status, d.warnings)


def _pair(seed: int, segmenter: str, people: int) -> tuple[ClosedLoop, ClosedLoop]:
    cfg = SafelandConfig().with_overrides({"sim.camera_hfov_deg": 60.0})
    fast = ClosedLoop(cfg, seed=seed, scene="industrial", people=people, segmenter=segmenter)
    ref = ClosedLoop(cfg, seed=seed, scene="industrial", people=people, segmenter=segmenter)
    ref.tree._tick_root = ref.tree.root.tick_once  # py_trees' own generators
    assert fast.tree._tick_root is not fast.tree.root.tick_once
    return fast, ref


def _fly(
    fast: ClosedLoop, ref: ClosedLoop, inject=None, max_frames: int = 2000
) -> tuple[set[str], list[Event]]:
    """Step both loops to the end in lockstep; the phases and events seen."""
    phases: set[str] = set()
    n = 0
    events: list[Event] = []
    try:
        while not fast.done and n < max_frames:
            if inject is not None:
                extra_a, extra_b = inject(n, fast), inject(n, ref)
                assert [_decision(d) for d in extra_a] == [_decision(d) for d in extra_b]
                phases.update(d.phase.value for d in extra_a)
                events.extend(e for d in extra_a for e in d.events)
            a, b = fast.step(), ref.step()
            assert _decision(a.decision) == _decision(b.decision), f"frame {n}"
            assert [_decision(d) for d in a.telemetry] == [_decision(d) for d in b.telemetry]
            assert _nodes_state(fast) == _nodes_state(ref), f"frame {n}"
            phases.add(a.decision.phase.value)
            events.extend(a.events)
            n += 1
        assert ref.done == fast.done
        if fast.done:
            assert fast.result is not None and ref.result is not None
            assert fast.result.outcome == ref.result.outcome
        return phases, events
    finally:
        fast.close()
        ref.close()


def test_fast_tick_matches_py_trees_over_a_flight() -> None:
    fast, ref = _pair(6, "noisy", 2)
    phases, _ = _fly(fast, ref)
    assert fast.done
    # the flight went through the tree's modes, not only a straight descent
    assert {"SEARCH", "APPROACH", "DESCEND", "LANDING", "LANDED"} <= phases
    assert {"ABORT_CLIMB", "PAUSED"} & phases


def test_fast_tick_matches_py_trees_with_operator_and_watchdog() -> None:
    fast, ref = _pair(3, "truth", 6)

    def inject(n: int, loop: ClosedLoop) -> list[Decision]:
        commands: dict[int, OperatorCommand] = {
            20: Pause(),
            40: Resume(),
            60: SelectSpot(5.0, -5.0),
            90: Abort(),
            140: ClearOverride(),
        }
        cmd = commands.get(n)
        if cmd is not None:
            loop.submit(cmd)
        if n in (100, 101):  # an invalid AGL on telemetry: the watchdog trips, then recovers
            T, _ = loop.vehicle.telemetry()
            return [loop.pipeline.tick(loop.t_ns + 1, T, math.nan)]
        return []

    phases, events = _fly(fast, ref, inject, max_frames=160)
    assert {"OPERATOR_HOLD", "FAILSAFE_HOLD"} <= phases
    assert {"pause", "resume", "abort", "watchdog", "operator"} <= {e.kind for e in events}


def test_unknown_nodes_fall_back_to_py_trees() -> None:
    """A composite with memory is ticked by py_trees itself, inside a compiled tree."""
    counter = py_trees.behaviours.StatusQueue(
        "queue", queue=[Status.RUNNING, Status.SUCCESS], eventually=Status.FAILURE
    )
    with_memory = py_trees.composites.Sequence("memory", memory=True, children=[counter])
    root = py_trees.composites.Selector("root", memory=False, children=[with_memory])
    tick = compile_tick(root)
    seen = []
    for _ in range(3):
        tick()
        seen.append((root.status, with_memory.status, counter.status))
    assert seen == [
        (Status.RUNNING, Status.RUNNING, Status.RUNNING),
        (Status.SUCCESS, Status.SUCCESS, Status.SUCCESS),
        (Status.FAILURE, Status.FAILURE, Status.FAILURE),
    ]


def test_gated_decorator_fails_without_ticking_its_child() -> None:
    class Gate(GatedDecorator):
        open = True

        def gate(self) -> bool:
            return self.open

        def update(self) -> Status:
            return self.decorated.status

    child = py_trees.behaviours.Running("child")
    gate = Gate("gate", child)
    for ticker in (compile_tick(gate), gate.tick_once):
        gate.open = True
        ticker()
        assert (gate.status, child.status) == (Status.RUNNING, Status.RUNNING)
        gate.open = False
        ticker()
        assert (gate.status, child.status) == (Status.FAILURE, Status.INVALID)


def test_invalid_status_becomes_invalid_as_in_py_trees() -> None:
    class Bad(py_trees.behaviour.Behaviour):
        def update(self):  # type: ignore[override]
            return "SUCCESS"  # a string, not a Status

    for make in (lambda n: compile_tick(n), lambda n: n.tick_once):
        node = Bad("bad")
        make(node)()
        assert node.status is Status.INVALID
