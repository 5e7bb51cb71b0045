"""Poses, rotations, frame conventions and flat-ground projection.

World: local ENU (x east, y north, z up), metres. Body: FLU. Camera: OpenCV optical frame.
PX4 / MAVLink NED and FRD are converted here and only used at input edges.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from safeland.core.camera import PinholeCamera
from safeland.core.errors import InvalidInputError

__all__ = [
    "R_ENU_NED",
    "R_FRD_FLU",
    "T_body_cam_nadir",
    "footprint_on_ground",
    "ground_to_pixels",
    "make_T",
    "ned_frd_to_enu_flu",
    "enu_flu_to_ned_frd",
    "pixels_to_ground",
    "quat_from_rot",
    "rot_from_euler",
    "rot_from_quat",
    "validate_agl",
    "validate_pose",
    "yaw_from_rot",
]

FloatArray = npt.NDArray[np.float64]

#: Maps NED vectors to ENU vectors (a symmetric involution).
R_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: Maps FLU vectors to FRD vectors (and back).
R_FRD_FLU = np.diag([1.0, -1.0, -1.0])
_EYE4 = np.eye(4)


def make_T(R: npt.ArrayLike, t: npt.ArrayLike) -> FloatArray:
    """A 4x4 homogeneous transform from a rotation and a translation."""
    T = _EYE4.copy()  # (np.eye's own cost is several copies')
    T[:3, :3] = np.asarray(R, dtype=np.float64)
    T[:3, 3] = np.asarray(t, dtype=np.float64).ravel()
    return T


def rot_from_quat(w: float, x: float, y: float, z: float) -> FloatArray:
    """Rotation matrix from a quaternion (w, x, y, z); normalised first.

    Raises:
        InvalidInputError: a NaN or zero quaternion.
    """
    q = np.array([w, x, y, z], dtype=np.float64)
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-9:
        raise InvalidInputError(f"pose: invalid quaternion {q.tolist()}")
    w, x, y, z = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_rot(R: npt.ArrayLike) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) with w >= 0 from a rotation matrix."""
    m = np.asarray(R, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w = 0.25 * s
        x = (m[2, 1] - m[1, 2]) / s
        y = (m[0, 2] - m[2, 0]) / s
        z = (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        w = (m[2, 1] - m[1, 2]) / s
        x = 0.25 * s
        y = (m[0, 1] + m[1, 0]) / s
        z = (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        w = (m[0, 2] - m[2, 0]) / s
        x = (m[0, 1] + m[1, 0]) / s
        y = 0.25 * s
        z = (m[1, 2] + m[2, 1]) / s
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        w = (m[1, 0] - m[0, 1]) / s
        x = (m[0, 2] + m[2, 0]) / s
        y = (m[1, 2] + m[2, 1]) / s
        z = 0.25 * s
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return (float(w), float(x), float(y), float(z))


def rot_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (intrinsic z-y-x, aerospace convention in either frame)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    # flat arrays and ndarray.dot: the same matrices and BLAS products as nested lists and @,
    # at half the call cost (this runs for every telemetry tick)
    Rz = np.array((cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0)).reshape(3, 3)
    Ry = np.array((cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp)).reshape(3, 3)
    Rx = np.array((1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr)).reshape(3, 3)
    R: FloatArray = Rz.dot(Ry).dot(Rx)
    return R


def yaw_from_rot(R: npt.ArrayLike) -> float:
    """Heading of the body x axis in the world xy plane, radians (ENU: 0 = east, CCW)."""
    m = np.asarray(R, dtype=np.float64)
    return math.atan2(m[1, 0], m[0, 0])


def ned_frd_to_enu_flu(p_ned: npt.ArrayLike, R_ned_frd: npt.ArrayLike) -> FloatArray:
    """A NED position and FRD->NED attitude -> `T_world_body` in ENU / FLU."""
    p = R_ENU_NED @ np.asarray(p_ned, dtype=np.float64)
    R = R_ENU_NED @ np.asarray(R_ned_frd, dtype=np.float64) @ R_FRD_FLU
    return make_T(R, p)


def enu_flu_to_ned_frd(T_world_body: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """`T_world_body` (ENU / FLU) -> NED position and FRD->NED rotation (for MAVLink output)."""
    T = np.asarray(T_world_body, dtype=np.float64)
    p_ned = R_ENU_NED @ T[:3, 3]
    R_ned_frd = R_ENU_NED @ T[:3, :3] @ R_FRD_FLU
    return p_ned, R_ned_frd


def T_body_cam_nadir(pitch_deg: float = 0.0) -> FloatArray:
    """Default mount: camera looking straight down, image top towards body forward.

    Optical axes in body FLU: x_cam (right) = -y_body, y_cam (down in the image) = -x_body,
    z_cam (forward) = -z_body. `pitch_deg` tilts the optical axis forward about body y.
    """
    R_body_cam = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    if pitch_deg:
        a = math.radians(pitch_deg)
        # positive pitch tilts the camera's view towards body forward (+x)
        Ry = np.array([[math.cos(a), 0, -math.sin(a)], [0, 1.0, 0], [math.sin(a), 0, math.cos(a)]])
        R_body_cam = Ry @ R_body_cam
    return make_T(R_body_cam, np.zeros(3))


#: np.allclose(R @ R.T, eye(3), atol=1e-4)'s per-element bound, atol + rtol * |eye| (rtol 1e-5)
_ORTHONORMAL_TOL = 1e-4 + 1e-5 * np.abs(np.eye(3))
_EYE3 = np.eye(3)


def validate_pose(T_world_body: npt.ArrayLike, agl_m: float) -> None:
    """Raise `InvalidInputError` for a NaN or non-rigid pose or an AGL that is not positive."""
    T = np.asarray(T_world_body, dtype=np.float64)
    if T.shape != (4, 4):
        raise InvalidInputError("pose: T_world_body must be a finite 4x4 transform")
    if not _clearly_rigid(T.tolist()):
        # the exact tests: what they decide is what `_clearly_rigid` only shortcuts
        if not np.isfinite(T).all():
            raise InvalidInputError("pose: T_world_body must be a finite 4x4 transform")
        R = T[:3, :3]
        # the allclose test written out (T is finite here): allclose's generic path costs ~10x
        # more and this runs for every telemetry tick
        orthonormal = bool((np.abs(R @ R.T - _EYE3) <= _ORTHONORMAL_TOL).all())
        if not orthonormal or abs(np.linalg.det(R) - 1.0) > 1e-4:
            raise InvalidInputError("pose: rotation of T_world_body is not orthonormal")
    validate_agl(agl_m)


def _clearly_rigid(T: list[list[float]]) -> bool:
    """True when a 4x4 pose (as lists) is finite and its rotation passes `validate_pose`'s
    orthonormality and determinant tests with half their tolerance to spare.

    Python floats (numpy's per-call cost dominates a 3x3): this R R^T and det differ from
    numpy's by a few ulps of 1, far less than the spare 5e-5, so True means numpy's tests pass
    too; False (also for NaN / inf, which make the sum non-finite) leaves the decision to them.
    """
    r0, r1, r2 = T[0][:3], T[1][:3], T[2][:3]
    if not math.isfinite(sum(T[0]) + sum(T[1]) + sum(T[2]) + sum(T[3])):
        return False
    spare = 0.5e-4
    for a, b, eye in (
        (r0, r0, 1.0),
        (r1, r1, 1.0),
        (r2, r2, 1.0),
        (r0, r1, 0.0),
        (r0, r2, 0.0),
        (r1, r2, 0.0),
    ):
        if not abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] - eye) <= spare:
            return False
    det = (
        r0[0] * (r1[1] * r2[2] - r1[2] * r2[1])
        - r0[1] * (r1[0] * r2[2] - r1[2] * r2[0])
        + r0[2] * (r1[0] * r2[1] - r1[1] * r2[0])
    )
    return abs(det - 1.0) <= spare


def validate_agl(agl_m: float) -> None:
    """Raise `InvalidInputError` for an AGL that is not a positive finite number."""
    if not (isinstance(agl_m, (int, float)) and math.isfinite(agl_m) and agl_m > 0.0):
        raise InvalidInputError(
            f"agl: height above ground must be a positive number, got {agl_m!r}"
        )


def pixels_to_ground(
    camera: PinholeCamera,
    T_world_cam: npt.ArrayLike,
    z_ground_m: float,
    uv: npt.ArrayLike,
    *,
    max_range_m: float = math.inf,
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Intersect the rays of pixels (N, 2) with the plane z = z_ground.

    Returns:
        World points (N, 3) and a mask of rays that hit the ground in front of the camera within
        `max_range_m` horizontal distance.
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    rays_cam = camera.pixels_to_rays(uv)
    d = rays_cam @ T[:3, :3].T
    o = T[:3, 3]
    dz = d[:, 2]
    down = dz < -1e-9
    t = np.where(down, (z_ground_m - o[2]) / np.where(down, dz, -1.0), np.nan)
    pts = o[None, :] + d * t[:, None]
    horiz = np.hypot(pts[:, 0] - o[0], pts[:, 1] - o[1])
    ok = down & (t > 0) & (horiz <= max_range_m)
    return pts, ok


def ground_to_pixels(
    camera: PinholeCamera, T_cam_world: npt.ArrayLike, points_world: npt.ArrayLike
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """`s = [K|0] T_cam_world m~` with distortion: world points (N, 3) -> pixels, in-front mask."""
    T = np.asarray(T_cam_world, dtype=np.float64)
    p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    pc = p @ T[:3, :3].T + T[:3, 3]
    return camera.project(pc)


def footprint_on_ground(
    camera: PinholeCamera,
    T_world_cam: npt.ArrayLike,
    z_ground_m: float,
    *,
    max_range_m: float = math.inf,
    per_side: int = 8,
) -> FloatArray:
    """World xy (K, 2) of the image border projected on the ground; rays beyond range are clipped.

    Grazing or upward rays are replaced by the point at `max_range_m` along their horizontal
    direction, so the polygon stays bounded for a tilted camera.
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    uv = camera.border_pixels(per_side)
    pts, ok = pixels_to_ground(camera, T, z_ground_m, uv, max_range_m=max_range_m)
    o = T[:3, 3]
    if not np.all(ok):
        if not math.isfinite(max_range_m):
            raise InvalidInputError("projection: the camera does not see the ground")
        rays = camera.pixels_to_rays(uv[~ok]) @ T[:3, :3].T
        h = rays[:, :2]
        n = np.linalg.norm(h, axis=1, keepdims=True)
        h = np.where(n > 1e-9, h / np.maximum(n, 1e-9), 0.0)
        pts[~ok, :2] = o[None, :2] + h * max_range_m
    return pts[:, :2]
