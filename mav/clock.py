"""The run's clocks: one interval clock for schedules and timeouts, UNIX time only for stamps.

=================  ===================================  ===============================================
clock              live                                 replay (--mav x.tlog)
=================  ===================================  ===============================================
``now()``          ``time.monotonic()``: heartbeat and  the replay clock (the frame's time stamp), so a
                   stream schedules, command rate       replay is deterministic
                   limits, resolve timeouts, the
                   follow stream — never stalled or
                   doubled by a wall-clock step (NTP,
                   a companion computer without RTC)
``unix()``         ``time.time()`` — only to stamp      the replay clock (frames are stamped in UNIX
                   (TIMESYNC ts1, log records)          time)
``boot_ms(t)``     ms since the companion started: ``time_boot_ms`` of everything we send, FOLLOW_TARGET
                   ``timestamp``, setpoints (uint32, wraps after 49.7 days)
=================  ===================================  ===============================================

Data ages (the safety gate's telemetry and target ages) compare data stamps with each other in
the data's own (UNIX) base; they do not use ``now()``.
"""
from __future__ import annotations

import time

__all__ = ["RunClock"]


class RunClock:
    """``now()`` / ``unix()`` / ``boot_ms()`` for a live run or a replay (module docstring).

    Replay: ``advance(t)`` moves the clock to the frame's stamp (never backwards); live: the
    injected ``monotonic`` / ``wall`` functions (``time.monotonic`` / ``time.time``).
    """

    def __init__(self, replay: bool = False, monotonic=time.monotonic, wall=time.time) -> None:
        self.replay = bool(replay)
        self._monotonic = monotonic
        self._wall = wall
        self._replay_t: float | None = None
        self._boot = None if self.replay else monotonic()

    def advance(self, replay_time: float) -> None:
        """Replay: the run clock is now ``replay_time`` (its first value is the companion's boot)."""
        t = float(replay_time)
        if self._boot is None:
            self._boot = t
        if self._replay_t is None or t > self._replay_t:
            self._replay_t = t

    def now(self) -> float:
        """Interval / schedule time (s)."""
        if self.replay:
            return 0.0 if self._replay_t is None else self._replay_t
        return self._monotonic()

    def unix(self) -> float:
        """UNIX time (s), for stamps only."""
        return self.now() if self.replay else self._wall()

    def boot_ms(self, t: float | None = None) -> int:
        """Milliseconds since the companion's boot at run time ``t`` (default now), as uint32."""
        t = self.now() if t is None else t
        boot = t if self._boot is None else self._boot
        return int((t - boot) * 1000) & 0xFFFFFFFF
