"""A kinematic multirotor: position setpoints, speed and acceleration limits, touchdown.

It executes the pipeline's `Command`s the way an autopilot in position mode would: SETPOINT flies
to a point (speed profile that stops on it without overshoot), HOLD stops and holds where it is,
LAND descends at the land speed until touchdown. Attitude follows the acceleration (a multirotor
tilts to accelerate), so the camera sees the world tilted while manoeuvring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from safeland.core.decision import Command, CommandKind
from safeland.core.geometry import make_T, rot_from_euler

__all__ = ["KinematicVehicle", "VehicleState"]

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True, slots=True)
class VehicleState:
    """A snapshot of the vehicle (truth).

    Attributes:
        t_s: simulated time, seconds.
        xyz_m: world ENU position.
        vel_m_s: world ENU velocity.
        yaw_rad: heading, CCW from east.
        agl_m: height above the (flat) ground.
        landed: touched down.
        mode: "setpoint", "hold" or "land".
    """

    t_s: float
    xyz_m: tuple[float, float, float]
    vel_m_s: tuple[float, float, float]
    yaw_rad: float
    agl_m: float
    landed: bool
    mode: str

    def to_json(self) -> dict[str, object]:
        """Plain dict for JSON outputs."""
        return {
            "t_s": round(self.t_s, 3),
            "xyz_m": [round(v, 3) for v in self.xyz_m],
            "vel_m_s": [round(v, 3) for v in self.vel_m_s],
            "yaw_rad": round(self.yaw_rad, 4),
            "agl_m": round(self.agl_m, 3),
            "landed": self.landed,
            "mode": self.mode,
        }


class KinematicVehicle:
    """Point-mass vehicle with position setpoints.

    Args:
        xyz_m: start position (world ENU).
        yaw_rad: heading (kept constant; the tree does not command yaw here).
        max_h_speed_m_s, max_v_speed_m_s, max_accel_m_s2: the limits.
        land_speed_m_s: descent speed after LAND.
        ground_z_m: height of the flat ground.
        pose_noise_m: std of the position noise in the reported telemetry (0: exact).
        agl_noise_m: std of the AGL noise in the reported telemetry.
        attitude_noise_rad: std of the roll / pitch / yaw noise in the reported telemetry.
        rng: generator for the telemetry noise.
    """

    def __init__(
        self,
        xyz_m: tuple[float, float, float],
        *,
        yaw_rad: float = 0.0,
        max_h_speed_m_s: float = 5.0,
        max_v_speed_m_s: float = 2.0,
        max_accel_m_s2: float = 2.0,
        land_speed_m_s: float = 1.0,
        ground_z_m: float = 0.0,
        pose_noise_m: float = 0.0,
        agl_noise_m: float = 0.0,
        attitude_noise_rad: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> None:
        for name, v in (
            ("max_h_speed_m_s", max_h_speed_m_s),
            ("max_v_speed_m_s", max_v_speed_m_s),
            ("max_accel_m_s2", max_accel_m_s2),
            ("land_speed_m_s", land_speed_m_s),
        ):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"vehicle: {name} must be positive, got {v}")
        x0, y0, z0 = (float(v) for v in xyz_m)
        if not (math.isfinite(x0) and math.isfinite(y0) and math.isfinite(z0)):
            raise ValueError("vehicle: start position must be finite")
        # the state is kept in Python floats: numpy's per-call cost dominates 3-vector arithmetic,
        # and +, -, *, / and sqrt round the same in both (norms are sqrt(x*x + y*y + z*z) in
        # that order, as numpy's dot gives them)
        #: world ENU position (m), velocity (m/s), acceleration (m/s^2) and position target (m)
        self._xyz_m = [x0, y0, z0]
        self._vel_m_s = [0.0, 0.0, 0.0]
        self._acc_m_s2 = [0.0, 0.0, 0.0]
        self._target_m = [x0, y0, z0]
        self.yaw_rad = float(yaw_rad)
        self.max_h = float(max_h_speed_m_s)
        self.max_v = float(max_v_speed_m_s)
        self.max_a = float(max_accel_m_s2)
        self.land_speed = float(land_speed_m_s)
        self.ground_z_m = float(ground_z_m)
        self.pose_noise_m = float(pose_noise_m)
        self.agl_noise_m = float(agl_noise_m)
        self.attitude_noise_rad = float(attitude_noise_rad)
        self.rng = rng or np.random.default_rng(0)
        self.t_s = 0.0
        self.mode = "hold"
        self.landed = False
        self.touchdown_speed_m_s = math.nan

    # -- the state as arrays (copies) ------------------------------------------------------
    @property
    def pos(self) -> npt.NDArray[np.float64]:
        """World ENU position, metres (a copy)."""
        return np.array(self._xyz_m)

    @property
    def vel(self) -> npt.NDArray[np.float64]:
        """World ENU velocity, m/s (a copy)."""
        return np.array(self._vel_m_s)

    @property
    def acc(self) -> npt.NDArray[np.float64]:
        """World ENU acceleration of the last step, m/s^2 (a copy)."""
        return np.array(self._acc_m_s2)

    @property
    def target(self) -> npt.NDArray[np.float64]:
        """The position the current mode flies to, world ENU metres (a copy)."""
        return np.array(self._target_m)

    # -- commands --------------------------------------------------------------------------
    def apply(self, command: Command) -> None:
        """Take a command; NONE keeps the current one. A landed vehicle ignores everything."""
        if self.landed:
            return
        kind = command.kind
        if kind is CommandKind.SETPOINT:
            self.mode = "setpoint"
            self._target_m = [float(command.x_m), float(command.y_m), float(command.z_m)]
        elif kind is CommandKind.HOLD:
            if self.mode != "hold":
                self.mode = "hold"
                self._target_m = self._stopping_point()
        elif kind is CommandKind.LAND and self.mode != "land":
            self.mode = "land"
            self._target_m = self._stopping_point()
            self._target_m[2] = self.ground_z_m

    def _stopping_point(self) -> list[float]:
        """Where the vehicle comes to rest braking at the acceleration limit (world ENU, m)."""
        x, y, z = self._xyz_m
        vx, vy, vz = self._vel_m_s
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if speed < 1e-9:
            return [x + 0.0, y + 0.0, z + 0.0]
        k = speed / (2.0 * self.max_a)
        return [x + vx * k, y + vy * k, z + vz * k]

    # -- dynamics --------------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Advance the dynamics by `dt_s` seconds.

        The desired velocity is min(vmax, 0.9 sqrt(2 a d), 2 d) towards the target, horizontally
        and vertically apart (it stops on the target), or the land speed down when landing; the
        velocity change is limited to max_accel * dt.
        """
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"vehicle: dt must be positive, got {dt_s}")
        self.t_s += dt_s
        if self.landed:
            self._acc_m_s2 = [0.0, 0.0, 0.0]
            return
        x, y, z = self._xyz_m
        vx, vy, vz = self._vel_m_s
        tx, ty, tz = self._target_m
        ex, ey, ez = tx - x, ty - y, tz - z
        max_a = self.max_a
        vdx = vdy = vdz = 0.0
        d_h = math.sqrt(ex * ex + ey * ey)
        if not d_h < 1e-9:  # (a NaN distance goes on into the arithmetic)
            k = min(self.max_h, math.sqrt(2.0 * max_a * d_h) * 0.9, 2.0 * d_h) / d_h
            vdx, vdy = ex * k, ey * k
        if self.mode == "land":
            vdz = -self.land_speed
        else:
            d_v = math.sqrt(ez * ez)
            if not d_v < 1e-9:
                vdz = ez * (min(self.max_v, math.sqrt(2.0 * max_a * d_v) * 0.9, 2.0 * d_v) / d_v)
        dvx, dvy, dvz = vdx - vx, vdy - vy, vdz - vz
        n = math.sqrt(dvx * dvx + dvy * dvy + dvz * dvz)
        lim = max_a * dt_s
        if n > lim:
            k = lim / n
            dvx, dvy, dvz = dvx * k, dvy * k, dvz * k
        self._acc_m_s2 = [dvx / dt_s, dvy / dt_s, dvz / dt_s]
        vx, vy, vz = vx + dvx, vy + dvy, vz + dvz
        x, y, z = x + vx * dt_s, y + vy * dt_s, z + vz * dt_s
        if z <= self.ground_z_m:
            self.touchdown_speed_m_s = math.sqrt(vx * vx + vy * vy + vz * vz)
            self._xyz_m = [x, y, self.ground_z_m]
            self._vel_m_s = [0.0, 0.0, 0.0]
            self._acc_m_s2 = [0.0, 0.0, 0.0]
            self.landed = True
            self.mode = "landed"
            return
        self._xyz_m = [x, y, z]
        self._vel_m_s = [vx, vy, vz]

    # -- state -----------------------------------------------------------------------------
    @property
    def agl_m(self) -> float:
        """True height above the flat ground."""
        return self._xyz_m[2] - self.ground_z_m

    def _attitude(self) -> tuple[float, float]:
        """(roll, pitch) of a multirotor producing the current horizontal acceleration."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        ax, ay = self._acc_m_s2[0], self._acc_m_s2[1]
        a_fwd = ax * c + ay * s
        a_left = -ax * s + ay * c
        return (-math.atan2(a_left, GRAVITY_M_S2), math.atan2(a_fwd, GRAVITY_M_S2))

    @property
    def T_world_body(self) -> npt.NDArray[np.float64]:
        """True body pose (ENU / FLU)."""
        roll, pitch = self._attitude()
        return make_T(rot_from_euler(roll, pitch, self.yaw_rad), self._xyz_m)

    def telemetry(self) -> tuple[npt.NDArray[np.float64], float]:
        """What the autopilot reports: pose and AGL with the configured noise.

        The AGL is floored at 1 cm (a rangefinder on the ground still reads its mount height).
        """
        roll, pitch = self._attitude()
        yaw = self.yaw_rad
        xyz_m: list[float] = self._xyz_m
        if self.attitude_noise_rad > 0:
            d_roll, d_pitch, d_yaw = self.rng.normal(0.0, self.attitude_noise_rad, 3).tolist()
            roll, pitch, yaw = roll + d_roll, pitch + d_pitch, yaw + d_yaw
        if self.pose_noise_m > 0:
            dx, dy, dz = self.rng.normal(0.0, self.pose_noise_m, 3).tolist()
            xyz_m = [xyz_m[0] + dx, xyz_m[1] + dy, xyz_m[2] + dz]
        agl = self.agl_m
        if self.agl_noise_m > 0:
            agl += float(self.rng.normal(0.0, self.agl_noise_m))
        return make_T(rot_from_euler(roll, pitch, yaw), xyz_m), max(agl, 0.01)

    def state(self) -> VehicleState:
        """The truth snapshot."""
        return VehicleState(
            t_s=self.t_s,
            xyz_m=(self._xyz_m[0], self._xyz_m[1], self._xyz_m[2]),
            vel_m_s=(self._vel_m_s[0], self._vel_m_s[1], self._vel_m_s[2]),
            yaw_rad=self.yaw_rad,
            agl_m=self.agl_m,
            landed=self.landed,
            mode=self.mode,
        )
