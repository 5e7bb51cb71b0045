"""Procedural, seeded worlds seen from above, as a class raster in the 20 SafeLand classes.

World frame: local ENU metres, origin at the centre of the raster, flat ground at z = 0.
Raster row r covers y = y0 + (r + 0.5) * res_m (north increases with the row), column c covers
x = x0 + (c + 0.5) * res_m, the same convention as `MapSnapshot`.

Every scene family (industrial, urban, rural) guarantees a landing field near the origin (so a
trial starting above the origin has something to find) next to safe patches too small for
r_safe and clutter inside fields, so the spot choice is real.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from safeland.core.classes import NUM_CLASSES, Cls
from safeland.core.errors import InvalidInputError

__all__ = ["SCENES", "World"]

SCENES: tuple[str, ...] = ("industrial", "urban", "rural")


@dataclass(frozen=True, slots=True, eq=False)
class World:
    """A flat world: class raster plus a periodic texture tile for the RGB rendering.

    Attributes:
        classes: (N, N) uint8 class ids (0..19).
        res_m: raster cell size, metres (<= 0.1 by default).
        scene: scene family name.
        seed: the generator seed (-1 for hand-made worlds).
        texture: (T, T) uint8 periodic noise tile sampled at `res_m` for shading.
    """

    classes: npt.NDArray[np.uint8]
    res_m: float
    scene: str = "custom"
    seed: int = -1
    texture: npt.NDArray[np.uint8] | None = None
    _cache: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def texture_raster(self) -> npt.NDArray[np.uint8]:
        """The texture tile repeated over the raster (N, N), built once on first use."""
        tex = self._cache.get("texture")
        if tex is None:
            tile = self.texture if self.texture is not None else np.full((8, 8), 128, np.uint8)
            n = self.classes.shape[0]
            reps = (n + tile.shape[0] - 1) // tile.shape[0]
            tex = np.ascontiguousarray(np.tile(tile, (reps, reps))[:n, :n])
            self._cache["texture"] = tex
        return tex

    def __post_init__(self) -> None:
        c = self.classes
        if not isinstance(c, np.ndarray) or c.ndim != 2 or c.shape[0] != c.shape[1]:
            raise InvalidInputError("world: classes must be a square (N, N) array")
        if c.dtype != np.uint8:
            raise InvalidInputError("world: classes must be uint8")
        if not (self.res_m > 0 and math.isfinite(self.res_m)):
            raise InvalidInputError("world: res_m must be positive")

    @property
    def size_m(self) -> float:
        """Side length, metres."""
        return self.classes.shape[0] * self.res_m

    @property
    def origin_xy_m(self) -> tuple[float, float]:
        """World position of the corner of raster cell (0, 0)."""
        h = self.size_m / 2.0
        return (-h, -h)

    def cell_of(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) integer indices of world points (may lie outside the raster)."""
        x0, y0 = self.origin_xy_m
        col = np.floor((np.asarray(x_m, dtype=np.float64) - x0) / self.res_m).astype(np.int64)
        row = np.floor((np.asarray(y_m, dtype=np.float64) - y0) / self.res_m).astype(np.int64)
        return row, col

    def class_at(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> npt.NDArray[np.uint8]:
        """Class ids at world points; BACKGROUND outside the world."""
        row, col = self.cell_of(x_m, y_m)
        n = self.classes.shape[0]
        inside = (row >= 0) & (row < n) & (col >= 0) & (col < n)
        out = np.full(np.shape(row), int(Cls.BACKGROUND), dtype=np.uint8)
        out[inside] = self.classes[row[inside], col[inside]]
        return out

    def disc_classes(self, x_m: float, y_m: float, radius_m: float) -> npt.NDArray[np.uint8]:
        """Class ids of every raster cell whose centre lies within `radius_m` of a point."""
        k = int(math.ceil(radius_m / self.res_m)) + 1
        offs = (np.arange(-k, k + 1) + 0.0) * self.res_m
        gx, gy = np.meshgrid(offs, offs)
        inside = gx * gx + gy * gy <= radius_m * radius_m
        return self.class_at(x_m + gx[inside], y_m + gy[inside])

    @classmethod
    def from_classes(
        cls, classes: npt.ArrayLike, *, res_m: float = 0.1, scene: str = "custom"
    ) -> World:
        """A hand-made world (tests, examples) with the default texture."""
        arr = np.ascontiguousarray(np.asarray(classes, dtype=np.uint8))
        if arr.size and int(arr.max()) >= NUM_CLASSES:
            raise InvalidInputError("world: class ids must be in 0..19")
        return cls(arr, float(res_m), scene, -1, _texture_tile(np.random.default_rng(0)))

    @classmethod
    def generate(
        cls, seed: int, scene: str = "industrial", *, size_m: float = 300.0, res_m: float = 0.1
    ) -> World:
        """A procedural scene; the same seed and scene give the same world.

        Args:
            seed: generator seed.
            scene: "industrial", "urban" or "rural".
            size_m: side length (the world spans [-size/2, size/2] in x and y).
            res_m: raster resolution, metres per cell.

        Raises:
            InvalidInputError: unknown scene, size or resolution out of range.
        """
        if scene not in SCENES:
            raise InvalidInputError(f"world: unknown scene {scene!r}; expected one of {SCENES}")
        if not (40.0 <= size_m <= 2000.0):
            raise InvalidInputError(f"world: size_m must be in [40, 2000], got {size_m}")
        if not (0.01 <= res_m <= 0.1):
            raise InvalidInputError(f"world: res_m must be in [0.01, 0.1], got {res_m}")
        n = int(round(size_m / res_m))
        if n > 30000:
            raise InvalidInputError("world: raster too large (size_m / res_m > 30000)")
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, SCENES.index(scene)])
        canvas = _Canvas(n, res_m)
        _BUILDERS[scene](canvas, rng)
        return cls(canvas.img, float(res_m), scene, int(seed), _texture_tile(rng))


