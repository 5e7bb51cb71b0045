"""Nadir-camera rendering of a `World`: truth class ids and a textured BGR image, people as discs.

Each pixel's ray (precomputed per camera, distortion included) is intersected with the ground
plane z = 0 and the class raster is sampled there with `cv2.remap` (nearest). Rays that miss the
ground are sky; ground outside the world is background.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
import numpy.typing as npt

from safeland.core.camera import PinholeCamera
from safeland.core.classes import NUM_CLASSES, Cls
from safeland.sim import _render_kernels as _kern
from safeland.sim.world import World

__all__ = ["PERSON_RADIUS_M", "BGR_BY_CLASS", "render", "render_classes"]

#: people are drawn as discs of this radius (about 0.5 m across)
PERSON_RADIUS_M = 0.28

#: natural-looking colours per class (B, G, R); not the label palette
BGR_BY_CLASS: npt.NDArray[np.uint8] = np.array(
    [
        (72, 70, 68),  # road: asphalt
        (70, 105, 140),  # dirt
        (150, 160, 168),  # gravel
        (115, 118, 122),  # rock
        (55, 145, 70),  # grass
        (45, 125, 100),  # vegetation (crops, shrubs)
        (35, 80, 35),  # tree
        (40, 140, 210),  # obstacle (containers, poles)
        (70, 100, 140),  # animal
        (60, 60, 200),  # person (overridden per person)
        (200, 60, 60),  # bicycle
        (170, 80, 50),  # vehicle
        (120, 85, 35),  # water
        (225, 225, 230),  # boat
        (125, 135, 150),  # wall
        (70, 80, 165),  # roof: tiles
        (235, 206, 135),  # sky
        (35, 35, 35),  # drone
        (70, 70, 80),  # train track
        (20, 20, 20),  # background
    ],
    dtype=np.uint8,
)
#: texture amplitude per class (fraction of brightness)
_TEXTURE_AMP = np.array(
    [
        0.12,
        0.3,
        0.35,
        0.3,
        0.35,
        0.45,
        0.55,
        0.1,
        0.2,
        0.1,
        0.1,
        0.1,
        0.12,
        0.05,
        0.15,
        0.2,
        0.03,
        0.05,
        0.3,
        0.0,
    ],
    dtype=np.float32,
)
_PERSON_COLOURS = np.array(
    [(40, 40, 220), (220, 120, 30), (30, 200, 230), (240, 240, 240), (30, 30, 30), (180, 40, 160)],
    dtype=np.uint8,
)


@dataclass(frozen=True, slots=True)
class _Rays:
    """Unit-z rays of every pixel in the optical frame, (3, H*W) float32."""

    rays: npt.NDArray[np.float32]


@lru_cache(maxsize=8)
def _rays(camera: PinholeCamera) -> _Rays:
    u, v = np.meshgrid(
        np.arange(camera.width_px, dtype=np.float64), np.arange(camera.height_px, dtype=np.float64)
    )
    uv = np.stack([u.ravel(), v.ravel()], axis=1)
    r = camera.pixels_to_rays(uv).T.astype(np.float32)
    return _Rays(np.ascontiguousarray(r))


@lru_cache(maxsize=8)
def _homography_consts(camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Per camera: `np.linalg.inv(camera.K)` and the image corners (3, 4) as homogeneous pixels
    (both read-only)."""
    K_inv = np.linalg.inv(camera.K)
    w, h = camera.width_px - 1.0, camera.height_px - 1.0
    corners = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1]], dtype=np.float64).T
    K_inv.setflags(write=False)
    corners.setflags(write=False)
    return K_inv, corners


