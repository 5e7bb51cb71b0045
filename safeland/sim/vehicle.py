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
        self.pos = np.array(xyz_m, dtype=np.float64)
        if not np.all(np.isfinite(self.pos)):
            raise ValueError("vehicle: start position must be finite")
        self.vel = np.zeros(3)
        self.acc = np.zeros(3)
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
        self.target = self.pos.copy()
        self.landed = False
        self.touchdown_speed_m_s = math.nan

    # -- commands --------------------------------------------------------------------------
    def apply(self, command: Command) -> None:
        """Take a command; NONE keeps the current one. A landed vehicle ignores everything."""
        if self.landed:
            return
        kind = command.kind
        if kind is CommandKind.SETPOINT:
            self.mode = "setpoint"
            self.target = np.array([command.x_m, command.y_m, command.z_m], dtype=np.float64)
        elif kind is CommandKind.HOLD:
            if self.mode != "hold":
                self.mode = "hold"
                self.target = self.pos + self._stopping_offset()
        elif kind is CommandKind.LAND and self.mode != "land":
            self.mode = "land"
            self.target = self.pos + self._stopping_offset()
            self.target[2] = self.ground_z_m

    def _stopping_offset(self) -> npt.NDArray[np.float64]:
        """Where the vehicle comes to rest braking at the acceleration limit."""
        v = self.vel
        speed = float(np.linalg.norm(v))
        if speed < 1e-9:
            return np.zeros(3)
        return v * (speed / (2.0 * self.max_a))

    # -- dynamics --------------------------------------------------------------------------
    def _profile(self, err: npt.NDArray[np.float64], vmax: float) -> npt.NDArray[np.float64]:
        """Velocity towards a target that stops on it: min(vmax, sqrt(2 a d), k d) along err."""
        d = float(np.linalg.norm(err))
        if d < 1e-9:
            return np.zeros_like(err)
        speed = min(vmax, math.sqrt(2.0 * self.max_a * d) * 0.9, 2.0 * d)
        return err * (speed / d)

    def step(self, dt_s: float) -> None:
        """Advance the dynamics by `dt_s` seconds."""
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"vehicle: dt must be positive, got {dt_s}")
        self.t_s += dt_s
        if self.landed:
            self.acc[:] = 0.0
            return
        err = self.target - self.pos
        v_des = np.zeros(3)
        v_des[:2] = self._profile(err[:2], self.max_h)
        if self.mode == "land":
            v_des[2] = -self.land_speed
        else:
            v_des[2] = self._profile(err[2:], self.max_v)[0]
        dv = v_des - self.vel
        n = float(np.linalg.norm(dv))
        lim = self.max_a * dt_s
        if n > lim:
            dv *= lim / n
        self.acc = dv / dt_s
        self.vel += dv
        self.pos += self.vel * dt_s
        if self.pos[2] <= self.ground_z_m:
            self.touchdown_speed_m_s = float(np.linalg.norm(self.vel))
            self.pos[2] = self.ground_z_m
            self.vel[:] = 0.0
            self.acc[:] = 0.0
            self.landed = True
            self.mode = "landed"

    # -- state -----------------------------------------------------------------------------
    @property
    def agl_m(self) -> float:
        """True height above the flat ground."""
        return float(self.pos[2] - self.ground_z_m)

    def _attitude(self) -> tuple[float, float]:
        """(roll, pitch) of a multirotor producing the current horizontal acceleration."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        a_fwd = self.acc[0] * c + self.acc[1] * s
        a_left = -self.acc[0] * s + self.acc[1] * c
        return (-math.atan2(a_left, GRAVITY_M_S2), math.atan2(a_fwd, GRAVITY_M_S2))

    @property
    def T_world_body(self) -> npt.NDArray[np.float64]:
        """True body pose (ENU / FLU)."""
        roll, pitch = self._attitude()
        return make_T(rot_from_euler(roll, pitch, self.yaw_rad), self.pos)

    def telemetry(self) -> tuple[npt.NDArray[np.float64], float]:
        """What the autopilot reports: pose and AGL with the configured noise.

        The AGL is floored at 1 cm (a rangefinder on the ground still reads its mount height).
        """
        roll, pitch = self._attitude()
        yaw = self.yaw_rad
        pos = self.pos.copy()
        if self.attitude_noise_rad > 0:
            dr, dp, dy = self.rng.normal(0.0, self.attitude_noise_rad, 3)
            roll, pitch, yaw = roll + dr, pitch + dp, yaw + dy
        if self.pose_noise_m > 0:
            pos += self.rng.normal(0.0, self.pose_noise_m, 3)
        agl = self.agl_m
        if self.agl_noise_m > 0:
            agl += float(self.rng.normal(0.0, self.agl_noise_m))
        return make_T(rot_from_euler(roll, pitch, yaw), pos), max(agl, 0.01)

    def state(self) -> VehicleState:
        """The truth snapshot."""
        return VehicleState(
            t_s=self.t_s,
            xyz_m=(float(self.pos[0]), float(self.pos[1]), float(self.pos[2])),
            vel_m_s=(float(self.vel[0]), float(self.vel[1]), float(self.vel[2])),
            yaw_rad=self.yaw_rad,
            agl_m=self.agl_m,
            landed=self.landed,
            mode=self.mode,
        )
