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

Queries (:meth:`TelemetryStore.query`): every series is read at t by the one bracket / hold / gap
rule of :func:`mav.series.bracket` — interpolated between the two samples around t (slerp for the
attitude and the gimbal, linear for positions) when they are at most the series' max gap apart and
of one generation (a reboot / clock-mapping step, or a position jump, starts a new one); held
within a short ``hold`` before the first and after the newest sample; the attitude alone is
continued at constant rate past the newest sample instead of held. The parameters per series:

==============  =====================  =====================  ===========
series          max gap                hold                   past newest
==============  =====================  =====================  ===========
attitude        stale_after_s          max_extrapolate_s      constant rate
local, global   position_max_gap_s     max_extrapolate_s      held
gimbal          gimbal_max_gap_s       gimbal_max_gap_s       held
==============  =====================  =====================  ===========

The answer is a :class:`PoseQuery` with ``pose`` (``None`` when there is none) and ``reason``.
Positions are NED: LOCAL_POSITION_NED's around the EKF origin (``position_frame`` 'local', used
when present) or GLOBAL_POSITION_INT's around ``home``, the first global fix ('global').
:meth:`TelemetryStore.position_in_home` gives either in the frame of ``home`` (where latitude /
longitude are converted), shifting a local position by (global − local) at the same instant.

Smoothing (``smooth_attitude``, ``smooth_position``, ``smooth_gimbal``; :class:`mav.smoothing.SeriesSmoother`,
:mod:`dmtrack.geometry.smoothing`): the samples that are interpolated are first smoothed by a local
polynomial whose window and degree are chosen per block of samples from the data (leave-one-out
cross-validation against the raw samples' expected error, from a difference-based noise
estimate), the attitude after removing what the ATTITUDE body rates explain (rate-aided), so white
sample noise no longer reaches the CMC homography while real vibration does; noise-free samples are
kept as they are. A sample's smoothed value is final once about 1.5·``smooth_block`` +
``smooth_max_halfwidth`` newer samples have arrived; the newest samples are smoothed one-sidedly
with what has arrived (no latency is added; those answers may still move by a fraction of the
noise as later samples come in).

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
from mav.series import TimeSeries, bracket
from mav.smoothing import SeriesSmoother
from mav.timesync import AutopilotClock, TimeSyncConfig

log = logging.getLogger(__name__)

__all__ = [
    "TelemetryConfig",
    "TelemetryStore",
    "PoseQuery",
    "VehicleState",
    "REASONS",
    "telemetry_config_from_dict",
    "load_telemetry_config",
]

#: PoseQuery.reason values
REASONS = {
    "ok": "pose available",
    "no_attitude": "no attitude received yet",
    "before_data": "time is before the first attitude sample by more than max_extrapolate_s",
    "stale": "no attitude close enough to the time (after the newest sample by more than max_extrapolate_s)",
    "gap": "attitude samples around the time are further apart than stale_after_s",
    "clock_jump": "a reboot or clock-mapping step lies between the samples around the time",
    "gimbal_stale": "the camera is on a gimbal but no gimbal attitude is close enough to the time",
}

