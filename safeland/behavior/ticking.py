"""py_trees' tick, without its generators: the same node calls in the same order, 2-3x cheaper.

py_trees ticks a tree through nested generators: every node's `tick()` is a generator, and each
node a leaf yields travels up through every ancestor's generator to `tick_once`. Deep trees pay
for that on every tick (the landing tree is ticked up to 30 times a second of simulated flight,
on every frame and every telemetry update), and each tick also formats the debug strings py_trees
logs. `compile_tick(root)` returns a function that ticks `root` once with the semantics of
`root.tick_once()` for the node types below, written as plain recursion:

- a behaviour that keeps `Behaviour.tick` (every leaf): initialise unless RUNNING, update, stop
  unless RUNNING, set the status;
- `Decorator`, `EternalGuard` and `GatedDecorator` (a decorator with a `gate()` test);
- `Selector` and `Sequence` without memory: priorities, the invalidation of lower priorities and
  of the rest of a sequence, `current_child`, exactly as py_trees 2.x writes them.

The nodes' own `initialise` / `update` / `terminate` are called as py_trees calls them, and
`stop` is py_trees' `Behaviour` / `Decorator` / `Composite.stop` written out the same way (a node
that overrides `stop` keeps its own). Any other node type (a composite with memory, a Parallel, a
decorator with its own tick) is ticked by py_trees itself, so the result is never a guess. The
children are read once, when the function is made: a tree that changes its children afterwards
needs a new one. What is not reproduced: py_trees' debug-level log lines of each tick and stop.
`tests/unit/behavior/test_ticking.py` flies whole trials with both ticks in lockstep and
compares every node's status on every tick.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

from py_trees.behaviour import Behaviour
from py_trees.common import Status
from py_trees.composites import Composite, Selector, Sequence
from py_trees.decorators import Decorator, EternalGuard

__all__ = ["GatedDecorator", "compile_tick"]

_RUNNING, _SUCCESS = Status.RUNNING, Status.SUCCESS
_FAILURE, _INVALID = Status.FAILURE, Status.INVALID
#: py_trees checks `new_status not in list(common.Status)`; a tuple tests membership the same way
_STATUSES = tuple(Status)

Tick = Callable[[], None]
Stop = Callable[[Status], None]


class GatedDecorator(Decorator):
    """A decorator that fails without ticking its child when `gate()` says no (the EternalGuard
    pattern with a test of its own); else it is a plain `Decorator`."""

    def gate(self) -> bool:
        """True: tick the child this time."""
        raise NotImplementedError

    def tick(self) -> Iterator[Behaviour]:
        if not self.gate():
            self.stop(_FAILURE)
            yield self
        else:
            yield from super().tick()


def compile_tick(root: Behaviour) -> Tick:
    """A function that ticks `root` once, as `root.tick_once()` does (see the module docstring)."""
    return _compile(root)[0]


def _compile(node: Behaviour) -> tuple[Tick, Stop]:
    """The node's tick and stop, as py_trees would run them."""
    cls = type(node)
    stop: Stop = node.stop
    if isinstance(node, Decorator):
        child_tick, child_stop = _compile(node.decorated)
        if cls.stop is Decorator.stop:
            stop = _decorator_stop(node, child_stop)
        if cls.tick is Decorator.tick:
            return _decorator(node, child_tick, stop), stop
        if cls.tick is EternalGuard.tick and isinstance(node, EternalGuard):
            return _eternal_guard(node, _decorator(node, child_tick, stop), stop), stop
        if cls.tick is GatedDecorator.tick and isinstance(node, GatedDecorator):
            return _gated(node, _decorator(node, child_tick, stop), stop), stop
        return node.tick_once, stop
    if isinstance(node, (Selector, Sequence)) and not node.memory:
        parts = [_compile(c) for c in node.children]
        if cls.stop in (Selector.stop, Sequence.stop):
            stop = _composite_stop(node, [p[1] for p in parts])
        if cls.tick is Selector.tick and isinstance(node, Selector):
            return _selector(node, parts, stop), stop
        if cls.tick is Sequence.tick and isinstance(node, Sequence):
            return _sequence(node, parts, stop), stop
        return node.tick_once, node.stop
    if isinstance(node, Composite):
        return node.tick_once, node.stop  # anything else: py_trees' own tick of this subtree
    if cls.stop is Behaviour.stop:
        stop = _leaf_stop(node)
    if cls.tick is Behaviour.tick:
        return _leaf(node, stop), stop
    return node.tick_once, stop


# -- stop: py_trees' Behaviour / Decorator / Composite.stop without the debug-string formatting --
def _leaf_stop(node: Behaviour) -> Stop:
    def stop(new_status: Status) -> None:
        node.terminate(new_status)
        node.status = new_status
        node.iterator = node.tick()

    return stop


