"""mav.profiles: mode decoding and the follow outputs per autopilot, against the autopilots' source.

* ArduCopter ``ArduCopter/mode.h`` ``enum class Number``: GUIDED = 4, LOITER = 5, FOLLOW = 23.
* ArduPlane ``ArduPlane/mode.h`` ``enum Number``: ACRO = 4, GUIDED = 15, QLOITER = 19, QACRO = 23
  (ArduCopter's GUIDED / FOLLOW numbers are other modes on a Plane or QuadPlane).
* Rover ``Rover/mode.h`` ``enum class Number``: HOLD = 4, FOLLOW = 6, GUIDED = 15.
* PX4 ``src/modules/commander/px4_custom_mode.h``: ``union px4_custom_mode {struct {uint16_t
  reserved; uint8_t main_mode; uint8_t sub_mode;}; uint32_t data;}`` with PX4_CUSTOM_MAIN_MODE
  MANUAL = 1 … AUTO = 4, ACRO, OFFBOARD = 6 and PX4_CUSTOM_SUB_MODE_AUTO READY = 1 … LAND = 6,
  RESERVED_DO_NOT_USE (was RTGS), FOLLOW_TARGET = 8.
"""
from __future__ import annotations

import struct

import pytest

from mav._pymavlink import mavlink
from mav.follow import GateInputs, GateReason, SafetyConfig, SafetyGate, VehicleHeartbeat
from mav.profiles import PROFILES, profile_for, px4_custom_mode

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
APM, PX4 = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_AUTOPILOT_PX4


def px4_union(main: int, sub: int) -> int:
    """The C union on a little-endian target: bytes reserved(2), main_mode, sub_mode → uint32."""
    return struct.unpack("<I", struct.pack("<HBB", 0, main, sub))[0]


@pytest.mark.parametrize("autopilot, mav_type, name", [
    (APM, mavlink.MAV_TYPE_QUADROTOR, "arducopter"), (APM, mavlink.MAV_TYPE_HEXAROTOR, "arducopter"),
    (APM, mavlink.MAV_TYPE_HELICOPTER, "arducopter"), (APM, mavlink.MAV_TYPE_FIXED_WING, "arduplane"),
    (APM, mavlink.MAV_TYPE_VTOL_QUADROTOR, "arduplane"), (APM, mavlink.MAV_TYPE_GROUND_ROVER, "ardurover"),
    (APM, mavlink.MAV_TYPE_SURFACE_BOAT, "ardurover"), (PX4, mavlink.MAV_TYPE_QUADROTOR, "px4"),
    (PX4, mavlink.MAV_TYPE_FIXED_WING, "px4"),
])
def test_profile_from_the_heartbeat(autopilot, mav_type, name):
    assert profile_for(autopilot, mav_type).name == name


def test_unknown_autopilot_has_no_profile_and_forced_profiles():
    assert profile_for(mavlink.MAV_AUTOPILOT_GENERIC, mavlink.MAV_TYPE_QUADROTOR) is None
    assert profile_for(mavlink.MAV_AUTOPILOT_GENERIC, 2, forced="px4").name == "px4"
    with pytest.raises(ValueError, match="arducopter"):
        profile_for(APM, 2, forced="inav")


@pytest.mark.parametrize("profile, custom_mode, mode, output", [
    ("arducopter", 4, "GUIDED", "velocity"), ("arducopter", 23, "FOLLOW", "beacon"), ("arducopter", 5, "LOITER", None),
    ("arduplane", 15, "GUIDED", None), ("arduplane", 19, "QLOITER", None), ("arduplane", 4, "ACRO", None),
    ("arduplane", 23, "QACRO", None),
    ("ardurover", 15, "GUIDED", "velocity"), ("ardurover", 6, "FOLLOW", "beacon"), ("ardurover", 4, "HOLD", None),
    ("px4", px4_union(6, 0), "OFFBOARD", "velocity"), ("px4", px4_union(4, 8), "AUTO_FOLLOW_TARGET", "beacon"),
    ("px4", px4_union(4, 3), "AUTO_LOITER", None), ("px4", px4_union(3, 0), "POSCTL", None),
    ("px4", 4, "MODE_4", None), ("px4", 23, "MODE_23", None),        # ArduCopter's numbers mean nothing on PX4
])
def test_mode_decoding_and_follow_output(profile, custom_mode, mode, output):
    p = PROFILES[profile]
    assert p.mode_name(custom_mode) == mode and p.output_in(custom_mode) == output


def test_px4_custom_mode_is_the_union_layout():
    for main, sub in ((6, 0), (4, 8), (4, 3), (1, 0)):
        assert px4_custom_mode(main, sub) == px4_union(main, sub) == main << 16 | sub << 24
    assert PROFILES["px4"].needs_stream(px4_custom_mode(6)) and not PROFILES["px4"].needs_stream(px4_custom_mode(4, 8))
    assert PROFILES["px4"].gimbal == "manager_attitude" and PROFILES["arducopter"].gimbal == "pitchyaw"


@pytest.mark.parametrize("autopilot, mav_type, custom_mode, reason", [
    (PX4, mavlink.MAV_TYPE_QUADROTOR, px4_custom_mode(6), GateReason.OK),
    (PX4, mavlink.MAV_TYPE_QUADROTOR, px4_custom_mode(4, 8), GateReason.OK),
    (PX4, mavlink.MAV_TYPE_QUADROTOR, px4_custom_mode(3), GateReason.WRONG_MODE),
    (PX4, mavlink.MAV_TYPE_QUADROTOR, 4, GateReason.WRONG_MODE),
    (APM, mavlink.MAV_TYPE_FIXED_WING, 15, GateReason.WRONG_MODE),       # no vehicle following on Plane
    (APM, mavlink.MAV_TYPE_FIXED_WING, 4, GateReason.WRONG_MODE),
    (APM, mavlink.MAV_TYPE_GROUND_ROVER, 15, GateReason.OK),
    (APM, mavlink.MAV_TYPE_GROUND_ROVER, 4, GateReason.WRONG_MODE),
    (mavlink.MAV_AUTOPILOT_GENERIC, mavlink.MAV_TYPE_QUADROTOR, 4, GateReason.NO_PROFILE),
])
def test_the_gate_decodes_modes_by_profile(autopilot, mav_type, custom_mode, reason):
    """The gate used to compare custom_mode with ArduCopter's 4 / 23 whatever the autopilot: a PX4
    in OFFBOARD never passed, a Plane in mode 4 did."""
    gate = SafetyGate(SafetyConfig())
    hb = VehicleHeartbeat(ARMED, custom_mode, 10.0, autopilot, mav_type)
    assert gate.check(GateInputs(True, True, hb, 10.0, "tracking"), 10.0).reason is reason


def test_allowed_modes_by_name_or_any():
    hb = VehicleHeartbeat(ARMED, 5, 10.0)                                  # ArduCopter LOITER
    assert SafetyGate(SafetyConfig(allowed_modes=("LOITER",))).check(GateInputs(True, True, hb, 10.0, "tracking"), 10.0).allowed
    assert SafetyGate(SafetyConfig(allowed_modes=None)).check(GateInputs(True, True, hb, 10.0, "tracking"), 10.0).allowed
    with pytest.raises(ValueError, match="allowed_modes"):
        SafetyConfig(allowed_modes="GUIDED")
    with pytest.raises(ValueError, match="autopilot"):
        SafetyConfig(autopilot="inav")
