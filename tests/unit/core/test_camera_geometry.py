"""Camera model, poses and flat-ground projection."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeland.core.camera import PinholeCamera
from safeland.core.errors import InvalidInputError
from safeland.core.geometry import (
    T_body_cam_nadir,
    enu_flu_to_ned_frd,
    footprint_on_ground,
    ground_to_pixels,
    make_T,
    ned_frd_to_enu_flu,
    pixels_to_ground,
    quat_from_rot,
    rot_from_euler,
    rot_from_quat,
    validate_pose,
)

CAM = PinholeCamera.from_hfov(640, 480, 60.0)


def nadir_pose(x=0.0, y=0.0, z=50.0, roll=0.0, pitch=0.0, yaw=0.0):
    return make_T(rot_from_euler(roll, pitch, yaw), [x, y, z]) @ T_body_cam_nadir()


def test_principal_point_maps_under_the_drone():
    T = nadir_pose(3.0, -4.0, 50.0, yaw=0.7)
    pts, ok = pixels_to_ground(CAM, T, 0.0, [[CAM.cx, CAM.cy]])
    assert ok[0]
    np.testing.assert_allclose(pts[0], [3.0, -4.0, 0.0], atol=1e-9)


def test_sixty_degree_camera_at_50m_covers_57_7m():
    T = nadir_pose(z=50.0)
    # the outer pixel edges (-0.5 and width - 0.5) along the image row through the centre
    pts, ok = pixels_to_ground(CAM, T, 0.0, [[-0.5, CAM.cy], [CAM.width_px - 0.5, CAM.cy]])
    assert ok.all()
    across = np.linalg.norm(pts[1, :2] - pts[0, :2])
    assert across == pytest.approx(2 * 50 * math.tan(math.radians(30)), abs=1e-6)
    assert across == pytest.approx(57.7, abs=0.05)


def test_image_top_is_body_forward_and_right_is_body_right():
    T = nadir_pose(yaw=0.0)  # body forward = east (+x), body right = south (-y)
    top, _ = pixels_to_ground(CAM, T, 0.0, [[CAM.cx, 0.0]])
    right, _ = pixels_to_ground(CAM, T, 0.0, [[CAM.width_px - 1.0, CAM.cy]])
    assert top[0, 0] > 10 and abs(top[0, 1]) < 1e-9
    assert right[0, 1] < -10 and abs(right[0, 0]) < 1e-9


@settings(max_examples=50, deadline=None)
@given(
    k1=st.floats(-0.3, 0.3),
    k2=st.floats(-0.1, 0.1),
    p1=st.floats(-0.01, 0.01),
    p2=st.floats(-0.01, 0.01),
    k3=st.floats(-0.02, 0.02),
)
def test_distortion_round_trip(k1, k2, p1, p2, k3):
    cam = PinholeCamera(640, 480, 500.0, 500.0, 320.0, 240.0, (k1, k2, p1, p2, k3))
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.5, 0.5, size=(64, 2))
    back = cam.undistort(cam.distort(xy))
    np.testing.assert_allclose(back, xy, atol=1e-6)


def test_projection_round_trip_with_distortion():
    cam = PinholeCamera(640, 480, 500.0, 505.0, 321.0, 238.0, (-0.2, 0.05, 0.001, -0.001, 0.0))
    T = nadir_pose(1.0, 2.0, 30.0, roll=0.05, pitch=-0.08, yaw=1.2)
    uv = np.array([[10.0, 20.0], [320.0, 240.0], [600.0, 450.0]])
    pts, ok = pixels_to_ground(cam, T, 0.0, uv)
    assert ok.all()
    uv2, front = ground_to_pixels(cam, np.linalg.inv(T), pts)
    assert front.all()
    np.testing.assert_allclose(uv2, uv, atol=1e-4)


def test_tilted_drone_moves_the_footprint_the_right_way():
    level = footprint_on_ground(CAM, nadir_pose(z=30.0), 0.0).mean(axis=0)
    # FLU: positive pitch about +y turns +x (forward) towards -z, nose down; the belly camera
    # then looks backwards, so the footprint moves to -x
    nose_down = footprint_on_ground(CAM, nadir_pose(z=30.0, pitch=0.2), 0.0).mean(axis=0)
    assert nose_down[0] < level[0] - 3.0
    # positive roll about +x turns +y (left) up: right wing down, the camera looks left (+y)
    right_down = footprint_on_ground(CAM, nadir_pose(z=30.0, roll=0.2), 0.0).mean(axis=0)
    assert right_down[1] > level[1] + 3.0
    # the same with a heading of 90 degrees (forward = north): nose down moves it south
    nose_down_n = footprint_on_ground(
        CAM, nadir_pose(z=30.0, pitch=0.2, yaw=math.pi / 2), 0.0
    ).mean(axis=0)
    assert nose_down_n[1] < level[1] - 3.0


def test_ned_and_enu_inputs_give_the_same_footprint():
    T_enu = make_T(rot_from_euler(0.05, -0.1, 0.9), [12.0, -7.0, 40.0])
    p_ned, R_ned_frd = enu_flu_to_ned_frd(T_enu)
    assert p_ned[2] == pytest.approx(-40.0) and p_ned[0] == pytest.approx(-7.0)
    T_back = ned_frd_to_enu_flu(p_ned, R_ned_frd)
    np.testing.assert_allclose(T_back, T_enu, atol=1e-12)
    fp_enu = footprint_on_ground(CAM, T_enu @ T_body_cam_nadir(), 0.0)
    fp_ned = footprint_on_ground(CAM, T_back @ T_body_cam_nadir(), 0.0)
    np.testing.assert_allclose(fp_ned, fp_enu, atol=1e-9)
    # PX4 yaw 0 faces north; in ENU north is +y, i.e. yaw +90 degrees
    T_north = ned_frd_to_enu_flu([0, 0, -10], np.eye(3))
    np.testing.assert_allclose(T_north[:3, 0], [0, 1, 0], atol=1e-12)


def test_quaternion_round_trip():
    R = rot_from_euler(0.3, -0.2, 2.5)
    q = quat_from_rot(R)
    np.testing.assert_allclose(rot_from_quat(*q), R, atol=1e-12)


def test_bad_camera_and_pose_raise_clear_errors():
    with pytest.raises(InvalidInputError, match="focal length"):
        PinholeCamera(640, 480, 0.0, 500.0, 320.0, 240.0)
    T = nadir_pose()
    T[0, 3] = np.nan
    with pytest.raises(InvalidInputError, match="pose"):
        validate_pose(T, 10.0)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InvalidInputError, match="agl"):
            validate_pose(np.eye(4), bad)
    with pytest.raises(InvalidInputError, match="quaternion"):
        rot_from_quat(0, 0, 0, 0)


def _numpy_pose_ok(T: np.ndarray) -> bool:
    """validate_pose's tests written with numpy (allclose and det), for comparison."""
    R = T[:3, :3]
    return bool(
        np.isfinite(T).all()
        and np.allclose(R @ R.T, np.eye(3), atol=1e-4)
        and abs(np.linalg.det(R) - 1.0) <= 1e-4
    )


def test_validate_pose_decides_as_numpy_at_the_tolerance():
    """The Python-float shortcut never accepts what the numpy tests reject, at the edge too."""
    rng = np.random.default_rng(0)
    for k in range(400):
        T = make_T(rot_from_euler(*rng.uniform(-3.0, 3.0, 3)), rng.uniform(-50.0, 50.0, 3))
        # scale and shear around the 1e-4 tolerance, a reflection, a non-finite entry
        if k % 4 == 0:
            T[:3, :3] *= 1.0 + rng.uniform(-1e-4, 1e-4)
        elif k % 4 == 1:
            T[rng.integers(0, 3), rng.integers(0, 3)] += rng.uniform(-2e-4, 2e-4)
        elif k % 4 == 2:
            T[:3, 2] *= -1.0 if k % 8 == 2 else 1.0
        else:
            T[rng.integers(0, 4), rng.integers(0, 4)] = rng.choice([np.nan, np.inf])
        try:
            validate_pose(T, 1.0)
            ok = True
        except InvalidInputError:
            ok = False
        assert ok == _numpy_pose_ok(T), T
