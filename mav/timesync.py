"""Autopilot boot time → UNIX time, robust to jitter, with reboot (clock jump) detection.

Every timed MAVLink message carries the sender's own boot clock (``time_boot_ms``). We map it
to UNIX seconds with an offset ``o`` so that ``t_unix = t_boot + o``, estimated from one of:

``system_time``  SYSTEM_TIME: ``o_i = time_unix_usec·1e-6 − time_boot_ms·1e-3`` (the autopilot's
                 own UNIX clock, GPS-disciplined on a real vehicle). Both fields are sampled
                 together, so the noise is small and symmetric: ``o = median(o_i)`` over the
                 last ``system_time_window`` samples. ``time_unix_usec = 0`` (no GPS time yet) is
                 ignored.
``timesync``     TIMESYNC replies to *our* requests (``tc1 ≠ 0``; ``ts1`` our UNIX ns at sending,
                 ``tc1`` the autopilot's boot ns at reception): round trip ``ρ = t_recv − ts1``,
                 ``o_i = ts1 + ρ/2 − tc1``; the sample with the smallest ρ is used.
``receive``      Any message's receive time: ``r_i = t_recv − t_boot = o + delay_i`` with
                 ``delay_i ≥ 0``, so ``o ≈ min(r_i)`` over the last ``receive_window`` samples (the
                 least-delayed packet). Autopilot TIMESYNC requests (``tc1 = 0``, ``ts1`` its
                 boot ns) carry the same one-way information as any timed message and
                 are not used (nor for reboot detection: their clock is not specified to be
                 ``time_boot_ms``'s); answer them with :func:`timesync_reply`.

``auto`` (default) prefers system_time, then timesync, then receive. The receive clock (this
computer, or the tlog's record stamps) and the autopilot's UNIX clock need not agree (ArduPilot
SITL logs differ by seconds): their difference ``skew = o_system − o_receive`` is measured whenever
both exist, logged when larger than ``skew_warn_s``, and carried across reboots so that a
receive-based mapping right after a reboot is already in the autopilot's UNIX time base.

Reboots. ``time_boot_ms`` going backwards by more than ``reboot_backjump_s`` (or going backwards
at all while the receive time advanced by more than that) starts a new *epoch*: every estimator is
cleared and the mapping is rebuilt from the first message of the new epoch (receive + carried skew),
then refined as soon as SYSTEM_TIME arrives. Smaller backward steps are reordered packets, left to
the caller to drop.

Frames on the receive clock. A live camera's frames are stamped with this computer's clock, so
telemetry must be mapped on it too. With ``frames_on_receive_clock`` (the app sets it on a live
link) an autopilot whose UNIX clock disagrees with the receive clock by more than ``skew_warn_s``
(no GPS time yet, a boot-relative SYSTEM_TIME, a log played back as a live link) is mapped on the
receive clock instead — TIMESYNC (our own clock) when there are round trips, else the receive
estimate — with one warning; an autopilot that agrees keeps its SYSTEM_TIME mapping.

Before any mapping exists in an epoch, ``auto`` waits up to ``mapping_wait_s`` of boot time for a
SYSTEM_TIME (when no skew is known yet) rather than guess with the receive clock; callers queue
samples meanwhile (``ready`` is False).

A mapping that changes by more than ``max_step_s`` at once (source switch, e.g. GPS time appearing
mid-flight) increments ``generation``: a consumer must not interpolate across generations.
"""
from __future__ import annotations

import logging
import math
import statistics
from collections import deque
from dataclasses import dataclass

log = logging.getLogger(__name__)

__all__ = ["TimeSyncConfig", "AutopilotClock", "SOURCES", "timesync_request", "timesync_reply"]

SOURCES = ("auto", "system_time", "timesync", "receive")


@dataclass(frozen=True)
class TimeSyncConfig:
    """Time alignment settings.

    source              str    'auto' | 'system_time' | 'timesync' | 'receive' (see module doc)
    system_time_window  int    SYSTEM_TIME samples in the median (trades jitter vs drift tracking)
    receive_window      int    receive samples in the minimum (longer: lower delay floor, slower drift)
    timesync_window     int    TIMESYNC round trips kept
    reboot_backjump_s   float  time_boot_ms going back more than this is a reboot
    mapping_wait_s      float  auto: boot seconds to wait for SYSTEM_TIME before using receive time
    max_step_s          float  a mapping change larger than this starts a new generation
    skew_warn_s         float  warn when the autopilot's UNIX clock and the receive clock differ more
    max_timesync_rtt_s  float  TIMESYNC replies with a longer (or negative) round trip are not ours
    frames_on_receive_clock  bool  frames are stamped on the receive clock: map a disagreeing
                               autopilot UNIX clock on the receive clock (module docstring)
    """

    source: str = "auto"
    system_time_window: int = 16
    receive_window: int = 64
    timesync_window: int = 16
    reboot_backjump_s: float = 1.0
    mapping_wait_s: float = 1.0
    max_step_s: float = 0.05
    skew_warn_s: float = 1.0
    max_timesync_rtt_s: float = 1.0
    frames_on_receive_clock: bool = False

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"TimeSyncConfig.source: {self.source!r} is not one of {', '.join(SOURCES)}")
        for name in ("system_time_window", "receive_window", "timesync_window"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"TimeSyncConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("reboot_backjump_s", "mapping_wait_s", "max_step_s", "skew_warn_s", "max_timesync_rtt_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"TimeSyncConfig.{name} must be a finite number >= 0, got {v!r}")