def _texture_tile(rng: np.random.Generator, size: int = 512) -> npt.NDArray[np.uint8]:
    """Periodic multi-scale noise in 0..255 (mean ~128), sampled with wrap-around."""
    acc = np.zeros((size, size), np.float32)
    for sigma, weight in ((1.0, 0.45), (4.0, 0.35), (16.0, 0.2)):
        raw = rng.standard_normal((size, size)).astype(np.float32)
        pad = int(3 * sigma) + 1
        big = np.pad(raw, pad, mode="wrap")  # blur a wrapped copy so the tile stays periodic
        blur = np.asarray(cv2.GaussianBlur(big, (0, 0), sigma)[pad:-pad, pad:-pad], np.float32)
        blur *= np.float32(1.0 / max(float(blur.std()), 1e-6))
        acc += weight * blur
    acc = acc / max(float(acc.std()), 1e-6)
    return np.clip(128.0 + 40.0 * acc, 0, 255).astype(np.uint8)


def _xy(rng: np.random.Generator, lo: float, hi: float) -> tuple[float, float]:
    """A uniform random point in [lo, hi)^2."""
    a, b = rng.uniform(lo, hi, 2)
    return float(a), float(b)


class _Canvas:
    """Drawing in world metres on the raster (cv2 primitives, row = north)."""

    def __init__(self, n: int, res_m: float) -> None:
        self.n = n
        self.res_m = res_m
        self.half_m = n * res_m / 2.0
        self.img = np.zeros((n, n), np.uint8)

    def _pt(self, x_m: float, y_m: float) -> tuple[float, float]:
        return ((x_m + self.half_m) / self.res_m - 0.5, (y_m + self.half_m) / self.res_m - 0.5)

    def fill(self, c: int) -> None:
        self.img[:] = c

    def rect(self, c: int, x: float, y: float, w: float, h: float, angle_deg: float = 0.0) -> None:
        box = cv2.boxPoints(((*self._pt(x, y),), (w / self.res_m, h / self.res_m), angle_deg))
        cv2.fillPoly(self.img, [np.round(box).astype(np.int32)], int(c))

    def rect_outline(
        self, c: int, x: float, y: float, w: float, h: float, angle_deg: float, thick_m: float
    ) -> None:
        box = cv2.boxPoints(((*self._pt(x, y),), (w / self.res_m, h / self.res_m), angle_deg))
        t = max(1, int(round(thick_m / self.res_m)))
        cv2.polylines(self.img, [np.round(box).astype(np.int32)], True, int(c), t)

    def disc(self, c: int, x: float, y: float, r: float) -> None:
        px, py = self._pt(x, y)
        cv2.circle(
            self.img,
            (int(round(px)), int(round(py))),
            max(1, int(round(r / self.res_m))),
            int(c),
            -1,
        )

    def ellipse(self, c: int, x: float, y: float, a: float, b: float, angle_deg: float) -> None:
        px, py = self._pt(x, y)
        axes = (max(1, int(round(a / self.res_m))), max(1, int(round(b / self.res_m))))
        cv2.ellipse(self.img, (int(round(px)), int(round(py))), axes, angle_deg, 0, 360, int(c), -1)

    def blob(self, c: int, x: float, y: float, r: float, rng: np.random.Generator) -> None:
        """An irregular region of mean radius r."""
        k = 14
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rad = r * rng.uniform(0.65, 1.25, k)
        pts = np.stack([x + rad * np.cos(ang), y + rad * np.sin(ang)], axis=1)
        px = np.array([self._pt(float(a), float(b)) for a, b in pts])
        cv2.fillPoly(self.img, [np.round(px).astype(np.int32)], int(c))

    def line(self, c: int, pts_m: list[tuple[float, float]], width_m: float) -> None:
        px = np.array([self._pt(x, y) for x, y in pts_m])
        t = max(1, int(round(width_m / self.res_m)))
        cv2.polylines(self.img, [np.round(px).astype(np.int32)], False, int(c), t)


