"""The MAVLink-store-backed pose provider for ``dmtrack.geometry.cmc`` (which sees only a callable).

``dmtrack.geometry.cmc.TelemetryMotionSource(provider, camera)`` calls ``provider(t)`` with a
frame's exposure time and reads ``provider.last_reason`` when it gets None. A
:class:`~mav.telemetry.TelemetryStore` is such a callable already, answering in the autopilot's UNIX
time base (SYSTEM_TIME). :class:`StorePoseProvider` adds the choice of the *frame* clock:

``frame_clock='autopilot'`` (default)  frame stamps are in the autopilot's UNIX time — frames.csv of
                                       the recordings, or a companion whose clock is NTP/GPS-synced
                                       like the autopilot's: ``pose = store(t)``.
``frame_clock='receive'``              frame stamps are on this computer's clock (or the tlog's record
                                       stamps), which may differ from the autopilot's by seconds (SITL):
                                       ``pose = store(t + skew)``, ``skew = o_system − o_receive``
                                       measured by the store's clock. The skew includes the link's
                                       minimum delay (ms), which the calibrated latency absorbs.
"""
from __future__ import annotations

import logging

from mav.telemetry import TelemetryStore

log = logging.getLogger(__name__)

__all__ = ["StorePoseProvider"]


class StorePoseProvider:
    """``provider(t) -> CameraPose | None`` over a TelemetryStore (see the module docstring)."""

    def __init__(self, store: TelemetryStore, frame_clock: str = "autopilot") -> None:
        if frame_clock not in ("autopilot", "receive"):
            raise ValueError(f"frame_clock: {frame_clock!r} is not one of autopilot, receive")
        self.store = store
        self.frame_clock = frame_clock
        self.last_reason = "no query yet"
        self._warned = False

    def to_store_time(self, t: float) -> float:
        """A frame-clock time in the store's (autopilot UNIX) time base."""
        if self.frame_clock == "autopilot":
            return t
        skew = self.store.clock.skew
        if skew is None:
            if not self._warned:
                self._warned = True
                log.warning("pose provider: frame clock 'receive' but no clock skew measured yet (no SYSTEM_TIME); using 0")
            return t
        return t + skew

    def __call__(self, t: float):
        pose = self.store.pose_at(self.to_store_time(t))
        self.last_reason = self.store.last_reason
        return pose
