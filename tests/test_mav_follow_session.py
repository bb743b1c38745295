"""mav.follow.FollowSession: what was started is stopped, for every way following ends, with the
messages each autopilot obeys; and the same over a real UDP link (pymavlink on 127.0.0.1).

PX4 behaviour relied on (PX4-Autopilot src/modules/gimbal/input_mavlink.cpp):
InputMavlinkGimbalV2::_process_command handles VEHICLE_CMD_DO_GIMBAL_MANAGER_CONFIGURE with param1 /
param2 = the new primary control sysid / compid (0..255; -1 unchanged; -2 itself; -3 release if in
control), and _process_set_attitude obeys GIMBAL_MANAGER_SET_ATTITUDE only when ``origin_sysid ==
sysid_primary_control && origin_compid == compid_primary_control``. PX4's custom_mode is
``main_mode << 16 | sub_mode << 24`` (src/modules/commander/px4_custom_mode.h, union px4_custom_mode).
"""
from __future__ import annotations

import math
import time

import pytest

from mav._pymavlink import mavlink, mavutil
from mav.connection import MavLink
from mav.follow import (
    STOP_REASONS, FollowBeacon, FollowConfig, FollowEncoder, FollowSession, GateInputs, GateReason, GimbalRateCommand,
    SafetyConfig, SafetyGate, VehicleHeartbeat, VelocitySetpoint, gimbal_takeover,
)
from mav.profiles import PROFILES, px4_custom_mode
from net_helpers import free_port  # noqa: E402

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
OFFBOARD = px4_custom_mode(6)
POSCTL = px4_custom_mode(3)
PX4 = mavlink.MAV_AUTOPILOT_PX4


class Recorder:
    def __init__(self):
        self.sent, self.texts = [], []

    def send(self, msg, as_ids):
        self.sent.append(msg)

    def statustext(self, severity, text):
        self.texts.append(text)

    def types(self):
        return [m.get_type() for m in self.sent]


def session(profile="arducopter"):
    rec = Recorder()
    s = FollowSession(FollowEncoder(FollowConfig()), rec.send, rec.statustext)
    s.profile = PROFILES[profile]
    return s, rec


def test_stop_zeroes_the_gimbal_and_the_velocity_that_were_started():
    s, rec = session()
    s.gimbal(GimbalRateCommand(0.2, -0.1), 1.0)
    s.velocity(VelocitySetpoint(2.0, 1.0, 0.0), 1.0)
    rec.sent.clear()
    assert s.stop("target lost", 1.1)
    assert rec.types() == ["GIMBAL_MANAGER_SET_PITCHYAW", "SET_POSITION_TARGET_LOCAL_NED"]
    g, v = rec.sent
    assert (g.pitch_rate, g.yaw_rate) == (0.0, 0.0) and (v.vx, v.vy, v.vz) == (0.0, 0.0, 0.0)
    assert rec.texts == ["follow stopped: target lost"]
    assert not s.stop("target lost", 1.2) and rec.texts == ["follow stopped: target lost"]   # once


def test_only_what_was_started_is_stopped():
    s, rec = session()
    s.gimbal(GimbalRateCommand(0.2, 0.0), 1.0)
    rec.sent.clear()
    s.stop("selection released", 2.0)
    assert rec.types() == ["GIMBAL_MANAGER_SET_PITCHYAW"]        # no velocity to a vehicle never commanded
    s2, rec2 = session()
    s2.beacon(FollowBeacon(47.0, 8.0, 500.0), 1.0)
    rec2.sent.clear()
    s2.stop("mode changed", 1.5)
    assert rec2.types() == ["SET_POSITION_TARGET_LOCAL_NED"]


