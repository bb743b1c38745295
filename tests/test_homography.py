"""dmtrack.geometry.homography (+ the conversions it rests on) against hand-computed numbers."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dmtrack.geometry.camera import CameraModel, GimbalAttitude, project
from dmtrack.geometry.homography import (
    apply_homography,
    plane_homography,
    rotation_homography,
    telemetry_homography,
)
from dmtrack.geometry.poses import CameraPose, interp_quat
from dmtrack.geometry.rotations import euler_to_matrix, euler_to_quat, quat_to_matrix

CAM = CameraModel(fx=1000.0, fy=1000.0, cx=640.0, cy=360.0, width=1280, height=720, mount_pitch=-90.0)
FWD = CameraModel(fx=800.0, fy=800.0, cx=640.0, cy=360.0, width=1280, height=720)


def test_euler_quaternion_and_mount_by_hand():
    # yaw 90°: body x (nose) points east
    R = euler_to_matrix(0.0, 0.0, math.pi / 2)
    assert np.allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # pitch 90° nose up: body x points up (NED -z)
    assert np.allclose(euler_to_matrix(0.0, math.pi / 2, 0.0) @ [1, 0, 0], [0, 0, -1], atol=1e-12)
    # roll 90° right wing down: body y points down
    assert np.allclose(euler_to_matrix(math.pi / 2, 0.0, 0.0) @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    # quaternion of yaw 90° = (cos 45°, 0, 0, sin 45°)
    h = math.sqrt(0.5)
    assert np.allclose(euler_to_quat(0.0, 0.0, math.pi / 2), [h, 0, 0, h], atol=1e-12)
    assert np.allclose(quat_to_matrix(euler_to_quat(0.1, -0.2, 2.5)), euler_to_matrix(0.1, -0.2, 2.5), atol=1e-12)
    # mount pitch -90, level vehicle heading north: optical axis down, image right east, image down south
    R_ned_cam = CAM.camera_rotation(np.eye(3))
    assert np.allclose(R_ned_cam[:, 2], [0, 0, 1], atol=1e-12)
    assert np.allclose(R_ned_cam[:, 0], [0, 1, 0], atol=1e-12)
    assert np.allclose(R_ned_cam[:, 1], [-1, 0, 0], atol=1e-12)
    # a ground point 10 m north of a camera 100 m up is 100 px above the image centre
    uv = project(CAM.K, [[10.0, 0.0, 0.0]], [0.0, 0.0, -100.0], R_ned_cam)
    assert np.allclose(uv, [[640.0, 260.0]], atol=1e-9)


def test_rotation_homography_pitch_by_hand():
    # forward camera, nose pitches up 5°: a point at infinity straight ahead drops fy·tan 5° px
    p1 = CameraPose(0.0, euler_to_matrix(0, 0, 0))
    p2 = CameraPose(0.1, euler_to_matrix(0, math.radians(5), 0))
    H = telemetry_homography(p1, p2, FWD)
    uv = apply_homography(H, [[640.0, 360.0]])
    assert np.allclose(uv, [[640.0, 360.0 + 800.0 * math.tan(math.radians(5))]], atol=1e-9)


def test_rotation_homography_yaw_of_down_camera_rotates_about_centre():
    # vehicle yaws +90° (clockwise seen from above): the ground appears to turn counter-clockwise
    p1 = CameraPose(0.0, np.eye(3))
    p2 = CameraPose(0.1, euler_to_matrix(0, 0, math.pi / 2))
    H = telemetry_homography(p1, p2, CAM)
    # the pixel 100 px right of centre (east) ends 100 px above... in the new frame image right is
    # south, image down is west: east is image up
    assert np.allclose(apply_homography(H, [[740.0, 360.0]]), [[640.0, 260.0]], atol=1e-9)
    assert np.allclose(apply_homography(H, [[640.0, 360.0]]), [[640.0, 360.0]], atol=1e-9)


def ground_points(n=50, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-40, 40, n), rng.uniform(-60, 60, n), np.zeros(n)])


def check_ground_transfer(pose1, pose2, camera, tol=1e-6):
    P = ground_points()
    R1, R2 = pose1.camera_rotation(camera), pose2.camera_rotation(camera)
    u1 = project(camera.K, P, pose1.position_ned, R1)
    u2 = project(camera.K, P, pose2.position_ned, R2)
    ok = np.all(np.isfinite(u1), axis=1) & np.all(np.isfinite(u2), axis=1)
    assert ok.sum() > 20
    H = telemetry_homography(pose1, pose2, camera)
    err = np.linalg.norm(apply_homography(H, u1[ok]) - u2[ok], axis=1)
    assert err.max() < tol, err.max()
    return H


def test_plane_homography_maps_static_ground_points_exactly():
    p1 = CameraPose(0.0, euler_to_matrix(0.05, -0.03, 0.4), np.array([3.0, -2.0, -80.0]), 80.0)
    p2 = CameraPose(0.033, euler_to_matrix(0.07, -0.01, 0.43), np.array([4.5, -1.2, -79.5]), 79.5)
    H = check_ground_transfer(p1, p2, CAM)
    # rotation-only would be wrong by the parallax of 1.5 m at 80 m ≈ 19 px
    Hr = rotation_homography(CAM.K, p2.camera_rotation(CAM).T @ p1.camera_rotation(CAM))
    assert np.linalg.norm(apply_homography(Hr, [[640, 360]]) - apply_homography(H, [[640, 360]])) > 10


def test_plane_homography_oblique_forward_camera_with_mount():
    cam = FWD.with_mount(pitch=-30.0, yaw=10.0)
    p1 = CameraPose(0.0, euler_to_matrix(0.0, 0.02, 1.0), np.array([0.0, 0.0, -50.0]), 50.0)
    p2 = CameraPose(0.1, euler_to_matrix(0.01, 0.0, 1.02), np.array([2.0, 1.0, -50.3]), 50.3)
    check_ground_transfer(p1, p2, cam)


@pytest.mark.parametrize("flags", [64, 32])
def test_gimbal_poses_earth_and_vehicle_frame(flags):
    # gimbal pointing 60° down, yawed 20° (earth frame) or 20° from the nose (vehicle frame)
    gq = euler_to_quat(0.0, math.radians(-60), math.radians(20))
    gq2 = euler_to_quat(0.0, math.radians(-58), math.radians(21))
    g1 = GimbalAttitude(tuple(gq), flags)
    g2 = GimbalAttitude(tuple(gq2), flags)
    p1 = CameraPose(0.0, euler_to_matrix(0.1, 0.05, 0.3), np.array([0.0, 0.0, -60.0]), 60.0, gimbal=g1)
    p2 = CameraPose(0.1, euler_to_matrix(0.12, 0.04, 0.35), np.array([1.0, 0.5, -60.0]), 60.0, gimbal=g2)
    check_ground_transfer(p1, p2, FWD)
    R = p1.camera_rotation(FWD)
    if flags == 64:  # earth frame: the vehicle attitude does not matter
        assert np.allclose(R[:, 2], quat_to_matrix(gq) @ [1, 0, 0], atol=1e-12)
    else:            # vehicle frame: only the vehicle's yaw adds
        assert np.allclose(R[:, 2], euler_to_matrix(0, math.radians(-60), math.radians(20) + 0.3) @ [1, 0, 0], atol=1e-12)


def test_no_height_or_position_gives_rotation_only():
    p1 = CameraPose(0.0, np.eye(3), np.zeros(3), None)
    p2 = CameraPose(0.1, euler_to_matrix(0, 0, 0.1), np.array([5.0, 0, 0]), None)
    Hr = rotation_homography(CAM.K, p2.camera_rotation(CAM).T @ p1.camera_rotation(CAM))
    assert np.allclose(telemetry_homography(p1, p2, CAM), Hr)
    p1b = CameraPose(0.0, np.eye(3), np.zeros(3), 0.3)  # below min_height_m
    assert np.allclose(telemetry_homography(p1b, p2, CAM), Hr)
    with pytest.raises(ValueError, match="d must be > 0"):
        plane_homography(CAM.K, np.eye(3), np.zeros(3), np.array([0, 0, -1.0]), 0.0)


def test_slerp_interpolation_wraps_yaw():
    q0 = euler_to_quat(0, 0, math.radians(179))
    q1 = euler_to_quat(0, 0, math.radians(-179))
    q = interp_quat(0.0, q0, 1.0, q1, 0.5)
    R = quat_to_matrix(q)
    assert math.isclose(abs(math.degrees(math.atan2(R[1, 0], R[0, 0]))), 180.0, abs_tol=1e-9)


def test_scalar_quaternion_helpers_equal_array_versions():
    from dmtrack.geometry.homography import TelemetryHomography
    from dmtrack.geometry.poses import quat4_multiply, quat4_to_matrix, slerp4
    from dmtrack.geometry.rotations import quat_multiply, quat_slerp

    rng = np.random.default_rng(7)
    for _ in range(50):
        q0, q1 = rng.normal(size=4), rng.normal(size=4)
        q0, q1 = q0 / np.linalg.norm(q0), q1 / np.linalg.norm(q1)
        a = rng.uniform(-0.2, 1.3)
        assert np.allclose(slerp4(q0, q1, a), quat_slerp(q0, q1, a), atol=1e-12)
        assert np.allclose(quat4_to_matrix(q0), quat_to_matrix(q0), atol=1e-12)
        assert np.allclose(quat4_multiply(q0, q1), quat_multiply(q0, q1), atol=1e-12)
    assert np.allclose(slerp4(q0, q0, 0.5), q0, atol=1e-12)
    # the cached per-frame path equals the reference formula
    p1 = CameraPose(0.0, euler_to_matrix(0.05, -0.03, 0.4), np.array([3.0, -2.0, -80.0]), 80.0)
    p2 = CameraPose(0.033, euler_to_matrix(0.07, -0.01, 0.43), np.array([4.5, -1.2, -79.5]), 79.5)
    from dmtrack.geometry.homography import relative_motion

    R, t, n, d = relative_motion(p1, p2, CAM)
    assert np.allclose(TelemetryHomography(CAM)(p1, p2), plane_homography(CAM.K, R, t, n, d), atol=1e-12)


@pytest.mark.parametrize("flags", [64, 32, None])
def test_cached_camera_rotation_equals_camera_module(flags):
    from dmtrack.geometry.homography import TelemetryHomography

    g = None if flags is None else GimbalAttitude(tuple(euler_to_quat(0.1, -0.9, 0.4)), flags)
    pose = CameraPose(0.0, euler_to_matrix(0.05, -0.1, 2.0), gimbal=g)
    for cam in (CAM, FWD.with_mount(roll=3, pitch=-20, yaw=5)):
        assert np.allclose(TelemetryHomography(cam).camera_rotation(pose), cam.camera_rotation(pose.R_ned_body, g), atol=1e-12)
