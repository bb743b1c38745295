"""mav.follow: follow outputs field by field (ids, NaN = ignore, bounds, beacon sysid) and the
safety gate's truth table."""
from __future__ import annotations

import itertools
import math
import socket
import time

import pytest

from mav._pymavlink import mavlink, mavutil
from mav.camera_protocol import pack
from mav.connection import MavLink
from mav.follow import (
    VELOCITY_ONLY_TYPE_MASK, FollowBeacon, FollowConfig, FollowEncoder, GateInputs, GateReason, GimbalRateCommand,
    SafetyConfig, SafetyGate, VehicleHeartbeat, VelocitySetpoint, send_as,
)

NAN = float("nan")


def wire(msg, mav):
    return mavlink.MAVLink(None).decode(bytearray(pack(msg, mav)))


@pytest.fixture
def enc():
    return FollowEncoder(FollowConfig(max_gimbal_rate_rad_s=0.5, max_speed_xy_m_s=4.0, max_speed_z_m_s=1.0))


def test_gimbal_rates_to_the_gimbal_manager(enc):
    m = wire(enc.gimbal(GimbalRateCommand(pitch_rate=0.2, yaw_rate=-0.1)), mavlink.MAVLink(None, 1, 100))
    assert m.get_msgId() == 287
    assert (m.target_system, m.target_component, m.gimbal_device_id, m.flags) == (1, 1, 0, 0)
    assert math.isnan(m.pitch) and math.isnan(m.yaw)
    assert (m.pitch_rate, m.yaw_rate) == pytest.approx((0.2, -0.1))


def test_gimbal_rates_bounded_nan_axis_ignored_inf_refused(enc):
    m = enc.gimbal(GimbalRateCommand(pitch_rate=3.0, yaw_rate=NAN))
    assert m.pitch_rate == 0.5 and math.isnan(m.yaw_rate)
    assert enc.gimbal(GimbalRateCommand(-3.0, -3.0)).yaw_rate == -0.5
    with pytest.raises(ValueError, match="yaw_rate"):
        enc.gimbal(GimbalRateCommand(0.0, math.inf))


def test_velocity_setpoint_velocity_only_and_bounded(enc):
    assert VELOCITY_ONLY_TYPE_MASK == 0x0DC7
    m = wire(enc.velocity(VelocitySetpoint(3.0, 4.0, -0.5, time_boot_ms=777)), mavlink.MAVLink(None, 1, 100))
    assert m.get_msgId() == 84 and m.type_mask == 0x0DC7 and m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert (m.target_system, m.target_component, m.time_boot_ms) == (1, 1, 777)
    assert math.hypot(m.vx, m.vy) == pytest.approx(4.0) and m.vx / m.vy == pytest.approx(0.75)   # direction kept
    assert m.vz == pytest.approx(-0.5)
    assert enc.velocity(VelocitySetpoint(0.0, 0.0, 9.0)).vz == 1.0
    slow = enc.velocity(VelocitySetpoint(1.0, -1.0, 0.0))
    assert (slow.vx, slow.vy) == pytest.approx((1.0, -1.0))
    for bad in (VelocitySetpoint(NAN, 0, 0), VelocitySetpoint(0, math.inf, 0), VelocitySetpoint(0, 0, -math.inf)):
        with pytest.raises(ValueError):
            enc.velocity(bad)


def test_beacon_follow_target_under_its_own_sysid(enc):
    b = FollowBeacon(47.3977419, 8.5455938, 510.0, alt_rel_m=22.5, vel_ned=(1.0, -2.0, 0.5), hdg_rad=math.pi / 2, time_boot_ms=5000)
    m = wire(enc.follow_target(b), enc.beacon_mav)
    assert m.get_msgId() == 144 and (m.get_srcSystem(), m.get_srcComponent()) == (2, 1)
    assert (m.lat, m.lon, m.alt, m.timestamp) == (473977419, 85455938, 510.0, 5000)
    assert m.est_capabilities == 1 | 2 and list(m.vel) == [1.0, -2.0, 0.5]
    assert list(m.attitude_q) == [1.0, 0.0, 0.0, 0.0]
    no_vel = enc.follow_target(FollowBeacon(47.0, 8.0, 500.0))
    assert no_vel.est_capabilities == 1 and list(no_vel.vel) == [0.0, 0.0, 0.0]


def test_beacon_global_position_int(enc):
    b = FollowBeacon(-33.8688, 151.2093, 58.25, alt_rel_m=20.0, vel_ned=(1.23, -4.56, 0.07), hdg_rad=-math.pi / 2)
    m = wire(enc.global_position_int(b), enc.beacon_mav)
    assert m.get_msgId() == 33 and m.get_srcSystem() == 2
    assert (m.lat, m.lon, m.alt, m.relative_alt) == (-338688000, 1512093000, 58250, 20000)
    assert (m.vx, m.vy, m.vz, m.hdg) == (123, -456, 7, 27000)
    unknown = enc.global_position_int(FollowBeacon(0.0, 0.0, 0.0))
    assert (unknown.hdg, unknown.vx, unknown.relative_alt) == (65535, 0, 0)
    with pytest.raises(ValueError, match="lat_deg"):
        enc.global_position_int(FollowBeacon(NAN, 0.0, 0.0))


def test_beacon_sysid_must_differ_from_the_autopilot():
    with pytest.raises(ValueError, match="FOLL_SYSID"):
        FollowConfig(autopilot_sysid=1, beacon_sysid=1)


