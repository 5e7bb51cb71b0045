"""Landing spots: clearance in metres, segments, border, history, zone checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from safeland.core.classes import UNKNOWN, Cls
from safeland.core.mapping import MapSnapshot, StillCells
from safeland.core.spots import (
    LandingSpot,
    SpotHistory,
    check_zone,
    find_candidates,
    select_spot,
)

SAFE = (Cls.GRASS, Cls.GRAVEL)
CELL = 0.25


def snapshot(classes: np.ndarray, origin=(-50.0, -50.0)) -> MapSnapshot:
    return MapSnapshot(
        classes=classes.astype(np.uint8),
        origin_xy_m=origin,
        cell_m=CELL,
        observed=np.ones(classes.shape, bool),
        z_ground_m=0.0,
        stamp_ns=0,
    )


def disc_map(radius_m: float, centre=(5.0, -3.0), n=400, background=Cls.ROAD):
    snap = snapshot(np.full((n, n), background))
    rr, cc = np.mgrid[0:n, 0:n]
    x = snap.origin_xy_m[0] + (cc + 0.5) * CELL
    y = snap.origin_xy_m[1] + (rr + 0.5) * CELL
    inside = (x - centre[0]) ** 2 + (y - centre[1]) ** 2 <= radius_m**2
    snap.classes[inside] = Cls.GRASS
    return snap, (x, y)


def test_a_10m_grass_disc_gives_one_spot_at_its_centre_with_5m_clearance():
    # a disc 10 m across (radius 5 m): the clearance is about 5 m (metres, not cells)
    snap, _ = disc_map(5.0)
    spots = find_candidates(snap, safe_classes=SAFE, r_safe_m=3.0)
    assert len(spots) == 1
    s = spots[0]
    off = s.distance_to(5.0, -3.0)
    assert off <= CELL  # the centre is a cell corner: the spot is the nearest cell centre
    assert s.clearance_m == pytest.approx(5.0, abs=1.5 * CELL)
    # clearance = radius - offset of the spot, up to the digitisation of the rim (half a cell)
    assert s.clearance_m == pytest.approx(5.0 - off, abs=0.5 * CELL)
    assert s.cls == Cls.GRASS


def test_a_person_inside_splits_the_zone():
    snap, (x, y) = disc_map(8.0, centre=(0.0, 0.0))
    whole = find_candidates(snap, safe_classes=SAFE, r_safe_m=3.0)
    assert len(whole) == 1 and whole[0].clearance_m == pytest.approx(8.0, abs=1.5 * CELL)
    # a person-wide wall across the middle splits the disc into two segments
    snap.classes[np.abs(x) <= 0.5] = Cls.PERSON
    split = find_candidates(snap, safe_classes=SAFE, r_safe_m=3.0)
    assert len(split) == 2
    assert {np.sign(s.x_m) for s in split} == {-1.0, 1.0}
    assert all(s.clearance_m < 4.0 for s in split)
    # a person at the centre moves the best spot away from them by at least r_safe
    snap2, (x2, y2) = disc_map(8.0, centre=(0.0, 0.0))
    snap2.classes[(x2**2 + y2**2) <= 0.3**2] = Cls.PERSON
    best = select_spot(find_candidates(snap2, safe_classes=SAFE, r_safe_m=3.0), safe_classes=SAFE)
    assert best is not None and best.distance_to(0.0, 0.0) >= 3.0


def test_the_map_border_and_unknown_limit_clearance():
    n = 400
    cls = np.full((n, n), Cls.GRASS)
    spots = find_candidates(snapshot(cls), safe_classes=SAFE, r_safe_m=3.0)
    assert len(spots) == 1
    assert spots[0].clearance_m == pytest.approx(50.0, abs=CELL)  # half the 100 m map
    cls[:, : n // 2] = UNKNOWN
    spots = find_candidates(snapshot(cls), safe_classes=SAFE, r_safe_m=3.0)
    assert spots[0].clearance_m == pytest.approx(25.0, abs=CELL)
    assert spots[0].x_m > 0


def test_below_r_safe_gives_none():
    snap, _ = disc_map(2.5)
    assert find_candidates(snap, safe_classes=SAFE, r_safe_m=3.0) == []
    assert len(find_candidates(snap, safe_classes=SAFE, r_safe_m=2.0)) == 1


def test_each_class_segment_is_its_own_and_rank_breaks_ties():
    n = 400
    cls = np.full((n, n), Cls.ROAD)
    cls[100:140, 100:140] = Cls.GRAVEL  # 10 m square
    cls[200:240, 200:240] = Cls.GRASS  # same size
    snap = snapshot(cls)
    cands = find_candidates(snap, safe_classes=SAFE, r_safe_m=3.0)
    assert sorted(c.cls for c in cands) == sorted([Cls.GRASS, Cls.GRAVEL])
    assert select_spot(cands, safe_classes=SAFE).cls == Cls.GRASS
    assert select_spot(cands, safe_classes=(Cls.GRAVEL, Cls.GRASS)).cls == Cls.GRAVEL
    # touching segments of different safe classes bound each other
    cls[140:180, 100:140] = Cls.GRASS
    both = find_candidates(snapshot(cls), safe_classes=SAFE, r_safe_m=3.0)
    gravel = [c for c in both if c.cls == Cls.GRAVEL]
    assert gravel and gravel[0].clearance_m <= 5.0 + CELL


def test_history_merges_repeated_sightings_within_r_safe():
    h = SpotHistory(merge_radius_m=3.0)
    h.add([LandingSpot(10.0, 10.0, 4.0, Cls.GRASS)], 1)
    h.add([LandingSpot(11.0, 10.5, 4.5, Cls.GRASS)], 2)
    h.add([LandingSpot(30.0, 10.0, 6.0, Cls.GRASS)], 3)
    assert len(h) == 2
    e = h.entries[0]
    assert e.sightings == 2 and e.first_seen_ns == 1 and e.last_seen_ns == 2
    assert e.spot.x_m == 11.0
    assert h.best(4, safe_classes=SAFE).x_m == 30.0
    h.reject(30.5, 10.0, 4, until_ns=100, reason="person in zone")
    assert h.is_rejected(30.0, 10.0, 50) and not h.is_rejected(30.0, 10.0, 100)
    assert h.best(50, safe_classes=SAFE).x_m == 11.0


def test_history_leaves_out_entries_that_drifted_next_to_a_rejected_one():
    h = SpotHistory(merge_radius_m=3.0)
    h.add([LandingSpot(0.0, 0.0, 5.0, Cls.GRASS), LandingSpot(5.0, 0.0, 4.0, Cls.GRASS)], 1)
    h.add([LandingSpot(2.6, 0.0, 4.0, Cls.GRASS)], 2)  # re-sighted: the second entry drifts in
    assert len(h) == 2 and h.entries[1].spot.x_m == 2.6
    rank = {int(c): i for i, c in enumerate(SAFE)}
    assert [s.x_m for s in h.ranked(3, rank=rank)] == [0.0, 2.6]
    h.reject(0.0, 0.0, 3, until_ns=100, reason="person in zone")
    assert h.ranked(50, rank=rank) == [] and h.best(50, safe_classes=SAFE) is None
    assert [s.x_m for s in h.ranked(100, rank=rank)] == [0.0, 2.6]


def test_zone_checks():
    snap, (x, y) = disc_map(8.0, centre=(0.0, 0.0))
    kw = dict(r_safe_m=3.0, safe_classes=SAFE)
    z = check_zone(snap, 0.0, 0.0, **kw)
    assert not z.has_unsafe and not z.has_dynamic and z.reason() == ""
    # unknown cells do not invalidate
    snap.classes[(x**2 + y**2) <= 1.0] = UNKNOWN
    z = check_zone(snap, 0.0, 0.0, **kw)
    assert not z.has_unsafe and z.unknown_cells > 0
    # an observed tree 2.5 m away invalidates; 3.5 m away does not
    snap.classes[(np.abs(x - 2.5) < 0.2) & (np.abs(y) < 0.2)] = Cls.TREE
    assert check_zone(snap, 0.0, 0.0, **kw).has_unsafe
    assert not check_zone(snap, -1.1, 0.0, **kw).has_unsafe
    # a person in the zone is dynamic (and unsafe)
    snap.classes[(np.abs(x + 1.0) < 0.3) & (np.abs(y - 1.0) < 0.3)] = Cls.PERSON
    z = check_zone(snap, 0.0, 0.0, **kw)
    assert z.has_dynamic and z.dynamic_class == Cls.PERSON and "person" in z.reason()
    assert not check_zone(snapshot(np.full((400, 400), UNKNOWN)), 500.0, 0.0, **kw).in_map


def test_guard_ring_counts_people_just_outside_the_zone_and_nothing_else():
    snap, (x, y) = disc_map(20.0, centre=(0.0, 0.0))
    kw = dict(r_safe_m=3.0, safe_classes=SAFE)
    people = (Cls.PERSON, Cls.ANIMAL)
    # a person 7 m east: outside the zone, inside a 6 m ring (r_safe + 6 = 9 m), not a 3 m one
    snap.classes[(np.abs(x - 7.0) < 0.3) & (np.abs(y) < 0.3)] = Cls.PERSON
    plain = check_zone(snap, 0.0, 0.0, **kw)
    assert not plain.has_dynamic and not plain.has_dynamic_near and plain.reason() == ""
    z = check_zone(snap, 0.0, 0.0, near_m=6.0, near_classes=people, **kw)
    assert not z.has_dynamic and z.has_dynamic_near and z.near_dynamic_cells > 0
    assert z.nearest_dynamic_m == pytest.approx(7.0, abs=0.4)
    assert z.nearest_dynamic_class == Cls.PERSON
    assert z.reason() == f"person {z.nearest_dynamic_m:.1f} m from the landing spot (guard ring)"
    assert not check_zone(snap, 0.0, 0.0, near_m=3.0, near_classes=people, **kw).has_dynamic_near
    # the ring only watches the classes it is given: a parked vehicle there is not a walker
    snap.classes[snap.classes == Cls.PERSON] = Cls.VEHICLE
    assert not check_zone(snap, 0.0, 0.0, near_m=6.0, near_classes=people, **kw).has_dynamic_near
    # a person in the zone is reported as in the zone, not as near (the ring starts at r_safe)
    snap.classes[(np.abs(x - 1.0) < 0.3) & (np.abs(y) < 0.3)] = Cls.PERSON
    z = check_zone(snap, 0.0, 0.0, near_m=6.0, near_classes=people, **kw)
    assert z.has_dynamic and not z.has_dynamic_near
    assert z.nearest_dynamic_m == pytest.approx(1.0, abs=0.4)
    assert "in the landing zone" in z.reason()
    with pytest.raises(ValueError, match="near_m"):
        check_zone(snap, 0.0, 0.0, near_m=-1.0, near_classes=people, **kw)


def test_clearance_is_exact_so_ties_and_choices_are_reproducible():
    # OpenCV's float distance differs in its last bits between processes; clearance is snapped
    # to the exact root of an integer squared distance, so symmetric cells tie exactly and the
    # same map always gives the same spot (campaigns must replay bit for bit)
    from safeland.core.spots import _clearance_m

    mask = np.zeros((64, 64), bool)
    mask[10:30, 20:40] = True  # even-sized square: four centre cells tie
    c = _clearance_m(mask, CELL)
    d = c[mask] / CELL + 0.5
    np.testing.assert_array_equal(d * d, np.rint(d * d))
    centre = c[19:21, 29:31]
    assert np.unique(centre).size == 1 and centre[0, 0] == c.max()
    spots = [
        find_candidates(
            snapshot(np.where(mask, Cls.GRASS, Cls.ROAD)), safe_classes=SAFE, r_safe_m=1.0
        )
        for _ in range(3)
    ]
    assert spots[0] == spots[1] == spots[2] and len(spots[0]) == 1


def _still(cells: dict) -> StillCells:
    rows, cols = zip(*cells, strict=True)
    return StillCells(
        np.asarray(rows, np.int32),
        np.asarray(cols, np.int32),
        np.asarray(list(cells.values()), np.float32),
    )


def test_guard_ring_leaves_out_people_standing_still_but_never_inside_the_zone():
    snap, (x, y) = disc_map(20.0, centre=(0.0, 0.0))
    kw = dict(r_safe_m=3.0, safe_classes=SAFE, near_m=6.0, near_classes=(Cls.PERSON, Cls.ANIMAL))
    stand = (np.abs(x - 7.0) < 0.3) & (np.abs(y) < 0.3)  # 7 m east, in the ring
    snap.classes[stand] = Cls.PERSON
    rows, cols = np.nonzero(stand)
    # the map saw one cell of that blob occupied for 25 s, the others only lately
    snap = dataclasses.replace(snap, still=_still({(rows[0], cols[0]): 25.0}))
    assert not check_zone(snap, 0.0, 0.0, still_s=20.0, **kw).has_dynamic_near
    assert check_zone(snap, 0.0, 0.0, still_s=30.0, **kw).has_dynamic_near  # not long enough
    assert check_zone(snap, 0.0, 0.0, **kw).has_dynamic_near  # the default watches everyone
    # a second person in the ring, just arrived: counts, and is the one reported
    walk = (np.abs(x + 6.0) < 0.3) & (np.abs(y) < 0.3)
    snap.classes[walk] = Cls.PERSON
    z = check_zone(snap, 0.0, 0.0, still_s=20.0, **kw)
    assert z.has_dynamic_near and z.near_dynamic_cells == int(walk.sum())
    assert z.nearest_dynamic_m == pytest.approx(6.0, abs=0.4)
    # standing still inside r_safe is still a person in the zone
    snap.classes[walk] = Cls.ROAD
    inside = (np.abs(x - 1.0) < 0.3) & (np.abs(y) < 0.3)
    snap.classes[inside] = Cls.PERSON
    r_in, c_in = np.nonzero(inside)
    snap = dataclasses.replace(
        snap, still=_still({(rows[0], cols[0]): 25.0, (r_in[0], c_in[0]): 100.0})
    )
    assert check_zone(snap, 0.0, 0.0, still_s=20.0, **kw).has_dynamic


def test_the_zone_reports_people_seen_in_it_within_the_last_second_even_when_missed_now():
    # the map follows a person's cells for a second after a detection is missed
    # (StillCells); a spot there must not be chosen although this frame's classes show grass
    snap, (x, y) = disc_map(20.0, centre=(0.0, 0.0))
    kw = dict(r_safe_m=3.0, safe_classes=SAFE)
    assert check_zone(snap, 0.0, 0.0, **kw).recent_dynamic_cells == 0  # nobody followed
    inside = (np.abs(x - 2.0) < 0.3) & (np.abs(y) < 0.3)  # 2 m east: in the zone
    outside = (np.abs(x - 4.0) < 0.3) & (np.abs(y) < 0.3)  # 4 m east: beyond r_safe
    cells = {(int(r), int(c)): 0.0 for r, c in zip(*np.nonzero(inside | outside), strict=True)}
    snap = dataclasses.replace(snap, still=_still(cells))
    z = check_zone(snap, 0.0, 0.0, **kw)
    assert z.recent_dynamic_cells == int(inside.sum()) and z.had_dynamic
    assert not z.has_dynamic and z.reason() == ""  # what the map shows now is grass
    z = check_zone(snap, 0.0, 0.0, **{**kw, "r_safe_m": 1.5})
    assert z.recent_dynamic_cells == 0 and not z.had_dynamic


def test_class_boxes_match_the_numpy_bounds() -> None:
    """The one-pass class boxes that `find_candidates` crops to equal numpy's any/flatnonzero
    bounds, for present and absent classes, on uint8 maps and on a map of another dtype."""
    from safeland.core.spots import _class_boxes

    def numpy_boxes(classes: np.ndarray, ids: list[int]) -> dict:
        out = {}
        for c in ids:
            hit = classes == c
            rows, cols = np.flatnonzero(hit.any(axis=1)), np.flatnonzero(hit.any(axis=0))
            if rows.size:
                out[c] = (int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)
        return out

    rng = np.random.default_rng(4)
    for k in range(60):
        h, w = int(rng.integers(1, 90)), int(rng.integers(1, 90))
        classes = rng.choice(np.array([0, 1, 3, 4, 9, 255], np.uint8), size=(h, w))
        classes[rng.random((h, w)) < rng.uniform(0, 1)] = 255  # sparse classes too
        ids = [3, 4, 4, 7] if k % 2 else [4, 3]  # a duplicate and an absent class
        assert _class_boxes(classes, ids) == numpy_boxes(classes, sorted(set(ids)))
        wide = classes.astype(np.int32)
        assert _class_boxes(wide, ids) == numpy_boxes(wide, sorted(set(ids)))
    empty = np.full((5, 6), 255, np.uint8)
    assert _class_boxes(empty, [3, 4]) == {}
