"""MAVLink side of dmtrack-companion: link, telemetry store, time alignment, log readers.

Importing any part of ``mav`` sets ``MAVLINK20=1`` before pymavlink loads (see ``mav._pymavlink``).
``mav`` never imports torch; it may import ``dmtrack.geometry`` (pure numpy) for poses.

Main entry points (imported lazily, ``from mav import X`` works)::

    MavLink(url, source_system, source_component, replay_speed=None)   mav.connection
    parse_url(url) -> LinkSpec                                          mav.connection
    TelemetryStore(TelemetryConfig()) ; store.handle(msg) ; store.pose_at(t)   mav.telemetry
    TimeSeries, bracket(series, t, max_gap, hold)                       mav.series (the one hold / gap rule)
    StorePoseProvider(store, frame_clock='autopilot'|'receive')         mav.poses (for dmtrack.geometry.cmc)
    load_tlog_store(path, config) -> TelemetryStore                     mav.logs
    read_ulog(path) / load_ulog_store(path, config)                     mav.logs (needs pyulog)
"""
from mav import _pymavlink  # noqa: F401  (MAVLINK20=1 before anything else touches pymavlink)

_EXPORTS = {
    "MavLink": "mav.connection",
    "LinkConfig": "mav.connection",
    "parse_url": "mav.connection",
    "TelemetryStore": "mav.telemetry",
    "TelemetryConfig": "mav.telemetry",
    "load_telemetry_config": "mav.telemetry",
    "TimeSyncConfig": "mav.timesync",
    "AutopilotClock": "mav.timesync",
    "StorePoseProvider": "mav.poses",
    "load_tlog_store": "mav.logs",
    "read_ulog": "mav.logs",
    "load_ulog_store": "mav.logs",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'mav' has no attribute {name!r}")
