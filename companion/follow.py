"""Following the selected target: the control laws (the MAVLink encoding, the one object that
sends follow commands and stops them, and the safety gate live in mav/follow.py).

Gimbal mode — point the camera at the target, using the gimbal's *measured* attitude.
With the camera orientation ``R_ned_cam`` (3, 3) (columns: camera x right, y down, z forward in
NED; from the gimbal's reported attitude, ``CameraPose.camera_rotation``) and the target's box
centre (u, v) in undistorted pixels, the target's line of sight and the optical axis are

    r = R_ned_cam · normalise([(u − cx)/fx, (v − cy)/fy, 1]),     b = R_ned_cam[:, 2]

and, for a pitch/yaw gimbal (its image-right axis x = R_ned_cam[:, 0] stays horizontal),

    θ(d) = atan2(−d_z, √(d_x² + d_y²))           elevation of a direction (pitch, up > 0)
    ψ_cam = atan2(−x_x, x_y)                     the camera's yaw, defined at any pitch (nadir too)
    e_pitch = θ(r) − θ(b),   e_yaw = wrap(atan2(r_y, r_x) − ψ_cam)

The errors are the earth-frame pitch / yaw turns that put the optical axis on the target, so the
law is right at any pitch: level, it reduces to the image law e_yaw = atan((u − cx)/fx),
e_pitch = −atan((v − cy)/fy); looking down it yaws towards the side the target is on and pitches
along it (a target right of centre at nadir needs a quarter yaw turn: the image x axis is then the
pitch axis). ``rate = k_p · e`` per axis; zero when the angle between r and b is inside the dead
band; each rate bounded by ±max_rate and its change by max_accel · dt (:class:`GimbalController`).
No pose (R_ned_cam None): a level camera is assumed, i.e. the image law.

Vehicle mode — guided velocity. With the target's ground position p_t and velocity v_t (NED) and
the vehicle's position p_v, fly to the point `standoff` metres short of the target along the
horizontal line of sight, feeding the target's velocity forward:

    d = (p_t − p_v)_horizontal,   e = d − standoff · d / |d|,   v_cmd = v_t + k_p · e

clamped to max_speed horizontally; no vertical command (the vehicle keeps its height).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: a level camera looking north: camera x → east, y → down, z → north
_LEVEL = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class GimbalFollowConfig:
    """Gimbal pointing law (module docstring).

    kp               1/s     rate per radian of pointing error
    max_rate_deg_s   deg/s   bound on each of the pitch and yaw rates (30: a smooth video)
    max_accel_deg_s2 deg/s²  bound on the change of a rate between control steps
    deadband_deg     deg     no command while the target is this close to the optical axis
    max_pose_age_s   s       no motor command from a gimbal/vehicle pose or a frame older than
                             this (AP_Camera / AP_Mount stop tracking on stale input too); the
                             gimbal is held (zero rates) instead
    """

    kp: float = 1.5
    max_rate_deg_s: float = 30.0
    max_accel_deg_s2: float = 90.0
    deadband_deg: float = 0.3
    max_pose_age_s: float = 0.35

    def __post_init__(self) -> None:
        for name in ("kp", "max_rate_deg_s", "max_accel_deg_s2", "max_pose_age_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"GimbalFollowConfig.{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.deadband_deg, (int, float)) and 0 <= self.deadband_deg < 10):
            raise ValueError(f"GimbalFollowConfig.deadband_deg must be in [0, 10), got {self.deadband_deg!r}")


@dataclass(frozen=True)
class VehicleFollowConfig:
    """Vehicle velocity law: kp 1/s (velocity per metre of position error), max_speed m/s
    (horizontal), standoff m (horizontal distance kept from the target)."""

    kp: float = 0.5
    max_speed: float = 5.0
    standoff: float = 10.0

    def __post_init__(self) -> None:
        for name in ("kp", "max_speed", "standoff"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"VehicleFollowConfig.{name} must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True)
class FollowSettings:
    """The ``follow:`` section of ``--config`` besides ``mode`` (which is ``--follow``).

    stream_hz         zero setpoints after a stop in a mode that needs a stream (PX4 OFFBOARD)
    max_speed_z_m_s   vertical speed bound of the velocity setpoints
    gimbal            GimbalFollowConfig (``follow.gimbal:``)
    vehicle           VehicleFollowConfig (``follow.vehicle:``)
    """

    stream_hz: float = 10.0
    max_speed_z_m_s: float = 1.0
    gimbal: GimbalFollowConfig = field(default_factory=GimbalFollowConfig)
    vehicle: VehicleFollowConfig = field(default_factory=VehicleFollowConfig)

    def __post_init__(self) -> None:
        if not (isinstance(self.stream_hz, (int, float)) and 2.0 <= self.stream_hz <= 50.0):
            raise ValueError(f"FollowSettings.stream_hz must be 2..50 Hz (PX4 OFFBOARD needs > 2 Hz), got {self.stream_hz!r}")
        if not (isinstance(self.max_speed_z_m_s, (int, float)) and math.isfinite(self.max_speed_z_m_s) and self.max_speed_z_m_s >= 0):
            raise ValueError(f"FollowSettings.max_speed_z_m_s must be a finite number >= 0, got {self.max_speed_z_m_s!r}")


def _elevation(d: np.ndarray) -> float:
    return math.atan2(-d[2], math.hypot(d[0], d[1]))


def pointing_error(box_centre_px, fx: float, fy: float, cx: float, cy: float,
                   R_ned_cam: np.ndarray | None = None) -> tuple[float, float, float]:
    """(e_pitch, e_yaw, off_axis) in rad: the earth-frame turns that put the optical axis on the
    box centre, and the angle between them (module docstring)."""
    R = _LEVEL if R_ned_cam is None else np.asarray(R_ned_cam, float)
    u, v = float(box_centre_px[0]), float(box_centre_px[1])
    ray_cam = np.array([(u - cx) / fx, (v - cy) / fy, 1.0])
    r = R @ (ray_cam / np.linalg.norm(ray_cam))
    b, x = R[:, 2], R[:, 0]
    psi_cam = math.atan2(-x[0], x[1])
    e_pitch = _elevation(r) - _elevation(b)
    e_yaw = math.remainder(math.atan2(r[1], r[0]) - psi_cam, math.tau)
    off_axis = math.acos(max(-1.0, min(1.0, float(r @ b))))
    return e_pitch, e_yaw, off_axis


def gimbal_rates(box_centre_px, fx: float, fy: float, cx: float, cy: float,
                 config: GimbalFollowConfig = GimbalFollowConfig(), R_ned_cam: np.ndarray | None = None
                 ) -> tuple[float, float]:
    """(pitch_rate, yaw_rate) rad/s, rate-bounded (not acceleration-bounded: GimbalController)."""
    e_pitch, e_yaw, off_axis = pointing_error(box_centre_px, fx, fy, cx, cy, R_ned_cam)
    if off_axis < math.radians(config.deadband_deg):
        return 0.0, 0.0
    lim = math.radians(config.max_rate_deg_s)
    return (float(np.clip(config.kp * e_pitch, -lim, lim)), float(np.clip(config.kp * e_yaw, -lim, lim)))


class GimbalController:
    """:func:`gimbal_rates` with the rate change bounded by ``max_accel_deg_s2`` between steps.

    ``rates(..., now)``; ``reset()`` when following stops (the stop itself is a zero command).
    """

    def __init__(self, config: GimbalFollowConfig = GimbalFollowConfig()) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        self._last = np.zeros(2)
        self._time: float | None = None

    def rates(self, box_centre_px, fx, fy, cx, cy, R_ned_cam, now: float) -> tuple[float, float]:
        want = np.array(gimbal_rates(box_centre_px, fx, fy, cx, cy, self.config, R_ned_cam))
        # the first step after a start is one nominal 30 Hz frame away from rest
        dt = 1.0 / 30.0 if self._time is None else min(max(now - self._time, 0.0), 0.5)
        step = math.radians(self.config.max_accel_deg_s2) * dt
        out = self._last + np.clip(want - self._last, -step, step)
        self._last, self._time = out, now
        return float(out[0]), float(out[1])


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