def _building(cv: _Canvas, x: float, y: float, w: float, h: float, ang: float) -> None:
    cv.rect(Cls.ROOF, x, y, w, h, ang)
    cv.rect_outline(Cls.WALL, x, y, w, h, ang, 0.4)


def _clutter_field(cv: _Canvas, rng: np.random.Generator, x: float, y: float, r: float) -> None:
    """A few small obstacles inside a field (rocks, bushes, posts)."""
    for _ in range(int(rng.integers(0, 4))):
        a, d = rng.uniform(0, 2 * np.pi), rng.uniform(0.2, 0.9) * r
        c = int(rng.choice([Cls.ROCK, Cls.VEGETATION, Cls.OBSTACLE, Cls.TREE]))
        cv.disc(c, x + d * math.cos(a), y + d * math.sin(a), rng.uniform(0.3, 1.5))


def _small_patches(
    cv: _Canvas, rng: np.random.Generator, c: int, n: int, spread: float, on: Callable[..., None]
) -> None:
    """Safe patches too small for r_safe = 3 m (widths 2-5 m)."""
    for _ in range(n):
        x, y = rng.uniform(-spread, spread, 2)
        on(
            c,
            float(x),
            float(y),
            float(rng.uniform(2.0, 5.0)),
            float(rng.uniform(2.0, 8.0)),
            float(rng.uniform(0, 180)),
        )


def _landing_field(cv: _Canvas, rng: np.random.Generator, c: int = Cls.GRASS) -> None:
    """The guaranteed field near the origin: 14-30 m across, 2-18 m from the origin."""
    a, d = rng.uniform(0, 2 * np.pi), rng.uniform(2.0, 18.0)
    x, y = d * math.cos(a), d * math.sin(a)
    w, h = rng.uniform(14.0, 30.0, 2)
    if rng.random() < 0.5:
        cv.rect(c, x, y, float(w), float(h), float(rng.uniform(0, 90)))
    else:
        cv.ellipse(c, x, y, float(w) / 2, float(h) / 2, float(rng.uniform(0, 180)))
    _clutter_field(cv, rng, x, y, float(min(w, h)) / 2)


