"""Compiled person-disc painting of the renderer's homography path (numba). Pure array functions.

`paint_discs` is `safeland.sim.render._draw_people` with the homography `xy_of` for every person
at once: each person's pixel box, every box pixel's world xy and the disc test, without the
per-person meshgrid, stack and masks. The arithmetic is numpy's, operation for operation, in
float64: `p = Hm @ (u, v, 1)`, `x = (p0 / p2 + 0.5) * res + x0`, `bx = x - px`,
`bx * bx + by * by <= radius * radius`. numpy's matmul of a 3x3 by a 3xN array goes to BLAS
(gemm, or gemv when N is 1), whose dot products may fuse and need not sum left to right: an
`order` picks one of `ORDERS` (OpenBLAS's x86 kernels: 1 for gemm, 2 for gemv); the renderer
finds which ones its numpy computes (or none, and keeps numpy). No fast-math flags, so nothing
else is reassociated or contracted.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

_F64 = ir.DoubleType()


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c rounded once (llvm.fma.f64)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(_F64, [_F64, _F64, _F64])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.fma.f64")
        return builder.call(fn, args)

    return sig, codegen


#: the summation orders of one row of `Hm @ (u, v, 1)` that `_dot` offers
ORDERS = ("(h0 u + h1 v) + h2", "fma(h1, v, h0 u) + h2", "fma(h0, u, h1 v) + h2")


@njit(cache=True, nogil=True, inline="always")
def _dot(h0, h1, h2, u, v, order):
    """One row of `Hm @ (u, v, 1)` summed in `ORDERS[order]`."""
    if order == 1:
        return _fma(h1, v, h0 * u) + h2  # type: ignore[call-arg]
    if order == 2:
        return _fma(h0, u, h1 * v) + h2  # type: ignore[call-arg]
    return (h0 * u + h1 * v) + h2


@njit(cache=True, nogil=True)
def apply_h(Hm, u, v, order):
    """`Hm @ (u, v, 1)` for pixel arrays u, v (N,) -> (3, N), as `paint_discs` computes it with
    `order` (the renderer's check against numpy's matmul)."""
    out = np.empty((3, u.shape[0]), dtype=np.float64)
    for j in range(u.shape[0]):
        for i in range(3):
            out[i, j] = _dot(Hm[i, 0], Hm[i, 1], Hm[i, 2], u[j], v[j], order)
    return out


@njit(cache=True, nogil=True)
def disc_corners(pts, radius):
    """Each person's disc bounding square, corners (-r,-r) (-r,r) (r,-r) (r,r) around pts (K, 2):
    `(corners (4K, 3) with z = 0, finite (K,))`; a NaN or inf position gets corners around 0."""
    n = pts.shape[0]
    ring = np.zeros((4 * n, 3), dtype=np.float64)
    finite = np.empty(n, dtype=np.bool_)
    for i in range(n):
        x = pts[i, 0]
        y = pts[i, 1]
        finite[i] = np.isfinite(x) and np.isfinite(y)
        if not finite[i]:
            x = 0.0
            y = 0.0
        for j in range(4):
            ring[4 * i + j, 0] = (radius if j >= 2 else -radius) + x
            ring[4 * i + j, 1] = (radius if j % 2 == 1 else -radius) + y
    return ring, finite


@njit(cache=True, nogil=True, inline="always")
def _lo_index(x, n):
    """`max(int(floor(x)) - 1, 0)`, clipped to n (a box starting at n is empty either way)."""
    f = np.floor(x) - 1.0
    if f <= 0.0:
        return 0
    if f >= n:
        return n
    return int(f)


@njit(cache=True, nogil=True, inline="always")
def _hi_index(x, n):
    """`min(int(ceil(x)) + 2, n)`, clipped to 0 (a box ending at 0 is empty either way)."""
    f = np.ceil(x) + 2.0
    if f >= n:
        return n
    if f <= 0.0:
        return 0
    return int(f)


@njit(cache=True, nogil=True)
def paint_discs(
    ids, Hm, pts, finite, pc, fx, fy, cx, cy, res, x0, y0, radius, value, order_1, order_n
):
    """Paint the person discs into ids (H, W) uint8 in place.

    Person i is drawn when `finite[i]` and all four corners `pc[4i:4i+4]` (camera frame, from
    `disc_corners`) lie more than 1 mm in front of the camera: its box is
    `max(floor(lo) - 1, 0) .. min(ceil(hi) + 2, size)` in u and v, lo / hi the min / max of the
    corners' pixels (`PinholeCamera.project` without distortion), and the box pixels with world
    xy within `radius` of `pts[i]` get `value`. The homography sums in `ORDERS[order_1]` for a
    box of one pixel (numpy's matmul with N = 1), else in `ORDERS[order_n]`.

    Returns:
        `(counts, boxes, rows, cols)`: per person the number of pixels painted (-1 where it is
        not drawn or its box misses the image) and its box (u0, u1, v0, v1); the painted
        pixels' rows and columns (int64, row-major per person), person after person.
    """
    H, W = ids.shape
    n = pts.shape[0]
    boxes = np.zeros((n, 4), dtype=np.int64)
    counts = np.full(n, -1, dtype=np.int64)
    total = 0
    for i in range(n):
        if not finite[i]:
            continue
        front = True
        for j in range(4 * i, 4 * i + 4):
            front = front and not pc[j, 2] <= 1e-3
        if not front:
            continue
        ulo = uhi = (pc[4 * i, 0] / pc[4 * i, 2]) * fx + cx
        vlo = vhi = (pc[4 * i, 1] / pc[4 * i, 2]) * fy + cy
        for j in range(4 * i + 1, 4 * i + 4):
            u = (pc[j, 0] / pc[j, 2]) * fx + cx
            v = (pc[j, 1] / pc[j, 2]) * fy + cy
            ulo = min(ulo, u)
            uhi = max(uhi, u)
            vlo = min(vlo, v)
            vhi = max(vhi, v)
        u0 = _lo_index(ulo, W)
        u1 = _hi_index(uhi, W)
        v0 = _lo_index(vlo, H)
        v1 = _hi_index(vhi, H)
        if u1 > u0 and v1 > v0:
            boxes[i, 0] = u0
            boxes[i, 1] = u1
            boxes[i, 2] = v0
            boxes[i, 3] = v1
            counts[i] = 0
            total += (u1 - u0) * (v1 - v0)
    rows = np.empty(total, dtype=np.int64)
    cols = np.empty(total, dtype=np.int64)
    r2 = radius * radius
    h00, h01, h02 = Hm[0, 0], Hm[0, 1], Hm[0, 2]
    h10, h11, h12 = Hm[1, 0], Hm[1, 1], Hm[1, 2]
    h20, h21, h22 = Hm[2, 0], Hm[2, 1], Hm[2, 2]
    m = 0
    for i in range(n):
        if counts[i] < 0:
            continue
        u0, u1, v0, v1 = boxes[i, 0], boxes[i, 1], boxes[i, 2], boxes[i, 3]
        px = pts[i, 0]
        py = pts[i, 1]
        order = order_1 if (u1 - u0) * (v1 - v0) == 1 else order_n
        start = m
        for vi in range(v0, v1):
            v = float(vi)
            for ui in range(u0, u1):
                u = float(ui)
                p0 = _dot(h00, h01, h02, u, v, order)
                p1 = _dot(h10, h11, h12, u, v, order)
                p2 = _dot(h20, h21, h22, u, v, order)
                bx = (p0 / p2 + 0.5) * res + x0 - px
                by = (p1 / p2 + 0.5) * res + y0 - py
                if bx * bx + by * by <= r2:
                    ids[vi, ui] = value
                    rows[m] = vi
                    cols[m] = ui
                    m += 1
        counts[i] = m - start
    return counts, boxes, rows[:m], cols[:m]
