"""Following the selected target: the control laws (the MAVLink encoding and the safety gate
live in mav/follow.py).

Gimbal mode — centre the target. The target's angular offset from the optical axis, from its
box centre (u, v) in undistorted pixels:

    e_yaw   = atan((u − cx) / fx)      (right of centre → positive, yaw right)
    e_pitch = −atan((v − cy) / fy)     (below centre → negative, pitch down)

is driven to zero by a proportional rate command `rate = k_p · e`, clamped to ±max_rate, with a
small dead band so that a centred target gets no command.

Vehicle mode — guided velocity. With the target's ground position p_t and velocity v_t (NED) and
the vehicle's position p_v, fly to the point `standoff` metres short of the target along the
horizontal line of sight, feeding the target's velocity forward:

    d = (p_t − p_v)_horizontal,   e = d − standoff · d / |d|,   v_cmd = v_t + k_p · e

clamped to max_speed horizontally; no vertical command (the vehicle keeps its height).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GimbalFollowConfig:
    kp: float = 1.5               # 1/s: rate per radian of offset
    max_rate: float = 1.0         # rad/s
    deadband: float = 0.005       # rad


@dataclass(frozen=True)
class VehicleFollowConfig:
    kp: float = 0.5               # 1/s: velocity per metre of position error
    max_speed: float = 5.0        # m/s, horizontal
    standoff: float = 10.0        # m, horizontal distance kept from the target


def gimbal_rates(box_centre_px: np.ndarray, fx: float, fy: float, cx: float, cy: float,
                 config: GimbalFollowConfig = GimbalFollowConfig()) -> tuple[float, float]:
    """(pitch_rate, yaw_rate) in rad/s that move the optical axis towards the box centre."""
    u, v = float(box_centre_px[0]), float(box_centre_px[1])
    e_yaw = math.atan((u - cx) / fx)
    e_pitch = -math.atan((v - cy) / fy)
    return _rate(e_pitch, config), _rate(e_yaw, config)


def _rate(error: float, config: GimbalFollowConfig) -> float:
    if abs(error) < config.deadband:
        return 0.0
    return float(np.clip(config.kp * error, -config.max_rate, config.max_rate))


def follow_velocity(target_ned: np.ndarray, target_vel_ned: np.ndarray, vehicle_ned: np.ndarray,
                    config: VehicleFollowConfig = VehicleFollowConfig()) -> np.ndarray:
    """Velocity setpoint (3,) NED m/s, vertical component 0; see the module docstring."""
    d = (np.asarray(target_ned, float) - np.asarray(vehicle_ned, float))[:2]
    dist = float(np.hypot(*d))
    e = d - config.standoff * d / dist if dist > 1e-6 else np.zeros(2)
    v = np.asarray(target_vel_ned, float)[:2] + config.kp * e
    speed = float(np.hypot(*v))
    if speed > config.max_speed:
        v = v * (config.max_speed / speed)
    return np.array([v[0], v[1], 0.0])