def _industrial(cv: _Canvas, rng: np.random.Generator) -> None:
    half = cv.half_m
    cv.fill(Cls.ROAD)
    span = np.arange(-half, half, 70.0)
    # warehouses, yards and container stacks on a 70 m grid
    for gx in span:
        for gy in span:
            x, y = gx + rng.uniform(20, 50), gy + rng.uniform(20, 50)
            kind = rng.random()
            if kind < 0.4:
                _building(cv, x, y, rng.uniform(18, 50), rng.uniform(12, 35), rng.uniform(-5, 5))
            elif kind < 0.6:
                cv.rect(Cls.GRAVEL, x, y, rng.uniform(10, 40), rng.uniform(8, 30))
                for _ in range(int(rng.integers(2, 10))):
                    cv.rect(
                        Cls.OBSTACLE,
                        x + rng.uniform(-12, 12),
                        y + rng.uniform(-10, 10),
                        2.4,
                        6.0,
                        float(rng.choice([0.0, 90.0])),
                    )
            elif kind < 0.8:
                cv.rect(Cls.GRASS, x, y, rng.uniform(8, 35), rng.uniform(6, 30), rng.uniform(0, 30))
                _clutter_field(cv, rng, x, y, 8.0)
            else:
                for i in range(int(rng.integers(3, 12))):
                    cv.rect(Cls.VEHICLE, x + (i % 6) * 3.0, y + (i // 6) * 6.0, 2.0, 4.6)
    # grass strips, rails, a basin, dirt piles, poles
    for _ in range(8):
        x = rng.uniform(-half, half)
        cv.line(Cls.GRASS, [(x, -half), (x + rng.uniform(-20, 20), half)], rng.uniform(2.0, 5.0))
    y = rng.uniform(-half * 0.8, -40)
    cv.line(Cls.TRAIN_TRACK, [(-half, y), (half, y + rng.uniform(-10, 10))], 3.0)
    cv.ellipse(Cls.WATER, rng.uniform(40, 100), rng.uniform(40, 100), 12, 8, rng.uniform(0, 180))
    for _ in range(10):
        cv.blob(Cls.DIRT, *_xy(rng, -half, half), rng.uniform(2, 6), rng)
    for _ in range(60):
        cv.disc(Cls.OBSTACLE, *_xy(rng, -half, half), 0.3)
    _small_patches(cv, rng, Cls.GRASS, 12, 40.0, cv.rect)
    _landing_field(cv, rng, Cls.GRASS)


def _urban(cv: _Canvas, rng: np.random.Generator) -> None:
    half = cv.half_m
    cv.fill(Cls.ROAD)
    block, street = 48.0, 12.0
    pitch = block + street
    offs = rng.uniform(0, pitch, 2)
    for gx in np.arange(-half - pitch, half + pitch, pitch) + offs[0]:
        for gy in np.arange(-half - pitch, half + pitch, pitch) + offs[1]:
            cx, cy = gx + block / 2, gy + block / 2
            kind = rng.random()
            if kind < 0.55:
                for _ in range(int(rng.integers(2, 6))):
                    _building(
                        cv,
                        cx + rng.uniform(-14, 14),
                        cy + rng.uniform(-14, 14),
                        rng.uniform(8, 22),
                        rng.uniform(8, 22),
                        0.0,
                    )
                for _ in range(int(rng.integers(0, 4))):  # back gardens, mostly too small
                    cv.rect(
                        Cls.GRASS,
                        cx + rng.uniform(-20, 20),
                        cy + rng.uniform(-20, 20),
                        rng.uniform(2.5, 7.0),
                        rng.uniform(2.5, 9.0),
                    )
            elif kind < 0.8:  # park
                cv.rect(Cls.GRASS, cx, cy, block, block)
                cv.line(
                    Cls.GRAVEL,
                    [
                        (cx - block / 2, cy + rng.uniform(-10, 10)),
                        (cx + block / 2, cy + rng.uniform(-10, 10)),
                    ],
                    2.0,
                )
                for _ in range(int(rng.integers(3, 15))):
                    cv.disc(
                        Cls.TREE,
                        cx + rng.uniform(-22, 22),
                        cy + rng.uniform(-22, 22),
                        rng.uniform(1.5, 4.0),
                    )
                if rng.random() < 0.4:
                    cv.ellipse(
                        Cls.WATER,
                        cx + rng.uniform(-10, 10),
                        cy + rng.uniform(-10, 10),
                        rng.uniform(3, 8),
                        rng.uniform(2, 6),
                        rng.uniform(0, 180),
                    )
            else:  # parking lot
                cv.rect(Cls.ROAD, cx, cy, block, block)
                for i in range(int(rng.integers(5, 30))):
                    cv.rect(
                        Cls.VEHICLE, cx - 20 + (i % 10) * 4.2, cy - 15 + (i // 10) * 12.0, 2.0, 4.6
                    )
            cv.rect_outline(Cls.OBSTACLE, cx, cy, block, block, 0.0, 0.3)  # kerb / fences
    for _ in range(80):  # street trees and poles
        x, y = rng.uniform(-half, half, 2)
        cv.disc(Cls.TREE if rng.random() < 0.6 else Cls.OBSTACLE, x, y, rng.uniform(0.3, 3.0))
    for _ in range(40):
        cv.rect(Cls.VEHICLE, *_xy(rng, -half, half), 2.0, 4.6, float(rng.choice([0.0, 90.0])))
    _landing_field(cv, rng, Cls.GRASS)


def _rural(cv: _Canvas, rng: np.random.Generator) -> None:
    half = cv.half_m
    cv.fill(Cls.VEGETATION)
    # a patchwork of fields: grass meadows, crops (vegetation), dirt (ploughed)
    for gx in np.arange(-half, half, 40.0):
        for gy in np.arange(-half, half, 40.0):
            c = int(rng.choice([Cls.GRASS, Cls.GRASS, Cls.VEGETATION, Cls.DIRT]))
            cv.rect(
                c, gx + 20, gy + 20, rng.uniform(25, 42), rng.uniform(25, 42), rng.uniform(-8, 8)
            )
    for _ in range(5):  # dirt roads
        x0, y0, x1, y1 = rng.uniform(-half, half, 4)
        cv.line(Cls.DIRT, [(x0, -half), (x1, y1), (y0, half)], rng.uniform(3, 5))
    for _ in range(25):  # tree clusters and hedges
        x, y = rng.uniform(-half, half, 2)
        for _ in range(int(rng.integers(3, 12))):
            cv.disc(Cls.TREE, x + rng.uniform(-8, 8), y + rng.uniform(-8, 8), rng.uniform(1.5, 4))
    for _ in range(10):
        x, y = rng.uniform(-half, half, 2)
        cv.line(Cls.TREE, [(x, y), (x + rng.uniform(-40, 40), y + rng.uniform(-40, 40))], 2.5)
    fx, fy = rng.uniform(-half * 0.7, half * 0.7, 2)  # a farm
    for _ in range(4):
        _building(
            cv,
            fx + rng.uniform(-20, 20),
            fy + rng.uniform(-20, 20),
            rng.uniform(8, 25),
            rng.uniform(6, 14),
            rng.uniform(0, 90),
        )
    cv.rect(Cls.GRAVEL, fx, fy, 20, 14)
    cv.ellipse(Cls.WATER, *_xy(rng, -half * 0.8, half * 0.8), 15, 9, rng.uniform(0, 180))
    for _ in range(60):
        cv.disc(Cls.ROCK, *_xy(rng, -half, half), rng.uniform(0.3, 1.2))
    for _ in range(12):  # grazing animals (dynamic class, static here)
        cv.ellipse(Cls.ANIMAL, *_xy(rng, -half, half), 1.0, 0.4, rng.uniform(0, 180))
    for _ in range(4):
        cv.rect(Cls.VEHICLE, *_xy(rng, -half, half), 2.2, 5.0, rng.uniform(0, 180))
    _small_patches(cv, rng, Cls.GRASS, 8, 40.0, cv.rect)
    # the field near the origin is surrounded by crops, so it is a distinct segment
    cv.rect(Cls.VEGETATION, 0, 0, 30, 30, 0)
    _landing_field(cv, rng, Cls.GRASS)


_BUILDERS: dict[str, Callable[[_Canvas, np.random.Generator], None]] = {
    "industrial": _industrial,
    "urban": _urban,
    "rural": _rural,
}
