"""Non-cooperative people: wanderers, people standing still, and intruders.

Intruders behave like the paper's participants: at a random moment of each descent they walk
(or run) into the currently selected landing zone, scheduled to arrive before the drone commits
at the landing altitude; some stay, the others leave after a few seconds. Everyone else is
random-waypoint wandering or standing. Positions are world ENU metres on the ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from safeland.core.classes import Cls
from safeland.sim.world import World

__all__ = ["Crowd", "Person"]

#: classes nobody stands on (buildings, water, trees, things)
_UNWALKABLE = (Cls.ROOF, Cls.WALL, Cls.WATER, Cls.TREE, Cls.OBSTACLE, Cls.VEHICLE, Cls.BOAT)
MAX_RUN_SPEED_M_S = 2.5


@dataclass(slots=True)
class Person:
    """One agent; `state` drives it (idle, walking, dwelling, scheduled, intruding, staying)."""

    kind: str  # "wanderer" | "standing" | "intruder"
    pos: npt.NDArray[np.float64]
    home: npt.NDArray[np.float64]
    speed_m_s: float
    state: str = "idle"
    #: intruders: waiting, scheduled, intruding, dwelling, staying, leaving, done
    mode: str = "waiting"
    target: npt.NDArray[np.float64] | None = None
    #: intruders: where they walk in to (and later away to)
    goal: npt.NDArray[np.float64] | None = None
    wait_until_s: float = 0.0
    start_s: float = 0.0
    stays: bool = False
    zone_xy: tuple[float, float] | None = None
    tried_zone: tuple[float, float] | None = None
    intrusions: int = 0
    walk_speed_m_s: float = 1.0
    log: list[str] = field(default_factory=list)


class Crowd:
    """Up to N people around a start point; `step` moves them in simulated time.

    Args:
        n: number of people (the first is always an intruder when n >= 1).
        rng: the trial's generator.
        world: for walkable spawn points.
        center_xy_m: spawn centre.
        spread_m: spawn radius.
        intruder_fraction, standing_fraction: shares of the other people.
        stay_prob: probability an intruder stays in the zone.
        landing_altitude_m: the commit altitude intruders must beat.
        keen: intruders stand where they are until a descent begins, and one who cannot make
            the drawn moment runs in at full speed if that still beats the commit, instead of
            waiting for the next descent. The MAVLink vehicle's people are keen: it promises
            that its first person walks in, however long the ground station takes to start.
    """

    def __init__(
        self,
        n: int,
        rng: np.random.Generator,
        *,
        world: World | None = None,
        center_xy_m: tuple[float, float] = (0.0, 0.0),
        spread_m: float = 30.0,
        intruder_fraction: float = 0.35,
        standing_fraction: float = 0.25,
        stay_prob: float = 0.4,
        landing_altitude_m: float = 2.0,
        keen: bool = False,
    ) -> None:
        if n < 0:
            raise ValueError("crowd: n must be >= 0")
        self.rng = rng
        self.world = world
        self.stay_prob = stay_prob
        self.landing_altitude_m = landing_altitude_m
        self.keen = keen
        self.people: list[Person] = []
        for i in range(n):
            u = rng.random()
            if i == 0 or u < intruder_fraction:
                kind = "intruder"
            elif u < intruder_fraction + standing_fraction:
                kind = "standing"
            else:
                kind = "wanderer"
            p = self._spawn(center_xy_m, spread_m)
            self.people.append(
                Person(
                    kind=kind,
                    pos=p.copy(),
                    home=p.copy(),
                    speed_m_s=float(rng.uniform(0.6, 1.4)),
                    walk_speed_m_s=float(rng.uniform(0.6, 1.4)),
                )
            )
        self._zone: tuple[float, float] | None = None

    def _walkable(self, xy: npt.NDArray[np.float64]) -> bool:
        if self.world is None:
            return True
        c = int(self.world.class_at(xy[0], xy[1]))
        return c not in _UNWALKABLE

    def _spawn(self, center: tuple[float, float], spread: float) -> npt.NDArray[np.float64]:
        p = np.zeros(2)
        for _ in range(30):
            r = spread * math.sqrt(self.rng.random())
            a = self.rng.uniform(0, 2 * math.pi)
            p = np.array([center[0] + r * math.cos(a), center[1] + r * math.sin(a)])
            if self._walkable(p):
                break
        return p

    @property
    def xy_m(self) -> npt.NDArray[np.float64]:
        """(K, 2) positions."""
        if not self.people:
            return np.zeros((0, 2))
        return np.array([p.pos for p in self.people])  # np.stack's checks cost 2x

    # -- intruders ---------------------------------------------------------------------------
    def _schedule(
        self, p: Person, t_s: float, zone: tuple[float, float], agl_m: float, descent_m_s: float
    ) -> None:
        """Pick an arrival moment in this descent and the speed / start time to make it."""
        time_left = max((agl_m - self.landing_altitude_m) / max(descent_m_s, 0.1), 0.0)
        a = self.rng.uniform(0, 2 * math.pi)
        r = 1.5 * math.sqrt(self.rng.random())
        p.goal = np.array([zone[0] + r * math.cos(a), zone[1] + r * math.sin(a)])
        p.zone_xy = zone
        d = float(np.linalg.norm(p.goal - p.pos))
        arrive = t_s + self.rng.uniform(0.15, 0.85) * time_left
        need = d / max(arrive - t_s, 1e-3)
        if need > MAX_RUN_SPEED_M_S and self.keen and d / MAX_RUN_SPEED_M_S <= 0.85 * time_left:
            arrive, need = t_s + d / MAX_RUN_SPEED_M_S, MAX_RUN_SPEED_M_S
        if need > MAX_RUN_SPEED_M_S:  # cannot make it this descent: wait for the next one
            p.zone_xy = None
            p.log.append(f"{t_s:.2f}: cannot reach ({zone[0]:.1f}, {zone[1]:.1f}) in time")
            return
        p.speed_m_s = float(min(max(need, 1.0), MAX_RUN_SPEED_M_S))
        p.start_s = arrive - d / p.speed_m_s
        p.mode = "scheduled"
        p.stays = bool(self.rng.random() < self.stay_prob)
        p.log.append(f"{t_s:.2f}: scheduled for ({zone[0]:.1f}, {zone[1]:.1f}) at {arrive:.2f}")

    def _step_intruder(
        self,
        p: Person,
        dt: float,
        t_s: float,
        zone: tuple[float, float] | None,
        descending: bool,
        agl_m: float,
        descent_m_s: float,
    ) -> None:
        if p.mode == "scheduled" and zone != p.zone_xy:
            p.mode, p.zone_xy = "waiting", None  # the drone went elsewhere: reschedule
        if p.mode == "waiting":
            if descending and zone is not None and zone != p.tried_zone:
                p.tried_zone = zone  # one try per descent: no late re-draws near the ground
                self._schedule(p, t_s, zone, agl_m, descent_m_s)
            if p.mode == "waiting":
                if not self.keen:
                    self._wander(p, dt, t_s)
                return
        if p.mode == "scheduled":
            if t_s < p.start_s:
                return  # waits for the moment (standing still keeps the arrival on time)
            p.mode = "intruding"
            p.log.append(f"{t_s:.2f}: walking in at {p.speed_m_s:.2f} m/s")
        if p.mode == "intruding":
            assert p.goal is not None
            if self._walk(p, p.goal, p.speed_m_s, dt):
                p.intrusions += 1
                p.log.append(f"{t_s:.2f}: in the zone" + (", staying" if p.stays else ""))
                if p.stays:
                    p.mode = "staying"
                else:
                    p.mode = "dwelling"
                    p.wait_until_s = t_s + float(self.rng.uniform(1.0, 6.0))
            return
        if p.mode == "dwelling" and t_s >= p.wait_until_s:
            a = self.rng.uniform(0, 2 * math.pi)
            d = self.rng.uniform(12.0, 20.0)
            p.goal = p.pos + d * np.array([math.cos(a), math.sin(a)])
            p.mode = "leaving"
            return
        if p.mode == "leaving":
            assert p.goal is not None
            if self._walk(p, p.goal, 1.2, dt):
                p.home = p.pos.copy()
                p.state, p.target = "idle", None
                p.mode = "done"
            return
        if p.mode == "done":
            self._wander(p, dt, t_s)

    # -- everyone else -----------------------------------------------------------------------
    def _walk(self, p: Person, target: npt.NDArray[np.float64], speed: float, dt: float) -> bool:
        """Move towards target; True on arrival.

        In Python floats (numpy's per-call cost dominates 2-vectors; the same IEEE operations, and
        the distance is sqrt(dx*dx + dy*dy) in that order, as numpy's norm gives it).
        """
        x_m, y_m = p.pos.tolist()
        tx_m, ty_m = target.tolist()
        dx_m, dy_m = tx_m - x_m, ty_m - y_m
        dist_m = math.sqrt(dx_m * dx_m + dy_m * dy_m)
        step_m = speed * dt
        if dist_m <= step_m:
            p.pos = target.copy()
            return True
        k = step_m / dist_m
        p.pos = np.array((x_m + dx_m * k, y_m + dy_m * k))
        return False

    def _wander(self, p: Person, dt: float, t_s: float) -> None:
        if t_s < p.wait_until_s:
            return
        if p.target is None or p.state != "walking":
            for _ in range(10):
                a = self.rng.uniform(0, 2 * math.pi)
                r = 15.0 * math.sqrt(self.rng.random())
                cand = p.home + r * np.array([math.cos(a), math.sin(a)])
                if self._walkable(cand):
                    break
            p.target = cand
            p.state = "walking"
        if self._walk(p, p.target, p.walk_speed_m_s, dt):
            p.state = "idle"
            p.target = None
            p.wait_until_s = t_s + float(self.rng.uniform(0.0, 4.0))

    def step(
        self,
        dt_s: float,
        t_s: float,
        *,
        zone_xy_m: tuple[float, float] | None,
        descending: bool,
        agl_m: float,
        descent_speed_m_s: float = 2.0,
    ) -> None:
        """Advance every person by `dt_s`.

        Args:
            zone_xy_m: the currently selected landing spot, if any.
            descending: the drone is descending onto that spot (intruders schedule then).
            agl_m: the drone's height, for scheduling arrivals before the commit.
        """
        for p in self.people:
            if p.kind == "standing":
                continue
            if p.kind == "intruder":
                self._step_intruder(p, dt_s, t_s, zone_xy_m, descending, agl_m, descent_speed_m_s)
            else:
                self._wander(p, dt_s, t_s)