def test_gimbal_taken_by_a_ground_station_gets_no_zero_rate():
    """A zero rate would override the operator's manual command: only the STATUSTEXT."""
    s, rec = session()
    s.gimbal(GimbalRateCommand(0.2, 0.0), 1.0)
    rec.sent.clear()
    gcs = mavlink.MAVLink(None, 255, 190)
    raw = gcs.gimbal_manager_set_pitchyaw_encode(1, 1, 0, 0, math.nan, math.nan, 0.3, 0.0)
    msg = mavlink.MAVLink(None).decode(bytearray(raw.pack(gcs)))
    who = gimbal_takeover(msg, (1, 100), (1, 1))
    assert who == "255/190"
    s.stop(f"gimbal taken by {who}", 1.1, gimbal_taken=True)
    assert rec.sent == [] and rec.texts == ["follow stopped: gimbal taken by 255/190"]
    own = mavlink.MAVLink(None, 1, 100)
    mine = mavlink.MAVLink(None).decode(bytearray(raw.pack(own)))
    assert gimbal_takeover(mine, (1, 100), (1, 1)) is None     # our own command echoed back
    ap = mavlink.MAVLink(None, 1, 1)
    status = ap.gimbal_manager_status_encode(0, 0, 154, 255, 190, 0, 0)
    assert gimbal_takeover(mavlink.MAVLink(None).decode(bytearray(status.pack(ap))), (1, 100), (1, 1)) == "255/190"
    status = ap.gimbal_manager_status_encode(0, 0, 154, 1, 100, 0, 0)
    assert gimbal_takeover(mavlink.MAVLink(None).decode(bytearray(status.pack(ap))), (1, 100), (1, 1)) is None


def test_px4_gimbal_configure_then_set_attitude_rates_and_release():
    s, rec = session("px4")
    s.gimbal(GimbalRateCommand(0.2, -0.3), 1.0)
    s.gimbal(GimbalRateCommand(0.1, -0.1), 1.1)
    assert rec.types() == ["COMMAND_LONG", "GIMBAL_MANAGER_SET_ATTITUDE", "GIMBAL_MANAGER_SET_ATTITUDE"]
    cfg, att = rec.sent[0], rec.sent[1]
    assert cfg.command == mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE and (cfg.target_system, cfg.target_component) == (1, 1)
    assert (cfg.param1, cfg.param2, cfg.param3, cfg.param4) == (1, 100, -1, -1)      # primary control: our ids
    assert all(math.isnan(q) for q in att.q) and math.isnan(att.angular_velocity_x)
    assert (att.angular_velocity_y, att.angular_velocity_z) == pytest.approx((0.2, -0.3))
    rec.sent.clear()
    s.stop("stopped by the operator", 2.0)
    assert rec.types() == ["GIMBAL_MANAGER_SET_ATTITUDE", "COMMAND_LONG"]
    assert (rec.sent[0].angular_velocity_y, rec.sent[0].angular_velocity_z) == (0.0, 0.0)
    assert (rec.sent[1].param1, rec.sent[1].param2) == (-3, -3)                     # release if in control


