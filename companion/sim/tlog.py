"""MAVLink 2 telemetry log writer (pymavlink), and the schedule of the vehicle's messages.

tlog record = 8-byte big-endian UNIX time in µs (when the ground side *received* the packet) +
the raw MAVLink 2 packet. Each source (sysid, compid) has its own pymavlink ``MAVLink`` encoder,
so sequence numbers run per source as on a real link. Record times are sample time + link
latency + exponential jitter, kept increasing per source (a serial link does not reorder), and
the file is written sorted by record time.

Messages written (``write_vehicle_telemetry``):

| message                        | from    | rate                  | time base                 |
| ------------------------------ | ------- | --------------------- | ------------------------- |
| HEARTBEAT (QUADROTOR, ArduPilot)| 1/1    | 1 Hz                  | —                         |
| SYSTEM_TIME                    | 1/1     | 1 Hz                  | time_unix_usec, time_boot_ms |
| ATTITUDE                       | 1/1     | attitude_rate_hz      | time_boot_ms = sample     |
| LOCAL_POSITION_NED             | 1/1     | position_rate_hz      | time_boot_ms = sample     |
| GLOBAL_POSITION_INT            | 1/1     | position_rate_hz      | time_boot_ms = sample     |
| GIMBAL_DEVICE_ATTITUDE_STATUS  | 1/154   | gimbal.rate_hz        | time_boot_ms = sample     |
| HEARTBEAT (GCS)                | 255/190 | 1 Hz                  | —                         |
| COMMAND_LONG → 1/100           | 255/190 | scripted              | —                         |

``time_boot_ms`` of a sample at sim time τ is ``round((τ - τ_boot) · 1000)`` with
``τ_boot = -(telemetry_lead_s + boot_age_s)``; samples fall on whole milliseconds, so
``SYSTEM_TIME``'s ``offset = time_unix_usec·1e-6 − time_boot_ms·1e-3`` is exact.
"""
from __future__ import annotations

import math
import os
import struct
from pathlib import Path

import numpy as np

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from companion.sim.config import ScenarioConfig  # noqa: E402
from companion.sim.flight import Trajectory  # noqa: E402
from dmtrack.geometry.geodetic import ned_to_geodetic  # noqa: E402
from dmtrack.geometry.rotations import euler_to_quat, quat_multiply, wrap_angle  # noqa: E402

__all__ = ["TlogWriter", "write_vehicle_telemetry", "VEHICLE", "GIMBAL", "GCS", "COMPANION"]

VEHICLE = (1, 1)
GIMBAL = (1, 154)
GCS = (255, 190)
COMPANION = (1, 100)
ARDUCOPTER_GUIDED = 4


class _Sink:
    """File-like sink pymavlink's encoder writes into (we take the packed bytes ourselves)."""

    def write(self, b):  # pragma: no cover - unused
        pass


class TlogWriter:
    """Collects messages with send times, writes them as a .tlog sorted by record time."""

    def __init__(self, rng: np.random.Generator, latency_s: float, jitter_s: float, unix_start: float):
        self._enc: dict[tuple[int, int], mavlink2.MAVLink] = {}
        self._last_rec: dict[tuple[int, int], int] = {}
        self._queue: list[tuple] = []
        self.counts: dict[str, int] = {}
        self.rng = rng
        self.latency_s = latency_s
        self.jitter_s = jitter_s
        self.unix_start = unix_start

    def encoder(self, src: tuple[int, int]) -> mavlink2.MAVLink:
        if src not in self._enc:
            self._enc[src] = mavlink2.MAVLink(_Sink(), srcSystem=src[0], srcComponent=src[1])
        return self._enc[src]

    def send(self, src: tuple[int, int], msg, sim_time: float, jitter: bool = True) -> None:
        """Queue ``msg`` from ``src``, sent at sim time ``sim_time`` (s); packed in time order on write."""
        delay = self.latency_s + (self.rng.exponential(self.jitter_s) if jitter and self.jitter_s > 0 else 0.0)
        self._queue.append((src, float(sim_time), len(self._queue), delay, msg))
        name = msg.get_type()
        self.counts[name] = self.counts.get(name, 0) + 1

    def write(self, path: str | Path) -> None:
        """Pack per source in send order (sequence numbers), record time = send + delay kept
        increasing per source, then write all records sorted by record time (stable)."""
        records = []
        for src, st, order, delay, msg in sorted(self._queue, key=lambda q: (q[1], q[2])):
            buf = msg.pack(self.encoder(src))
            rec = int(round((self.unix_start + st + delay) * 1e6))
            rec = max(rec, self._last_rec.get(src, -1) + 1)
            self._last_rec[src] = rec
            records.append((rec, order, buf))
        records.sort(key=lambda r: (r[0], r[1]))
        with open(path, "wb") as f:
            for rec, _, buf in records:
                f.write(struct.pack(">Q", rec))
                f.write(buf)


def _boot_ms_grid(t0: float, t1: float, tau_boot: float, rate_hz: float) -> np.ndarray:
    """Whole-millisecond sample times (as boot ms) at ``rate_hz`` covering [t0, t1] sim seconds."""
    step = 1000.0 / rate_hz
    ms0 = math.ceil((t0 - tau_boot) * 1000.0 / step) * step
    ms = np.arange(ms0, (t1 - tau_boot) * 1000.0, step)
    return np.round(ms).astype(np.int64)


