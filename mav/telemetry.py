"""Telemetry store: timed vehicle and gimbal poses from MAVLink, queried at any UNIX time.

Data flow (DESIGN.md §1b): MAVLink messages → :meth:`TelemetryStore.handle` → ring buffers in
UNIX time → :meth:`TelemetryStore.pose_at` ``(t)`` → :class:`dmtrack.geometry.poses.CameraPose`.

Messages used (others are counted and ignored):

=================================  =========================  =======================================
message                            from                       stored
=================================  =========================  =======================================
ATTITUDE (30)                      autopilot (default 1/1)    q = euler_to_quat(roll, pitch, yaw)
ATTITUDE_QUATERNION (31)           autopilot                  q1..q4 (w, x, y, z)
LOCAL_POSITION_NED (32)            autopilot                  x, y, z (m, NED)
GLOBAL_POSITION_INT (33)           autopilot                  lat, lon (degE7), alt, relative_alt (mm)
GIMBAL_DEVICE_ATTITUDE_STATUS 285  gimbal (default 1/154)     q (w, x, y, z), flags (64 earth, 32 vehicle)
HEARTBEAT (0)                      autopilot                  armed (base_mode & 128), mode name
SYSTEM_TIME (2), TIMESYNC (111)    autopilot                  boot → UNIX mapping (mav.timesync)
=================================  =========================  =======================================

Times: each sample's own ``time_boot_ms`` mapped to UNIX by the sender's
:class:`mav.timesync.AutopilotClock` (never the receive stamp, which carries transport jitter).
Samples that arrive before a mapping exists wait in a bounded queue and are placed once it does.

Series are ring buffers of ``capacity`` samples (numpy, bounded memory). A sample is dropped and
counted (``store.dropped[reason]``, with a logged message naming the message, the field and the
value) when it is NaN/inf, a zero quaternion, out of order (earlier than the newest sample of its
series), or a duplicate time.

Queries (:meth:`TelemetryStore.query`): attitude by slerp between the bracketing samples, never
across a gap longer than ``stale_after_s`` nor across a clock jump (reboot / mapping step: the
samples carry a *generation* number); a short hold past the newest sample (``max_extrapolate_s``,
constant body rate). Position and height by linear interpolation. The answer is a
:class:`PoseQuery` with ``pose`` (``None`` when there is none) and ``reason``.

``is_stale(now)``: no attitude *received* for longer than ``stale_after_s`` on the receive clock
(this computer's, or the tlog's record stamps in replay).
"""
from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from dmtrack.geometry.camera import GimbalAttitude
from dmtrack.geometry.geodetic import geodetic_to_ned
from dmtrack.geometry.poses import CameraPose, quat4_multiply, quat4_to_matrix, slerp4
from dmtrack.geometry.rotations import euler_to_quat
from mav.timesync import AutopilotClock, TimeSyncConfig

log = logging.getLogger(__name__)

__all__ = [
    "TelemetryConfig",
    "TelemetryStore",
    "PoseQuery",
    "VehicleState",
    "TimeSeries",
    "REASONS",
    "telemetry_config_from_dict",
    "load_telemetry_config",
]

#: PoseQuery.reason values
REASONS = {
    "ok": "pose available",
    "no_attitude": "no attitude received yet",
    "before_data": "time is before the first attitude sample",
    "stale": "no attitude close enough to the time (after the newest sample by more than max_extrapolate_s)",
    "gap": "attitude samples around the time are further apart than stale_after_s",
    "clock_jump": "a reboot or clock-mapping step lies between the samples around the time",
    "gimbal_stale": "the camera is on a gimbal but no gimbal attitude is close enough to the time",
}

MAV_MODE_FLAG_SAFETY_ARMED = 128
GIMBAL_FLAG_YAW_LOCK = 16


