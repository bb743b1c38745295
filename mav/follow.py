"""Follow outputs: encoding of gimbal / beacon / velocity messages, and the gate that allows them.

The controller that turns the target's image position into rates or velocities is the app's
(``companion/``); this module only encodes its outputs, bounded, and decides per tick whether
anything may be sent at all.

Outputs (pymavlink 2.4.50, MAVLink 2)
-------------------------------------
GIMBAL_MANAGER_SET_PITCHYAW (287)  from :class:`GimbalRateCommand` — ArduPilot's gimbal path
    to the autopilot's gimbal manager (``autopilot_sysid/compid``, default 1/1),
    ``gimbal_device_id`` 0 (primary), ``pitch``/``yaw`` angles NaN (= ignore: rate control),
    ``pitch_rate``/``yaw_rate`` rad/s clipped to ±``max_gimbal_rate_rad_s`` (NaN = ignore that
    axis), ``flags`` ``gimbal_flags`` (0: yaw follows the vehicle).
MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE (1001) + GIMBAL_MANAGER_SET_ATTITUDE (282) — PX4's gimbal path
    PX4 has no handler for SET_PITCHYAW, and InputMavlinkGimbalV2::_process_set_attitude obeys
    SET_ATTITUDE only from ``sysid/compid_primary_control``, which _process_command sets from
    DO_GIMBAL_MANAGER_CONFIGURE param1/param2 (0..255 = that id, -1 unchanged, -2 the autopilot
    itself, -3 release if in control). So the session first sends CONFIGURE(param1 our sysid,
    param2 our compid, param3/4 -1, param7 gimbal_device_id), then SET_ATTITUDE with ``q`` all NaN
    (no attitude) and ``angular_velocity_x`` NaN, ``_y`` = pitch rate, ``_z`` = yaw rate; on stop
    it releases control with CONFIGURE(-3, -3).
FOLLOW_TARGET (144) and GLOBAL_POSITION_INT (33)  from :class:`FollowBeacon`
    ArduPilot's Follow mode reads either from the system named by FOLL_SYSID and **drops
    messages whose sysid equals its own**, so the beacon goes out under ``beacon_sysid``
    (default 2) — pack it with :meth:`FollowEncoder.beacon_mav` or send it with
    :func:`send_as`. FOLLOW_TARGET: ``est_capabilities`` POS (1) | VEL (2) when the velocity is
    known, lat/lon degE7, ``alt`` m AMSL, vel NED m/s (0 when unknown), acc 0, attitude_q
    (1, 0, 0, 0), ``timestamp`` ms. GLOBAL_POSITION_INT: alt mm AMSL, relative_alt mm, vx/vy/vz
    cm/s, hdg cdeg (UINT16_MAX unknown).
SET_POSITION_TARGET_LOCAL_NED (84)  from :class:`VelocitySetpoint`
    guided-mode velocity only: ``type_mask`` 0x0DC7 (ignore position, acceleration, yaw, yaw
    rate), ``coordinate_frame`` MAV_FRAME_LOCAL_NED, to the autopilot. The horizontal speed is
    scaled down to ``max_speed_xy_m_s`` (direction kept), the vertical one clipped to
    ``max_speed_z_m_s``. ArduCopter stops after GUID_TIMEOUT (3 s) without setpoints; PX4
    offboard wants > 2 Hz.

Non-finite velocities / positions raise ``ValueError``: a NaN must never reach the vehicle.

Stopping what was started
-------------------------
:class:`FollowSession` is the one object that sends these messages, so it is the one place that
knows what was started. ArduPilot keeps a MAVLink gimbal rate target until it is replaced and flies
the last guided velocity for GUID_TIMEOUT (3 s), so when following ends for any reason (STOP,
release, target lost, gate closed, link or telemetry stale, the gimbal taken by a ground station,
shutdown) :meth:`FollowSession.stop` sends at once a zero-rate gimbal command (if rates were sent)
and a zero-velocity setpoint (if vehicle following ran), logs the reason and sends STATUSTEXT
"follow stopped: <reason>". After it nothing non-zero is sent until following starts again. Where
the autopilot needs a stream (PX4 OFFBOARD fails over without setpoints), :meth:`FollowSession.tick`
keeps the zero setpoint streaming at ``stream_hz`` until the vehicle leaves that mode. When a ground
station took the gimbal, no zero rate is sent: it would override the operator's command.

Safety gate
-----------
:class:`SafetyGate` ``check(inputs, now) -> GateDecision(allowed, reason, detail)``: everything
must hold, checked in this order (the first failure is the reason):

=================  ==============================================================================
reason             fails when
=================  ==============================================================================
DISABLED           follow not explicitly enabled by the operator
LINK_DOWN          the MAVLink link reports no traffic
NO_HEARTBEAT       no autopilot HEARTBEAT yet, or the last one older than ``heartbeat_timeout_s``
NO_PROFILE         the HEARTBEAT's autopilot is neither ArduPilot nor PX4 (``mav.profiles``)
NOT_ARMED          ``require_armed`` and HEARTBEAT.base_mode lacks MAV_MODE_FLAG_SAFETY_ARMED (128)
WRONG_MODE         the mode (decoded by the autopilot's profile) is not allowed: ``allowed_modes``
                   "profile" = the profile's vehicle-following modes (ArduCopter GUIDED / FOLLOW,
                   Rover GUIDED / FOLLOW, PX4 OFFBOARD / AUTO_FOLLOW_TARGET, none on ArduPlane),
                   None = any mode (gimbal following), or a tuple of mode names / custom_mode numbers
TELEMETRY_STALE    no vehicle pose yet, or the last one older than ``telemetry_timeout_s``
NO_TARGET          nothing selected (target state None or 'idle')
TARGET_LOST        the target is lost while still selected (state 'error': past its coast timeout,
                   companion/target.py owns the timers; 'tracking' and 'coasting' pass)
=================  ==============================================================================

Ages are measured on the run's clock (``now``); a time in the future (clock reset) counts as age 0.
"""
from __future__ import annotations