#: mav.series.bracket reason -> PoseQuery reason of the attitude
_ATTITUDE_REASONS = {"empty": "no_attitude", "before": "before_data", "after": "stale", "gap": "gap",
                     "clock_jump": "clock_jump"}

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
    smooth_attitude    bool   smooth the attitude samples before interpolating (module docstring):
                              removes white angle noise, keeps vibration; False: the raw samples
    smooth_rates       bool   let the ATTITUDE / ATTITUDE_QUATERNION body rates carry the fast motion
                              (rate-aided); False: the angles alone are smoothed
    smooth_position    bool   the same smoothing (without rates) of LOCAL_POSITION_NED and
                              GLOBAL_POSITION_INT (north, east, down, relative_alt)
    smooth_gimbal      bool   the same smoothing (without rates) of the gimbal attitude samples
    smooth_block       int    samples per window choice (scored over them and half a block each side);
                              more: a steadier choice, fewer: a quicker reaction to a change of regime
    smooth_max_halfwidth int  widest window tried, samples each side (of smoothing.HALFWIDTHS); also the
                              number of newer samples after which a smoothed value is final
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
    smooth_attitude: bool = True
    smooth_rates: bool = True
    smooth_position: bool = True
    smooth_gimbal: bool = True
    smooth_block: int = 32
    smooth_max_halfwidth: int = 32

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
        for name in ("smooth_attitude", "smooth_rates", "smooth_position", "smooth_gimbal"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"TelemetryConfig.{name} must be true or false, got {getattr(self, name)!r}")
        for name, lo in (("smooth_block", 4), ("smooth_max_halfwidth", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"TelemetryConfig.{name} must be an integer >= {lo}, got {v!r}")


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
        self.attitude = TimeSeries(11, c.capacity)     # q (w, x, y, z) body → NED, ω (rad/s body, NaN: none), P integrated gyro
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
        self._gimbal_earth: dict = {}   # sample time -> (earth-frame q of a vehicle-frame gimbal sample, stamp) (memo)
        self._segments: dict = {}       # id(series) -> position segment (bumped at a jump)
        self._unknown_logged: set = set()
        # smoothed rows of the interpolated series (None: the raw samples)
        self._att_smoother = (
            SeriesSmoother(self.attitude, "attitude", c.stale_after_s, c.smooth_block, c.smooth_max_halfwidth)
            if c.smooth_attitude else None
        )
        self._smoothers = {
            id(s): SeriesSmoother(s, "vector", c.position_max_gap_s, c.smooth_block, c.smooth_max_halfwidth)
            for s in (self.local, self.global_)
        } if c.smooth_position else {}
        self._gimbal_smoother = (
            SeriesSmoother(self.gimbal, "quaternion", c.gimbal_max_gap_s, c.smooth_block, c.smooth_max_halfwidth)
            if c.smooth_gimbal else None
        )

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

    def _attitude_row(self, t: float, values, gen: int) -> np.ndarray:
        """(11,) q, ω and P for a new attitude sample: P = P_prev ⊗ Δq (smoothing.gyro_increment, with the
        sample before that when it is of the same segment: the one-sided three-point rule) after a
        sample of the same generation at most stale_after_s earlier (else the identity: a new
        segment). The previous step, which now has a later rate, is redone with the centred
        four-point rule and the previous row's P updated in place (the one-sided rule delays P by
        ≈ 1 ms at 50 Hz). Rates are NaN when absent or when smooth_rates is off (P then stays constant)."""
        row = np.empty(11)
        row[0:7] = values
        if not self.config.smooth_rates:
            row[4:7] = np.nan
        row[7:11] = (1.0, 0.0, 0.0, 0.0)
        s = self.attitude
        if len(s):
            dt = t - float(s.times[-1])
            if s.generations[-1] == gen and 0 < dt <= self.config.stale_after_s:
                from dmtrack.geometry.smoothing import gyro_increment

                V, T = s.values, s.times
                ok = [k for k in (2, 3) if len(s) >= k and s.generations[-k] == gen
                      and T[-k + 1] - T[-k] <= self.config.stale_after_s]
                if ok[:1] == [2]:
                    # the step before the newest now has a later rate: redo it with the centred rule
                    before = (V[-3, 4:7], float(T[-2] - T[-3])) if ok == [2, 3] else (None, 0.0)
                    if before[0] is not None:
                        p = quat4_multiply(V[-2, 7:11], gyro_increment(V[-2, 4:7], V[-1, 4:7], float(T[-1] - T[-2]),
                                                                       *before, row[4:7], dt))
                        V[-1, 7:11] = np.asarray(p) / math.sqrt(sum(x * x for x in p))
                before = (V[-2, 4:7], float(T[-1] - T[-2])) if ok[:1] == [2] else (None, 0.0)
                p = quat4_multiply(V[-1, 7:11], gyro_increment(V[-1, 4:7], row[4:7], dt, *before))
                row[7:11] = np.asarray(p) / math.sqrt(sum(x * x for x in p))
        return row

    def _append(self, series: TimeSeries, t: float, values, gen: int, what: str, boot_ms) -> bool:
        if series is self.local or series is self.global_:
            gen = self._position_generation(series, t, values, gen, what)
        elif series is self.attitude:
            values = self._attitude_row(t, values, gen)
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
        vals = np.concatenate([q, _rates(msg)])
        ok = self._place(self.attitude, self.clock, msg.time_boot_ms, recv_unix, vals, "ATTITUDE", "attitude")
        if ok:
            self._last_att_recv = recv_unix
        return ok

    def _unit_quaternion(self, q, what: str) -> np.ndarray | None:
        """q (4,) normalised, or None (dropped and logged) when it is not finite or far from unit norm."""
        if not _finite(*q):
            self._drop("nan", "%s q = %r is not finite", what, q)
            return None
        n = math.sqrt(sum(v * v for v in q))
        if abs(n - 1.0) > 0.1:
            self._drop("bad_quaternion", "%s q = %r has norm %.3f (expected 1)", what, q, n)
            return None
        return np.asarray(q, dtype=np.float64) / n

    def _on_attitude_quaternion(self, msg, recv_unix) -> bool:
        q = self._unit_quaternion((msg.q1, msg.q2, msg.q3, msg.q4), "ATTITUDE_QUATERNION")
        if q is None:
            return False
        vals = np.concatenate([q, _rates(msg)])
        ok = self._place(self.attitude, self.clock, msg.time_boot_ms, recv_unix, vals, "ATTITUDE_QUATERNION", "attitude")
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
        q = self._unit_quaternion(tuple(msg.q), "GIMBAL_DEVICE_ATTITUDE_STATUS")
        if q is None:
            return False
        if self.gimbal_clock is not self.clock and self.clock.skew is not None:
            self.gimbal_clock.skew = self.clock.skew   # put the gimbal in the autopilot's UNIX time base
        flags = int(msg.flags)
        vals = (*q, float(flags))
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
    def add_attitude(self, unix_time: float, q, generation: int = 0, rates=None) -> bool:
        """Attitude sample (w, x, y, z) at a UNIX time (bypasses the MAVLink clock); rates: optional
        body rates (rad/s, roll/pitch/yaw axes) for the rate-aided smoothing."""
        q = np.asarray(q, dtype=np.float64)
        w = np.full(3, np.nan) if rates is None else np.asarray(rates, dtype=np.float64).reshape(3)
        with self._lock:
            if not np.all(np.isfinite(q)) or not np.isfinite(unix_time) or np.linalg.norm(q) < 0.5:
                self._drop("nan", "attitude q = %r at t = %r is not a finite unit quaternion", q, unix_time)
                return False
            vals = np.concatenate([q / np.linalg.norm(q), np.where(np.isfinite(w), w, np.nan)])
            ok = self._append(self.attitude, float(unix_time), vals, generation, "attitude", -1)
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
        """The latest time up to which every live series (attitude, gimbal, local and global
        position) has samples on both sides: poses at or before it are interpolated, never held
        or extrapolated. A series that stopped (newest sample more than its max gap behind the
        newest attitude) is left out: poses no longer use it, and waiting for it would wait forever.
        None before the first attitude."""
        with self._lock:
            newest = self.attitude.last_time()
            if newest is None:
                return None
            c = self.config
            ends = [newest] + [s.last_time() for s, gap in ((self.gimbal, c.gimbal_max_gap_s), (self.local, c.position_max_gap_s),
                                                             (self.global_, c.position_max_gap_s))
                               if len(s) and newest - s.last_time() <= gap]
            return min(ends)

    def is_stale(self, now: float | None = None) -> bool:
        """True when no attitude was received within ``stale_after_s`` of ``now`` (receive clock;
        default time.time(); in replay pass the replay time)."""
        if self._last_att_recv is None:
            return True
        now = time.time() if now is None else now
        return now - self._last_att_recv > self.config.stale_after_s

    def _interp_attitude(self, t: float):
        """(q (4,) or None, reason, detail) of the (smoothed) attitude at t (mav.series.bracket:
        across at most stale_after_s, held max_extrapolate_s before the first sample, continued at
        constant rate max_extrapolate_s past the newest)."""
        c = self.config
        b = bracket(self.attitude, t, c.stale_after_s, c.max_extrapolate_s, extrapolate=True, what="attitude")
        if not b.ok:
            return None, _ATTITUDE_REASONS[b.reason], b.detail
        row = self._row_reader(self.attitude, self._att_smoother, slice(0, 4))
        if b.i0 == b.i1:
            return row(b.i0), "ok", b.how
        return slerp4(row(b.i0), row(b.i1), b.a), "ok", b.how

    def _interp_series(self, s: TimeSeries, t: float, max_gap: float, hold: float):
        """Linear interpolation of a series' (smoothed) rows at t (mav.series.bracket), or None."""
        b = bracket(s, t, max_gap, hold)
        if not b.ok:
            return None
        row = self._row_reader(s, self._smoothers.get(id(s)))
        if b.i0 == b.i1:
            return row(b.i0)
        return (1.0 - b.a) * row(b.i0) + b.a * row(b.i1)

    @staticmethod
    def _row_reader(s: TimeSeries, smoother, cols=slice(None)):
        """row(j) -> a copy of sample j's value: the smoother's (its kind's columns) or the raw ``cols``."""
        if smoother is not None:
            return lambda j: smoother.row(j).copy()
        v = s.values[:, cols]
        return lambda j: v[j].copy()

    def _gimbal_at(self, t: float, q_vehicle) -> GimbalAttitude | None:
        """Gimbal attitude at t as an earth-frame GimbalAttitude (flags 64), or None.

        Vehicle-frame samples (flag 32) are first made earth-frame *at their own sample times*,
        q_earth,k = qz(ψ_vehicle(t_k)) ⊗ q_k (DESIGN.md §2: only the vehicle's yaw adds), then the
        smooth earth-frame attitude is slerped to t — composing after interpolation would mix the
        vehicle's yaw at t with gimbal samples taken at other times.
        """
        s, gap = self.gimbal, self.config.gimbal_max_gap_s
        b = bracket(s, t, gap, gap, what="gimbal attitude")
        if not b.ok:
            return None
        times, vals, idx = s.times, s.values, b.rows
        earth = []
        gsm = self._gimbal_smoother
        # a memo entry holds until more samples arrive (stamp), or for good once final (stamp None)
        stamp = (self.attitude.end_index, self.attitude.cuts, s.end_index, s.cuts)
        for j in idx:
            if _gimbal_frame_flags(int(vals[j, 4])) == 32:
                tj = float(times[j])
                cached = self._gimbal_earth.get(tj)
                if cached is not None and (cached[1] is None or cached[1] == stamp):
                    earth.append(cached[0])
                    continue
                qg = vals[j, :4] if gsm is None else gsm.row(j)
                qv = self._interp_attitude(tj)[0]
                if qv is None:
                    qv = q_vehicle
                w, x, y, z = (float(a) for a in qv)
                half = 0.5 * math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
                qg = quat4_multiply((math.cos(half), 0.0, 0.0, math.sin(half)), qg)
                # memoised once final: the vehicle yaw at tj interpolated between final samples and,
                # when smoothed, the gimbal sample itself final
                if self._att_smoother is None:
                    last_att = self.attitude.last_time()
                    final = last_att is not None and tj <= last_att
                else:
                    last_att = self._att_smoother.final_time()
                    final = last_att is not None and tj < last_att
                if final and gsm is not None:
                    last_g = gsm.final_time()
                    final = last_g is not None and tj <= last_g
                if len(self._gimbal_earth) >= 16 and tj not in self._gimbal_earth:
                    self._gimbal_earth.pop(next(iter(self._gimbal_earth)))
                self._gimbal_earth[tj] = (qg, None if final else stamp)
            else:
                qg = vals[j, :4] if gsm is None else gsm.row(j)
            earth.append(qg)
        qe = earth[0] if len(earth) == 1 else slerp4(earth[0], earth[1], b.a)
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

    def position_in_home(self, pose: CameraPose) -> np.ndarray:
        """(3,) the vehicle position of ``pose`` in NED around ``home`` (the first global fix), the
        frame in which latitude / longitude are converted (``ned_to_geodetic(*p, *store.home)``).

        'global' poses are in it already. A 'local' position (LOCAL_POSITION_NED, around the EKF
        origin) is shifted by the EKF origin's position in that frame, o(t) = g(t) − l(t), both
        series read at the pose's time by the one rule (mav.series.bracket; the offset is constant
        between EKF resets, so it is also held up to position_max_gap_s past either series' end).
        Without a global position near t (or before any fix: ``home`` None) the local position is
        returned as it is.
        """
        p = np.asarray(pose.position_ned, dtype=np.float64)
        if pose.position_frame == "global":
            return p
        c = self.config
        with self._lock:
            gap = c.position_max_gap_s
            glob = self._interp_series(self.global_, pose.unix_time, gap, gap)
            local = self._interp_series(self.local, pose.unix_time, gap, gap)
        if glob is None or local is None:
            return p
        return p + (glob[:3] - local)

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


def _rates(msg) -> np.ndarray:
    """(3,) body rates (rad/s) of an ATTITUDE / ATTITUDE_QUATERNION message; NaN where not finite."""
    w = np.array([getattr(msg, k, np.nan) for k in ("rollspeed", "pitchspeed", "yawspeed")], dtype=np.float64)
    return np.where(np.isfinite(w), w, np.nan)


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
    from dmtrack.config import section_from_dict

    return section_from_dict(TelemetryConfig, data, "telemetry", file)


def load_telemetry_config(path) -> TelemetryConfig:
    """TelemetryConfig from a YAML file: its ``telemetry:`` section, or the whole file when absent."""
    from pathlib import Path

    from dmtrack.config import read_yaml

    path = Path(path)
    data = read_yaml(path)
    if isinstance(data, dict) and "telemetry" in data:
        data = data["telemetry"]
    return telemetry_config_from_dict(data, file=path)
