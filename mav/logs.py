"""Readers for recorded telemetry: MAVLink .tlog (pymavlink) and PX4 ULog (pyulog, optional).

tlog: records of an 8-byte big-endian UNIX-µs stamp + one raw MAVLink packet (DESIGN.md §3),
replayed through :class:`mav.connection.MavLink` (so live and replay share one path) into a
:class:`mav.telemetry.TelemetryStore`. Corrupt bytes (pymavlink's BAD_DATA), record stamps that
jump or run backwards, ids outside the dialect, and a truncated last record are logged, naming the
file and what is wrong, and counted in :class:`TlogReport`; reading goes on past them.

ULog: ``vehicle_attitude`` (q, w first) and ``vehicle_local_position`` (x, y, z NED) with their
boot-µs ``timestamp``; UNIX time from ``vehicle_gps_position`` / ``sensor_gps`` ``time_utc_usec``
when the log has GPS time (``o = median(time_utc_usec − timestamp)``), otherwise boot seconds.
pyulog is an optional extra (``pip install dmtrack-companion[ulog]``), imported only when a ULog is
read.
"""
from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mav.connection import MavLink
from mav.telemetry import TelemetryConfig, TelemetryStore

log = logging.getLogger(__name__)

__all__ = ["TlogReport", "iter_tlog", "load_tlog_store", "ULogSeries", "read_ulog", "load_ulog_store", "ULogUnavailable"]


@dataclass
class TlogReport:
    """What reading a tlog found.

    messages          int      packets decoded
    bad_data          int      corrupt packets skipped
    truncated_bytes   int      bytes of an incomplete last record (0 = file ends cleanly)
    bad_stamps        int      records whose stamp ran backwards or jumped more than a day
    first_stamp, last_stamp   float | None   record stamps (UNIX s) of the first/last packet
    types             Counter  packets by message type
    """

    path: str
    messages: int = 0
    bad_data: int = 0
    truncated_bytes: int = 0
    bad_stamps: int = 0
    first_stamp: float | None = None
    last_stamp: float | None = None
    types: Counter = field(default_factory=Counter)


def iter_tlog(path: str | Path, report: TlogReport | None = None, replay_speed: float | None = None):
    """Yield the messages of a tlog (fast, or paced × replay_speed); fills ``report`` when given."""
    path = Path(path)
    rep = report if report is not None else TlogReport(str(path))
    link = MavLink(f"file:{path}", replay_speed=replay_speed)
    last = None
    try:
        while True:
            msg = link.recv(timeout=1.0 if replay_speed else 0.0)
            if msg is None:
                if link.eof:
                    break
                continue
            ts = float(getattr(msg, "_timestamp", math.nan))
            if last is not None and (ts < last - 1.0 or ts > last + 86400.0):
                rep.bad_stamps += 1
                if rep.bad_stamps == 1 or rep.bad_stamps % 100 == 0:
                    log.warning("tlog %s: record stamp %.3f after %.3f (%s) is implausible (#%d)", path, ts, last, msg.get_type(), rep.bad_stamps)
            else:
                last = ts
            if rep.first_stamp is None:
                rep.first_stamp = ts
            rep.last_stamp = ts
            rep.messages += 1
            rep.types[msg.get_type()] += 1
            yield msg
    finally:
        rep.bad_data = link.stats["bad_data"]
        rep.truncated_bytes = link.stats["truncated_bytes"]
        link.close()
    if rep.bad_data:
        log.warning("tlog %s: %d corrupt packet(s) skipped", path, rep.bad_data)
    if rep.messages == 0:
        log.warning("tlog %s: no MAVLink packet could be read", path)


