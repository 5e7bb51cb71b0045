"""Map snapshots: class colours, north up, east right, the zone ring where the spot is."""

from __future__ import annotations

import numpy as np

from safeland.analysis.flight_report import render_grid
from safeland.analysis.streams import GridSample
from safeland.core.classes import PALETTE_RGB, Cls


def test_north_up_east_right_and_overlays() -> None:
    classes = np.full((40, 40), int(Cls.GRASS), dtype=np.uint8)  # 10 m x 10 m at 0.25 m
    classes[30:, 30:] = Cls.ROAD  # rows grow north, columns east: the north-east corner
    classes[:10, :10] = Cls.WATER  # south-west
    g = GridSample(0, classes, (100.0, 200.0), 0.25)
    img = render_grid(g, spot_xy_m=(105.0, 205.0), r_safe_m=2.0, view_m=10.0, size_px=200)
    assert img.shape == (200, 200, 3)
    assert tuple(img[10, 190]) == tuple(PALETTE_RGB[Cls.ROAD])  # top right
    assert tuple(img[190, 10]) == tuple(PALETTE_RGB[Cls.WATER])  # bottom left
    assert tuple(img[100, 80]) == tuple(PALETTE_RGB[Cls.GRASS])  # inside the ring
    # the white ring of r_safe = 2 m around the centre: 40 px at 20 px a metre
    ring = img[100, 135:145]
    assert (ring.min(axis=1) > 200).any()


def test_dynamic_cells_are_ringed_and_unknown_outside_the_grid() -> None:
    classes = np.full((20, 20), int(Cls.GRASS), dtype=np.uint8)
    classes[10, 10] = Cls.PERSON
    g = GridSample(0, classes, (0.0, 0.0), 0.25)
    img = render_grid(g, drone_xy_m=(2.5, 2.5), view_m=20.0, size_px=200)
    magenta = (img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] > 200)
    assert magenta.sum() > 10
    assert tuple(img[5, 5]) != tuple(PALETTE_RGB[Cls.GRASS])  # beyond the 5 m grid: unknown
