"""MAVLink telemetry -> ENU pose and AGL (real pymavlink message objects, no sockets)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav2

from safeland.core.geometry import enu_flu_to_ned_frd, make_T, quat_from_rot, rot_from_euler
from safeland.mavlink.telemetry import TelemetryFuser


def lpn(x: float, y: float, z: float, vx: float = 0.0, vy: float = 0.0, vz: float = 0.0):
    return mav2.MAVLink_local_position_ned_message(0, x, y, z, vx, vy, vz)


def quat(w: float, x: float, y: float, z: float):
    return mav2.MAVLink_attitude_quaternion_message(0, w, x, y, z, 0, 0, 0, [0, 0, 0, 0])


def att(roll: float, pitch: float, yaw: float):
    return mav2.MAVLink_attitude_message(0, roll, pitch, yaw, 0, 0, 0)


def dist(cm: int, *, lo: int = 20, hi: int = 4000, orientation: int = 25):
    return mav2.MAVLink_distance_sensor_message(0, lo, hi, cm, 0, 0, orientation, 255)


def feed(f: TelemetryFuser, *msgs, t: float = 0.0) -> None:
    for m in msgs:
        f.update(m, t, int(t * 1e9))


def test_ned_position_and_frd_attitude_become_enu_flu() -> None:
    f = TelemetryFuser()
    # 10 m north, 5 m east, 20 m up; nose north (identity FRD -> NED)
    feed(f, lpn(10.0, 5.0, -20.0, 1.0, 2.0, -0.5), quat(1, 0, 0, 0), dist(2000))
    tel = f.snapshot(0.1)
    assert tel.T_world_body is not None
    np.testing.assert_allclose(tel.T_world_body[:3, 3], [5.0, 10.0, 20.0])
    R = tel.T_world_body[:3, :3]
    np.testing.assert_allclose(R[:, 0], [0, 1, 0], atol=1e-12)  # forward = north
    np.testing.assert_allclose(R[:, 1], [-1, 0, 0], atol=1e-12)  # left = west
    np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=1e-12)  # up
    assert tel.velocity_enu_m_s == pytest.approx((2.0, 1.0, 0.5))
    assert tel.agl_m == pytest.approx(20.0) and tel.agl_source == "distance_sensor"


def test_attitude_euler_yaw_east() -> None:
    f = TelemetryFuser()
    feed(f, lpn(0, 0, -5), att(0.0, 0.0, math.pi / 2))
    R = f.snapshot(0.0).T_world_body[:3, :3]  # type: ignore[index]
    np.testing.assert_allclose(R[:, 0], [1, 0, 0], atol=1e-12)  # nose east


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-500, 500),
    y=st.floats(-500, 500),
    z=st.floats(0.5, 200),
    roll=st.floats(-0.6, 0.6),
    pitch=st.floats(-0.6, 0.6),
    yaw=st.floats(-3.1, 3.1),
)
def test_round_trip_enu_pose_through_mavlink(x, y, z, roll, pitch, yaw) -> None:
    """A world pose sent as MAVLink (NED / FRD, quaternion or Euler) reads back identically."""
    T = make_T(rot_from_euler(roll, pitch, yaw), [x, y, z])
    p_ned, R_ned_frd = enu_flu_to_ned_frd(T)
    for use_quat in (True, False):
        f = TelemetryFuser()
        if use_quat:
            a = quat(*quat_from_rot(R_ned_frd))
        else:
            r = math.atan2(R_ned_frd[2, 1], R_ned_frd[2, 2])
            p = -math.asin(max(-1.0, min(1.0, R_ned_frd[2, 0])))
            w = math.atan2(R_ned_frd[1, 0], R_ned_frd[0, 0])
            a = att(r, p, w)
        feed(f, lpn(*p_ned), a)
        got = f.snapshot(0.0).T_world_body
        assert got is not None
        np.testing.assert_allclose(got[:3, 3], T[:3, 3], atol=1e-4)  # float32 on the wire
        np.testing.assert_allclose(got[:3, :3], T[:3, :3], atol=1e-5)


def test_nan_and_out_of_range_are_rejected_and_do_not_overwrite() -> None:
    f = TelemetryFuser()
    feed(f, lpn(1, 2, -3), quat(1, 0, 0, 0), t=0.0)
    feed(
        f,
        lpn(math.nan, 0, 0),
        lpn(2e5, 0, 0),
        lpn(0, 0, 0, 500.0),
        quat(math.nan, 0, 0, 0),
        quat(2.0, 0, 0, 0),
        att(0.0, 2.0, 0.0),
        t=0.1,
    )
    assert f.rejected == {
        "LOCAL_POSITION_NED: non-finite": 1,
        "LOCAL_POSITION_NED: position out of range": 1,
        "LOCAL_POSITION_NED: velocity out of range": 1,
        "ATTITUDE_QUATERNION: non-finite": 1,
        "ATTITUDE_QUATERNION: quaternion norm out of range": 1,
        "ATTITUDE: angle out of range": 1,
    }
    tel = f.snapshot(0.2)
    assert tel.xyz_m == pytest.approx((2.0, 1.0, 3.0))  # the last valid one
    assert f.snapshot(0.6).T_world_body is None  # and it ages out after 0.5 s


def test_pose_needs_attitude() -> None:
    f = TelemetryFuser()
    feed(f, lpn(0, 0, -10))
    assert f.snapshot(0.0).T_world_body is None


def test_distance_sensor_rules_and_fallbacks() -> None:
    f = TelemetryFuser()
    feed(f, lpn(0, 0, -10), quat(1, 0, 0, 0))
    feed(f, dist(1000, orientation=0))  # forward-looking: not an AGL source, not an error
    assert f.snapshot(0.0).agl_m is None and f.rejected_total == 0
    feed(f, dist(4000), dist(10), dist(5000))  # at max, below min, beyond max
    assert f.rejected_total == 3 and f.snapshot(0.0).agl_m is None
    # fallback 1: ALTITUDE.bottom_clearance (negative means "not available")
    feed(f, mav2.MAVLink_altitude_message(0, 0, 0, 0, 0, 0, -1.0))
    assert f.snapshot(0.0).agl_m is None
    feed(f, mav2.MAVLink_altitude_message(0, 0, 0, 0, 0, 0, 9.5))
    tel = f.snapshot(0.0)
    assert tel.agl_m == pytest.approx(9.5) and tel.agl_source == "altitude"
    # fallback 2: TERRAIN_REPORT.current_height, once ALTITUDE is stale
    feed(f, mav2.MAVLink_terrain_report_message(0, 0, 100, 0, 9.0, 0, 1), t=0.4)
    feed(f, lpn(0, 0, -10), quat(1, 0, 0, 0), t=0.8)
    tel = f.snapshot(0.8)
    assert tel.agl_m == pytest.approx(9.0) and tel.agl_source == "terrain_report"
    # a valid down-looking range wins, corrected for the tilt
    tilt = math.radians(30)
    R = rot_from_euler(tilt, 0.0, 0.0)
    feed(f, quat(*quat_from_rot(R)), dist(1000), t=0.8)
    tel = f.snapshot(0.8)
    assert tel.agl_source == "distance_sensor"
    assert tel.agl_m == pytest.approx(10.0 * math.cos(tilt), rel=1e-5)
    # nothing fresh: no AGL (the live loop never descends then)
    assert f.snapshot(5.0).agl_m is None


def test_landed_state() -> None:
    f = TelemetryFuser()
    feed(f, mav2.MAVLink_extended_sys_state_message(0, 1))
    assert f.snapshot(0.0).landed_state == "on_ground"