@dataclass(frozen=True)
class TelemetryConfig:
    """Telemetry store settings (every threshold of the store lives here).

    stale_after_s      float  no attitude for longer than this = stale; also the largest gap
                              between two attitude samples that is interpolated across
    autopilot          (sys, comp)  vehicle telemetry is taken from this sender only
    gimbal             (sys, comp)  gimbal attitude is taken from this sender only (MAV_COMP_ID_GIMBAL 154)
    capacity           int    samples kept per series (ring buffer; 4096 ≈ 80 s at 50 Hz)
    max_extrapolate_s  float  attitude is held (at constant rate) this long past the newest sample
    position_max_gap_s float  position/height interpolated only between samples this close; else none
    position_max_speed_mps float  consecutive positions implying a faster motion are a jump (EKF
                              origin reset: the SITL log's LOCAL_POSITION_NED jumps 545 m), never
                              interpolated across
    gimbal_max_gap_s   float  same for the gimbal attitude; beyond it the pose is 'gimbal_stale'
    gimbal_clock       str    'own': the gimbal's time_boot_ms is its own clock (mapped by receive
                              time + the autopilot's measured skew; safe for any gimbal);
                              'autopilot': it is the autopilot's clock (exact; ArduPilot mounts)
    height_source      str    'auto' (relative_alt, else −z of LOCAL_POSITION_NED) | 'relative_alt' | 'local_z'
    pending_max        int    samples queued while the boot → UNIX mapping is not known yet
    time               TimeSyncConfig  boot → UNIX mapping (source, windows, reboot threshold)
    log_every          int    a repeated problem is logged the first time and then every Nth time
    """

    stale_after_s: float = 0.5
    autopilot: tuple[int, int] = (1, 1)
    gimbal: tuple[int, int] = (1, 154)
    capacity: int = 4096
    max_extrapolate_s: float = 0.25
    position_max_gap_s: float = 2.0
    position_max_speed_mps: float = 150.0
    gimbal_max_gap_s: float = 0.5
    gimbal_clock: str = "own"
    height_source: str = "auto"
    pending_max: int = 2048
    time: TimeSyncConfig = field(default_factory=TimeSyncConfig)
    log_every: int = 100

    def __post_init__(self) -> None:
        for name in ("stale_after_s", "max_extrapolate_s", "position_max_gap_s", "gimbal_max_gap_s", "position_max_speed_mps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"TelemetryConfig.{name} must be a finite number >= 0, got {v!r}")
        for name in ("autopilot", "gimbal"):
            v = tuple(getattr(self, name))
            if len(v) != 2 or not all(isinstance(x, int) and 0 <= x < 256 for x in v):
                raise ValueError(f"TelemetryConfig.{name} must be (system, component) ints in 0..255, got {v!r}")
            object.__setattr__(self, name, v)
        for name in ("capacity", "pending_max", "log_every"):
            if int(getattr(self, name)) < 2:
                raise ValueError(f"TelemetryConfig.{name} must be >= 2, got {getattr(self, name)!r}")
        if self.gimbal_clock not in ("own", "autopilot"):
            raise ValueError(f"TelemetryConfig.gimbal_clock: {self.gimbal_clock!r} is not one of own, autopilot")
        if self.height_source not in ("auto", "relative_alt", "local_z"):
            raise ValueError(f"TelemetryConfig.height_source: {self.height_source!r} is not one of auto, relative_alt, local_z")


class TimeSeries:
    """Bounded, time-sorted samples: times (n,), values (n, width), generation (n,).

    Stored in arrays of 2·capacity; when the end is reached the newest ``capacity`` rows move to
    the front (amortised O(1) append, contiguous views for ``np.searchsorted``).
    """

    def __init__(self, width: int, capacity: int) -> None:
        self.capacity = int(capacity)
        self._t = np.empty(2 * self.capacity)
        self._v = np.empty((2 * self.capacity, width))
        self._g = np.empty(2 * self.capacity, dtype=np.int64)
        self._s = 0
        self._e = 0

    def __len__(self) -> int:
        return self._e - self._s

    @property
    def times(self) -> np.ndarray:
        return self._t[self._s:self._e]

    @property
    def values(self) -> np.ndarray:
        return self._v[self._s:self._e]

    @property
    def generations(self) -> np.ndarray:
        return self._g[self._s:self._e]

    def last_time(self) -> float | None:
        return float(self._t[self._e - 1]) if self._e > self._s else None

    def append(self, t: float, v, generation: int) -> str:
        """Add a sample. Returns 'ok', 'out_of_order' or 'duplicate' (the last two are not added).

        A sample of a newer generation that is earlier than stored samples (the time base stepped
        back) first removes the stored samples at or after it.
        """
        if self._e > self._s:
            last = self._t[self._e - 1]
            if t <= last:
                if generation != self._g[self._e - 1]:
                    cut = self._s + int(np.searchsorted(self.times, t, side="left"))
                    self._e = cut
                elif t == last:
                    return "duplicate"
                else:
                    return "out_of_order"
        if self._e == len(self._t):
            keep = min(self.capacity - 1, self._e - self._s)
            self._t[:keep] = self._t[self._e - keep:self._e]
            self._v[:keep] = self._v[self._e - keep:self._e]
            self._g[:keep] = self._g[self._e - keep:self._e]
            self._s, self._e = 0, keep
        self._t[self._e] = t
        self._v[self._e] = v
        self._g[self._e] = generation
        self._e += 1
        if self._e - self._s > self.capacity:
            self._s += 1
        return "ok"

    def bracket(self, t: float) -> int:
        """Index i (into ``times``) of the first sample later than t (0..n)."""
        return int(np.searchsorted(self.times, t, side="right"))


@dataclass(frozen=True)
class PoseQuery:
    """Answer of :meth:`TelemetryStore.query`: pose or None, a reason key (REASONS) and detail."""

    pose: CameraPose | None
    reason: str
    detail: str = ""


@dataclass
class VehicleState:
    """From the autopilot's HEARTBEAT: armed, flight mode, and when it was last heard (receive clock)."""

    armed: bool = False
    mode: str = ""
    mav_type: int | None = None
    autopilot: int | None = None
    last_heartbeat: float | None = None


def _finite(*vals) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals)