def load_tlog_store(
    path: str | Path, config: TelemetryConfig = TelemetryConfig(), store: TelemetryStore | None = None
) -> TelemetryStore:
    """Read a whole tlog into a TelemetryStore (``store.tlog_report`` holds the TlogReport).

    The store's capacity should cover the flight for offline use (``TelemetryConfig(capacity=...)``);
    this function raises it automatically to the number of packets in the file when the default
    would drop early samples.
    """
    path = Path(path)
    if store is None:
        size = path.stat().st_size if path.is_file() else 0
        need = max(config.capacity, size // 30)  # ≥ one slot per packet (smallest records ~30 bytes)
        if need > config.capacity:
            from dataclasses import replace

            config = replace(config, capacity=int(need))
        store = TelemetryStore(config)
    rep = TlogReport(str(path))
    for msg in iter_tlog(path, rep):
        store.handle(msg)
    store.tlog_report = rep
    s = store.summary()
    log.info(
        "tlog %s: %d packets, %d attitude samples over %s, time source %s, dropped %s",
        path, rep.messages, s["attitude_samples"], s["time_range"], s["time_source"], s["dropped"] or "none",
    )
    return store


# -- ULog -----------------------------------------------------------------------------------------

class ULogUnavailable(ImportError):
    """pyulog is not installed."""


@dataclass(frozen=True)
class ULogSeries:
    """Attitude and position series of a ULog.

    attitude_t    (N,)   s   sample times (UNIX when ``unix_offset`` is set, else boot seconds)
    attitude_q    (N, 4)     body → NED quaternion (w, x, y, z)
    position_t    (M,)   s
    position_ned  (M, 3) m   local NED (x north, y east, z down)
    unix_offset   float | None   UNIX − boot seconds (from GPS time), None when the log has none
    """

    path: str
    attitude_t: np.ndarray
    attitude_q: np.ndarray
    position_t: np.ndarray
    position_ned: np.ndarray
    unix_offset: float | None


def _import_pyulog():
    try:
        from pyulog import ULog
    except ImportError as exc:
        raise ULogUnavailable(
            "reading a ULog needs pyulog: pip install pyulog (or dmtrack-companion[ulog])"
        ) from exc
    return ULog


#: message types of a ULog's definitions section (PX4 docs, ULog file format: B flag bits, F format,
#: I info, M info multiple, P parameter, Q parameter default); A / L / C start the data section
_ULOG_DEFINITIONS, _ULOG_DATA = b"BFIMPQ", b"ALC"


def check_ulog_definitions(path: str | Path) -> None:
    """ValueError naming the file when the header or definitions section is not well formed.

    pyulog's recovery from a corrupt definitions section can loop for ever (it seeks back by more
    than it read near a message that overruns the file), so the section is walked here first:
    every message must be of a definitions type and fit in the file, up to the first data message.
    """
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        if f.read(7) != b"ULog\x01\x12\x35":
            raise ValueError(f"ULog {path}: not a ULog file (bad header)")
        pos = 16
        f.seek(pos)
        while True:
            head = f.read(3)
            if len(head) < 3:
                return
            n, kind = int.from_bytes(head[:2], "little"), head[2:3]
            if kind in _ULOG_DATA:
                return
            if kind not in _ULOG_DEFINITIONS or pos + 3 + n > size:
                raise ValueError(f"ULog {path}: corrupt definitions section: message {kind!r} of {n} bytes at byte {pos}")
            pos += 3 + n
            f.seek(pos)


def read_ulog(path: str | Path) -> ULogSeries:
    """Attitude/position series of a PX4 ULog (see the module docstring). Raises ULogUnavailable
    without pyulog, ValueError naming the file when it has no vehicle_attitude."""
    ULog = _import_pyulog()
    path = Path(path)
    topics = ["vehicle_attitude", "vehicle_local_position", "vehicle_gps_position", "sensor_gps"]
    check_ulog_definitions(path)
    try:
        ulog = ULog(str(path), topics)
    except Exception as exc:  # noqa: BLE001 - pyulog raises several types for a bad file
        raise ValueError(f"ULog {path}: cannot be read ({type(exc).__name__}: {exc})") from exc
    data = {}
    for d in ulog.data_list:
        if d.multi_id == 0 or d.name not in data:
            data[d.name] = d.data
    if "vehicle_attitude" not in data:
        raise ValueError(f"ULog {path}: no vehicle_attitude topic")
    att = data["vehicle_attitude"]
    t_att = att["timestamp"].astype(np.float64) * 1e-6
    q = np.stack([att[f"q[{i}]"] for i in range(4)], axis=1).astype(np.float64)  # (N,4)
    good = np.all(np.isfinite(q), axis=1) & (np.linalg.norm(q, axis=1) > 0.5)
    if not np.all(good):
        log.warning("ULog %s: %d vehicle_attitude sample(s) not finite or not unit, dropped", path, int((~good).sum()))
    t_att, q = t_att[good], q[good] / np.linalg.norm(q[good], axis=1, keepdims=True)
    if "vehicle_local_position" in data:
        lp = data["vehicle_local_position"]
        t_pos = lp["timestamp"].astype(np.float64) * 1e-6
        pos = np.stack([lp["x"], lp["y"], lp["z"]], axis=1).astype(np.float64)
        ok = np.all(np.isfinite(pos), axis=1)
        t_pos, pos = t_pos[ok], pos[ok]
    else:
        t_pos, pos = np.empty(0), np.empty((0, 3))
    offset = None
    for name in ("vehicle_gps_position", "sensor_gps"):
        g = data.get(name)
        if g is not None and "time_utc_usec" in g:
            utc = g["time_utc_usec"].astype(np.float64)
            ok = utc > 0
            if np.any(ok):
                offset = float(np.median(utc[ok] * 1e-6 - g["timestamp"][ok].astype(np.float64) * 1e-6))
                break
    if offset is None:
        log.info("ULog %s: no GPS time; times are boot seconds", path)
    else:
        t_att = t_att + offset
        t_pos = t_pos + offset
    return ULogSeries(str(path), t_att, q, t_pos, pos, offset)


def load_ulog_store(path: str | Path, config: TelemetryConfig = TelemetryConfig()) -> TelemetryStore:
    """A TelemetryStore filled from a ULog (attitude + local position; capacity raised to fit)."""
    from dataclasses import replace

    s = read_ulog(path)
    need = max(config.capacity, len(s.attitude_t) + 1, len(s.position_t) + 1)
    store = TelemetryStore(replace(config, capacity=int(need)))
    for t, q in zip(s.attitude_t, s.attitude_q):
        store.add_attitude(float(t), q)
    for t, p in zip(s.position_t, s.position_ned):
        store.add_local_position(float(t), p)
    store.ulog_series = s
    return store