class AutopilotClock:
    """Maps one sender's boot clock to UNIX seconds (see the module docstring).

    Attributes
    ----------
    epoch : int        increments at each detected reboot
    generation : int   increments at each reboot and at each mapping step > max_step_s
    source : str|None  estimator in use now ('system_time' | 'timesync' | 'receive'), None = no mapping
    skew : float|None  o_system − o_receive (seconds), kept across reboots
    reboots : int
    """

    def __init__(self, config: TimeSyncConfig = TimeSyncConfig(), name: str = "autopilot") -> None:
        self.config = config
        self.name = name
        self.epoch = 0
        self.generation = 0
        self.reboots = 0
        self.skew: float | None = None
        self._skew_warned = False
        self._offset: float | None = None
        self.source: str | None = None
        self._source_before_reboot: str | None = None
        self._reset_epoch()

    def _reset_epoch(self) -> None:
        c = self.config
        self._sys = deque(maxlen=int(c.system_time_window))   # o_i from SYSTEM_TIME
        self._sys_est: float | None = None                     # median(self._sys)
        self._recv = deque(maxlen=int(c.receive_window))       # r_i = t_recv - t_boot
        self._ts = deque(maxlen=int(c.timesync_window))        # (rtt, o_i)
        self._max_boot: float | None = None
        self._recv_at_max: float | None = None
        self._first_boot: float | None = None

    # -- observations -----------------------------------------------------------------------------
    def observe(self, boot_s: float, recv_unix: float | None = None) -> str:
        """Feed a message's boot time (s) and receive time (UNIX s). Returns 'ok' | 'reboot' | 'late'.

        'late' = a small backward step (reordered packet): the caller should drop that sample.
        'reboot' = a new epoch started with this message (estimators cleared).
        """
        if not math.isfinite(boot_s):
            return "late"
        status = "ok"
        if self._max_boot is not None and boot_s < self._max_boot:
            back = self._max_boot - boot_s
            advanced = (
                recv_unix is not None and self._recv_at_max is not None
                and recv_unix - self._recv_at_max > self.config.reboot_backjump_s
            )
            if back > self.config.reboot_backjump_s or advanced:
                self._reboot(boot_s, back)
                status = "reboot"
            else:
                return "late"
        if self._max_boot is None or boot_s >= self._max_boot:
            self._max_boot = boot_s
            self._recv_at_max = recv_unix
        if self._first_boot is None:
            self._first_boot = boot_s
        if recv_unix is not None and math.isfinite(recv_unix):
            self._recv.append(recv_unix - boot_s)
        self._update()
        return status

    def _reboot(self, boot_s: float, back: float) -> None:
        self.epoch += 1
        self.reboots += 1
        self.generation += 1
        log.warning(
            "%s clock: time_boot_ms went back %.3f s (to %.3f s): reboot, time mapping reset (epoch %d)",
            self.name, back, boot_s, self.epoch,
        )
        self._reset_epoch()
        self._source_before_reboot = self.source
        self._offset = None
        self.source = None

    def add_system_time(self, time_unix_usec: int, time_boot_ms: int, recv_unix: float | None = None) -> str:
        """SYSTEM_TIME sample. Returns observe()'s status, or 'no_unix' when time_unix_usec is 0."""
        boot_s = time_boot_ms * 1e-3
        status = self.observe(boot_s, recv_unix)
        if status == "late":
            return status
        if not time_unix_usec:
            if self.config.frames_on_receive_clock and not self._skew_warned:
                self._skew_warned = True
                log.warning("%s clock: SYSTEM_TIME has no UNIX time (time_unix_usec 0: no GPS time yet); "
                            "telemetry is mapped on the receive clock", self.name)
            return "no_unix"
        self._sys.append(time_unix_usec * 1e-6 - boot_s)
        self._sys_est = statistics.median(self._sys)
        self._update()
        return status

    def add_timesync(self, tc1: int, ts1: int, recv_unix: float) -> str:
        """TIMESYNC (ns fields). tc1 ≠ 0: reply to our request (ts1 our UNIX ns at sending, tc1
        the autopilot's boot ns) -> round-trip sample. tc1 = 0 is the autopilot's own request: its
        ts1 adds nothing to the receive estimator and its clock is not specified to be
        time_boot_ms's, so it is not used ('request'). Returns a status."""
        if tc1 == 0:
            return "request"
        sent = ts1 * 1e-9
        rtt = recv_unix - sent
        if not (0.0 <= rtt <= self.config.max_timesync_rtt_s):
            return "not_ours"
        status = self.observe(tc1 * 1e-9, None)
        if status == "late":
            return status
        self._ts.append((rtt, sent + rtt / 2.0 - tc1 * 1e-9))
        self._update()
        return status

    # -- estimate ---------------------------------------------------------------------------------
    def _estimates(self) -> dict[str, float]:
        est = {}
        if self._sys_est is not None:
            est["system_time"] = self._sys_est
        if self._ts:
            est["timesync"] = min(self._ts)[1]
        if self._recv:
            est["receive"] = float(min(self._recv))
        return est

    def _update(self) -> None:
        est = self._estimates()
        if "system_time" in est and "receive" in est:
            self.skew = est["system_time"] - est["receive"]
            if abs(self.skew) > self.config.skew_warn_s and not self._skew_warned:
                self._skew_warned = True
                if self.config.frames_on_receive_clock:
                    log.warning(
                        "%s clock: the autopilot's UNIX time (SYSTEM_TIME) and this computer's clock differ by "
                        "%.3f s (no GPS time yet, a boot-relative clock, or a log played back); the frames are "
                        "stamped on this computer's clock, so telemetry is mapped on the receive clock",
                        self.name, self.skew)
                else:
                    log.warning(
                        "%s clock: the autopilot's UNIX time (SYSTEM_TIME) and the receive clock differ by %.3f s; "
                        "frame times must be in the autopilot's UNIX time (or use time source 'receive')",
                        self.name, self.skew,
                    )
        src = self.config.source
        offset, used = None, None
        on_receive = (self.config.frames_on_receive_clock and self.skew is not None
                      and abs(self.skew) > self.config.skew_warn_s)
        if src == "auto" and on_receive:
            # on the receive clock: our own TIMESYNC round trips, else the least-delayed packet
            if "timesync" in est:
                offset, used = est["timesync"], "timesync"
            elif "receive" in est:
                offset, used = est["receive"], "receive"
        elif src == "auto":
            if "system_time" in est:
                offset, used = est["system_time"], "system_time"
            elif "timesync" in est:
                offset, used = est["timesync"], "timesync"
            elif "receive" in est:
                waited = self._max_boot is not None and self._first_boot is not None and (
                    self._max_boot - self._first_boot >= self.config.mapping_wait_s
                )
                if self.skew is not None:
                    offset, used = est["receive"] + self.skew, "receive"
                elif waited or self._source_before_reboot == "receive":
                    # (no SYSTEM_TIME before the reboot either: nothing to wait for)
                    offset, used = est["receive"], "receive"
        elif src in est:
            offset, used = est[src], src
        if offset is None:
            return
        if self._offset is not None and abs(offset - self._offset) > self.config.max_step_s:
            self.generation += 1
            log.warning(
                "%s clock: mapping stepped by %.3f s (%s -> %s); not interpolating across it",
                self.name, offset - self._offset, self.source, used,
            )
        if used != self.source:
            log.info("%s clock: time mapping from %s (offset %.6f s)", self.name, used, offset)
        self._offset, self.source = offset, used

    @property
    def ready(self) -> bool:
        """A mapping exists in the current epoch."""
        return self._offset is not None

    @property
    def offset(self) -> float | None:
        """o in t_unix = t_boot + o (seconds), or None."""
        return self._offset

    def to_unix(self, boot_s: float) -> float | None:
        """UNIX seconds of a boot time in the current epoch, or None without a mapping."""
        return None if self._offset is None else boot_s + self._offset


def timesync_request(now_unix: float) -> dict:
    """Fields of a TIMESYNC request from us: ``link.mav.timesync_send(**timesync_request(time.time()))``.

    tc1 = 0, ts1 = our UNIX time in ns; the autopilot's reply (tc1 = its boot ns, ts1 echoed) feeds
    the round-trip estimator (``AutopilotClock.add_timesync``, via ``TelemetryStore.handle``).
    """
    return {"tc1": 0, "ts1": int(round(now_unix * 1e9))}


def timesync_reply(tc1: int, ts1: int, now_unix: float) -> dict | None:
    """Fields of our answer to a peer's TIMESYNC request (tc1 = 0), or None for a reply.

    tc1 = our UNIX time in ns at reception, ts1 = the request's ts1 (echoed).
    """
    if tc1 != 0:
        return None
    return {"tc1": int(round(now_unix * 1e9)), "ts1": int(ts1)}