def test_px4_offboard_zero_setpoints_stream_until_the_mode_changes():
    """PX4 OFFBOARD fails over without setpoints: after a stop zero setpoints keep coming at
    stream_hz (≥ 2 Hz) while the vehicle stays in OFFBOARD; none once it left."""
    s, rec = session("px4")
    hb = VehicleHeartbeat(ARMED, OFFBOARD, 0.0, PX4, mavlink.MAV_TYPE_QUADROTOR)
    s.velocity(VelocitySetpoint(1.0, 0.0, 0.0), 0.0)
    rec.sent.clear()
    s.stop("target lost", 0.0, hb)
    t = 0.0
    while t < 2.0:
        t += 0.02
        s.tick(t, hb)
    sps = [m for m in rec.sent if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert 19 <= len(sps) <= 22 and all((m.vx, m.vy, m.vz) == (0, 0, 0) for m in sps)   # 10 Hz for 2 s + the stop
    n = len(rec.sent)
    left = VehicleHeartbeat(ARMED, POSCTL, 2.0, PX4, mavlink.MAV_TYPE_QUADROTOR)
    for k in range(50):
        s.tick(2.0 + 0.02 * k, left)
    assert len(rec.sent) == n and not s.streaming


def gate_case(reason: GateReason):
    """GateInputs that close the gate for ``reason`` (after following was allowed)."""
    now = 10.0
    hb = VehicleHeartbeat(ARMED, 4, now)
    base = dict(follow_enabled=True, link_ok=True, heartbeat=hb, telemetry_time=now, target_state="tracking")
    change = {
        GateReason.DISABLED: {"follow_enabled": False},
        GateReason.LINK_DOWN: {"link_ok": False},
        GateReason.NO_HEARTBEAT: {"heartbeat": VehicleHeartbeat(ARMED, 4, now - 5)},
        GateReason.NO_PROFILE: {"heartbeat": VehicleHeartbeat(ARMED, 4, now, mavlink.MAV_AUTOPILOT_GENERIC)},
        GateReason.NOT_ARMED: {"heartbeat": VehicleHeartbeat(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, now)},
        GateReason.WRONG_MODE: {"heartbeat": VehicleHeartbeat(ARMED, 5, now)},
        GateReason.TELEMETRY_STALE: {"telemetry_time": now - 2},
        GateReason.NO_TARGET: {"target_state": None},
        GateReason.TARGET_LOST: {"target_state": "error"},   # companion/target.py: past its coast timeout
    }[reason]
    return GateInputs(**base), GateInputs(**{**base, **change}), now


@pytest.mark.parametrize("reason", [r for r in GateReason if r is not GateReason.OK], ids=lambda r: r.name)
def test_every_gate_reason_stops_what_was_started(reason):
    s, rec = session()
    gate = SafetyGate(SafetyConfig())
    ok, closed, now = gate_case(reason)
    d = gate.check(ok, now)
    assert s.apply(d, now, ok.heartbeat) and d.output == "velocity"
    s.velocity(VelocitySetpoint(2.0, 0.0, 0.0), now)
    rec.sent.clear()
    d = gate.check(closed, now + 0.1)
    assert d.reason is reason and not s.apply(d, now + 0.1, closed.heartbeat)
    assert rec.types() == ["SET_POSITION_TARGET_LOCAL_NED"] and (rec.sent[0].vx, rec.sent[0].vy) == (0, 0)
    assert rec.texts == [f"follow stopped: {STOP_REASONS[reason]}"] and len(rec.texts[0].encode()) <= 50


@pytest.mark.parametrize("reason", ["stopped by the operator", "selection released", "target lost", "mode changed",
                                    "link stale", "shutdown"])
def test_live_stop_reaches_a_pymavlink_autopilot(reason):
    """Over UDP on 127.0.0.1: the autopilot receives the zero-rate gimbal command, the zero-velocity
    setpoint and the STATUSTEXT, and nothing after them."""
    port = free_port()
    rx = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    link = MavLink(f"udpout:127.0.0.1:{port}", source_system=1, source_component=100)
    rep_mav = mavlink.MAVLink(None, 1, 100)
    try:
        s = FollowSession(FollowEncoder(FollowConfig()), lambda m, ids: link.send(m),
                          lambda sev, text: link.send(rep_mav.statustext_encode(sev, text.encode())))
        s.profile = PROFILES["arducopter"]
        s.gimbal(GimbalRateCommand(0.3, 0.2), 0.0)
        s.velocity(VelocitySetpoint(3.0, 0.0, 0.0), 0.0)
        s.stop(reason, 0.1)
        got = []
        deadline = time.monotonic() + 3.0
        while len(got) < 5 and time.monotonic() < deadline:
            m = rx.recv_match(blocking=True, timeout=0.1)
            if m is not None and m.get_type() != "BAD_DATA":
                got.append(m)
        assert [m.get_type() for m in got] == ["GIMBAL_MANAGER_SET_PITCHYAW", "SET_POSITION_TARGET_LOCAL_NED",
                                               "GIMBAL_MANAGER_SET_PITCHYAW", "SET_POSITION_TARGET_LOCAL_NED", "STATUSTEXT"]
        assert (got[2].pitch_rate, got[2].yaw_rate) == (0.0, 0.0) and (got[3].vx, got[3].vy, got[3].vz) == (0, 0, 0)
        assert got[4].text == f"follow stopped: {reason}" and got[4].severity == mavlink.MAV_SEVERITY_WARNING
        assert rx.recv_match(blocking=True, timeout=0.3) is None      # nothing after the stop
    finally:
        link.close()
        rx.close()
