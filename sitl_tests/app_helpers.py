"""Run the companion in-process on a recording folder, as `dmtrack-companion --recording` does."""
from __future__ import annotations

import math
import os
import struct
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

import numpy as np  # noqa: E402

from companion.app import AppConfig, Companion  # noqa: E402
from companion.app_cli import open_pipeline  # noqa: E402
from dmtrack.geometry.geodetic import geodetic_to_ned  # noqa: E402


def run_recording(rec: Path, out: Path, **overrides) -> dict:
    """Replay ``rec`` (video.mp4, frames.csv, flight.tlog, camera.yaml, det.txt) into ``out``, no
    annotated video; ``overrides`` are AppConfig fields. Returns the run summary."""
    fields = dict(video=str(rec / "video.mp4"), frame_times=str(rec / "frames.csv"), mav=str(rec / "flight.tlog"),
                  camera=str(rec / "camera.yaml"), detector=f"dets:{rec / 'det.txt'}", out=str(out), annotate=False)
    cfg = AppConfig(**{**fields, **overrides})
    camera, source, detector, link = open_pipeline(cfg)
    try:
        return Companion(cfg, camera, source, detector, link).run()
    finally:
        link.close()
        source.close()


def read_tlog(path: Path) -> list:
    """Every message of a tlog, in order (``msg._timestamp`` = record time)."""
    conn = mavutil.mavlink_connection(str(path))
    msgs = []
    while (m := conn.recv_match()) is not None:
        msgs.append(m)
    conn.close()
    return msgs


def rewrite_heartbeats(src: Path, dst: Path, base_mode: int | None = None, custom_mode: int | None = None,
                       after: float = -math.inf) -> None:
    """Copy a tlog, changing the autopilot's (1/1) HEARTBEAT base_mode / custom_mode (from ``after`` on)."""
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    n = 0

    def edit(m, buf):
        nonlocal n
        if m.get_type() == "HEARTBEAT" and (m.get_srcSystem(), m.get_srcComponent()) == (1, 1) and m._timestamp >= after:
            hb = enc.heartbeat_encode(m.type, m.autopilot, m.base_mode if base_mode is None else base_mode,
                                      m.custom_mode if custom_mode is None else custom_mode,
                                      m.system_status, m.mavlink_version)
            enc.seq = m.get_seq()
            n += 1
            return [hb.pack(enc)]
        return [buf]

    rewrite_tlog(src, dst, edit)
    assert n >= 3


def rewrite_tlog(src: Path, dst: Path, edit) -> None:
    """Copy a tlog record by record; ``edit(msg, buf) -> [bufs]`` (empty: dropped), same record time."""
    conn = mavutil.mavlink_connection(str(src))
    with open(dst, "wb") as f:
        while (m := conn.recv_match()) is not None:
            for buf in edit(m, bytes(m.get_msgbuf())):
                f.write(struct.pack(">Q", int(round(m._timestamp * 1e6))) + buf)
    conn.close()


def vehicle_positions(tlog: Path, home: dict):
    """time -> vehicle NED around ``home`` (lat, lon, alt), from the tlog's GLOBAL_POSITION_INT."""
    conn = mavutil.mavlink_connection(str(tlog))
    t, p = [], []
    while (m := conn.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        t.append(m._timestamp)
        p.append(geodetic_to_ned(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, home["lat"], home["lon"], home["alt"]))
    conn.close()
    t, p = np.array(t), np.array(p, float)
    return lambda ts: np.array([np.interp(ts, t, p[:, k]) for k in range(3)])
