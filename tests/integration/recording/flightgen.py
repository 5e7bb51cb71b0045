"""A tiny synthetic flight for the recorder / reader tests, independent of the simulator.

World: a class raster (grass, a road strip, rocks, optional people discs) on flat ground z = 0.
Camera: nadir, rendered by intersecting every pixel ray with the ground (exact for flat ground).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from safeland.core.camera import PinholeCamera
from safeland.core.classes import PALETTE_RGB, Cls
from safeland.core.geometry import T_body_cam_nadir, make_T, rot_from_euler
from safeland.core.pipeline import Frame


@dataclass
class World:
    """Class raster centred on the origin, `res_m` a cell."""

    size_m: float = 120.0
    res_m: float = 0.1
    people_xy_m: list[tuple[float, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        n = int(self.size_m / self.res_m)
        ids = np.full((n, n), int(Cls.GRASS), dtype=np.uint8)
        ys, xs = self.cell_centres()
        ids[np.abs(xs - 12.0) < 2.0] = Cls.ROAD  # a north-south road at x = 12
        for cx, cy, r in ((-8.0, 6.0, 2.5), (4.0, -9.0, 1.5), (20.0, 20.0, 3.0)):
            ids[(xs - cx) ** 2 + (ys - cy) ** 2 < r * r] = Cls.ROCK
        self.ids = ids

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        n = int(self.size_m / self.res_m)
        c = (np.arange(n) + 0.5) * self.res_m - self.size_m / 2
        return c[:, None] * np.ones((1, n)), c[None, :] * np.ones((n, 1))

    def class_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        n = self.ids.shape[0]
        j = np.floor((x + self.size_m / 2) / self.res_m).astype(np.int64)
        i = np.floor((y + self.size_m / 2) / self.res_m).astype(np.int64)
        ok = (i >= 0) & (i < n) & (j >= 0) & (j < n)
        out = np.full(x.shape, int(Cls.BACKGROUND), dtype=np.uint8)
        out[ok] = self.ids[i[ok], j[ok]]
        for px, py in self.people_xy_m:
            out[(x - px) ** 2 + (y - py) ** 2 < 0.35**2] = Cls.PERSON
        return out


def render(world: World, camera: PinholeCamera, T_world_cam: np.ndarray) -> np.ndarray:
    """Truth class ids (H, W) of a camera over flat ground z = 0."""
    H, W = camera.height_px, camera.width_px
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    d_cam = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)])
    R, o = T_world_cam[:3, :3], T_world_cam[:3, 3]
    d = np.tensordot(R, d_cam, axes=1)
    t = -o[2] / np.where(d[2] < -1e-9, d[2], -1e-9)
    return world.class_at(o[0] + t * d[0], o[1] + t * d[1])


def flight_frames(
    *,
    n: int = 30,
    hz: float = 10.0,
    size: tuple[int, int] = (320, 240),
    start_xyz: tuple[float, float, float] = (0.0, 0.0, 20.0),
    end_xyz: tuple[float, float, float] = (4.0, 3.0, 8.0),
    yaw_rad: float = 0.3,
    world: World | None = None,
    t0_ns: int = 1_700_000_000_000_000_000,
    seed: int = 0,
) -> list[Frame]:
    """`n` frames along a straight descent, with truth classes and a noisy palette image."""
    world = world or World()
    rng = np.random.default_rng(seed)
    cam = PinholeCamera.from_hfov(size[0], size[1], 60.0)
    T_body_cam = T_body_cam_nadir()
    palette = np.asarray(PALETTE_RGB, dtype=np.int16)
    frames = []
    for k in range(n):
        a = k / max(n - 1, 1)
        p = (1 - a) * np.asarray(start_xyz) + a * np.asarray(end_xyz)
        R = rot_from_euler(0.02 * math.sin(k), 0.02 * math.cos(k), yaw_rad + 0.05 * a)
        T_wb = make_T(R, p)
        ids = render(world, cam, T_wb @ T_body_cam)
        rgb = palette[np.minimum(ids, 19)] + rng.integers(-12, 13, (*ids.shape, 3))
        bgr = np.clip(rgb[..., ::-1], 0, 255).astype(np.uint8)
        frames.append(
            Frame(
                stamp_ns=t0_ns + int(round(k * 1e9 / hz)),
                camera=cam,
                T_world_body=T_wb,
                agl_m=float(p[2]),
                image=bgr,
                truth_classes=ids,
                people_xy_m=np.asarray(world.people_xy_m, dtype=np.float64).reshape(-1, 2),
            )
        )
    return frames


def people_array(xy: list[tuple[float, float]]) -> npt.NDArray[np.float64]:
    return np.asarray(xy, dtype=np.float64).reshape(-1, 2)
