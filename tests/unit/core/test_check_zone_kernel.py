"""check_zone's compiled kernel against the plain numpy reference: the same ZoneCheck."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safeland.core.classes import DYNAMIC_CLASSES, UNKNOWN, Cls
from safeland.core.mapping import MapSnapshot, StillCells
from safeland.core.spots import _check_zone_numpy, check_zone

SAFE = (Cls.GRASS, Cls.GRAVEL)
PEOPLE = (Cls.PERSON, Cls.ANIMAL)


def random_snapshot(rng: np.random.Generator, n: int) -> MapSnapshot:
    palette = np.array(
        [Cls.GRASS, Cls.GRAVEL, Cls.ROAD, UNKNOWN, Cls.PERSON, Cls.VEHICLE, Cls.ANIMAL],
        dtype=np.uint8,
    )
    weights = rng.dirichlet(np.ones(len(palette)))
    classes = rng.choice(palette, size=(n, n), p=weights).astype(np.uint8)
    if rng.random() < 0.5:  # blobs of people
        for _ in range(int(rng.integers(1, 8))):
            r, c = rng.integers(0, n, 2)
            classes[r : r + int(rng.integers(1, 6)), c : c + int(rng.integers(1, 6))] = Cls.PERSON
    still = None
    if rng.random() < 0.8:
        m = int(rng.integers(0, 3 * n))
        rows = rng.integers(-3, n + 3, m).astype(np.int32)
        cols = rng.integers(-3, n + 3, m).astype(np.int32)
        secs = rng.choice([0.0, 0.5, 10.0, 19.9999, 20.0, 25.0, 40.0, -1.0], m)
        still = StillCells(rows, cols, secs.astype(np.float32))
    cell = float(rng.choice([0.25, 0.2, 0.5, 0.3]))
    origin = (float(rng.uniform(-60, -40)), float(rng.uniform(-60, -40)))
    return MapSnapshot(
        classes=classes,
        origin_xy_m=origin,
        cell_m=cell,
        observed=np.ones((n, n), bool),
        z_ground_m=0.0,
        stamp_ns=0,
        still=still,
    )


def both(snap: MapSnapshot, x: float, y: float, **kw):
    return check_zone(snap, x, y, **kw), _check_zone_numpy(snap, x, y, **kw)


def test_kernel_matches_numpy_on_random_snapshots() -> None:
    rng = np.random.default_rng(7)
    n_in = 0
    for _ in range(600):
        n = int(rng.integers(5, 120))
        snap = random_snapshot(rng, n)
        span = n * snap.cell_m
        ox, oy = snap.origin_xy_m
        # centres inside, near the edges and beyond them
        x = ox + float(rng.uniform(-0.3, 1.3)) * span
        y = oy + float(rng.uniform(-0.3, 1.3)) * span
        if rng.random() < 0.2:  # exactly on a cell centre or corner
            x = ox + (int(rng.integers(0, n)) + 0.5 * int(rng.integers(0, 2))) * snap.cell_m
            y = oy + (int(rng.integers(0, n)) + 0.5 * int(rng.integers(0, 2))) * snap.cell_m
        kw = dict(
            r_safe_m=float(rng.choice([0.0, 1.0, 2.5, 3.0, rng.uniform(0.1, 8.0)])),
            safe_classes=SAFE,
            dynamic_classes=DYNAMIC_CLASSES if rng.random() < 0.8 else (Cls.VEHICLE, UNKNOWN),
            near_m=float(rng.choice([0.0, 2.0, 3.0, rng.uniform(0.0, 6.0)])),
            near_classes=PEOPLE if rng.random() < 0.8 else (),
            still_s=float(rng.choice([math.inf, 20.0, 0.0, 19.99995, float(rng.uniform(0, 40))])),
        )
        fast, ref = both(snap, x, y, **kw)
        assert fast == ref, (kw, x, y)
        n_in += ref.in_map
    assert n_in > 300


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
def test_kernel_matches_numpy_on_ties_and_edge_cases() -> None:
    classes = np.full((60, 60), Cls.GRASS, np.uint8)
    # symmetric dynamic cells: equal distances, the first in row-major order wins
    classes[20, 30] = classes[40, 30] = Cls.VEHICLE
    classes[30, 20] = classes[30, 40] = Cls.PERSON
    classes[10:12, 30] = Cls.PERSON
    classes[50, 29:31] = UNKNOWN
    still = StillCells(
        np.array([10, 10, 50], np.int32),
        np.array([30, 30, 30], np.int32),
        np.array([30.0, 5.0, 1.0], np.float32),  # a repeated cell: the last one counts
    )
    snap = MapSnapshot(classes, (-7.5, -7.5), 0.25, np.ones((60, 60), bool), 0.0, 0, still)
    for r_safe in (2.5, 2.6, 5.0, 10.0):
        for still_s in (math.inf, 4.0, 5.0, 6.0, 1e39, -1e39):
            kw = dict(
                r_safe_m=r_safe,
                safe_classes=SAFE,
                near_m=3.0,
                near_classes=PEOPLE,
                still_s=still_s,
            )
            fast, ref = both(snap, 0.0, 0.0, **kw)
            assert fast == ref
    with pytest.raises(ValueError):
        check_zone(snap, 0.0, 0.0, r_safe_m=3.0, safe_classes=SAFE, near_m=math.nan)
    assert not check_zone(snap, 500.0, 0.0, r_safe_m=3.0, safe_classes=SAFE).in_map
    # non-uint8 classes and no still list go through as well
    wide = MapSnapshot(classes.astype(np.int16), (-7.5, -7.5), 0.25, snap.observed, 0.0, 0)
    kw = dict(r_safe_m=3.0, safe_classes=SAFE, near_m=3.0, near_classes=PEOPLE, still_s=4.0)
    assert both(wide, 0.1, -0.2, **kw)[0] == both(wide, 0.1, -0.2, **kw)[1]


def test_kernel_matches_numpy_on_a_real_flight() -> None:
    from safeland.sim.trial import ClosedLoop

    loop = ClosedLoop(seed=3)
    rng = np.random.default_rng(3)
    checked = 0
    for step in range(200):
        if loop.done:
            break
        loop.step()
        snap = loop.pipeline.snapshot
        if snap is None or step % 5:
            continue
        n = snap.classes.shape[0]
        ox, oy = snap.origin_xy_m
        for _ in range(4):
            x = ox + float(rng.uniform(0.0, 1.0)) * n * snap.cell_m
            y = oy + float(rng.uniform(0.0, 1.0)) * n * snap.cell_m
            kw = dict(
                r_safe_m=3.0,
                safe_classes=SAFE,
                near_m=float(rng.choice([0.0, 3.0])),
                near_classes=PEOPLE,
                still_s=float(rng.choice([math.inf, 20.0, 1.0])),
            )
            fast, ref = both(snap, x, y, **kw)
            assert fast == ref
            checked += 1
    assert checked > 50