def test_send_as_over_a_link_uses_the_beacon_sysid_then_restores():
    port = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    port.bind(("127.0.0.1", 0))
    p = port.getsockname()[1]
    port.close()
    rx = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p}")
    link = MavLink(f"udpout:127.0.0.1:{p}", source_system=1, source_component=100)
    try:
        enc = FollowEncoder()
        assert send_as(link, enc.follow_target(FollowBeacon(47.0, 8.0, 500.0)), 2, 1)
        assert link.send(link.mav.heartbeat_encode(30, 8, 0, 0, 4))
        got = []
        deadline = time.monotonic() + 3.0
        while len(got) < 2 and time.monotonic() < deadline:
            m = rx.recv_match(blocking=True, timeout=0.1)
            if m is not None:
                got.append(m)
        assert [(m.get_type(), m.get_srcSystem(), m.get_srcComponent()) for m in got] == [
            ("FOLLOW_TARGET", 2, 1), ("HEARTBEAT", 1, 100)]
    finally:
        link.close()
        rx.close()


# ---- safety gate truth table ---------------------------------------------------------------------
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
GUIDED, FOLLOW, LOITER = 4, 23, 5
NOW = 100.0


def inputs(enabled=True, link=True, hb="fresh", armed=True, mode=GUIDED, telem="fresh", target="fresh"):
    hb_obj = None if hb is None else VehicleHeartbeat(ARMED if armed else mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode,
                                                     NOW - (0.5 if hb == "fresh" else 10.0))
    t_tel = None if telem is None else NOW - (0.1 if telem == "fresh" else 2.0)
    # the target's state comes from companion.target.Target, which owns the coast / lost timers
    t_tgt = None if target is None else {"fresh": "tracking", "coasting": "coasting", "stale": "error"}[target]
    return GateInputs(enabled, link, hb_obj, t_tel, t_tgt)


def expected(enabled, link, hb, armed, mode, telem, target):
    if not enabled:
        return GateReason.DISABLED
    if not link:
        return GateReason.LINK_DOWN
    if hb != "fresh":
        return GateReason.NO_HEARTBEAT
    if not armed:
        return GateReason.NOT_ARMED
    if mode not in (GUIDED, FOLLOW):
        return GateReason.WRONG_MODE
    if telem != "fresh":
        return GateReason.TELEMETRY_STALE
    if target is None:
        return GateReason.NO_TARGET
    if target == "stale":
        return GateReason.TARGET_LOST
    return GateReason.OK


TABLE = list(itertools.product([True, False], [True, False], ["fresh", "stale", None], [True, False],
                               [GUIDED, FOLLOW, LOITER], ["fresh", "stale", None], ["fresh", "coasting", "stale", None]))


def test_gate_truth_table():
    gate = SafetyGate(SafetyConfig())
    allowed = 0
    for row in TABLE:
        d = gate.check(inputs(*row), NOW)
        want = expected(*row)
        assert d.reason == want, row
        assert d.allowed == (want is GateReason.OK)
        allowed += d.allowed
    assert allowed == 4                                      # GUIDED or FOLLOW, everything fresh, target tracked or coasting


@pytest.mark.parametrize("field, value, reason", [
    ("heartbeat_timeout_s", 3.0, GateReason.NO_HEARTBEAT),
    ("telemetry_timeout_s", 0.5, GateReason.TELEMETRY_STALE),
])
def test_gate_timeouts_are_inclusive_boundaries(field, value, reason):
    gate = SafetyGate(SafetyConfig(**{field: value}))
    hb = VehicleHeartbeat(ARMED, GUIDED, NOW)
    times = {"heartbeat_timeout_s": "hb", "telemetry_timeout_s": "tel"}[field]

    def at(age):
        return GateInputs(True, True,
                          VehicleHeartbeat(ARMED, GUIDED, NOW - age) if times == "hb" else hb,
                          NOW - age if times == "tel" else NOW, "tracking")

    assert gate.check(at(value), NOW).allowed
    assert gate.check(at(value + 0.01), NOW).reason is reason


def test_gate_any_mode_unarmed_allowed_when_configured():
    gate = SafetyGate(SafetyConfig(allowed_modes=None, require_armed=False))     # e.g. gimbal-only pointing
    d = gate.check(inputs(armed=False, mode=LOITER), NOW)
    assert d.allowed and d.reason is GateReason.OK


def test_gate_from_a_real_heartbeat_and_reasons_logged(caplog):
    ap = mavlink.MAVLink(None, 1, 1)
    raw = ap.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, ARMED, FOLLOW, 4)
    hb = VehicleHeartbeat.from_msg(mavlink.MAVLink(None).decode(bytearray(raw.pack(ap))), NOW)
    assert hb.armed and hb.custom_mode == FOLLOW
    gate = SafetyGate()
    caplog.set_level("INFO", logger="mav.follow")
    assert gate.check(GateInputs(True, True, hb, NOW, "tracking"), NOW).allowed
    d = gate.check(GateInputs(True, True, hb, NOW, "error"), NOW + 0.1)
    assert not d.allowed and d.reason is GateReason.TARGET_LOST and "target lost" in str(d)
    assert "follow: stopped — target lost" in caplog.text
    assert gate.last is d


def test_clock_reset_counts_as_fresh_not_negative():
    gate = SafetyGate()
    d = gate.check(GateInputs(True, True, VehicleHeartbeat(ARMED, GUIDED, NOW + 5), NOW + 5, "tracking"), NOW)
    assert d.allowed