def _decorator_stop(node: Decorator, child_stop: Stop) -> Stop:
    decorated = node.decorated

    def stop(new_status: Status) -> None:
        node.terminate(new_status)
        if new_status == _INVALID:
            child_stop(new_status)
        if decorated.status == _RUNNING:
            child_stop(_INVALID)
        node.status = new_status

    return stop


def _composite_stop(node: Composite, child_stops: list[Stop]) -> Stop:
    pairs = list(zip(node.children, child_stops, strict=True))

    def stop(new_status: Status) -> None:
        if new_status == _INVALID:
            node.current_child = None
            for child, child_stop in pairs:
                if child.status != _INVALID:
                    child_stop(new_status)
        node.terminate(new_status)
        node.status = new_status
        node.iterator = node.tick()

    return stop


# -- tick ----------------------------------------------------------------------------------------
def _checked(node: Behaviour, new_status: Status) -> Status:
    if new_status not in _STATUSES:
        node.logger.error(
            "A behaviour returned an invalid status, setting to INVALID "
            f"[{new_status}][{node.name}]"
        )
        return _INVALID
    return new_status


def _leaf(node: Behaviour, stop: Stop) -> Tick:
    def tick() -> None:
        if node.status != _RUNNING:
            node.initialise()
        new_status = node.update()
        if new_status not in _STATUSES:
            new_status = _checked(node, new_status)
        if new_status != _RUNNING:
            stop(new_status)
        node.status = new_status

    return tick


def _decorator(node: Decorator, child: Tick, stop: Stop) -> Tick:
    def tick() -> None:
        if node.status != _RUNNING:
            node.initialise()
        child()
        new_status = node.update()
        if new_status not in _STATUSES:
            new_status = _checked(node, new_status)
        if new_status != _RUNNING:
            stop(new_status)
        node.status = new_status

    return tick


def _eternal_guard(node: EternalGuard, body: Tick, stop: Stop) -> Tick:
    def tick() -> None:
        result = node.condition()
        if isinstance(result, Status):
            result = result != _FAILURE
        elif not isinstance(result, bool):
            message = f"conditional check must return 'bool' or 'common.Status' [{type(result)}]"
            node.logger.error(f"The {message}")
            raise RuntimeError(message)
        if not result:
            stop(_FAILURE)
        else:
            body()

    return tick


def _gated(node: GatedDecorator, body: Tick, stop: Stop) -> Tick:
    def tick() -> None:
        if not node.gate():
            stop(_FAILURE)
        else:
            body()

    return tick


def _selector(node: Selector, parts: list[tuple[Tick, Stop]], stop: Stop) -> Tick:
    children = list(node.children)
    steps = [(child, tick, child_stop) for child, (tick, child_stop) in zip(children, parts)]

    def tick() -> None:
        if node.status != _RUNNING:
            node.current_child = children[0] if children else None
            node.initialise()
        if not children:
            node.current_child = None
            stop(_FAILURE)
            return
        previous = node.current_child
        for child, child_tick, _ in steps:
            child_tick()
            status = child.status
            if status is _RUNNING or status is _SUCCESS:  # py_trees: ==, the same on an Enum
                node.current_child = child
                if previous is None or previous is not child:
                    # a new priority won: invalidate everything below it
                    passed = False
                    for lower, _, lower_stop in steps:
                        if passed and lower.status != _INVALID:
                            lower_stop(_INVALID)
                        passed = passed or lower is child
                if status == _SUCCESS:
                    stop(status)
                else:
                    node.status = status
                return
        stop(_FAILURE)
        node.current_child = children[-1]

    return tick


def _sequence(node: Sequence, parts: list[tuple[Tick, Stop]], stop: Stop) -> Tick:
    children = list(node.children)
    n = len(children)
    steps = [(child, tick, child_stop) for child, (tick, child_stop) in zip(children, parts)]

    def tick() -> None:
        if node.status != _RUNNING:
            node.current_child = children[0] if children else None
            for child, _, child_stop in steps:
                if child.status != _INVALID:
                    child_stop(_INVALID)
            node.initialise()
        else:
            node.current_child = children[0] if children else None
        if not children:
            node.current_child = None
            stop(_SUCCESS)
            return
        for index, (child, child_tick, _) in enumerate(steps):
            child_tick()
            status = child.status
            if status != _SUCCESS:
                # halt: invalidate the rest of the sequence (dangling runners)
                for rest, _, rest_stop in steps[index + 1 :]:
                    if rest.status != _INVALID:
                        rest_stop(_INVALID)
                if status != _RUNNING:
                    stop(status)
                else:
                    node.status = status
                return
            if index + 1 < n:
                node.current_child = children[index + 1]
        stop(_SUCCESS)

    return tick
