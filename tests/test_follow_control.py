import math

import numpy as np
import pytest

from companion.follow import GimbalFollowConfig, VehicleFollowConfig, follow_velocity, gimbal_rates


def test_gimbal_rates_point_towards_the_target():
    # target 100 px right and 50 px below centre of a f = 500 camera
    pitch, yaw = gimbal_rates(np.array([420.0, 290.0]), 500, 500, 320, 240, GimbalFollowConfig(kp=2.0, max_rate=10))
    assert yaw == pytest.approx(2.0 * math.atan(100 / 500))
    assert pitch == pytest.approx(-2.0 * math.atan(50 / 500))


def test_gimbal_rates_clamp_and_deadband():
    cfg = GimbalFollowConfig(kp=10.0, max_rate=0.5, deadband=0.01)
    pitch, yaw = gimbal_rates(np.array([640.0, 241.0]), 500, 500, 320, 240, cfg)
    assert yaw == 0.5 and pitch == 0.0


def test_follow_velocity_standoff_feedforward_and_limit():
    cfg = VehicleFollowConfig(kp=0.5, max_speed=5.0, standoff=10.0)
    # target 30 m north, still: error 20 m -> 10 m/s, limited to 5
    np.testing.assert_allclose(follow_velocity([30, 0, 0], [0, 0, 0], [0, 0, -50], cfg), [5, 0, 0])
    # at the standoff distance, moving east at 2 m/s: pure feed-forward
    np.testing.assert_allclose(follow_velocity([10, 0, 0], [0, 2, 0], [0, 0, -50], cfg), [0, 2, 0], atol=1e-12)