import contextlib
import enum
import logging
import math
from dataclasses import dataclass

from mav._pymavlink import mavlink
from mav.profiles import PROFILE_NAMES, AutopilotProfile, profile_for

log = logging.getLogger(__name__)

__all__ = [
    "GimbalRateCommand", "FollowBeacon", "VelocitySetpoint", "FollowConfig", "FollowEncoder",
    "send_as", "source_ids", "VELOCITY_ONLY_TYPE_MASK",
    "GateReason", "VehicleHeartbeat", "GateInputs", "SafetyConfig", "GateDecision", "SafetyGate",
    "FollowSession", "gimbal_takeover", "STOP_REASONS",
]

NAN = float("nan")

#: SET_POSITION_TARGET_LOCAL_NED type_mask: use vx, vy, vz only
VELOCITY_ONLY_TYPE_MASK = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
assert VELOCITY_ONLY_TYPE_MASK == 0x0DC7

_FT_POS = 1   # FOLLOW_TARGET.est_capabilities bits (common.xml: 0 pos, 1 vel, 2 accel, 3 att + rates)
_FT_VEL = 2


def _need_finite(name: str, v: float) -> float:
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return v


@dataclass(frozen=True)
class GimbalRateCommand:
    """Gimbal rates (rad/s; NaN = leave that axis alone); angles NaN = rate control only."""

    pitch_rate: float
    yaw_rate: float
    pitch: float = NAN
    yaw: float = NAN


@dataclass(frozen=True)
class FollowBeacon:
    """Where the target is, for the autopilot's Follow mode.

    lat_deg, lon_deg  WGS84 degrees;  alt_amsl_m  m AMSL;  alt_rel_m  m above home (NaN = unknown)
    vel_ned  (3,) m/s (NaN = unknown);  hdg_rad  course over ground, NED (NaN = unknown)
    time_boot_ms  our own ms clock for the message timestamps
    """

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_rel_m: float = NAN
    vel_ned: tuple[float, float, float] = (NAN, NAN, NAN)
    hdg_rad: float = NAN
    time_boot_ms: int = 0


@dataclass(frozen=True)
class VelocitySetpoint:
    """Guided-mode velocity, local NED (m/s)."""

    vn: float
    ve: float
    vd: float
    time_boot_ms: int = 0