class TelemetryStore:
    """Timed vehicle and gimbal poses (see the module docstring).

    Parameters
    ----------
    config : TelemetryConfig

    Attributes
    ----------
    clock : AutopilotClock          the autopilot's boot → UNIX mapping
    gimbal_clock : AutopilotClock   the gimbal's own boot clock (receive time + the autopilot's skew)
    vehicle : VehicleState
    counts : Counter                accepted messages by type
    dropped : Counter               dropped samples/messages by reason ('nan', 'out_of_order', ...)
    ignored : Counter               messages not used, by type ('UNKNOWN_<id>' for ids not in the dialect)
    last_reason : str               reason of the last pose_at() call
    """

    def __init__(self, config: TelemetryConfig = TelemetryConfig()) -> None:
        self.config = config
        c = config
        self.clock = AutopilotClock(c.time, name=f"autopilot {c.autopilot[0]}/{c.autopilot[1]}")
        self.gimbal_clock = (
            self.clock if (c.gimbal == c.autopilot or c.gimbal_clock == "autopilot") else AutopilotClock(c.time, name=f"gimbal {c.gimbal[0]}/{c.gimbal[1]}")
        )
        self.attitude = TimeSeries(4, c.capacity)      # q (w, x, y, z) body → NED
        self.local = TimeSeries(3, c.capacity)         # x, y, z NED m
        self.global_ = TimeSeries(4, c.capacity)       # north, east, down (m, around the first fix), relative_alt m
        self.gimbal = TimeSeries(5, c.capacity)        # q (w, x, y, z), flags
        self.home: tuple[float, float, float] | None = None   # first global fix (lat, lon, alt)
        self.vehicle = VehicleState()
        self.counts: Counter = Counter()
        self.dropped: Counter = Counter()
        self.ignored: Counter = Counter()
        self.last_reason = "no_attitude"
        self.last_detail = ""
        self._last_att_recv: float | None = None
        self._pending: list = []
        self._other_sources: set = set()
        self._lock = threading.RLock()  # handle() may run in a link thread while frames query
        self._gimbal_earth: dict = {}   # sample time -> earth-frame q of a vehicle-frame gimbal sample (memo)
        self._segments: dict = {}       # id(series) -> position segment (bumped at a jump)
        self._unknown_logged: set = set()

    # -- logging helpers ----------------------------------------------------------------------------
    def _drop(self, reason: str, text: str, *args) -> None:
        self.dropped[reason] += 1
        n = self.dropped[reason]
        if n == 1 or n % self.config.log_every == 0:
            log.warning("telemetry: " + text + " — sample dropped (%s #%d)", *args, reason, n)

    # -- ingestion ----------------------------------------------------------------------------------
    def handle(self, msg, recv_unix: float | None = None) -> bool:
        """Feed one pymavlink message; returns True when it was used.

        recv_unix: receive time (UNIX s); defaults to ``msg._timestamp`` (pymavlink stamps live
        messages with time.time() and tlog messages with the record time). Thread-safe with
        respect to the queries.
        """
        with self._lock:
            return self._handle(msg, recv_unix)

    def _handle(self, msg, recv_unix) -> bool:
        mtype = msg.get_type()
        if recv_unix is None:
            recv_unix = getattr(msg, "_timestamp", None)
            if recv_unix is None:
                recv_unix = time.time()
        if mtype == "BAD_DATA":
            self.dropped["bad_data"] += 1
            n = self.dropped["bad_data"]
            if n == 1 or n % self.config.log_every == 0:
                log.warning("telemetry: corrupt packet (%s) skipped (bad_data #%d)", getattr(msg, "reason", "?"), n)
            return False
        if mtype.startswith("UNKNOWN"):
            self.ignored[mtype] += 1
            if mtype not in self._unknown_logged:
                self._unknown_logged.add(mtype)
                log.warning("telemetry: message id not in the MAVLink 2 dialect (%s) ignored", mtype)
            return False
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        c = self.config
        used = False
        if src == c.autopilot:
            handler = self._AUTOPILOT.get(mtype)
            if handler is not None:
                used = handler(self, msg, recv_unix)
        if not used and src == c.gimbal and mtype == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            used = self._on_gimbal(msg, recv_unix)
        if used:
            self.counts[mtype] += 1
        else:
            self.ignored[mtype] += 1
            if src not in (c.autopilot, c.gimbal) and mtype in self._AUTOPILOT and src not in self._other_sources:
                self._other_sources.add(src)
                log.info("telemetry: %s from %d/%d ignored (autopilot is %d/%d)", mtype, *src, *c.autopilot)
        if self._pending and self.clock.ready:
            self._flush_pending()
        return used

    def _time(self, clock: AutopilotClock, boot_ms, recv_unix: float, what: str):
        """(unix, generation) for a sample, 'late' when out of order, or None when queued/not mappable."""
        if not _finite(boot_ms):
            self._drop("bad_time", "%s time_boot_ms=%r is not a number", what, boot_ms)
            return "bad"
        # a 'late' status (small backward step of the boot clock) is left to the series' own order
        # check: different message types may legitimately carry slightly older sample times
        clock.observe(boot_ms * 1e-3, recv_unix)
        if not clock.ready:
            return None
        return clock.to_unix(boot_ms * 1e-3), clock.generation

    def _place(self, series: TimeSeries, clock, boot_ms, recv_unix, values, what: str, kind: str) -> bool:
        tg = self._time(clock, boot_ms, recv_unix, what)
        if tg == "bad":
            return False
        if tg == "late":
            self._drop("out_of_order", "%s time_boot_ms=%d is earlier than samples already received", what, boot_ms)
            return False
        if tg is None:
            if len(self._pending) >= self.config.pending_max:
                self._drop("unmapped", "%s at time_boot_ms=%d: no boot→UNIX mapping yet and the queue is full", what, boot_ms)
                return False
            self._pending.append((kind, clock, clock.epoch, boot_ms, values, what))
            return True
        if self._pending:
            self._flush_pending()   # older queued samples go in first
        return self._append(series, tg[0], values, tg[1], what, boot_ms)

    _SEGMENT = 1 << 32   # generation offset per position jump (generations stay distinct)

    def _position_generation(self, series: TimeSeries, t: float, values, gen: int, what: str) -> int:
        """gen, raised by a new segment when the position jumps faster than position_max_speed_mps."""
        seg = self._segments.get(id(series), 0)
        n = len(series)
        if n:
            t0 = series.times[-1]
            dt = t - t0
            if dt > 0:
                step = float(np.linalg.norm(np.asarray(values[:3], dtype=np.float64) - series.values[-1, :3]))
                if step / dt > self.config.position_max_speed_mps:
                    seg += 1
                    self._segments[id(series)] = seg
                    self.counts[f"{what} jumps"] += 1
                    log.warning(
                        "telemetry: %s jumped %.1f m in %.3f s (%.0f m/s > %.0f: EKF reset?); not interpolated across",
                        what, step, dt, step / dt, self.config.position_max_speed_mps,
                    )
        return gen + seg * self._SEGMENT

    def _append(self, series: TimeSeries, t: float, values, gen: int, what: str, boot_ms) -> bool:
        if series is self.local or series is self.global_:
            gen = self._position_generation(series, t, values, gen, what)
        status = series.append(t, values, gen)
        if status == "ok":
            return True
        if status == "duplicate":
            self.dropped["duplicate"] += 1   # e.g. ATTITUDE and ATTITUDE_QUATERNION of the same instant
            return False
        self._drop("out_of_order", "%s time_boot_ms=%d is earlier than the newest stored sample", what, boot_ms)
        return False

    def _flush_pending(self) -> None:
        pending, self._pending = self._pending, []
        series = {"attitude": self.attitude, "local": self.local, "global": self.global_, "gimbal": self.gimbal}
        for kind, clock, epoch, boot_ms, values, what in pending:
            if not clock.ready:
                self._pending.append((kind, clock, epoch, boot_ms, values, what))
                continue
            if epoch != clock.epoch:
                self._drop("unmapped", "%s at time_boot_ms=%d: received before a reboot, never mapped", what, boot_ms)
                continue
            self._append(series[kind], clock.to_unix(boot_ms * 1e-3), values, clock.generation, what, boot_ms)

    def _on_attitude(self, msg, recv_unix) -> bool:
        if not _finite(msg.roll, msg.pitch, msg.yaw):
            self._drop("nan", "ATTITUDE roll/pitch/yaw = %r/%r/%r is not finite", msg.roll, msg.pitch, msg.yaw)
            return False
        q = euler_to_quat(msg.roll, msg.pitch, msg.yaw)
        ok = self._place(self.attitude, self.clock, msg.time_boot_ms, recv_unix, q, "ATTITUDE", "attitude")
        if ok:
            self._last_att_recv = recv_unix
        return ok

    def _on_attitude_quaternion(self, msg, recv_unix) -> bool:
        q = (msg.q1, msg.q2, msg.q3, msg.q4)
        if not _finite(*q):
            self._drop("nan", "ATTITUDE_QUATERNION q = %r is not finite", q)
            return False
        n = math.sqrt(sum(v * v for v in q))
        if abs(n - 1.0) > 0.1:
            self._drop("bad_quaternion", "ATTITUDE_QUATERNION q = %r has norm %.3f (expected 1)", q, n)
            return False
        q = np.asarray(q) / n
        ok = self._place(self.attitude, self.clock, msg.time_boot_ms, recv_unix, q, "ATTITUDE_QUATERNION", "attitude")
        if ok:
            self._last_att_recv = recv_unix
        return ok

    def _on_local(self, msg, recv_unix) -> bool:
        if not _finite(msg.x, msg.y, msg.z):
            self._drop("nan", "LOCAL_POSITION_NED x/y/z = %r/%r/%r is not finite", msg.x, msg.y, msg.z)
            return False
        return self._place(self.local, self.clock, msg.time_boot_ms, recv_unix, (msg.x, msg.y, msg.z), "LOCAL_POSITION_NED", "local")

    def _on_global(self, msg, recv_unix) -> bool:
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        if (lat == 0 and lon == 0) or not (-90 <= lat <= 90 and -180 <= lon <= 180):
            self._drop("no_fix", "GLOBAL_POSITION_INT lat/lon = %r/%r is not a fix", lat, lon)
            return False
        if self.home is None:
            self.home = (lat, lon, alt)
        n, e, d = geodetic_to_ned(lat, lon, alt, *self.home)
        vals = (float(n), float(e), float(d), msg.relative_alt * 1e-3)
        return self._place(self.global_, self.clock, msg.time_boot_ms, recv_unix, vals, "GLOBAL_POSITION_INT", "global")

    def _on_gimbal(self, msg, recv_unix) -> bool:
        q = tuple(msg.q)
        if not _finite(*q):
            self._drop("nan", "GIMBAL_DEVICE_ATTITUDE_STATUS q = %r is not finite", q)
            return False
        n = math.sqrt(sum(v * v for v in q))
        if abs(n - 1.0) > 0.1:
            self._drop("bad_quaternion", "GIMBAL_DEVICE_ATTITUDE_STATUS q = %r has norm %.3f (expected 1)", q, n)
            return False
        if self.gimbal_clock is not self.clock and self.clock.skew is not None:
            self.gimbal_clock.skew = self.clock.skew   # put the gimbal in the autopilot's UNIX time base
        flags = int(msg.flags)
        vals = (q[0] / n, q[1] / n, q[2] / n, q[3] / n, float(flags))
        return self._place(self.gimbal, self.gimbal_clock, msg.time_boot_ms, recv_unix, vals, "GIMBAL_DEVICE_ATTITUDE_STATUS", "gimbal")

    def _on_system_time(self, msg, recv_unix) -> bool:
        status = self.clock.add_system_time(msg.time_unix_usec, msg.time_boot_ms, recv_unix)
        if status == "late":
            self._drop("out_of_order", "SYSTEM_TIME time_boot_ms=%d is earlier than messages already received", msg.time_boot_ms)
            return False
        return True

    def _on_timesync(self, msg, recv_unix) -> bool:
        return self.clock.add_timesync(msg.tc1, msg.ts1, recv_unix) in ("ok", "reboot", "request")

    def _on_heartbeat(self, msg, recv_unix) -> bool:
        from mav._pymavlink import mavutil

        v = self.vehicle
        armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        try:
            mode = mavutil.mode_string_v10(msg)
        except Exception:  # noqa: BLE001 - unknown vehicle/autopilot combinations
            mode = str(msg.custom_mode)
        if (armed, mode) != (v.armed, v.mode):
            log.info("telemetry: vehicle %s, mode %s", "armed" if armed else "disarmed", mode)
        v.armed, v.mode, v.mav_type, v.autopilot, v.last_heartbeat = armed, mode, msg.type, msg.autopilot, recv_unix
        return True

    _AUTOPILOT = {
        "ATTITUDE": _on_attitude,
        "ATTITUDE_QUATERNION": _on_attitude_quaternion,
        "LOCAL_POSITION_NED": _on_local,
        "GLOBAL_POSITION_INT": _on_global,
        "SYSTEM_TIME": _on_system_time,
        "TIMESYNC": _on_timesync,
        "HEARTBEAT": _on_heartbeat,
    }   # GIMBAL_DEVICE_ATTITUDE_STATUS only from config.gimbal (which may equal config.autopilot)

    # -- direct feeding (ULog, tests, other sources): times already in UNIX seconds -----------------
    def add_attitude(self, unix_time: float, q, generation: int = 0) -> bool:
        """Attitude sample (w, x, y, z) at a UNIX time (bypasses the MAVLink clock)."""
        q = np.asarray(q, dtype=np.float64)
        with self._lock:
            if not np.all(np.isfinite(q)) or not np.isfinite(unix_time) or np.linalg.norm(q) < 0.5:
                self._drop("nan", "attitude q = %r at t = %r is not a finite unit quaternion", q, unix_time)
                return False
            ok = self._append(self.attitude, float(unix_time), q / np.linalg.norm(q), generation, "attitude", -1)
            if ok:
                self._last_att_recv = float(unix_time)
            return ok

    def add_local_position(self, unix_time: float, xyz, generation: int = 0) -> bool:
        """Local NED position sample (m) at a UNIX time (bypasses the MAVLink clock)."""
        xyz = np.asarray(xyz, dtype=np.float64)
        with self._lock:
            if not np.all(np.isfinite(xyz)) or not np.isfinite(unix_time):
                self._drop("nan", "local position %r at t = %r is not finite", xyz, unix_time)
                return False
            return self._append(self.local, float(unix_time), xyz, generation, "local position", -1)

    # -- queries ------------------------------------------------------------------------------------
    def newest_complete_time(self) -> float | None:
        """The latest time up to which every non-empty series (attitude, gimbal, local and global
        position) has samples on both sides: poses at or before it are interpolated, never held
        or extrapolated. None before the first attitude."""
        with self._lock:
            if not len(self.attitude):
                return None
            return min(s.last_time() for s in (self.attitude, self.gimbal, self.local, self.global_) if len(s))

    def is_stale(self, now: float | None = None) -> bool:
        """True when no attitude was received within ``stale_after_s`` of ``now`` (receive clock;
        default time.time(); in replay pass the replay time)."""
        if self._last_att_recv is None:
            return True
        now = time.time() if now is None else now
        return now - self._last_att_recv > self.config.stale_after_s

    def _interp_attitude(self, t: float):
        s = self.attitude
        n = len(s)
        if n == 0:
            return None, "no_attitude", ""
        times = s.times
        i = s.bracket(t)
        if i == 0:
            return None, "before_data", f"t = {t:.3f}, first attitude at {times[0]:.3f}"
        gens = s.generations
        q = s.values
        if i == n:
            dt = t - times[-1]
            if dt > self.config.max_extrapolate_s:
                return None, "stale", f"t = {t:.3f} is {dt:.3f} s after the newest attitude ({times[-1]:.3f})"
            if dt == 0 or n < 2 or gens[-2] != gens[-1] or times[-1] - times[-2] > self.config.stale_after_s:
                return q[-1].copy(), "ok", "held"
            return slerp4(q[-2], q[-1], (t - times[-2]) / (times[-1] - times[-2])), "ok", "extrapolated"
        t0, t1 = times[i - 1], times[i]
        if gens[i - 1] != gens[i]:
            return None, "clock_jump", f"t = {t:.3f} lies between {t0:.3f} and {t1:.3f} across a reboot/clock step"
        if t1 - t0 > self.config.stale_after_s:
            return None, "gap", f"t = {t:.3f}: attitude samples {t0:.3f} and {t1:.3f} are {t1 - t0:.3f} s apart"
        if t == t0:
            return q[i - 1].copy(), "ok", ""
        return slerp4(q[i - 1], q[i], (t - t0) / (t1 - t0)), "ok", ""

    def _interp_series(self, s: TimeSeries, t: float, max_gap: float, hold: float):
        """Linear interpolation of a series at t (within max_gap), or the newest/oldest row within hold."""
        n = len(s)
        if n == 0:
            return None
        times = s.times
        i = s.bracket(t)
        v = s.values
        if i == 0:
            return v[0].copy() if times[0] - t <= hold else None
        if i == n:
            return v[-1].copy() if t - times[-1] <= hold else None
        t0, t1 = times[i - 1], times[i]
        if t1 - t0 > max_gap or s.generations[i - 1] != s.generations[i]:
            return None
        a = (t - t0) / (t1 - t0)
        return (1.0 - a) * v[i - 1] + a * v[i]

    def _gimbal_at(self, t: float, q_vehicle) -> GimbalAttitude | None:
        """Gimbal attitude at t as an earth-frame GimbalAttitude (flags 64), or None.

        Vehicle-frame samples (flag 32) are first made earth-frame *at their own sample times*,
        q_earth,k = qz(ψ_vehicle(t_k)) ⊗ q_k (DESIGN.md §2: only the vehicle's yaw adds), then the
        smooth earth-frame attitude is slerped to t — composing after interpolation would mix the
        vehicle's yaw at t with gimbal samples taken at other times.
        """
        s, gap = self.gimbal, self.config.gimbal_max_gap_s
        n = len(s)
        times, vals = s.times, s.values
        i = s.bracket(t)
        if i == 0:
            idx = [0] if times[0] - t <= gap else None
        elif i == n:
            idx = [n - 1] if t - times[-1] <= gap else None
        elif times[i] - times[i - 1] > gap or s.generations[i - 1] != s.generations[i]:
            idx = None
        else:
            idx = [i - 1, i]
        if idx is None:
            return None
        earth = []
        last_att = self.attitude.last_time()
        for j in idx:
            qg = vals[j, :4]
            if _gimbal_frame_flags(int(vals[j, 4])) == 32:
                tj = float(times[j])
                cached = self._gimbal_earth.get(tj)
                if cached is not None:
                    earth.append(cached)
                    continue
                qv = self._interp_attitude(tj)[0]
                if qv is None:
                    qv = q_vehicle
                w, x, y, z = (float(a) for a in qv)
                half = 0.5 * math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
                qg = quat4_multiply((math.cos(half), 0.0, 0.0, math.sin(half)), qg)
                if last_att is not None and tj <= last_att:   # final: the vehicle yaw at tj is interpolated
                    if len(self._gimbal_earth) >= 16:
                        self._gimbal_earth.pop(next(iter(self._gimbal_earth)))
                    self._gimbal_earth[tj] = qg
            earth.append(qg)
        if len(earth) == 1:
            qe = earth[0]
        else:
            qe = slerp4(earth[0], earth[1], (t - times[idx[0]]) / (times[idx[1]] - times[idx[0]]))
        return GimbalAttitude(q=tuple(float(a) for a in qe), flags=64)

    def query(self, unix_time: float) -> PoseQuery:
        """Pose at a UNIX time with the reason when there is none (see REASONS)."""
        with self._lock:
            return self._query(unix_time)

    def _query(self, unix_time: float) -> PoseQuery:
        c = self.config
        t = float(unix_time)
        q, reason, detail = self._interp_attitude(t)
        if q is None:
            return PoseQuery(None, reason, detail)
        hold = c.max_extrapolate_s
        local = self._interp_series(self.local, t, c.position_max_gap_s, hold)
        glob = self._interp_series(self.global_, t, c.position_max_gap_s, hold)
        position, frame = None, "local"
        if local is not None:
            position = local
        elif glob is not None:
            position, frame = glob[:3].copy(), "global"
        height = None
        if c.height_source in ("auto", "relative_alt") and glob is not None:
            height = float(glob[3])
        if height is None and c.height_source in ("auto", "local_z") and local is not None:
            height = float(-local[2])
        gimbal = None
        if len(self.gimbal):
            gimbal = self._gimbal_at(t, q)
            if gimbal is None:
                return PoseQuery(None, "gimbal_stale", f"t = {t:.3f}: no gimbal attitude within {c.gimbal_max_gap_s} s")
        pose = CameraPose(
            unix_time=t,
            R_ned_body=quat4_to_matrix(q),
            position_ned=position,
            height_agl=height,
            gimbal=gimbal,
            position_frame=frame,
        )
        return PoseQuery(pose, "ok", detail)

    def pose_at(self, unix_time: float) -> CameraPose | None:
        """Pose at a UNIX time, or None (the reason is in ``last_reason`` / ``last_detail``)."""
        res = self.query(unix_time)
        self.last_reason, self.last_detail = res.reason, res.detail
        return res.pose

    __call__ = pose_at   # a store is a pose provider: store(t) -> CameraPose | None

    def time_range(self) -> tuple[float, float] | None:
        """(first, last) attitude sample time, UNIX s."""
        if not len(self.attitude):
            return None
        return float(self.attitude.times[0]), float(self.attitude.times[-1])

    def summary(self) -> dict:
        """Counts for a run summary: accepted by type, dropped by reason, clock state."""
        return {
            "accepted": dict(self.counts),
            "dropped": dict(self.dropped),
            "ignored_types": len(self.ignored),
            "attitude_samples": len(self.attitude),
            "time_source": self.clock.source,
            "clock_offset_s": self.clock.offset,
            "clock_skew_s": self.clock.skew,
            "reboots": self.clock.reboots,
            "time_range": self.time_range(),
        }