def write_vehicle_telemetry(cfg: ScenarioConfig, traj: Trajectory, t0: float, t1: float, writer: TlogWriter,
                            rng: np.random.Generator) -> dict:
    """Schedule every vehicle/gimbal/GCS-heartbeat message over [t0, t1]; returns time-base facts."""
    tau_boot = t0 - cfg.boot_age_s
    noise = cfg.telemetry
    on = noise.enabled
    rad = math.radians

    def tau(ms):
        return tau_boot + ms / 1000.0

    # HEARTBEAT + SYSTEM_TIME at 1 Hz, GCS heartbeat at 1 Hz (offset by 0.4 s)
    for ms in _boot_ms_grid(t0, t1, tau_boot, 1.0):
        st = tau(ms)
        enc = writer.encoder(VEHICLE)
        writer.send(VEHICLE, enc.heartbeat_encode(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
            | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED,
            ARDUCOPTER_GUIDED, mavlink2.MAV_STATE_ACTIVE, 3), st)
        unix_us = int(round((cfg.unix_start + st) * 1e6))
        writer.send(VEHICLE, enc.system_time_encode(unix_us, int(ms)), st)
        g = writer.encoder(GCS)
        writer.send(GCS, g.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                            mavlink2.MAV_STATE_ACTIVE, 3), st + 0.4)

    # ATTITUDE
    ms = _boot_ms_grid(t0, t1, tau_boot, cfg.attitude_rate_hz)
    ts = tau_boot + ms / 1000.0
    att = traj.attitude(ts)
    rates = traj.body_rates(ts)
    if on:
        s = rad(noise.attitude_deg)
        att = att + rng.normal(0, 1, att.shape) * np.array([s, s, 2 * s])
        rates = rates + rng.normal(0, rad(0.3), rates.shape)
    enc = writer.encoder(VEHICLE)
    for k in range(len(ms)):
        writer.send(VEHICLE, enc.attitude_encode(int(ms[k]), float(att[k, 0]), float(att[k, 1]),
                                                 float(wrap_angle(att[k, 2])), *map(float, rates[k])), ts[k])
    n_att = len(ms)

    # LOCAL_POSITION_NED + GLOBAL_POSITION_INT
    ms = _boot_ms_grid(t0, t1, tau_boot, cfg.position_rate_hz)
    ts = tau_boot + ms / 1000.0
    pos = traj.position(ts)
    vel = traj.velocity(ts)
    yaw = traj.attitude(ts)[:, 2]
    if on:
        pos = pos + rng.normal(0, 1, pos.shape) * noise.position_m * np.array([1, 1, 1.5])
        vel = vel + rng.normal(0, noise.velocity_mps, vel.shape)
    lat, lon, alt = ned_to_geodetic(pos[:, 0], pos[:, 1], pos[:, 2], cfg.home_lat, cfg.home_lon, cfg.home_alt)
    for k in range(len(ms)):
        writer.send(VEHICLE, enc.local_position_ned_encode(int(ms[k]), *map(float, pos[k]), *map(float, vel[k])), ts[k])
        hdg = int(round(math.degrees(float(wrap_angle(yaw[k]))) % 360.0 * 100)) % 36000
        writer.send(VEHICLE, enc.global_position_int_encode(
            int(ms[k]), int(round(lat[k] * 1e7)), int(round(lon[k] * 1e7)), int(round(alt[k] * 1000)),
            int(round(-pos[k, 2] * 1000)), *[int(round(v * 100)) for v in vel[k]], hdg), ts[k] + 0.0002)
    n_pos = len(ms)

    # GIMBAL_DEVICE_ATTITUDE_STATUS
    n_gim = 0
    if cfg.gimbal is not None and traj.gimbal_rpy is not None:
        genc = writer.encoder(GIMBAL)
        ms = _boot_ms_grid(t0, t1, tau_boot, cfg.gimbal.rate_hz)
        ts = tau_boot + ms / 1000.0
        g = traj.gimbal_attitude(ts)
        if on:
            g = g + rng.normal(0, rad(noise.gimbal_deg), g.shape)
        q_earth = euler_to_quat(g[:, 0], g[:, 1], g[:, 2])
        vyaw = traj.attitude(ts)[:, 2]
        if cfg.gimbal.flags & 64:
            q_rep = q_earth
        else:  # yaw in vehicle frame: q = Rz(-ψ_vehicle) ⊗ q_earth
            q_rep = quat_multiply(euler_to_quat(np.zeros_like(vyaw), np.zeros_like(vyaw), -vyaw), q_earth)
        dg = np.gradient(g, ts, axis=0) if len(ts) > 1 else np.zeros_like(g)
        for k in range(len(ms)):
            q = q_rep[k] * (1 if q_rep[k, 0] >= 0 else -1)
            writer.send(GIMBAL, genc.gimbal_device_attitude_status_encode(
                0, 0, int(ms[k]), int(cfg.gimbal.flags), [float(x) for x in q],
                float(dg[k, 0]), float(dg[k, 1]), float(dg[k, 2]), 0,
                float(wrap_angle(g[k, 2] - vyaw[k])), float("nan"), 0), ts[k] + 0.0005)
        n_gim = len(ms)
    return {
        "tau_boot": tau_boot,
        "boot_unix": cfg.unix_start + tau_boot,
        "counts": {"ATTITUDE": n_att, "LOCAL_POSITION_NED": n_pos, "GLOBAL_POSITION_INT": n_pos,
                   "GIMBAL_DEVICE_ATTITUDE_STATUS": n_gim},
    }
