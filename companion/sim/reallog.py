"""Real flight attitude (and velocity where present) from a PX4 ULog or a MAVLink tlog.

Both readers return an :class:`AttitudeLog` on a common footing:

* ``t`` (N,) seconds from the first attitude sample (autopilot clock: ULog ``timestamp`` µs,
  tlog ATTITUDE ``time_boot_ms``, never the tlog record time);
* ``rpy`` (N, 3) roll, pitch, yaw in radians, ZYX body→NED, yaw unwrapped (continuous);
* ``vel_t`` (M,) / ``vel`` (M, 3) NED velocity in m/s on the same clock, or None.

ULog: ``vehicle_attitude.q[0..3]`` is the Hamilton quaternion (w, x, y, z) body→NED (PX4), the
velocity comes from ``vehicle_local_position.vx/vy/vz``. tlog: ATTITUDE roll/pitch/yaw and
LOCAL_POSITION_NED vx/vy/vz (read with ``mav.logs.iter_tlog``, the companion's replay reader).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dmtrack.geometry.rotations import matrix_to_euler, quat_to_matrix

log = logging.getLogger(__name__)

__all__ = ["AttitudeLog", "read_attitude_log", "read_ulog_attitude", "read_tlog_attitude"]


@dataclass(frozen=True)
class AttitudeLog:
    source: str
    t: np.ndarray
    rpy: np.ndarray
    vel_t: np.ndarray | None = None
    vel: np.ndarray | None = None

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    def sample(self, times: np.ndarray, offset_s: float = 0.0) -> tuple[np.ndarray, np.ndarray | None]:
        """Attitude (len(times), 3) and velocity (or None) at ``times`` seconds from ``offset_s``.

        Times beyond the log are mirrored back into it (ping-pong), so a short log still gives a
        continuous path of any length.
        """
        dur = self.duration - offset_s
        if dur <= 0.1:
            raise ValueError(f"{self.source}: offset {offset_s} s leaves no attitude data (log is {self.duration:.1f} s)")
        tt = np.asarray(times, dtype=np.float64) - float(times[0])
        period = 2.0 * dur
        ph = np.mod(tt, period)
        local = np.where(ph <= dur, ph, period - ph) + offset_s + self.t[0]
        rpy = np.stack([np.interp(local, self.t, self.rpy[:, i]) for i in range(3)], axis=1)
        vel = None
        if self.vel is not None and self.vel_t is not None and len(self.vel_t) > 1:
            sign = np.where(ph <= dur, 1.0, -1.0)[:, None]  # reversed time reverses velocity
            vel = np.stack([np.interp(local, self.vel_t, self.vel[:, i]) for i in range(3)], axis=1) * sign
        return rpy, vel


def read_ulog_attitude(path: str | Path) -> AttitudeLog:
    """vehicle_attitude + vehicle_local_position from a PX4 ULog (needs pyulog)."""
    try:
        from pyulog import ULog
    except ImportError as exc:  # optional dependency (extra "ulog")
        raise ImportError("reading .ulg files needs pyulog (pip install pyulog)") from exc
    from mav.logs import check_ulog_definitions

    check_ulog_definitions(path)  # pyulog can loop for ever on a corrupt definitions section
    try:
        ulog = ULog(str(path), ["vehicle_attitude", "vehicle_local_position"])
    except Exception as exc:  # noqa: BLE001 - pyulog raises many types on a bad file (as mav.logs.read_ulog)
        raise ValueError(f"{path}: not a readable ULog ({type(exc).__name__}: {exc})") from None
    att = [d for d in ulog.data_list if d.name == "vehicle_attitude" and d.multi_id == 0]
    if not att or any(f"q[{i}]" not in att[0].data for i in range(4)):
        raise ValueError(f"{path}: no vehicle_attitude topic with q[0..3]")
    a = att[0].data
    t = a["timestamp"].astype(np.float64) * 1e-6
    q = np.stack([a[f"q[{i}]"] for i in range(4)], axis=1).astype(np.float64)
    ok = np.isfinite(t) & np.all(np.isfinite(q), axis=1) & (np.linalg.norm(q, axis=1) > 0.5)
    t, q = t[ok], q[ok]
    if len(t) < 2:
        raise ValueError(f"{path}: field 'vehicle_attitude.q': fewer than two valid samples")
    roll, pitch, yaw = matrix_to_euler(quat_to_matrix(q))
    rpy = np.stack([roll, pitch, np.unwrap(yaw)], axis=1)
    t0 = t[0]
    vel_t = vel = None
    lp = [d for d in ulog.data_list if d.name == "vehicle_local_position" and d.multi_id == 0]
    if lp and all(k in lp[0].data for k in ("timestamp", "vx", "vy", "vz")):
        d = lp[0].data
        vt = d["timestamp"].astype(np.float64) * 1e-6
        v = np.stack([d["vx"], d["vy"], d["vz"]], axis=1).astype(np.float64)
        good = np.all(np.isfinite(v), axis=1)
        if good.sum() > 1:
            vel_t, vel = vt[good] - t0, v[good]
    return AttitudeLog(str(path), t - t0, rpy, vel_t, vel)


def read_tlog_attitude(path: str | Path) -> AttitudeLog:
    """ATTITUDE + LOCAL_POSITION_NED from a MAVLink tlog (first system that sends ATTITUDE)."""
    from mav.logs import iter_tlog  # the streaming reader the companion replays with (corrupt bytes skipped)

    att, vel = [], []
    sysid = None
    for m in iter_tlog(path):
        kind = m.get_type()
        if kind not in ("ATTITUDE", "LOCAL_POSITION_NED"):
            continue
        src = m.get_srcSystem()
        if sysid is None and kind == "ATTITUDE":
            sysid = src
        if src != sysid:
            continue
        if kind == "ATTITUDE":
            att.append((m.time_boot_ms * 1e-3, m.roll, m.pitch, m.yaw))
        else:
            vel.append((m.time_boot_ms * 1e-3, m.vx, m.vy, m.vz))
    att = [a for a in att if all(math.isfinite(v) for v in a)]
    if len(att) < 2:
        raise ValueError(f"{path}: fewer than two ATTITUDE messages")
    a = np.asarray(att)
    order = np.argsort(a[:, 0], kind="stable")
    a = a[order]
    keep = np.concatenate([[True], np.diff(a[:, 0]) > 0])
    a = a[keep]
    t0 = a[0, 0]
    rpy = np.stack([a[:, 1], a[:, 2], np.unwrap(a[:, 3])], axis=1)
    vel_t = v = None
    if len(vel) > 1:
        b = np.asarray(vel)
        b = b[np.argsort(b[:, 0], kind="stable")]
        b = b[np.concatenate([[True], np.diff(b[:, 0]) > 0])]
        vel_t, v = b[:, 0] - t0, b[:, 1:]
    log.debug("%s: %d ATTITUDE, %d LOCAL_POSITION_NED", path, len(a), len(vel))
    return AttitudeLog(str(path), a[:, 0] - t0, rpy, vel_t, v)


def read_attitude_log(path: str | Path) -> AttitudeLog:
    """Dispatch on the suffix: .ulg → ULog, .tlog/.bin-less MAVLink → tlog."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"attitude log not found: {p}")
    if p.suffix.lower() == ".ulg":
        return read_ulog_attitude(p)
    if p.suffix.lower() in (".tlog", ".mavlink"):
        return read_tlog_attitude(p)
    raise ValueError(f"{p}: unknown log type {p.suffix!r} (expected .ulg or .tlog)")
