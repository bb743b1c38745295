"""MAVLink side of dmtrack-companion: link, telemetry store, time alignment, log readers.

Importing any part of ``mav`` sets ``MAVLINK20=1`` before pymavlink loads (see ``mav._pymavlink``).
``mav`` never imports torch; it may import ``dmtrack.geometry`` (pure numpy) for poses.
"""
from mav import _pymavlink  # noqa: F401  (MAVLINK20=1 before anything else touches pymavlink)

__all__ = ["_pymavlink"]
