"""Pinhole camera with plumb_bob (Brown-Conrady) distortion, in the OpenCV optical frame.

Optical frame: x right, y down, z forward. Pixel centres sit at integer coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from safeland.core.errors import InvalidInputError

__all__ = ["PinholeCamera"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class PinholeCamera:
    """Intrinsics of one image stream.

    Attributes:
        width_px, height_px: image size in pixels.
        fx, fy, cx, cy: focal lengths and principal point in pixels.
        dist: plumb_bob coefficients (k1, k2, p1, p2, k3).
    """

    width_px: int
    height_px: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0:
            raise InvalidInputError(
                f"camera: image size must be positive, got {self.width_px}x{self.height_px}"
            )
        vals = (self.fx, self.fy, self.cx, self.cy, *self.dist)
        if not all(math.isfinite(v) for v in vals):
            raise InvalidInputError("camera: intrinsics must be finite numbers")
        if self.fx <= 0 or self.fy <= 0:
            raise InvalidInputError(
                f"camera: focal length must be positive, got fx={self.fx}, fy={self.fy}"
            )
        if len(self.dist) != 5:
            raise InvalidInputError("camera: plumb_bob needs 5 coefficients (k1 k2 p1 p2 k3)")

    @classmethod
    def from_hfov(
        cls,
        width_px: int,
        height_px: int,
        hfov_deg: float,
        dist: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0),
    ) -> PinholeCamera:
        """Square pixels, principal point at the image centre, given horizontal field of view."""
        if not (0.0 < hfov_deg < 180.0):
            raise InvalidInputError(f"camera: hfov must be in (0, 180) degrees, got {hfov_deg}")
        f = (width_px / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        d = tuple(float(x) for x in dist)
        return cls(width_px, height_px, f, f, (width_px - 1) / 2.0, (height_px - 1) / 2.0, d)  # type: ignore[arg-type]

    @classmethod
    def from_camera_info(
        cls, width: int, height: int, k: npt.ArrayLike, d: npt.ArrayLike
    ) -> PinholeCamera:
        """From a ROS CameraInfo's K (row-major 3x3) and D (plumb_bob; padded to 5)."""
        K = np.asarray(k, dtype=np.float64).reshape(3, 3)
        dd = [float(x) for x in np.asarray(d, dtype=np.float64).ravel()][:5]
        dd += [0.0] * (5 - len(dd))
        return cls(int(width), int(height), K[0, 0], K[1, 1], K[0, 2], K[1, 2], tuple(dd))  # type: ignore[arg-type]

    @property
    def K(self) -> FloatArray:
        """The 3x3 intrinsic matrix."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def hfov_rad(self) -> float:
        """Horizontal field of view of the undistorted model, radians."""
        return 2.0 * math.atan((self.width_px / 2.0) / self.fx)

    def resized(self, width_px: int, height_px: int) -> PinholeCamera:
        """The same camera at another resolution (e.g. a segmenter's 1/4 output)."""
        sx = width_px / self.width_px
        sy = height_px / self.height_px
        return PinholeCamera(
            width_px,
            height_px,
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            self.dist,
        )

    @property
    def has_distortion(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return any(v != 0.0 for v in self.dist)

    def distort(self, xy: FloatArray) -> FloatArray:
        """Apply plumb_bob to normalised coordinates (N, 2) -> distorted normalised (N, 2)."""
        if not self.has_distortion:
            return xy
        k1, k2, p1, p2, k3 = self.dist
        x = xy[..., 0]
        y = xy[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def undistort(self, xy_d: FloatArray, iterations: int = 20) -> FloatArray:
        """Invert `distort` by fixed-point iteration (as OpenCV's undistortPoints)."""
        if not self.has_distortion:
            return xy_d
        k1, k2, p1, p2, k3 = self.dist
        xy = xy_d.copy()
        for _ in range(iterations):
            x = xy[..., 0]
            y = xy[..., 1]
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            xy = np.stack([(xy_d[..., 0] - dx) / radial, (xy_d[..., 1] - dy) / radial], axis=-1)
        return xy

    def pixels_to_rays(self, uv: npt.ArrayLike) -> FloatArray:
        """Pixels (N, 2) -> unit-free rays (N, 3) in the optical frame with z = 1."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        xy_d = np.stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy], axis=-1)
        xy = self.undistort(xy_d)
        return np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)

    def project(self, points_cam: npt.ArrayLike) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        """Points in the optical frame (N, 3) -> pixels (N, 2) and a mask of points in front."""
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        z = p[:, 2]
        front = z > 1e-6
        zs = np.where(front, z, 1.0)
        # whole-array ufuncs instead of per-column ones and np.stack: the same divisions,
        # products and sums element by element (bit-identical), at half the per-call cost
        xy = self.distort(p[:, :2] / zs[:, None])
        uv = xy * (self.fx, self.fy) + (self.cx, self.cy)
        return uv, front

    def border_pixels(self, per_side: int = 8) -> FloatArray:
        """Pixels along the image border (corners included), for footprints under distortion."""
        w = self.width_px - 1.0
        h = self.height_px - 1.0
        t = np.linspace(0.0, 1.0, per_side, endpoint=False)
        top = np.stack([t * w, np.zeros_like(t)], axis=-1)
        right = np.stack([np.full_like(t, w), t * h], axis=-1)
        bottom = np.stack([w - t * w, np.full_like(t, h)], axis=-1)
        left = np.stack([np.zeros_like(t), h - t * h], axis=-1)
        return np.concatenate([top, right, bottom, left])