def _ground_coords(
    world: World, camera: PinholeCamera, T_world_cam: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-pixel ground point (x, y) world metres, raster map coords and a hit mask, all (H, W)."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    H, W = camera.height_px, camera.width_px
    d = T[:3, :3].astype(np.float32) @ _rays(camera).rays  # (3, N)
    o = T[:3, 3]
    dz = d[2]
    hit = dz < -1e-6
    t = np.where(hit, np.float32(-o[2]) / np.where(hit, dz, np.float32(-1.0)), np.float32(0.0))
    x = np.float32(o[0]) + t * d[0]
    y = np.float32(o[1]) + t * d[1]
    x0, y0 = world.origin_xy_m
    inv = np.float32(1.0 / world.res_m)
    mx = (x - np.float32(x0)) * inv - np.float32(0.5)
    my = (y - np.float32(y0)) * inv - np.float32(0.5)
    mx[~hit] = -1e6
    my[~hit] = -1e6
    return (x.reshape(H, W), y.reshape(H, W), mx.reshape(H, W), my.reshape(H, W), hit.reshape(H, W))


def _ground_homography(
    world: World, camera: PinholeCamera, T_world_cam: npt.ArrayLike
) -> npt.NDArray[np.float64] | None:
    """The 3x3 map pixel (u, v, 1) -> raster (col, row, 1), or None when it does not apply.

    Without distortion the ground plane is a homography of the image: `d = R K^-1 [u v 1]`,
    `x = (o_x d_z - o_z d_x) / d_z`, `y = (o_y d_z - o_z d_y) / d_z`. It needs every corner ray
    to hit the ground (then every ray does) and the camera above the ground.
    """
    if camera.has_distortion:
        return None
    T = np.asarray(T_world_cam, dtype=np.float64)
    o = T[:3, 3]
    if not o[2] > 1e-6:
        return None
    K_inv, corners = _homography_consts(camera)
    M = T[:3, :3] @ K_inv
    if not np.all((M @ corners)[2] < -1e-6):
        return None
    G = np.empty((3, 3))
    G[:2] = o[:2, None] * M[2] - o[2] * M[:2]  # rows o_x M2 - o_z M0 and o_y M2 - o_z M1
    G[2] = M[2]
    x0, y0 = world.origin_xy_m
    r = world.res_m
    A = np.array([[1 / r, 0, -x0 / r - 0.5], [0, 1 / r, -y0 / r - 0.5], [0, 0, 1.0]])
    return A @ G


def _person_boxes(
    camera: PinholeCamera, T_world_cam: npt.ArrayLike, pts: np.ndarray, radius_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Image bounds of each person's disc: `(T_cam_world, idx, lo, hi)`.

    `lo` / `hi` (K, 2) are the min / max (u, v) of the projected corners of each disc's bounding
    square; `idx` lists the people with a finite position and no corner behind the camera (the
    others' bounds are 0).
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    T_cam_world = np.linalg.inv(T)
    R_T, t_cw = T_cam_world[:3, :3].T, T_cam_world[:3, 3]
    # each disc's bounding square, corners (-r,-r) (-r,r) (r,-r) (r,r) around the person, for
    # everyone in one product and one projection (most people are out of view)
    n = pts.shape[0]
    finite = np.asarray(np.isfinite(pts).all(axis=1), dtype=np.bool_)
    at = np.where(finite[:, None], pts, 0.0)  # no arithmetic on a NaN or inf position
    ring = np.zeros((n, 4, 3))
    ring[:, :, 0] = np.array([-radius_m, -radius_m, radius_m, radius_m]) + at[:, :1]
    ring[:, :, 1] = np.array([-radius_m, radius_m, -radius_m, radius_m]) + at[:, 1:]
    pc = ring.reshape(-1, 3) @ R_T + t_cw
    finite &= ~(pc[:, 2] <= 1e-3).reshape(n, 4).any(axis=1)  # and no corner behind the camera
    uv = camera.project(pc)[0].reshape(n, 4, 2)
    lo = np.where(finite[:, None], uv.min(axis=1), 0.0)
    hi = np.where(finite[:, None], uv.max(axis=1), 0.0)
    return T_cam_world, np.flatnonzero(finite), lo, hi


def _centre_pixel(
    camera: PinholeCamera,
    T_cam_world: np.ndarray,
    px: float,
    py: float,
    box: tuple[int, int, int, int],
    shape: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray] | None:
    """A disc smaller than a pixel: the pixel under its centre, moved into the box (u0, u1, v0,
    v1), as (rows, cols) of one; None when the centre is outside the image."""
    u0, u1, v0, v1 = box
    H, W = shape
    c, _ = camera.project((np.array([[px, py, 0.0]]) @ T_cam_world[:3, :3].T) + T_cam_world[:3, 3])
    cu, cv_ = int(round(c[0, 0])), int(round(c[0, 1]))
    if not (0 <= cu < W and 0 <= cv_ < H):
        return None
    rr = np.array([min(max(cv_ - v0, 0), v1 - v0 - 1) + v0], dtype=np.intp)
    cc = np.array([min(max(cu - u0, 0), u1 - u0 - 1) + u0], dtype=np.intp)
    return rr, cc


def _draw_people(
    ids: np.ndarray,
    xw: np.ndarray | None,
    yw: np.ndarray | None,
    camera: PinholeCamera,
    T_world_cam: npt.ArrayLike,
    people_xy_m: npt.ArrayLike | None,
    radius_m: float,
    *,
    xy_of: Callable[[int, int, int, int], tuple[np.ndarray, np.ndarray]] | None = None,
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Paint person discs into `ids` in place; returns (index, rows, cols) per person drawn.

    World xy of pixels comes from the full per-pixel arrays (`xw`, `yw`) or from `xy_of` for a
    pixel box (u0, u1, v0, v1).
    """
    drawn: list[tuple[int, np.ndarray, np.ndarray]] = []
    if people_xy_m is None:
        return drawn
    pts = np.asarray(people_xy_m, dtype=np.float64).reshape(-1, 2)
    if pts.size == 0:
        return drawn
    T_cam_world, idx, lo, hi = _person_boxes(camera, T_world_cam, pts, radius_m)
    H, W = ids.shape
    for i in idx.tolist():
        px, py = float(pts[i, 0]), float(pts[i, 1])
        u0 = max(int(math.floor(lo[i, 0])) - 1, 0)
        u1 = min(int(math.ceil(hi[i, 0])) + 2, W)
        v0 = max(int(math.floor(lo[i, 1])) - 1, 0)
        v1 = min(int(math.ceil(hi[i, 1])) + 2, H)
        if u1 <= u0 or v1 <= v0:
            continue
        if xy_of is not None:
            gx, gy = xy_of(u0, u1, v0, v1)
        else:
            assert xw is not None and yw is not None
            gx, gy = xw[v0:v1, u0:u1], yw[v0:v1, u0:u1]
        bx = gx - px
        by = gy - py
        inside = bx * bx + by * by <= radius_m * radius_m
        if inside.any():
            rr, cc = np.nonzero(inside)
            rr += v0
            cc += u0
        else:
            # smaller than a pixel: still mark the pixel under its centre
            centre = _centre_pixel(camera, T_cam_world, px, py, (u0, u1, v0, v1), (H, W))
            if centre is None:
                continue
            rr, cc = centre
        ids[rr, cc] = Cls.PERSON
        drawn.append((i, rr, cc))
    return drawn


def _matmul_order(sizes: tuple[int, ...]) -> int | None:
    """The `_render_kernels.ORDERS` entry that reproduces numpy's `Hm @ uv1` (3x3 by 3xN
    float64) bit for bit for every N in `sizes`, on random homographies and pixels; None if
    none does."""
    for order in range(len(_kern.ORDERS)):
        rng = np.random.default_rng(0)
        for n in sizes:
            Hm = rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-4.0, 4.0, size=(3, 3))
            uv1 = np.ones((3, n))  # as `_draw_people_numpy_h` builds it
            uv1[0] = rng.integers(0, 2000, n)
            uv1[1] = rng.integers(0, 2000, n)
            if not np.array_equal(Hm @ uv1, _kern.apply_h(Hm, uv1[0], uv1[1], order)):
                break
        else:
            return order
    return None


@lru_cache(maxsize=1)
def _matmul_orders() -> tuple[int, int] | None:
    """How numpy's matmul sums the homography of a one-pixel box and of a larger one (gemv and
    gemm in BLAS), as `_render_kernels.ORDERS` indices; None where the kernel cannot follow."""
    one = _matmul_order((1,) * 64)
    more = _matmul_order(tuple(range(2, 66)) + (255, 1000, 4099, 20000) + (2, 3, 4) * 20)
    return None if one is None or more is None else (one, more)


def _draw_people_numpy_h(
    ids: np.ndarray,
    Hm: np.ndarray,
    world: World,
    camera: PinholeCamera,
    T_world_cam: npt.ArrayLike,
    people_xy_m: npt.ArrayLike | None,
    radius_m: float,
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """`_draw_people_h` in numpy: `_draw_people` with the world xy of each person's pixel box
    through the homography (the reference of the kernel, and the path where numpy's matmul sums
    in an order the kernel does not reproduce)."""
    x0, y0 = world.origin_xy_m
    r = world.res_m

    def xy_of(u0: int, u1: int, v0: int, v1: int) -> tuple[np.ndarray, np.ndarray]:
        uu, vv = np.meshgrid(
            np.arange(u0, u1, dtype=np.float64), np.arange(v0, v1, dtype=np.float64)
        )
        uv1 = np.ones((3, uu.size))  # homogeneous pixel coordinates (np.stack costs more)
        uv1[0], uv1[1] = uu.ravel(), vv.ravel()
        p = Hm @ uv1
        col, row = p[0] / p[2], p[1] / p[2]
        shape = uu.shape
        return ((col + 0.5) * r + x0).reshape(shape), ((row + 0.5) * r + y0).reshape(shape)

    return _draw_people(ids, None, None, camera, T_world_cam, people_xy_m, radius_m, xy_of=xy_of)


def _draw_people_h(
    ids: np.ndarray,
    Hm: np.ndarray,
    world: World,
    camera: PinholeCamera,
    T_world_cam: npt.ArrayLike,
    people_xy_m: npt.ArrayLike | None,
    radius_m: float,
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """People discs on the homography path: world xy of the pixels near each person only.

    The boxes and the disc test of everyone run in one compiled pass (`_render_kernels`), with
    `_draw_people_numpy_h`'s arithmetic; the same ids and (index, rows, cols) bit for bit.
    """
    if people_xy_m is None:
        return []
    pts = np.asarray(people_xy_m, dtype=np.float64).reshape(-1, 2)
    if pts.size == 0:
        return []
    orders = _matmul_orders()
    if orders is None:
        return _draw_people_numpy_h(ids, Hm, world, camera, T_world_cam, pts, radius_m)
    # `_person_boxes` in the kernels but for its two LAPACK / BLAS products
    T_cam_world = np.linalg.inv(np.asarray(T_world_cam, dtype=np.float64))
    pts = np.ascontiguousarray(pts)
    ring, finite = _kern.disc_corners(pts, radius_m)
    pc = ring @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    x0, y0 = world.origin_xy_m
    counts, boxes, rows, cols = _kern.paint_discs(
        ids,
        np.ascontiguousarray(Hm, dtype=np.float64),
        pts,
        finite,
        pc,
        float(camera.fx),
        float(camera.fy),
        float(camera.cx),
        float(camera.cy),
        float(world.res_m),
        float(x0),
        float(y0),
        float(radius_m),
        int(Cls.PERSON),
        *orders,
    )
    drawn: list[tuple[int, np.ndarray, np.ndarray]] = []
    at = 0
    for i, n in enumerate(counts.tolist()):
        if n > 0:
            drawn.append((i, rows[at : at + n], cols[at : at + n]))
            at += n
        elif n == 0:  # smaller than a pixel: still mark the pixel under its centre
            u0, u1, v0, v1 = boxes[i].tolist()
            centre = _centre_pixel(
                camera, T_cam_world, float(pts[i, 0]), float(pts[i, 1]), (u0, u1, v0, v1), ids.shape
            )
            if centre is not None:
                ids[centre] = Cls.PERSON
                drawn.append((i, *centre))
    return drawn


def render_classes(
    world: World,
    camera: PinholeCamera,
    T_world_cam: npt.ArrayLike,
    people_xy_m: npt.ArrayLike | None = None,
    *,
    person_radius_m: float = PERSON_RADIUS_M,
) -> npt.NDArray[np.uint8]:
    """Truth class ids (H, W) uint8 only (the fast path when no RGB image is needed)."""
    ids, _, _ = _render_ids(world, camera, T_world_cam, people_xy_m, person_radius_m)
    return ids


def _render_ids(
    world: World,
    camera: PinholeCamera,
    T_world_cam: npt.ArrayLike,
    people_xy_m: npt.ArrayLike | None,
    person_radius_m: float,
) -> tuple[
    np.ndarray, tuple[np.ndarray, ...] | np.ndarray, list[tuple[int, np.ndarray, np.ndarray]]
]:
    Hm = _ground_homography(world, camera, T_world_cam)
    if Hm is not None:
        size = (camera.width_px, camera.height_px)
        flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
        ids = cv2.warpPerspective(
            world.classes,
            Hm,
            size,
            flags=flags,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=int(Cls.BACKGROUND),
        )
        drawn = _draw_people_h(ids, Hm, world, camera, T_world_cam, people_xy_m, person_radius_m)
        return ids, Hm, drawn
    xw, yw, mx, my, hit = _ground_coords(world, camera, T_world_cam)
    ids = cv2.remap(
        world.classes,
        mx,
        my,
        cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=int(Cls.BACKGROUND),
    )
    if not hit.all():
        ids[~hit] = Cls.SKY
    drawn = _draw_people(ids, xw, yw, camera, T_world_cam, people_xy_m, person_radius_m)
    return ids, (mx, my, hit), drawn


def render(
    world: World,
    camera: PinholeCamera,
    T_world_cam: npt.ArrayLike,
    people_xy_m: npt.ArrayLike | None = None,
    *,
    rng: np.random.Generator | None = None,
    person_radius_m: float = PERSON_RADIUS_M,
    sensor_noise: float = 3.0,
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8]]:
    """Render the truth class ids and a BGR image from a camera pose.

    Args:
        world: the scene.
        camera: intrinsics (distortion included) of the rendered image.
        T_world_cam: 4x4 camera pose (OpenCV optical frame) in the world.
        people_xy_m: (K, 2) people positions, drawn as discs of `person_radius_m`.
        rng: sensor-noise generator (None: noise-free image).
        sensor_noise: standard deviation of the additive pixel noise (0..255 scale).

    Returns:
        `(truth_ids, bgr)`: (H, W) uint8 class ids and (H, W, 3) uint8 BGR.
    """
    ids, geo, drawn = _render_ids(world, camera, T_world_cam, people_xy_m, person_radius_m)
    tex_src = world.texture if world.texture is not None else np.full((8, 8), 128, np.uint8)
    if isinstance(geo, np.ndarray):  # the homography path
        tex = cv2.warpPerspective(
            world.texture_raster(),
            geo,
            (camera.width_px, camera.height_px),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=128,
        )
    else:
        mx, my, _ = geo
        tex = cv2.remap(tex_src, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    amp = _TEXTURE_AMP[np.minimum(ids, NUM_CLASSES - 1)]
    shade = 1.0 + amp * (tex.astype(np.float32) * np.float32(1.0 / 128.0) - np.float32(1.0))
    base = BGR_BY_CLASS[np.minimum(ids, NUM_CLASSES - 1)].astype(np.float32)
    img = base * shade[..., None]
    for i, rr, cc in drawn:
        img[rr, cc] = _PERSON_COLOURS[i % len(_PERSON_COLOURS)]
    if rng is not None and sensor_noise > 0:
        img += rng.normal(0.0, sensor_noise, size=img.shape).astype(np.float32)
    bgr = np.clip(img, 0, 255).astype(np.uint8)
    return ids, bgr