def _gimbal_frame_flags(flags: int) -> int:
    """Normalise GIMBAL_DEVICE_FLAGS to 64 (earth) or 32 (vehicle) for GimbalAttitude.

    64 / 32 as sent. Neither (older gimbals): YAW_LOCK (16) means the yaw holds in the earth frame,
    otherwise it follows the vehicle (MAVLink's documented fallback).
    """
    if flags & 64:
        return 64
    if flags & 32:
        return 32
    return 64 if flags & GIMBAL_FLAG_YAW_LOCK else 32


# -- YAML ---------------------------------------------------------------------------------------------

def telemetry_config_from_dict(data: dict | None, file=None) -> TelemetryConfig:
    """TelemetryConfig from a mapping (e.g. the ``telemetry:`` section of configs/mavlink.yaml).

    Keys are the TelemetryConfig fields; ``time:`` holds TimeSyncConfig fields. Unknown keys, wrong
    types and out-of-range values raise ``dmtrack.config.ConfigError`` naming the file and field.
    """
    import dataclasses

    from dmtrack.config import ConfigError

    where = f"{file}: " if file else ""
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(f"{where}telemetry: expected a mapping, got {type(data).__name__}")

    def build(cls, d, prefix):
        names = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ConfigError(f"{where}{prefix}{unknown[0]}: unknown key (valid: {', '.join(sorted(names))})")
        kw = {}
        for k, v in d.items():
            default = getattr(cls(), k) if k != "time" else None
            if k == "time" and cls is TelemetryConfig:
                if not isinstance(v, dict):
                    raise ConfigError(f"{where}{prefix}time: expected a mapping")
                kw[k] = build(TimeSyncConfig, v, prefix + "time.")
                continue
            if isinstance(default, tuple):
                if not isinstance(v, (list, tuple)):
                    raise ConfigError(f"{where}{prefix}{k}: expected [system, component], got {v!r}")
                v = tuple(v)
            elif isinstance(default, bool) or isinstance(v, bool):
                if not isinstance(v, bool) or not isinstance(default, bool):
                    raise ConfigError(f"{where}{prefix}{k}: expected {type(default).__name__}, got {v!r}")
            elif isinstance(default, (int, float)):
                if not isinstance(v, (int, float)) or (isinstance(default, int) and not isinstance(default, bool) and not float(v).is_integer()):
                    raise ConfigError(f"{where}{prefix}{k}: expected a number, got {v!r}")
                v = type(default)(v)
            elif isinstance(default, str) and not isinstance(v, str):
                raise ConfigError(f"{where}{prefix}{k}: expected a string, got {v!r}")
            kw[k] = v
        try:
            return cls(**kw)
        except ValueError as exc:
            raise ConfigError(f"{where}{prefix.rstrip('.') or 'telemetry'}: {exc}") from exc

    return build(TelemetryConfig, data, "telemetry.")


def load_telemetry_config(path) -> TelemetryConfig:
    """TelemetryConfig from a YAML file: its ``telemetry:`` section, or the whole file when absent."""
    from pathlib import Path

    from dmtrack.config import read_yaml

    path = Path(path)
    data = read_yaml(path)
    if isinstance(data, dict) and "telemetry" in data:
        data = data["telemetry"]
    return telemetry_config_from_dict(data, file=path)
