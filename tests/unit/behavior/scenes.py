"""Hand-made worlds and scripted people for the behaviour-tree scenario tests."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from safeland.core.classes import Cls
from safeland.core.config import SafelandConfig
from safeland.core.decision import Phase
from safeland.sim.people import Crowd, Person
from safeland.sim.trial import ClosedLoop, SimTick
from safeland.sim.world import World

RES_M = 0.1
SIZE_M = 120.0


def field_world(fields: list[tuple[float, float, float]], base: int = Cls.ROAD) -> World:
    """A road world with square grass fields (centre x, centre y, side), metres."""
    n = int(SIZE_M / RES_M)
    img = np.full((n, n), base, np.uint8)
    half = SIZE_M / 2
    for cx, cy, side in fields:
        c0 = int(round((cx - side / 2 + half) / RES_M))
        c1 = int(round((cx + side / 2 + half) / RES_M))
        r0 = int(round((cy - side / 2 + half) / RES_M))
        r1 = int(round((cy + side / 2 + half) / RES_M))
        img[r0:r1, c0:c1] = Cls.GRASS
    return World.from_classes(img, res_m=RES_M)


#: F1 (10 x 10 m, clearance ~5 m) is chosen first; F2 (8 x 8 m) is the fallback
TWO_FIELDS = [(10.0, 0.0, 10.0), (-12.0, 0.0, 8.0)]
F1 = (10.0, 0.0)
F2 = (-12.0, 0.0)


def scripted_crowd(n: int) -> Crowd:
    """`n` people who only move when the test moves them (kind 'standing'), parked far away."""
    crowd = Crowd(0, np.random.default_rng(0))
    for i in range(n):
        p = np.array([200.0 + 10 * i, 200.0])
        crowd.people.append(Person(kind="standing", pos=p.copy(), home=p.copy(), speed_m_s=0.0))
    return crowd


def make_loop(
    *,
    fields: list[tuple[float, float, float]] | None = None,
    people: int = 1,
    altitude_m: float = 40.0,
    perception_hz: float = 10.0,
    config: SafelandConfig | None = None,
) -> ClosedLoop:
    """A closed loop over a hand-made world, heading east, with scripted people.

    The scenes (fields, where people stand, at which height they are in view) are laid out for
    a 60-degree camera, the simulator's before 25 Dec; its 90 degrees would see both fields and
    the people from the start, which is not what these tests are about."""
    cfg = (config or SafelandConfig()).with_overrides({"sim.camera_hfov_deg": 60.0})
    return ClosedLoop(
        cfg,
        world=field_world(fields if fields is not None else TWO_FIELDS),
        crowd=scripted_crowd(people),
        altitude_m=altitude_m,
        perception_hz=perception_hz,
        render_bgr=False,
        yaw_rad=0.0,
    )


def run_until(
    loop: ClosedLoop, cond: Callable[[SimTick], bool], *, max_s: float = 120.0
) -> SimTick:
    """Step until `cond(tick)`; fails the test when it never happens."""
    while not loop.done and loop.t_s < max_s:
        tick = loop.step()
        if cond(tick):
            return tick
    raise AssertionError(f"condition not reached by t={loop.t_s:.1f} s (done={loop.done})")


def events_of(ticks: list[SimTick], kind: str) -> list:
    """Every event of a kind in a list of ticks."""
    return [e for t in ticks for e in t.events if e.kind == kind]


def descending_below(agl_m: float) -> Callable[[SimTick], bool]:
    return lambda t: t.decision.phase is Phase.DESCEND and t.vehicle.agl_m <= agl_m
