"""The telemetry streams the companion needs, asked of the autopilot (once it is heard), and checked.

Camera-motion compensation and geolocation need the vehicle attitude fast (ATTITUDE ≥ 50 Hz), the
position, the autopilot's clock and the gimbal's attitude. ArduPilot's stream rates depend on its
SRx_ parameters and PX4's on its MAVLink mode, so the companion asks: MAV_CMD_SET_MESSAGE_INTERVAL
(param1 message id, param2 interval µs) to the autopilot for each stream, again every
``resend_s`` while a stream is short, and once ``check_after_s`` have passed it compares the rate
it measures over the last ``window_s`` with the one it asked for: a stream below
``min_fraction`` of it is reported (log and, through the caller, STATUSTEXT "<NAME> <x> Hz, asked
<y>") once, until it recovers.
"""
from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass

from mav._pymavlink import mavlink

log = logging.getLogger(__name__)

__all__ = ["StreamRequestConfig", "StreamRequests"]


@dataclass(frozen=True)
class StreamRequestConfig:
    """rates_hz: (message name, Hz) pairs asked of the autopilot; the others as in the module docstring."""

    rates_hz: tuple[tuple[str, float], ...] = (
        ("ATTITUDE", 50.0), ("GLOBAL_POSITION_INT", 10.0), ("SYSTEM_TIME", 2.0), ("GIMBAL_DEVICE_ATTITUDE_STATUS", 20.0),
    )
    check_after_s: float = 5.0
    resend_s: float = 10.0
    window_s: float = 3.0
    min_fraction: float = 0.6

    def __post_init__(self) -> None:
        for name, hz in self.rates_hz:
            if not hasattr(mavlink, f"MAVLINK_MSG_ID_{name}"):
                raise ValueError(f"StreamRequestConfig.rates_hz: {name!r} is not a MAVLink message")
            if not (math.isfinite(hz) and 0 < hz <= 400):
                raise ValueError(f"StreamRequestConfig.rates_hz: {name} at {hz!r} Hz is not in (0, 400]")
        for k in ("check_after_s", "resend_s", "window_s"):
            if not getattr(self, k) > 0:
                raise ValueError(f"StreamRequestConfig.{k} must be > 0")
        if not 0 < self.min_fraction <= 1:
            raise ValueError("StreamRequestConfig.min_fraction must be in (0, 1]")


class StreamRequests:
    """``observe(msg, now)`` every received message; ``tick(now) -> (commands, reports)``:
    SET_MESSAGE_INTERVAL commands to send, and "NAME at x Hz, asked y" texts newly short.

    ``sources``: the (sysid, compid) a stream is counted from — the autopilot, and the gimbal
    device for GIMBAL_DEVICE_ATTITUDE_STATUS. ``now`` is the run's interval clock (mav.clock).
    """

    def __init__(self, config: StreamRequestConfig, autopilot: tuple[int, int], sources=None, mav=None) -> None:
        self.config = config
        self.autopilot = tuple(autopilot)
        self.sources = set(sources or ()) | {self.autopilot}
        self.mav = mav or mavlink.MAVLink(None)
        self._wanted = dict(config.rates_hz)
        self._arrivals: dict[str, deque] = {n: deque() for n in self._wanted}
        self._started: float | None = None
        self._last_sent: float = -math.inf
        self._short: set[str] = set()

    def observe(self, msg, now: float) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._started is None and src == self.autopilot:
            self._started = now                  # nothing is asked or checked before the autopilot is heard
        q = self._arrivals.get(msg.get_type())
        if q is not None and src in self.sources:
            q.append(now)

    def rate(self, name: str, now: float) -> float:
        q = self._arrivals[name]
        while q and q[0] < now - self.config.window_s:
            q.popleft()
        return len(q) / self.config.window_s

    def tick(self, now: float) -> tuple[list, list[str]]:
        c = self.config
        if self._started is None:
            return [], []
        cmds, reports = [], []
        checking = now - self._started >= c.check_after_s
        short = {n for n in self._wanted if checking and self.rate(n, now) < c.min_fraction * self._wanted[n]}
        if now - self._last_sent >= c.resend_s and (not checking or short):
            self._last_sent = now
            for name in (short if checking else self._wanted):
                mid = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
                cmds.append(self.mav.command_long_encode(
                    *self.autopilot, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                    float(mid), 1e6 / self._wanted[name], 0, 0, 0, 0, 0))
        for name in sorted(short - self._short):
            text = f"{name} {self.rate(name, now):.0f} Hz, asked {self._wanted[name]:.0f}"   # ≤ 50 bytes
            log.warning("%s", text)
            reports.append(text)
        for name in self._short - short:
            log.info("telemetry %s back at %.0f Hz", name, self.rate(name, now))
        self._short = short if checking else self._short
        return cmds, reports
