"""Spot choice (beyond the paper's "largest clearance"): which spot the tree flies to.

In this order: a spot in view with nobody in its guard ring, one from the landing history with
nobody in its ring, then the same two with someone in the ring. A spot whose zone held a person
within the last second is ruled out, and so is a history spot whose zone the map now shows
blocked. Pure functions of one tick's input; the behaviours that call them act on the answer.
"""

from __future__ import annotations

from safeland.behavior.state import Settings, xyz_m
from safeland.core.pipeline import BehaviorInput, ZoneChecker
from safeland.core.spots import LandingSpot, select_spot

__all__ = ["choose", "usable"]


def usable(spot: LandingSpot, zone: ZoneChecker, s: Settings, *, from_history: bool) -> bool | None:
    """None when the map rules the spot out, else whether its guard ring is clear.

    Ruled out: someone in its zone within the last second (a missed detection turns the cells
    under a person standing on a spot back to grass for a frame, and that spot then tops the
    distance transform again: choosing it aborts on the next frame) or, for a history entry, an
    obstacle or unsafe cell in its zone (seen before a person stopped there). A candidate of this
    frame has a clear zone on this map by construction (clearance >= r_safe). A person in the
    guard ring does not rule a spot out: it only ranks below spots with a clear ring (in a crowd
    every spot may have someone within r_safe + guard_m, and by the time the drone is down at the
    guard altitude they may have moved; if not, the guard pauses the descent there).
    """
    zc = zone(spot.x_m, spot.y_m, guard=s.behavior.guard_m > 0.0)
    if zc.had_dynamic or (from_history and (zc.has_dynamic or zc.has_unsafe)):
        return None
    return not zc.has_dynamic_near


def _in_view(
    inp: BehaviorInput, zone: ZoneChecker, s: Settings
) -> tuple[list[LandingSpot], list[LandingSpot]]:
    """This frame's usable candidates: (guard ring clear, someone in the ring)."""
    clear: list[LandingSpot] = []
    ringed: list[LandingSpot] = []
    for c in inp.candidates:
        if inp.history.is_rejected(c.x_m, c.y_m, inp.stamp_ns):
            continue
        ok = usable(c, zone, s, from_history=False)
        if ok is not None:
            (clear if ok else ringed).append(c)
    return clear, ringed


def _best_of_view(
    spots: list[LandingSpot], s: Settings, xyz: tuple[float, float, float] | None
) -> LandingSpot | None:
    return select_spot(
        spots,
        safe_classes=s.safe_classes,
        policy=s.policy,
        uav_xy_m=(xyz[0], xyz[1]) if xyz is not None else None,
    )


def _in_history(
    inp: BehaviorInput, zone: ZoneChecker, s: Settings, xyz: tuple[float, float, float] | None
) -> tuple[LandingSpot | None, LandingSpot | None]:
    """The history's best usable spot with a clear guard ring, else (None, its best with someone
    in the ring); zone checks stop at the first clear one."""
    near = (xyz[0], xyz[1]) if xyz is not None else None
    ringed: LandingSpot | None = None
    for spot in inp.history.ranked(inp.stamp_ns, rank=s.rank, near_xy_m=near):
        ok = usable(spot, zone, s, from_history=True)
        if ok:
            return spot, None
        if ok is not None and ringed is None:
            ringed = spot
    return None, ringed


def choose(
    inp: BehaviorInput, zone: ZoneChecker, s: Settings, *, history: bool
) -> tuple[LandingSpot, str] | None:
    """The spot to fly to and its source ("view" or "history"): a clear-ring spot in view, then
    one from the history (when `history`), then the same two with someone in the ring."""
    xyz = xyz_m(inp)
    clear, ringed = _in_view(inp, zone, s)
    best = _best_of_view(clear, s, xyz)
    if best is not None:
        return best, "view"  # the usual case: no history zone checks on this frame
    h_clear, h_ringed = _in_history(inp, zone, s, xyz) if history else (None, None)
    for spot, source in (
        (h_clear, "history"),
        (_best_of_view(ringed, s, xyz), "view"),
        (h_ringed, "history"),
    ):
        if spot is not None:
            return spot, source
    return None
