import numpy as np
import pytest

from dmtrack.geometry.camera import CameraModel
from dmtrack.geometry.geolocate import geolocate_box
from dmtrack.geometry.rotations import euler_to_matrix


def camera(pitch):
    return CameraModel(width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0).with_mount(pitch=pitch)


def test_nadir_box_at_image_centre_is_below_the_vehicle():
    cam = camera(-90)
    R = cam.camera_rotation(euler_to_matrix(0, 0, 0))
    fix = geolocate_box(cam, [310, 230, 330, 250], np.array([10.0, 20.0, -50.0]), R, height_agl=50.0, object_height=2.0)
    np.testing.assert_allclose(fix.position_ned, [10, 20, -1.0], atol=1e-9)  # mid-height plane
    assert fix.slant_range == pytest.approx(49.0)
    assert fix.depression == pytest.approx(np.pi / 2)


def test_oblique_hand_computed():
    # camera 45° down looking north from 100 m: the image centre hits the ground 100 m north
    cam = camera(-45)
    R = cam.camera_rotation(euler_to_matrix(0, 0, 0))
    fix = geolocate_box(cam, [315, 235, 325, 245], np.zeros(3) + [0, 0, -100.0], R, height_agl=100.0, object_height=0.0)
    np.testing.assert_allclose(fix.position_ned, [100.0, 0.0, 0.0], atol=1e-6)
    assert fix.slant_range == pytest.approx(100 * np.sqrt(2))
    delta = np.hypot(2.0 / 500, 0.01)
    assert fix.h_accuracy == pytest.approx(100 * np.sqrt(2) * delta / np.sin(np.pi / 4))


def test_ray_above_the_horizon_has_no_fix():
    cam = camera(0)
    R = cam.camera_rotation(euler_to_matrix(0, 0, 0))
    assert geolocate_box(cam, [300, 0, 340, 20], np.array([0, 0, -50.0]), R, height_agl=50.0) is None
