"""NED / FRD -> ENU / FLU for arrays of log samples, built on `safeland.core.geometry`.

Both frame changes are proper rotations (`R_ENU_NED`, `R_FRD_FLU`), so an attitude converts as
q_enu_flu = q(R_ENU_NED) * q_ned_frd * q(R_FRD_FLU), the quaternion form of
`ned_frd_to_enu_flu`, vectorised over samples.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from safeland.core.geometry import R_ENU_NED, R_FRD_FLU, quat_from_rot

__all__ = ["enu_from_ned", "quat_enu_flu_from_euler_ned", "quat_enu_flu_from_ned_frd", "quat_mul"]

FloatArray = npt.NDArray[np.float64]

_Q_ENU_NED = np.array(quat_from_rot(R_ENU_NED))
_Q_FRD_FLU = np.array(quat_from_rot(R_FRD_FLU))


def enu_from_ned(v_ned: npt.ArrayLike) -> FloatArray:
    """(N, 3) NED vectors -> ENU vectors."""
    return np.asarray(v_ned, dtype=np.float64) @ R_ENU_NED.T


def quat_mul(a: npt.ArrayLike, b: npt.ArrayLike) -> FloatArray:
    """Hamilton product of (N, 4) or (4,) quaternions (w, x, y, z), broadcast."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_enu_flu_from_ned_frd(q_ned_frd: npt.ArrayLike) -> FloatArray:
    """(N, 4) FRD -> NED attitudes (w, x, y, z) -> FLU -> ENU, normalised, w >= 0."""
    q = quat_mul(quat_mul(_Q_ENU_NED, q_ned_frd), _Q_FRD_FLU)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    q = q / np.where(n > 0, n, np.nan)
    return np.where(q[..., :1] < 0, -q, q)


def quat_enu_flu_from_euler_ned(
    roll_rad: npt.ArrayLike, pitch_rad: npt.ArrayLike, yaw_rad: npt.ArrayLike
) -> FloatArray:
    """Aerospace roll, pitch, yaw (FRD body in NED, z-y-x) -> (N, 4) FLU -> ENU attitudes."""
    r = np.asarray(roll_rad, dtype=np.float64) / 2
    p = np.asarray(pitch_rad, dtype=np.float64) / 2
    y = np.asarray(yaw_rad, dtype=np.float64) / 2
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    q = np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )
    return quat_enu_flu_from_ned_frd(q)
