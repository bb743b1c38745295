"""companion.follow: the gimbal pointing law against independently computed geometry (a kinematic
pitch/yaw gimbal integrated step by step), its bounds, and the vehicle velocity law."""
import math

import numpy as np
import pytest

from companion.follow import (
    GimbalController, GimbalFollowConfig, VehicleFollowConfig, follow_velocity, gimbal_rates, pointing_error,
)

F, CX, CY = 500.0, 320.0, 240.0


def gimbal_R(pitch: float, yaw: float) -> np.ndarray:
    """R_ned_cam of a pitch/yaw gimbal: camera z forward, x right (horizontal), y down."""
    fwd = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch)])
    right = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    down = np.cross(fwd, right)
    return np.column_stack([right, down, fwd])


def pixel_of(target_dir: np.ndarray, R: np.ndarray) -> np.ndarray | None:
    c = R.T @ target_dir
    if c[2] <= 0:
        return None
    return np.array([CX + F * c[0] / c[2], CY + F * c[1] / c[2]])


def test_level_camera_reduces_to_the_image_law():
    # target 100 px right and 50 px below centre of a f = 500 camera
    pitch, yaw = gimbal_rates(np.array([420.0, 290.0]), F, F, CX, CY, GimbalFollowConfig(kp=2.0, max_rate_deg_s=1000))
    assert yaw == pytest.approx(2.0 * math.atan(100 / 500))
    assert pitch == pytest.approx(-2.0 * math.atan(50 / math.hypot(500, 100)), rel=1e-9)
    assert gimbal_rates(np.array([420.0, 290.0]), F, F, CX, CY, GimbalFollowConfig(kp=2.0, max_rate_deg_s=1000),
                        gimbal_R(0.0, 1.0)) == pytest.approx((pitch, yaw))     # any heading


def test_rates_bounded_and_deadband():
    cfg = GimbalFollowConfig(kp=10.0, max_rate_deg_s=30.0, deadband_deg=0.5)
    pitch, yaw = gimbal_rates(np.array([640.0, 241.0]), F, F, CX, CY, cfg)
    assert yaw == pytest.approx(math.radians(30)) and abs(pitch) <= math.radians(30)
    assert gimbal_rates(np.array([CX + 2.0, CY - 1.0]), F, F, CX, CY, cfg) == (0.0, 0.0)     # 0.26° off axis


@pytest.mark.parametrize("pitch_deg", [0.0, -30.0, -60.0, -80.0, -90.0])
@pytest.mark.parametrize("du, dv", [(120, 0), (-120, 0), (0, 100), (0, -100), (90, 70)])
def test_pointing_errors_are_the_turns_that_centre_the_target(pitch_deg, du, dv):
    """Applying e_pitch, e_yaw to the measured gimbal attitude puts the target on the optical axis,
    for any pitch including nadir (independent geometry: the target direction in NED)."""
    R = gimbal_R(math.radians(pitch_deg), 0.4)
    ray = R @ np.array([du / F, dv / F, 1.0])
    ray /= np.linalg.norm(ray)
    e_p, e_y, off = pointing_error(np.array([CX + du, CY + dv]), F, F, CX, CY, R)
    assert off == pytest.approx(math.acos(ray @ R[:, 2]))
    moved = gimbal_R(math.radians(pitch_deg) + e_p, 0.4 + e_y)
    assert moved[:, 2] @ ray == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("pitch_deg", [0.0, -45.0, -85.0, -90.0])
@pytest.mark.parametrize("du, dv", [(150, 0), (-150, 0), (0, 120), (0, -120), (100, -80)])
def test_closed_loop_centres_the_target_at_any_pitch(pitch_deg, du, dv):
    """A kinematic gimbal driven by GimbalController at 30 Hz: the target reaches the dead band,
    rates stay within 30°/s and their change within max_accel·dt; the image law (x → yaw, y →
    pitch, ignoring the attitude) does not centre it near nadir in the same time."""
    cfg = GimbalFollowConfig()
    pitch, yaw = math.radians(pitch_deg), 0.3
    R0 = gimbal_R(pitch, yaw)
    target = R0 @ np.array([du / F, dv / F, 1.0])
    target /= np.linalg.norm(target)
    ctl = GimbalController(cfg)
    dt, last = 1 / 30, np.zeros(2)
    lim, step = math.radians(cfg.max_rate_deg_s), math.radians(cfg.max_accel_deg_s2) * dt
    for k in range(int(8.0 / dt)):
        R = gimbal_R(pitch, yaw)
        px = pixel_of(target, R)
        assert px is not None
        rates = np.array(ctl.rates(px, F, F, CX, CY, R, k * dt))
        assert np.all(np.abs(rates) <= lim + 1e-12) and np.all(np.abs(rates - last) <= step + 1e-12)
        last = rates
        pitch = min(math.radians(30), max(math.radians(-90), pitch + rates[0] * dt))   # the gimbal's pitch range
        yaw += rates[1] * dt
    off = math.degrees(math.acos(min(1.0, gimbal_R(pitch, yaw)[:, 2] @ target)))
    assert off < cfg.deadband_deg + 0.2, off


@pytest.mark.parametrize("pitch_deg, miss_deg", [(-60.0, 5.0), (-80.0, 10.0)])
def test_image_law_turn_misses_looking_down_where_the_attitude_law_hits(pitch_deg, miss_deg):
    """The old law's errors (e_yaw = atan(x), e_pitch = −atan(y), attitude ignored), applied as
    turns, miss a target right of centre when the camera looks down: yawing by e_yaw moves the
    optical axis by only about e_yaw·cos(pitch) across the image."""
    R = gimbal_R(math.radians(pitch_deg), 0.0)
    ray = R @ np.array([150 / F, 0.0, 1.0])
    ray /= np.linalg.norm(ray)
    old = gimbal_R(math.radians(pitch_deg), math.atan(150 / F))
    assert math.degrees(math.acos(old[:, 2] @ ray)) > miss_deg
    e_p, e_y, _ = pointing_error(np.array([CX + 150, CY]), F, F, CX, CY, R)
    new = gimbal_R(math.radians(pitch_deg) + e_p, e_y)
    assert math.degrees(math.acos(min(1.0, new[:, 2] @ ray))) < 1e-6


def test_config_validated():
    with pytest.raises(ValueError, match="max_rate_deg_s"):
        GimbalFollowConfig(max_rate_deg_s=0)
    with pytest.raises(ValueError, match="standoff"):
        VehicleFollowConfig(standoff=math.nan)


def test_follow_velocity_standoff_feedforward_and_limit():
    cfg = VehicleFollowConfig(kp=0.5, max_speed=5.0, standoff=10.0)
    # target 30 m north, still: error 20 m -> 10 m/s, limited to 5
    np.testing.assert_allclose(follow_velocity([30, 0, 0], [0, 0, 0], [0, 0, -50], cfg), [5, 0, 0])
    # at the standoff distance, moving east at 2 m/s: pure feed-forward
    np.testing.assert_allclose(follow_velocity([10, 0, 0], [0, 2, 0], [0, 0, -50], cfg), [0, 2, 0], atol=1e-12)
