"""The one place that imports pymavlink: MAVLink 2 always (DESIGN.md §3).

pymavlink picks its wire protocol from the ``MAVLINK20`` environment variable *when mavutil is
imported*; without it the v1 dialect loads and the camera-tracking and gimbal-v2 messages are
missing. Every module of ``mav/`` imports ``mavutil`` / ``mavlink`` from here, never from pymavlink
directly, so the variable is always set first.

If some other code imported pymavlink before us without ``MAVLINK20``, ``mavutil.mavlink`` is the
v1 dialect; we then switch it with ``mavutil.set_dialect`` (which re-reads the variable) and log it.
"""
from __future__ import annotations

import logging
import os

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402  (must follow the environment variable)

log = logging.getLogger(__name__)

#: pymavlink's default dialect ("all" in 2.4.50: common + ardupilotmega + the others)
DIALECT = getattr(mavutil, "current_dialect", None) or "all"

if getattr(mavutil.mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":  # pragma: no cover - import order
    log.warning("pymavlink was imported before mav/ with MAVLink 1; switching to the MAVLink 2 %s dialect", DIALECT)
    mavutil.set_dialect(DIALECT)

#: the MAVLink 2 dialect module (message classes, enums, MAVLink encoder class)
mavlink = mavutil.mavlink

__all__ = ["mavutil", "mavlink", "DIALECT"]
