"""Hand-computed checks of the camera conventions (DESIGN.md §2) and the rotation helpers."""
import math

import numpy as np
import pytest

from dmtrack.geometry.camera import (
    C0,
    CameraConfigError,
    CameraModel,
    GimbalAttitude,
    load_camera_yaml,
    save_camera_yaml,
)
from dmtrack.geometry.geodetic import geodetic_to_ned, ned_to_geodetic
from dmtrack.geometry.rotations import (
    euler_to_matrix,
    euler_to_quat,
    matrix_to_euler,
    matrix_to_quat,
    quat_multiply,
    quat_slerp,
    quat_to_matrix,
    rot_x,
    rot_y,
    rot_z,
)

D = math.radians
CAM = CameraModel(fx=1000.0, fy=1000.0, cx=640.0, cy=360.0, width=1280, height=720)
LEVEL = np.eye(3)


def axes(R):
    """(right, down, forward) camera axes in NED."""
    return R[:, 0], R[:, 1], R[:, 2]


def test_nominal_frame_is_body_forward():
    right, down, fwd = axes(CAM.R_body_cam)
    np.testing.assert_allclose(fwd, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(right, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(down, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(C0, [[0, 0, 1], [1, 0, 0], [0, 1, 0]])


def test_pitch_minus_90_looks_straight_down():
    cam = CAM.with_mount(pitch=-90.0)
    right, down, fwd = axes(cam.camera_rotation(LEVEL))
    np.testing.assert_allclose(fwd, [0, 0, 1], atol=1e-12)     # optical axis = NED down
    np.testing.assert_allclose(right, [0, 1, 0], atol=1e-12)   # image right = east
    np.testing.assert_allclose(down, [-1, 0, 0], atol=1e-12)   # image down = south (top = forward)


def test_yaw_90_mount_looks_right():
    cam = CAM.with_mount(yaw=90.0)
    right, down, fwd = axes(cam.R_body_cam)
    np.testing.assert_allclose(fwd, [0, 1, 0], atol=1e-12)     # body +y (right)
    np.testing.assert_allclose(right, [-1, 0, 0], atol=1e-12)  # image right = body back
    # with the vehicle heading east (yaw 90°) a right-looking camera looks south
    R = cam.camera_rotation(euler_to_matrix(0.0, 0.0, D(90)))
    np.testing.assert_allclose(R[:, 2], [-1, 0, 0], atol=1e-12)


def test_mount_pitch_down_45_hits_ground_ahead():
    cam = CAM.with_mount(pitch=-45.0)
    R = cam.camera_rotation(LEVEL)
    p = cam.intersect_ground([[640.0, 360.0]], [0.0, 0.0, -100.0], R)
    np.testing.assert_allclose(p[0], [100.0, 0.0, 0.0], atol=1e-9)


def test_gimbal_flag_64_earth_frame_ignores_vehicle_attitude():
    q = euler_to_quat(0.0, D(-30), D(30))
    g = GimbalAttitude(q=tuple(q), flags=64)
    vehicle = euler_to_matrix(D(10), D(-5), D(90))
    R = CAM.camera_rotation(vehicle, gimbal=g)
    # optical axis: 30° below the horizon, heading 30°: (cos30 cos30, cos30 sin30, sin30)
    np.testing.assert_allclose(R[:, 2], [0.75, math.sqrt(3) / 4, 0.5], atol=1e-12)
    R0 = CAM.camera_rotation(LEVEL, gimbal=g)
    np.testing.assert_allclose(R, R0, atol=1e-12)


def test_gimbal_flag_32_vehicle_frame_adds_only_vehicle_yaw():
    q = euler_to_quat(0.0, D(-90), 0.0)  # nadir relative to the horizon
    g32 = GimbalAttitude(q=tuple(q), flags=32)
    g64 = GimbalAttitude(q=tuple(q), flags=64)
    vehicle = euler_to_matrix(D(20), D(10), D(90))  # rolled, pitched, heading east
    R32 = CAM.camera_rotation(vehicle, gimbal=g32)
    R64 = CAM.camera_rotation(vehicle, gimbal=g64)
    # both look straight down: roll/pitch of the vehicle do not enter
    np.testing.assert_allclose(R32[:, 2], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(R64[:, 2], [0, 0, 1], atol=1e-12)
    # flag 64: image right = east; flag 32: image right follows the vehicle's right = south
    np.testing.assert_allclose(R64[:, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(R32[:, 0], [-1, 0, 0], atol=1e-12)
    # and flag 32 is Rz(vehicle yaw) · q · C0, not vehicle · q · C0
    np.testing.assert_allclose(R32, rot_z(D(90)) @ quat_to_matrix(q) @ C0, atol=1e-12)
    assert not np.allclose(R32, vehicle @ quat_to_matrix(q) @ C0)


def test_project_and_back_project_nadir():
    cam = CAM.with_mount(pitch=-90.0)
    R = cam.camera_rotation(LEVEL)
    c = np.array([0.0, 0.0, -100.0])
    # point 10 m north, 20 m east: x_cam = 20 (east), y_cam = -10 (north is image up), z = 100
    uv = cam.project([[10.0, 20.0, 0.0]], c, R)
    np.testing.assert_allclose(uv[0], [840.0, 260.0], atol=1e-9)
    p = cam.intersect_ground(uv, c, R)
    np.testing.assert_allclose(p[0], [10.0, 20.0, 0.0], atol=1e-9)
    ray = cam.pixel_ray([[640.0, 360.0]], R)
    np.testing.assert_allclose(ray[0], [0, 0, 1], atol=1e-12)
    # a point above the camera is behind it
    assert np.all(np.isnan(cam.project([[0.0, 0.0, -200.0]], c, R)))
    # the horizon pixel of a forward camera never meets the ground
    assert np.all(np.isnan(CAM.intersect_ground([[640.0, 360.0]], c, CAM.camera_rotation(LEVEL))))


def test_project_back_project_random_roundtrip():
    rng = np.random.default_rng(0)
    cam = CAM.with_mount(pitch=-60.0, yaw=5.0, roll=2.0)
    R = cam.camera_rotation(euler_to_matrix(D(4), D(-3), D(130)))
    c = np.array([5.0, -7.0, -80.0])
    uv = rng.uniform([0, 0], [1280, 720], size=(50, 2))
    pts = cam.intersect_ground(uv, c, R, ground_down=1.5)
    np.testing.assert_allclose(pts[:, 2], 1.5, atol=1e-9)
    np.testing.assert_allclose(cam.project(pts, c, R), uv, atol=1e-7)


def test_distortion_roundtrip():
    cam = CameraModel(fx=800, fy=800, cx=640, cy=360, width=1280, height=720, dist=(-0.2, 0.05, 0.001, -0.001, 0.0))
    uv = np.array([[100.0, 50.0], [640.0, 360.0], [1200.0, 700.0]])
    d = cam.distort_pixels(uv)
    np.testing.assert_allclose(d[1], [640, 360])
    np.testing.assert_allclose(cam.undistort_pixels(d), uv, atol=1e-3)


def test_camera_yaml_roundtrip_and_errors(tmp_path):
    cam = CAM.with_mount(pitch=-35.0)
    p = tmp_path / "camera.yaml"
    save_camera_yaml(cam, p, extra={"note": "extra keys are ignored"})
    assert load_camera_yaml(p) == cam
    p.write_text("width: 1280\nheight: 720\nfx: 1000\nfy: -3\ncx: 640\ncy: 360\n")
    with pytest.raises(CameraConfigError, match="'fy'") as exc:
        load_camera_yaml(p)
    assert exc.value.field == "fy" and exc.value.file == str(p)
    p.write_text("width: 1280\nheight: 720\nfx: 1000\nfy: 1000\ncx: 640\ncy: 360\nmount: {pich: 3}\n")
    with pytest.raises(CameraConfigError, match="mount"):
        load_camera_yaml(p)
    p.write_text("width: 1280\nfx: 1000\nfy: 1000\ncx: 640\ncy: 360\n")
    with pytest.raises(CameraConfigError, match="'height'"):
        load_camera_yaml(p)


def test_rotation_helpers():
    a = 0.3
    np.testing.assert_allclose(rot_x(a) @ [0, 1, 0], [0, math.cos(a), math.sin(a)])
    np.testing.assert_allclose(rot_y(a) @ [0, 0, 1], [math.sin(a), 0, math.cos(a)])
    np.testing.assert_allclose(rot_z(a) @ [1, 0, 0], [math.cos(a), math.sin(a), 0])
    rpy = (0.1, -0.4, 2.9)
    R = euler_to_matrix(*rpy)
    np.testing.assert_allclose(matrix_to_euler(R), rpy, atol=1e-12)
    q = euler_to_quat(*rpy)
    np.testing.assert_allclose(quat_to_matrix(q), R, atol=1e-12)
    np.testing.assert_allclose(matrix_to_quat(R), q * np.sign(q[0]), atol=1e-12)
    q2 = euler_to_quat(0.2, 0.1, -1.0)
    np.testing.assert_allclose(quat_to_matrix(quat_multiply(q, q2)), R @ quat_to_matrix(q2), atol=1e-12)
    half = quat_slerp(euler_to_quat(0, 0, 0), euler_to_quat(0, 0, 1.0), 0.5)
    np.testing.assert_allclose(half, euler_to_quat(0, 0, 0.5), atol=1e-12)
    # batched
    Rs = euler_to_matrix(np.zeros(4), np.zeros(4), np.linspace(0, 1, 4))
    assert Rs.shape == (4, 3, 3)
    # gimbal lock
    r, p, y = matrix_to_euler(euler_to_matrix(0.0, math.pi / 2, 0.7))
    np.testing.assert_allclose(euler_to_matrix(r, p, y), euler_to_matrix(0.0, math.pi / 2, 0.7), atol=1e-9)


def test_geodetic_roundtrip():
    lat0, lon0, alt0 = 47.397742, 8.545594, 488.0
    n, e, d = 250.0, -130.0, -60.0
    lat, lon, alt = ned_to_geodetic(n, e, d, lat0, lon0, alt0)
    assert alt == pytest.approx(548.0)
    # 1e-5 deg latitude ≈ 1.11 m
    assert (lat - lat0) * 111_200 == pytest.approx(n, rel=2e-3)
    np.testing.assert_allclose(geodetic_to_ned(lat, lon, alt, lat0, lon0, alt0), (n, e, d), atol=1e-9)
