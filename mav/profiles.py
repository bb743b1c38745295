"""Autopilot profiles: what a HEARTBEAT's ``custom_mode`` means, where following is allowed, and
which messages move the gimbal and the vehicle — per autopilot, chosen from the HEARTBEAT.

==============  ==================================  =============================  ==================
profile         chosen when (HEARTBEAT)             vehicle following: mode → out  gimbal path
==============  ==================================  =============================  ==================
``arducopter``  autopilot ARDUPILOTMEGA (3), type   GUIDED 4 → velocity,           GIMBAL_MANAGER_
                a multirotor / helicopter           FOLLOW 23 → beacon             SET_PITCHYAW
``arduplane``   ARDUPILOTMEGA, type FIXED_WING or   none (no follow mode; GUIDED   SET_PITCHYAW
                a VTOL type (QuadPlane)             takes positions, not velocity)
``ardurover``   ARDUPILOTMEGA, GROUND_ROVER /       GUIDED 15 → velocity,          SET_PITCHYAW
                SURFACE_BOAT                        FOLLOW 6 → beacon
``px4``         autopilot PX4 (12), any type        OFFBOARD → velocity (streamed) MANAGER_CONFIGURE +
                                                    AUTO_FOLLOW_TARGET → beacon    SET_ATTITUDE
==============  ==================================  =============================  ==================

"velocity" = SET_POSITION_TARGET_LOCAL_NED velocity setpoints; "beacon" = FOLLOW_TARGET (+ the
autopilot computes its own velocity: ArduPilot's Follow mode, PX4's Follow Me). Never both: in a
beacon mode the autopilot flies to the beacon, and velocity setpoints would fight it.

Mode numbers, from the autopilots' source:

* ArduCopter ``ArduCopter/mode.h`` ``enum class Number``: STABILIZE 0, ALT_HOLD 2, AUTO 3,
  GUIDED 4, LOITER 5, RTL 6, LAND 9, POSHOLD 16, BRAKE 17, SMART_RTL 21, FOLLOW 23.
* ArduPlane ``ArduPlane/mode.h`` ``enum Number``: MANUAL 0, CIRCLE 1, STABILIZE 2, TRAINING 3,
  ACRO 4, FLY_BY_WIRE_A 5, FLY_BY_WIRE_B 6, CRUISE 7, AUTOTUNE 8, AUTO 10, RTL 11, LOITER 12,
  TAKEOFF 13, GUIDED 15, QSTABILIZE 17, QHOVER 18, QLOITER 19, QLAND 20, QRTL 21, QAUTOTUNE 22,
  QACRO 23, THERMAL 24 — ArduCopter's GUIDED 4 / FOLLOW 23 are ACRO / QACRO here.
* ArduRover ``Rover/mode.h`` ``enum class Number``: MANUAL 0, ACRO 1, STEERING 3, HOLD 4,
  LOITER 5, FOLLOW 6, SIMPLE 7, AUTO 10, RTL 11, SMART_RTL 12, GUIDED 15.
* PX4 ``src/modules/commander/px4_custom_mode.h`` ``union px4_custom_mode {struct {uint16_t
  reserved; uint8_t main_mode; uint8_t sub_mode;}; uint32_t data;}``, i.e. on a little-endian
  uint32 ``custom_mode = main_mode << 16 | sub_mode << 24``; main modes MANUAL 1, ALTCTL 2,
  POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7; AUTO sub modes READY 1, TAKEOFF 2,
  LOITER 3, MISSION 4, RTL 5, LAND 6, FOLLOW_TARGET 8, PRECLAND 9.

PX4's OFFBOARD mode needs setpoints streaming (it fails over when they stop, COM_OF_LOSS_T), also
before the switch into it: ``stream_modes`` lists such modes, and :class:`mav.follow.FollowSession`
keeps zero setpoints streaming there after following ends, until the mode changes.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from mav._pymavlink import mavlink

__all__ = ["AutopilotProfile", "PROFILES", "PROFILE_NAMES", "profile_for", "px4_custom_mode", "OUTPUTS", "GIMBAL_PATHS"]

#: what a vehicle-following mode is given
OUTPUTS = ("velocity", "beacon")
#: how the gimbal is driven: ArduPilot GIMBAL_MANAGER_SET_PITCHYAW; PX4 configure + SET_ATTITUDE
GIMBAL_PATHS = ("pitchyaw", "manager_attitude")


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """HEARTBEAT.custom_mode of a PX4 mode (px4_custom_mode.h, little-endian union)."""
    return (int(main_mode) & 0xFF) << 16 | (int(sub_mode) & 0xFF) << 24


@dataclass(frozen=True)
class AutopilotProfile:
    """One autopilot's conventions (module docstring).

    name           str                 'arducopter' | 'arduplane' | 'ardurover' | 'px4'
    modes          {custom_mode: name} decoded mode names (unknown numbers → 'MODE_<n>')
    vehicle_modes  {name: output}      modes in which vehicle following is allowed, and the output
                                       used there ('velocity' | 'beacon')
    stream_modes   frozenset[str]      modes that need setpoints streaming (PX4 OFFBOARD)
    gimbal         str                 'pitchyaw' | 'manager_attitude' (GIMBAL_PATHS)
    """

    name: str
    modes: Mapping[int, str]
    vehicle_modes: Mapping[str, str]
    stream_modes: frozenset[str] = field(default_factory=frozenset)
    gimbal: str = "pitchyaw"

    def __post_init__(self) -> None:
        if self.gimbal not in GIMBAL_PATHS:
            raise ValueError(f"AutopilotProfile {self.name}: gimbal must be one of {GIMBAL_PATHS}, got {self.gimbal!r}")
        for mode, out in self.vehicle_modes.items():
            if out not in OUTPUTS or mode not in self.modes.values():
                raise ValueError(f"AutopilotProfile {self.name}: vehicle mode {mode!r} -> {out!r} is not a known mode / output")

    def mode_name(self, custom_mode: int) -> str:
        return self.modes.get(int(custom_mode), f"MODE_{int(custom_mode)}")

    def output_in(self, custom_mode: int) -> str | None:
        """'velocity' / 'beacon' when vehicle following is allowed in this mode, else None."""
        return self.vehicle_modes.get(self.mode_name(custom_mode))

    def needs_stream(self, custom_mode: int) -> bool:
        return self.mode_name(custom_mode) in self.stream_modes


_PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
_PX4_AUTO = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW_TARGET", 9: "PRECLAND"}
_PX4_MODES = {px4_custom_mode(m): n for m, n in _PX4_MAIN.items()}
_PX4_MODES.update({px4_custom_mode(4, s): f"AUTO_{n}" for s, n in _PX4_AUTO.items()})

PROFILES: dict[str, AutopilotProfile] = {
    "arducopter": AutopilotProfile(
        "arducopter",
        {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 7: "CIRCLE",
         9: "LAND", 16: "POSHOLD", 17: "BRAKE", 21: "SMART_RTL", 23: "FOLLOW"},
        {"GUIDED": "velocity", "FOLLOW": "beacon"}),
    "arduplane": AutopilotProfile(
        "arduplane",
        {0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 3: "TRAINING", 4: "ACRO", 5: "FLY_BY_WIRE_A", 6: "FLY_BY_WIRE_B",
         7: "CRUISE", 8: "AUTOTUNE", 10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF", 15: "GUIDED", 17: "QSTABILIZE",
         18: "QHOVER", 19: "QLOITER", 20: "QLAND", 21: "QRTL", 22: "QAUTOTUNE", 23: "QACRO", 24: "THERMAL"},
        {}),
    "ardurover": AutopilotProfile(
        "ardurover",
        {0: "MANUAL", 1: "ACRO", 3: "STEERING", 4: "HOLD", 5: "LOITER", 6: "FOLLOW", 7: "SIMPLE", 10: "AUTO",
         11: "RTL", 12: "SMART_RTL", 15: "GUIDED"},
        {"GUIDED": "velocity", "FOLLOW": "beacon"}),
    "px4": AutopilotProfile(
        "px4", _PX4_MODES, {"OFFBOARD": "velocity", "AUTO_FOLLOW_TARGET": "beacon"},
        stream_modes=frozenset({"OFFBOARD"}), gimbal="manager_attitude"),
}
#: valid values of the ``follow.autopilot`` option ('auto' = from the HEARTBEAT)
PROFILE_NAMES = ("auto", *PROFILES)

_PLANE_TYPES = {mavlink.MAV_TYPE_FIXED_WING} | {
    getattr(mavlink, n) for n in dir(mavlink) if n.startswith("MAV_TYPE_VTOL_") and isinstance(getattr(mavlink, n), int)}
_ROVER_TYPES = {mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_TYPE_SURFACE_BOAT}


def profile_for(autopilot: int, mav_type: int, forced: str = "auto") -> AutopilotProfile | None:
    """The profile of a HEARTBEAT's (autopilot, type); ``forced`` a PROFILES name overrides it.

    None for an autopilot this project does not know (following is then never allowed)."""
    if forced != "auto":
        if forced not in PROFILES:
            raise ValueError(f"autopilot profile {forced!r} is not one of {', '.join(PROFILE_NAMES)}")
        return PROFILES[forced]
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return PROFILES["px4"]
    if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        if mav_type in _PLANE_TYPES:
            return PROFILES["arduplane"]
        if mav_type in _ROVER_TYPES:
            return PROFILES["ardurover"]
        return PROFILES["arducopter"]
    return None
