"""Where on the ground is a tracked box? Ray through the box ∩ the ground plane.

The ray goes through the box centre (undistorted pixels) and is intersected with the horizontal
plane at the object's mid-height, `down = ground_down − object_height / 2`: in a nadir view the
box centre is the middle of the object's top, in an oblique one roughly its middle, so mid-height
is the least biased plane for both. The ground plane is `ground_down = camera_down + height_agl`
(flat ground under the vehicle, DESIGN.md §2).

Accuracy (1 σ, metres): an angular error δ of the ray (pixel noise σ_px / f plus attitude error
σ_att) moves the ground point by about `range · δ / sin(ε)` along the view, where ε is the ray's
angle below the horizon, and by `range · δ` across it; the horizontal accuracy reported is the
larger of the two.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dmtrack.geometry.camera import CameraModel, intersect_ground, pixel_ray


@dataclass(frozen=True)
class GroundFix:
    """A geolocated target: position (3,) local NED metres, horizontal accuracy (m, 1 σ),
    slant range (m) from the camera, and the ray's angle below the horizon (rad)."""

    position_ned: np.ndarray
    h_accuracy: float
    slant_range: float
    depression: float


def geolocate_box(
    camera: CameraModel,
    xyxy_undistorted: np.ndarray,
    cam_pos_ned: np.ndarray,
    R_ned_cam: np.ndarray,
    height_agl: float,
    object_height: float = 1.5,
    pixel_sigma: float = 2.0,
    attitude_sigma_rad: float = 0.01,
) -> GroundFix | None:
    """Geolocate one box; None when its ray does not meet the ground in front of the camera."""
    b = np.asarray(xyxy_undistorted, dtype=np.float64)
    centre = np.array([[(b[0] + b[2]) / 2, (b[1] + b[3]) / 2]])
    cam = np.asarray(cam_pos_ned, dtype=np.float64).reshape(3)
    plane_down = cam[2] + float(height_agl) - min(object_height / 2, 0.9 * float(height_agl))
    p = intersect_ground(camera.K, centre, cam, R_ned_cam, ground_down=plane_down)[0]
    if not np.all(np.isfinite(p)):
        return None
    ray = pixel_ray(camera.K, centre, R_ned_cam)[0]
    rng = float(np.linalg.norm(p - cam))
    depression = float(np.arcsin(np.clip(ray[2], -1.0, 1.0)))
    delta = np.hypot(pixel_sigma / camera.fx, attitude_sigma_rad)
    h_acc = rng * delta / max(np.sin(depression), 0.05)
    return GroundFix(p, float(h_acc), rng, depression)
