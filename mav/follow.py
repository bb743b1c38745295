"""Follow outputs: encoding of gimbal / beacon / velocity messages, and the gate that allows them.

The controller that turns the target's image position into rates or velocities is the app's
(``companion/``); this module only encodes its outputs, bounded, and decides per tick whether
anything may be sent at all.

Outputs (pymavlink 2.4.50, MAVLink 2)
-------------------------------------
GIMBAL_MANAGER_SET_PITCHYAW (287)  from :class:`GimbalRateCommand`
    to the autopilot's gimbal manager (``autopilot_sysid/compid``, default 1/1),
    ``gimbal_device_id`` 0 (primary), ``pitch``/``yaw`` angles NaN (= ignore: rate control),
    ``pitch_rate``/``yaw_rate`` rad/s clipped to ±``max_gimbal_rate_rad_s`` (NaN = ignore that
    axis), ``flags`` ``gimbal_flags`` (0: yaw follows the vehicle).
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
NOT_ARMED          ``require_armed`` and HEARTBEAT.base_mode lacks MAV_MODE_FLAG_SAFETY_ARMED (128)
WRONG_MODE         ``allowed_modes`` given and HEARTBEAT.custom_mode not in it (ArduCopter GUIDED 4,
                   FOLLOW 23 by default)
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

log = logging.getLogger(__name__)

__all__ = [
    "GimbalRateCommand", "FollowBeacon", "VelocitySetpoint", "FollowConfig", "FollowEncoder",
    "send_as", "source_ids", "VELOCITY_ONLY_TYPE_MASK",
    "GateReason", "VehicleHeartbeat", "GateInputs", "SafetyConfig", "GateDecision", "SafetyGate",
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

    autopilot_sysid, autopilot_compid  target of setpoints and gimbal commands (1 / 1)
    beacon_sysid      sysid of the beacon (ArduPilot FOLL_SYSID); must differ from the autopilot's
    beacon_compid     component id of the beacon
    gimbal_device_id  0 = primary gimbal
    gimbal_flags      GIMBAL_MANAGER_FLAGS bits (0: yaw follows the vehicle)
    max_gimbal_rate_rad_s  |pitch_rate|, |yaw_rate| bound
    max_speed_xy_m_s  horizontal speed bound (vector norm)
    max_speed_z_m_s   vertical speed bound
    """

    autopilot_sysid: int = 1
    autopilot_compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    beacon_sysid: int = 2
    beacon_compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    gimbal_device_id: int = 0
    gimbal_flags: int = 0
    max_gimbal_rate_rad_s: float = 1.0
    max_speed_xy_m_s: float = 5.0
    max_speed_z_m_s: float = 1.0

    def __post_init__(self) -> None:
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
        c = self.config
        lim = c.max_gimbal_rate_rad_s

        def rate(name: str, v: float) -> float:
            v = float(v)
            if math.isnan(v):
                return NAN
            return min(lim, max(-lim, _need_finite(name, v)))

        def angle(name: str, v: float) -> float:
            v = float(v)
            return NAN if math.isnan(v) else _need_finite(name, v)

        return self._mav.gimbal_manager_set_pitchyaw_encode(
            c.autopilot_sysid, c.autopilot_compid, c.gimbal_flags, c.gimbal_device_id,
            angle("pitch", cmd.pitch), angle("yaw", cmd.yaw),
            rate("pitch_rate", cmd.pitch_rate), rate("yaw_rate", cmd.yaw_rate),
        )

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

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @classmethod
    def from_msg(cls, msg, now: float) -> "VehicleHeartbeat":
        return cls(int(msg.base_mode), int(msg.custom_mode), float(now))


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

    allowed_modes          tuple[int]|None  HEARTBEAT.custom_mode values allowed (ArduCopter GUIDED 4,
                                            FOLLOW 23); None = any mode
    require_armed          bool             need MAV_MODE_FLAG_SAFETY_ARMED
    heartbeat_timeout_s    float            autopilot heartbeat older than this = no heartbeat (1 Hz nominal)
    telemetry_timeout_s    float            vehicle pose older than this = stale
    """

    allowed_modes: tuple[int, ...] | None = (4, 23)
    require_armed: bool = True
    heartbeat_timeout_s: float = 3.0
    telemetry_timeout_s: float = 0.5

    def __post_init__(self) -> None:
        if self.allowed_modes is not None and not all(isinstance(m, int) and m >= 0 for m in self.allowed_modes):
            raise ValueError(f"SafetyConfig.allowed_modes must be non-negative integers or None, got {self.allowed_modes!r}")
        for name in ("heartbeat_timeout_s", "telemetry_timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"SafetyConfig.{name} must be a finite number > 0, got {v!r}")


@dataclass(frozen=True)
class GateDecision:
    allowed: bool
    reason: GateReason
    detail: str = ""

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
        if c.require_armed and not hb.armed:
            return GateDecision(False, GateReason.NOT_ARMED)
        if c.allowed_modes is not None and hb.custom_mode not in c.allowed_modes:
            return GateDecision(False, GateReason.WRONG_MODE, f"custom_mode {hb.custom_mode}, allowed {list(c.allowed_modes)}")
        if i.telemetry_time is None or not math.isfinite(i.telemetry_time) or age(i.telemetry_time) > c.telemetry_timeout_s:
            return GateDecision(False, GateReason.TELEMETRY_STALE,
                                "none" if i.telemetry_time is None else f"{age(i.telemetry_time):.2f} s old")
        if i.target_state in (None, "idle"):
            return GateDecision(False, GateReason.NO_TARGET)
        if i.target_state not in ("tracking", "coasting"):
            return GateDecision(False, GateReason.TARGET_LOST, f"target state {i.target_state}")
        return GateDecision(True, GateReason.OK)