@dataclass(frozen=True)
class FollowConfig:
    """Follow output settings.

    sysid, compid     the companion's own ids (the sender of gimbal and setpoint messages): PX4's
                      gimbal manager is configured to take rates from them
    autopilot_sysid, autopilot_compid  target of setpoints and gimbal commands (1 / 1)
    beacon_sysid      sysid of the beacon (ArduPilot FOLL_SYSID); must differ from the autopilot's
    beacon_compid     component id of the beacon
    gimbal_device_id  0 = primary gimbal
    gimbal_flags      GIMBAL_MANAGER_FLAGS bits (0: yaw follows the vehicle)
    max_gimbal_rate_rad_s  |pitch_rate|, |yaw_rate| bound
    max_speed_xy_m_s  horizontal speed bound (vector norm)
    max_speed_z_m_s   vertical speed bound
    stream_hz         zero setpoints after a stop, in a mode that needs a stream (PX4 OFFBOARD ≥ 2 Hz)
    """

    sysid: int = 1
    compid: int = mavlink.MAV_COMP_ID_CAMERA
    autopilot_sysid: int = 1
    autopilot_compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    beacon_sysid: int = 2
    beacon_compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    gimbal_device_id: int = 0
    gimbal_flags: int = 0
    max_gimbal_rate_rad_s: float = 1.0
    max_speed_xy_m_s: float = 5.0
    max_speed_z_m_s: float = 1.0
    stream_hz: float = 10.0

    def __post_init__(self) -> None:
        if not (isinstance(self.stream_hz, (int, float)) and math.isfinite(self.stream_hz) and 2.0 <= self.stream_hz <= 50.0):
            raise ValueError(f"FollowConfig.stream_hz must be 2..50 Hz (PX4 OFFBOARD needs > 2 Hz), got {self.stream_hz!r}")
        for name in ("sysid", "compid"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 1 <= v <= 255):
                raise ValueError(f"FollowConfig.{name} must be 1..255, got {v!r}")
        for name in ("autopilot_sysid", "beacon_sysid"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 1 <= v <= 255):
                raise ValueError(f"FollowConfig.{name} must be 1..255, got {v!r}")
        for name in ("autopilot_compid", "beacon_compid", "gimbal_device_id"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 0 <= v <= 255):
                raise ValueError(f"FollowConfig.{name} must be 0..255, got {v!r}")
        if self.beacon_sysid == self.autopilot_sysid:
            raise ValueError(
                f"FollowConfig.beacon_sysid ({self.beacon_sysid}) equals the autopilot's sysid: ArduPilot drops "
                "follow messages from its own sysid; use another one and set FOLL_SYSID to it"
            )
        for name in ("max_gimbal_rate_rad_s", "max_speed_xy_m_s", "max_speed_z_m_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"FollowConfig.{name} must be a finite number >= 0, got {v!r}")


class FollowEncoder:
    """Builds the follow messages (module docstring), bounded by :class:`FollowConfig`."""

    def __init__(self, config: FollowConfig = FollowConfig()) -> None:
        self.config = config
        #: encoder whose source ids are the beacon's (pack beacon messages with it)
        self.beacon_mav = mavlink.MAVLink(None, srcSystem=config.beacon_sysid, srcComponent=config.beacon_compid)
        self._mav = mavlink.MAVLink(None)

    def gimbal(self, cmd: GimbalRateCommand):
        """GIMBAL_MANAGER_SET_PITCHYAW (ArduPilot)."""
        c = self.config

        def angle(name: str, v: float) -> float:
            v = float(v)
            return NAN if math.isnan(v) else _need_finite(name, v)

        return self._mav.gimbal_manager_set_pitchyaw_encode(
            c.autopilot_sysid, c.autopilot_compid, c.gimbal_flags, c.gimbal_device_id,
            angle("pitch", cmd.pitch), angle("yaw", cmd.yaw), *self._rates(cmd),
        )

    def gimbal_attitude_rates(self, cmd: GimbalRateCommand):
        """GIMBAL_MANAGER_SET_ATTITUDE (PX4): q all NaN, rates in angular_velocity_y (pitch) / _z (yaw)."""
        c = self.config
        pitch_rate, yaw_rate = self._rates(cmd)
        return self._mav.gimbal_manager_set_attitude_encode(
            c.autopilot_sysid, c.autopilot_compid, c.gimbal_flags, c.gimbal_device_id,
            [NAN, NAN, NAN, NAN], NAN, pitch_rate, yaw_rate,
        )

    def gimbal_configure(self, take: bool = True):
        """MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: primary control to our ids (take) or released (-3)."""
        c = self.config
        sysid, compid = (c.sysid, c.compid) if take else (-3, -3)
        return self._mav.command_long_encode(
            c.autopilot_sysid, c.autopilot_compid, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 0,
            float(sysid), float(compid), -1.0, -1.0, 0.0, 0.0, float(c.gimbal_device_id),
        )

    def _rates(self, cmd: GimbalRateCommand) -> tuple[float, float]:
        lim = self.config.max_gimbal_rate_rad_s

        def rate(name: str, v: float) -> float:
            v = float(v)
            return NAN if math.isnan(v) else min(lim, max(-lim, _need_finite(name, v)))

        return rate("pitch_rate", cmd.pitch_rate), rate("yaw_rate", cmd.yaw_rate)

    def follow_target(self, b: FollowBeacon):
        lat, lon, alt = self._position(b)
        vel = [float(v) for v in b.vel_ned]
        has_vel = all(math.isfinite(v) for v in vel)
        return self.beacon_mav.follow_target_encode(
            int(b.time_boot_ms) & 0xFFFFFFFFFFFFFFFF,
            _FT_POS | (_FT_VEL if has_vel else 0),
            lat, lon, alt,
            vel if has_vel else [0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [NAN, NAN, NAN],
            0,
        )

    def global_position_int(self, b: FollowBeacon):
        lat, lon, alt = self._position(b)
        rel = float(b.alt_rel_m)
        vel = [float(v) for v in b.vel_ned]

        def cms(v: float) -> int:
            return int(round(max(-327.67, min(327.67, v)) * 100)) if math.isfinite(v) else 0

        hdg = float(b.hdg_rad)
        hdg_cdeg = int(round(math.degrees(hdg) % 360.0 * 100)) % 36000 if math.isfinite(hdg) else 65535
        return self.beacon_mav.global_position_int_encode(
            int(b.time_boot_ms) & 0xFFFFFFFF, lat, lon, int(round(alt * 1000)),
            int(round(rel * 1000)) if math.isfinite(rel) else 0,
            cms(vel[0]), cms(vel[1]), cms(vel[2]), hdg_cdeg,
        )

    def velocity(self, sp: VelocitySetpoint):
        c = self.config
        vn, ve, vd = _need_finite("vn", sp.vn), _need_finite("ve", sp.ve), _need_finite("vd", sp.vd)
        speed = math.hypot(vn, ve)
        if speed > c.max_speed_xy_m_s:
            k = c.max_speed_xy_m_s / speed
            vn, ve = vn * k, ve * k
        vd = min(c.max_speed_z_m_s, max(-c.max_speed_z_m_s, vd))
        return self._mav.set_position_target_local_ned_encode(
            int(sp.time_boot_ms) & 0xFFFFFFFF, c.autopilot_sysid, c.autopilot_compid,
            mavlink.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY_TYPE_MASK,
            0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, 0.0, 0.0,
        )

    @staticmethod
    def _position(b: FollowBeacon) -> tuple[int, int, float]:
        lat, lon = _need_finite("lat_deg", b.lat_deg), _need_finite("lon_deg", b.lon_deg)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise ValueError(f"beacon position ({lat}, {lon}) is not a WGS84 latitude/longitude")
        return int(round(lat * 1e7)), int(round(lon * 1e7)), _need_finite("alt_amsl_m", b.alt_amsl_m)


@contextlib.contextmanager
def source_ids(mav, sysid: int, compid: int):
    """Temporarily pack with other source ids on an encoder (``link.mav``), restoring them after.

    pymavlink packs at send time with the encoder's ``srcSystem``/``srcComponent``; this is how a
    beacon under its own sysid shares the companion's link (and its signing). The sequence
    number is shared with the companion's stream. Not thread-safe: send from one thread.
    """
    old = (mav.srcSystem, mav.srcComponent)
    mav.srcSystem, mav.srcComponent = int(sysid), int(compid)
    try:
        yield mav
    finally:
        mav.srcSystem, mav.srcComponent = old


def send_as(link, msg, sysid: int, compid: int) -> bool:
    """Send ``msg`` on a :class:`mav.connection.MavLink` as (sysid, compid); False if not sent."""
    mav = link.mav
    if mav is None:
        return False
    with source_ids(mav, sysid, compid):
        return link.send(msg)


# -- safety gate ---------------------------------------------------------------------------------
class GateReason(enum.Enum):
    OK = "following"
    DISABLED = "follow not enabled"
    LINK_DOWN = "MAVLink link down"
    NO_HEARTBEAT = "no autopilot heartbeat"
    NO_PROFILE = "autopilot not supported"
    NOT_ARMED = "vehicle not armed"
    WRONG_MODE = "vehicle not in a follow mode"
    TELEMETRY_STALE = "vehicle telemetry stale"
    NO_TARGET = "no target selected"
    TARGET_LOST = "target lost"


@dataclass(frozen=True)
class VehicleHeartbeat:
    """What the gate needs from the autopilot's HEARTBEAT, and when (run clock) it arrived."""

    base_mode: int
    custom_mode: int
    time: float
    autopilot: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    mav_type: int = mavlink.MAV_TYPE_QUADROTOR

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @classmethod
    def from_msg(cls, msg, now: float) -> "VehicleHeartbeat":
        return cls(int(msg.base_mode), int(msg.custom_mode), float(now), int(msg.autopilot), int(msg.type))


@dataclass(frozen=True)
class GateInputs:
    """One tick's facts. Times on the run clock (s); None = never.

    follow_enabled     operator switched following on
    link_ok            the link has traffic (``MavLink.link_ok``)
    heartbeat          the autopilot's last HEARTBEAT (filter by its sysid/compid before)
    telemetry_time     time of the last vehicle pose used for control
    target_state       the selected target's state: 'tracking' | 'coasting' | 'error' | 'idle'
                       (None = nothing selected), from companion.target.Target
    """

    follow_enabled: bool
    link_ok: bool
    heartbeat: VehicleHeartbeat | None
    telemetry_time: float | None
    target_state: str | None


@dataclass(frozen=True)
class SafetyConfig:
    """Gate settings.

    allowed_modes          "profile" | None | tuple  "profile": the autopilot profile's vehicle-following
                                            modes; None: any mode; a tuple of mode names (as the
                                            profile decodes them, e.g. "GUIDED") or custom_mode numbers
    autopilot              str              profile: "auto" (from the HEARTBEAT) or a mav.profiles name
    require_armed          bool             need MAV_MODE_FLAG_SAFETY_ARMED
    heartbeat_timeout_s    float            autopilot heartbeat older than this = no heartbeat (1 Hz nominal)
    telemetry_timeout_s    float            vehicle pose older than this = stale
    """

    allowed_modes: tuple[int | str, ...] | str | None = "profile"
    autopilot: str = "auto"
    require_armed: bool = True
    heartbeat_timeout_s: float = 3.0
    telemetry_timeout_s: float = 0.5

    def __post_init__(self) -> None:
        ok = self.allowed_modes is None or self.allowed_modes == "profile" or (
            isinstance(self.allowed_modes, tuple)
            and all((isinstance(m, int) and m >= 0) or (isinstance(m, str) and m) for m in self.allowed_modes))
        if not ok:
            raise ValueError(f"SafetyConfig.allowed_modes must be 'profile', None or mode names / numbers, got {self.allowed_modes!r}")
        if self.autopilot not in PROFILE_NAMES:
            raise ValueError(f"SafetyConfig.autopilot must be one of {', '.join(PROFILE_NAMES)}, got {self.autopilot!r}")
        for name in ("heartbeat_timeout_s", "telemetry_timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"SafetyConfig.{name} must be a finite number > 0, got {v!r}")


@dataclass(frozen=True)
class GateDecision:
    """``output`` 'velocity' / 'beacon' in a vehicle-following mode of the profile (None otherwise)."""

    allowed: bool
    reason: GateReason
    detail: str = ""
    profile: AutopilotProfile | None = None
    output: str | None = None

    def __str__(self) -> str:
        return self.reason.value + (f" ({self.detail})" if self.detail else "")


class SafetyGate:
    """Per-tick permission to send follow outputs (module docstring for the rules).

    ``check`` logs each change of decision once (INFO when following starts, WARNING when it stops,
    with the reason); ``last`` is the latest decision.
    """

    def __init__(self, config: SafetyConfig = SafetyConfig()) -> None:
        self.config = config
        self.last: GateDecision | None = None

    def check(self, inputs: GateInputs, now: float) -> GateDecision:
        d = self._decide(inputs, now)
        if self.last is None or d.reason != self.last.reason:
            if d.allowed:
                log.info("follow: enabled — sending outputs")
            elif self.last is not None and self.last.allowed:
                log.warning("follow: stopped — %s", d)
            else:
                log.info("follow: not sending — %s", d)
        self.last = d
        return d

    def _decide(self, i: GateInputs, now: float) -> GateDecision:
        c = self.config

        def age(t: float) -> float:
            return max(0.0, now - t)

        if not i.follow_enabled:
            return GateDecision(False, GateReason.DISABLED)
        if not i.link_ok:
            return GateDecision(False, GateReason.LINK_DOWN)
        hb = i.heartbeat
        if hb is None:
            return GateDecision(False, GateReason.NO_HEARTBEAT, "none received")
        if not math.isfinite(hb.time) or age(hb.time) > c.heartbeat_timeout_s:
            return GateDecision(False, GateReason.NO_HEARTBEAT, f"last {age(hb.time):.1f} s ago")
        profile = profile_for(hb.autopilot, hb.mav_type, c.autopilot)
        if profile is None:
            return GateDecision(False, GateReason.NO_PROFILE, f"HEARTBEAT autopilot {hb.autopilot}")
        if c.require_armed and not hb.armed:
            return GateDecision(False, GateReason.NOT_ARMED, profile=profile)
        mode = profile.mode_name(hb.custom_mode)
        output = profile.output_in(hb.custom_mode)
        if c.allowed_modes == "profile":
            allowed_modes = tuple(profile.vehicle_modes)
        else:
            allowed_modes = c.allowed_modes
        if allowed_modes is not None and mode not in allowed_modes and hb.custom_mode not in allowed_modes:
            return GateDecision(False, GateReason.WRONG_MODE, f"{profile.name} {mode}, allowed {list(allowed_modes)}", profile)
        if i.telemetry_time is None or not math.isfinite(i.telemetry_time) or age(i.telemetry_time) > c.telemetry_timeout_s:
            return GateDecision(False, GateReason.TELEMETRY_STALE,
                                "none" if i.telemetry_time is None else f"{age(i.telemetry_time):.2f} s old", profile)
        if i.target_state in (None, "idle"):
            return GateDecision(False, GateReason.NO_TARGET, profile=profile)
        if i.target_state not in ("tracking", "coasting"):
            return GateDecision(False, GateReason.TARGET_LOST, f"target state {i.target_state}", profile)
        return GateDecision(True, GateReason.OK, profile=profile, output=output)


# -- the one sender of follow commands -----------------------------------------------------------
_GIMBAL_COMMANDS = {
    mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, mavlink.MAV_CMD_DO_MOUNT_CONTROL,
    mavlink.MAV_CMD_DO_SET_ROI, mavlink.MAV_CMD_DO_SET_ROI_LOCATION, mavlink.MAV_CMD_DO_SET_ROI_NONE,
    mavlink.MAV_CMD_DO_SET_ROI_SYSID, mavlink.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET,
}
_GIMBAL_MESSAGES = ("GIMBAL_MANAGER_SET_PITCHYAW", "GIMBAL_MANAGER_SET_ATTITUDE", "GIMBAL_MANAGER_SET_MANUAL_CONTROL")


def gimbal_takeover(msg, own: tuple[int, int], autopilot: tuple[int, int]) -> str | None:
    """Who took the gimbal ("SYSID/COMPID"), if ``msg`` shows another controller commanding it; else None.

    A manual gimbal / ROI command from anyone but us (GIMBAL_MANAGER_SET_* messages, the
    DO_GIMBAL_MANAGER_PITCHYAW / DO_MOUNT_CONTROL / DO_SET_ROI* commands), or a
    GIMBAL_MANAGER_STATUS from the autopilot whose primary control is someone else (ArduPilot and
    PX4 report there who last took the gimbal).
    """
    mtype = msg.get_type()
    src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
    who = None
    if src == tuple(own):
        return None
    if mtype in _GIMBAL_MESSAGES or (mtype in ("COMMAND_LONG", "COMMAND_INT") and int(msg.command) in _GIMBAL_COMMANDS):
        who = src
    elif mtype == "GIMBAL_MANAGER_STATUS" and src == tuple(autopilot):
        primary = (int(msg.primary_control_sysid), int(msg.primary_control_compid))
        if primary != (0, 0) and primary != tuple(own):
            who = primary
    if who is None:
        return None
    log.info("gimbal: %s from %d/%d: %d/%d controls the gimbal", mtype, *src, *who)
    return f"{who[0]}/{who[1]}"


#: GateReason -> the reason in "follow stopped: <reason>" (STATUSTEXT text, ≤ 50 bytes)
STOP_REASONS = {
    GateReason.DISABLED: "follow disabled", GateReason.LINK_DOWN: "link stale",
    GateReason.NO_HEARTBEAT: "autopilot heartbeat lost", GateReason.NO_PROFILE: "autopilot not supported",
    GateReason.NOT_ARMED: "vehicle disarmed", GateReason.WRONG_MODE: "mode changed",
    GateReason.TELEMETRY_STALE: "telemetry stale", GateReason.NO_TARGET: "selection released",
    GateReason.TARGET_LOST: "target lost",
}


class FollowSession:
    """Sends every follow command, remembers what was started, and stops it (module docstring).

    ``send(msg, as_ids)`` puts a message on the link (``as_ids`` = (sysid, compid) to send under,
    the beacon's; None = the companion's own ids); ``statustext(severity, text)`` reaches the
    operator. The profile decides the gimbal path and whether a stopped mode needs a stream.
    """

    def __init__(self, encoder: FollowEncoder, send, statustext=None) -> None:
        self.encoder = encoder
        self.config = encoder.config
        self._send = send
        self._statustext = statustext or (lambda severity, text: None)
        self.profile: AutopilotProfile | None = None
        self.gimbal_started = False       # non-zero rates were sent since the last stop
        self.vehicle_started = False      # a beacon or velocity setpoint was sent since the last stop
        self._gimbal_configured = False   # PX4: primary control is ours
        self._stream_mode: str | None = None    # streaming zero setpoints while the vehicle is in this mode
        self._last_stream = -math.inf
        self._holding = False
        self.stops: list[tuple[float, str]] = []

    @property
    def active(self) -> bool:
        return self.gimbal_started or self.vehicle_started

    # -- commands ---------------------------------------------------------------------------------
    def gimbal(self, cmd: GimbalRateCommand, now: float) -> None:
        if self.profile is not None and self.profile.gimbal == "manager_attitude":
            if not self._gimbal_configured:
                self._send(self.encoder.gimbal_configure(True), None)
                self._gimbal_configured = True
            self._send(self.encoder.gimbal_attitude_rates(cmd), None)
        else:
            self._send(self.encoder.gimbal(cmd), None)
        moving = any(math.isfinite(v) and v != 0.0 for v in (cmd.pitch_rate, cmd.yaw_rate))
        self._starting(now, gimbal=moving)

    def beacon(self, b: FollowBeacon, now: float) -> None:
        c = self.config
        self._send(self.encoder.follow_target(b), (c.beacon_sysid, c.beacon_compid))
        self._starting(now, vehicle=True)

    def velocity(self, sp: VelocitySetpoint, now: float) -> None:
        self._send(self.encoder.velocity(sp), None)
        self._stream_mode = None
        self._starting(now, vehicle=True)

    def hold(self, now: float, time_boot_ms: int = 0) -> None:
        """Zero rates / zero velocity for what is running, once, without ending following: no motor
        command from a stale pose. The next command resumes; a stop still ends it (and says so)."""
        if self._holding or not self.active:
            return
        self._holding = True
        if self.gimbal_started:
            self._zero_gimbal()
        if self.vehicle_started:
            self._send(self.encoder.velocity(VelocitySetpoint(0.0, 0.0, 0.0, time_boot_ms)), None)
        log.info("follow: holding (stale pose)")

    def _starting(self, now: float, gimbal: bool = False, vehicle: bool = False) -> None:
        self._holding = False
        if not self.active and (gimbal or vehicle):
            log.info("follow: started (%s)", "gimbal" if gimbal else "vehicle")
        self.gimbal_started |= gimbal
        self.vehicle_started |= vehicle

    def _zero_gimbal(self) -> None:
        zero = GimbalRateCommand(0.0, 0.0)
        if self.profile is not None and self.profile.gimbal == "manager_attitude":
            self._send(self.encoder.gimbal_attitude_rates(zero), None)
        else:
            self._send(self.encoder.gimbal(zero), None)

    # -- ending -----------------------------------------------------------------------------------
    def apply(self, decision: GateDecision, now: float, heartbeat: VehicleHeartbeat | None, time_boot_ms: int = 0) -> bool:
        """One control step's gate decision: True = send commands now; False = following is not
        allowed, so what was started is stopped (reason :data:`STOP_REASONS`) and streams kept."""
        if decision.profile is not None:
            self.profile = decision.profile
        if decision.allowed:
            return True
        self.stop(STOP_REASONS.get(decision.reason, decision.reason.value), now, heartbeat, time_boot_ms)
        self.tick(now, heartbeat, time_boot_ms)
        return False

    def stop(self, reason: str, now: float, heartbeat: VehicleHeartbeat | None = None, time_boot_ms: int = 0,
             gimbal_taken: bool = False) -> bool:
        """End following: zero what was started, log, STATUSTEXT. False (nothing sent) when idle."""
        if not self.active and not self._gimbal_configured:
            return False
        if self.gimbal_started and not gimbal_taken:
            self._zero_gimbal()
        if self._gimbal_configured and not gimbal_taken:
            self._send(self.encoder.gimbal_configure(False), None)      # PX4: release primary control
        if self.vehicle_started:
            self._send(self.encoder.velocity(VelocitySetpoint(0.0, 0.0, 0.0, time_boot_ms)), None)
            if heartbeat is not None and self.profile is not None and self.profile.needs_stream(heartbeat.custom_mode):
                self._stream_mode = self.profile.mode_name(heartbeat.custom_mode)
                self._last_stream = now
        was = ("gimbal " if self.gimbal_started else "") + ("vehicle" if self.vehicle_started else "")
        self.gimbal_started = self.vehicle_started = self._gimbal_configured = self._holding = False
        self.stops.append((now, reason))
        log.warning("follow stopped (%s): %s", was.strip() or "gimbal control", reason)
        self._statustext(mavlink.MAV_SEVERITY_WARNING, f"follow stopped: {reason}")
        return True

    def tick(self, now: float, heartbeat: VehicleHeartbeat | None, time_boot_ms: int = 0) -> None:
        """After a stop in a streaming mode: a zero setpoint every 1/stream_hz until the mode changes."""
        if self._stream_mode is None or self.active:
            return
        mode = None if heartbeat is None or self.profile is None else self.profile.mode_name(heartbeat.custom_mode)
        if mode != self._stream_mode:
            log.info("follow: vehicle left %s; zero setpoints no longer streamed", self._stream_mode)
            self._stream_mode = None
            return
        if now - self._last_stream >= 1.0 / self.config.stream_hz or now < self._last_stream:
            self._last_stream = now
            self._send(self.encoder.velocity(VelocitySetpoint(0.0, 0.0, 0.0, time_boot_ms)), None)

    @property
    def streaming(self) -> bool:
        return self._stream_mode is not None
