"""mav.logs: the real shared tlog and ULogs, and damaged tlogs."""
from __future__ import annotations

import logging
import math
import struct
import sys
import time

import numpy as np
import pytest

from dmtrack.geometry.rotations import matrix_to_euler
from mav._pymavlink import mavlink
from mav.connection import MavLink
from mav.logs import ULogUnavailable, iter_tlog, load_tlog_store, load_ulog_store, read_ulog


@pytest.fixture(scope="module")
def sitl_store():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "tlogs" / "quadplane_sitl.tlog"
    if not path.is_file():
        pytest.skip(f"needs the shared data folder ({path} absent)")
    return load_tlog_store(path)


def test_real_tlog_into_store(shared_data, sitl_store):
    store = sitl_store
    rep = store.tlog_report
    assert rep.messages == 23894 and rep.bad_data == 0 and rep.truncated_bytes == 0
    assert store.counts["ATTITUDE"] == 888 and store.counts["GLOBAL_POSITION_INT"] == 807
    assert store.counts["LOCAL_POSITION_NED"] == 807 and store.counts["HEARTBEAT"] == 199
    assert store.clock.source == "system_time"
    # SITL's simulated UNIX clock runs ~16 s behind the tlog's record stamps: measured, not hidden
    assert -17.0 < store.clock.skew < -14.0
    # the log's time_boot_ms steps back 1.4 s once (SITL restart): treated as a clock jump
    assert store.clock.reboots == 1
    assert store.vehicle.mode == "QLAND" and not store.vehicle.armed
    first, last = store.time_range()
    assert 200 < last - first < 215


def test_real_tlog_query_matches_messages(shared_data, sitl_store):
    from pathlib import Path

    from mav.telemetry import TelemetryConfig

    # without smoothing the store answers a sample's exact time with that sample
    raw = TelemetryConfig(smooth_attitude=False, smooth_position=False, smooth_gimbal=False)
    store = load_tlog_store(Path(shared_data) / "tlogs" / "quadplane_sitl.tlog", raw)
    # find an ATTITUDE sample and compare the store's pose at its exact time
    link = MavLink(str(shared_data / "tlogs" / "quadplane_sitl.tlog"))
    msgs = []
    while len(msgs) < 400:
        m = link.recv()
        if m is None:
            break
        if m.get_type() in ("ATTITUDE", "SYSTEM_TIME", "GLOBAL_POSITION_INT"):
            msgs.append(m)
    link.close()
    offset = store.clock.offset
    att = [m for m in msgs if m.get_type() == "ATTITUDE"][-1]
    gpi = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT" and m.time_boot_ms == att.time_boot_ms]
    pose = store.pose_at(att.time_boot_ms * 1e-3 + offset)
    assert pose is not None
    r, p, y = matrix_to_euler(pose.R_ned_body)
    assert np.allclose([r, p, y], [att.roll, att.pitch, att.yaw], atol=1e-5)
    assert np.allclose(pose.R_ned_body @ pose.R_ned_body.T, np.eye(3), atol=1e-9)
    if gpi:
        assert pose.height_agl == pytest.approx(gpi[0].relative_alt * 1e-3, abs=1e-3)
    # the real log has ATTITUDE gaps of 2-3 s (link drop-outs): no pose inside them
    t = store.attitude.times
    i = int(np.argmax(np.diff(t)))
    assert t[i + 1] - t[i] > 2.0
    assert store.pose_at(0.5 * (t[i] + t[i + 1])) is None and store.last_reason == "gap"
    assert store.pose_at(t[-1] + 1.0) is None and store.last_reason == "stale"
    # smoothed (the default): this log's EKF attitude at 4 Hz is nearly noise-free, so the samples
    # stay put — within 0.2° everywhere, even in its 150°/s manoeuvres — and the gaps stay gaps
    smooth = sitl_store
    worst = 0.0
    for k in range(0, len(t), 3):
        a, b = store.pose_at(t[k]), smooth.pose_at(t[k])
        assert (a is None) == (b is None)
        if a is None:   # a sample just before a gap or clock jump
            continue
        c = (np.trace(a.R_ned_body.T @ b.R_ned_body) - 1) / 2
        worst = max(worst, math.degrees(math.acos(min(1.0, c))))
    assert worst < 0.2
    assert smooth.pose_at(0.5 * (t[i] + t[i + 1])) is None and smooth.last_reason == "gap"


def _packets(n=200, t0=1.7e9):
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for k in range(n):
        b = 10_000 + 20 * k
        if k % 50 == 0:
            out.append((t0 + b * 1e-3, mavlink.MAVLink_system_time_message(int((t0 + b * 1e-3) * 1e6), b).pack(enc)))
        out.append((t0 + b * 1e-3 + 0.01, mavlink.MAVLink_attitude_message(b, 0.0, 0.0, 0.001 * k, 0, 0, 0).pack(enc)))
    return out


def write_tlog(path, packets):
    with open(path, "wb") as f:
        for t, buf in packets:
            f.write(struct.pack(">Q", int(t * 1e6)) + bytes(buf))


def test_corrupt_and_truncated_tlog_is_read_past_and_reported(tmp_path, caplog):
    pk = _packets()
    path = tmp_path / "bad.tlog"
    write_tlog(path, pk)
    data = bytearray(path.read_bytes())
    # corrupt the CRC of packet 100's payload and scramble some bytes later; cut the last record
    rec = 8 + len(pk[0][1])
    data[rec * 100 + 20] ^= 0xFF
    for i in range(rec * 150 + 3, rec * 150 + 40):
        data[i] = (data[i] * 31 + 7) & 0xFF
    data = data[:-9]
    path.write_bytes(bytes(data))
    with caplog.at_level(logging.WARNING):
        store = load_tlog_store(path)
    rep = store.tlog_report
    assert rep.bad_data >= 1 and rep.truncated_bytes > 0
    assert "truncated" in caplog.text and "corrupt" in caplog.text and str(path) in caplog.text
    assert 180 <= store.counts["ATTITUDE"] < 204
    assert store.pose_at(1.7e9 + 11.0) is not None   # the store works on what was readable


def test_unknown_message_in_tlog_is_counted(tmp_path, caplog):
    from pymavlink.generator.mavcrc import x25crc

    unknown_id = next(i for i in range(100, 400) if i not in mavlink.mavlink_map)
    payload = b"\x01\x02\x03\x04"
    hdr = bytes([0xFD, len(payload), 0, 0, 7, 1, 1]) + unknown_id.to_bytes(3, "little")
    crc = x25crc(hdr[1:] + payload)
    pkt = hdr + payload + struct.pack("<H", crc.crc)
    pk = _packets(60)
    pk.insert(10, (pk[10][0], pkt))
    path = tmp_path / "unknown.tlog"
    write_tlog(path, pk)
    with caplog.at_level(logging.WARNING, logger="mav.telemetry"):
        store = load_tlog_store(path)
    assert store.ignored[f"UNKNOWN_{unknown_id}"] == 1 and f"UNKNOWN_{unknown_id}" in caplog.text
    assert store.counts["ATTITUDE"] == 60


def test_paced_replay_follows_record_times(tmp_path):
    pk = _packets(40)  # 0.8 s of records
    path = tmp_path / "paced.tlog"
    write_tlog(path, pk)
    t0 = time.monotonic()
    n = sum(1 for _ in iter_tlog(path, replay_speed=4.0))
    dt = time.monotonic() - t0
    assert n == len(pk)
    assert 0.15 < dt < 0.6   # 0.79 s of records at ×4 ≈ 0.2 s


def test_real_ulog_series_and_store(shared_data):
    s = read_ulog(shared_data / "ulog" / "px4_auav_x21_real.ulg")
    assert s.attitude_q.shape == (6461, 4) and s.position_ned.shape == (678, 3)
    assert np.allclose(np.linalg.norm(s.attitude_q, axis=1), 1.0)
    assert s.unix_offset is None and 100 < s.attitude_t[0] < 200   # boot seconds
    assert abs(np.median(s.position_ned[:, 2]) - 0.1) < 0.5
    c = read_ulog(shared_data / "ulog" / "px4_cubeorange_real.ulg")
    assert c.unix_offset is not None and 1.6e9 < c.attitude_t[0] < 1.7e9   # GPS time (2021)
    store = load_ulog_store(shared_data / "ulog" / "px4_auav_x21_real.ulg")
    mid = 0.5 * (s.attitude_t[0] + s.attitude_t[-1])
    pose = store.pose_at(mid)
    assert pose is not None and pose.position_ned is not None
    # yaw range over the log (~28°) is seen through the store
    yaws = [matrix_to_euler(store.pose_at(t).R_ned_body)[2] for t in np.linspace(s.attitude_t[0], s.attitude_t[-1], 60)]
    span = math.degrees(np.ptp(np.unwrap(yaws)))
    assert 15 < span < 60


def test_ulog_without_pyulog_says_what_to_install(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "pyulog", None)
    with pytest.raises(ULogUnavailable, match="pip install pyulog"):
        read_ulog(tmp_path / "x.ulg")


def test_bad_ulog_names_the_file(tmp_path):
    p = tmp_path / "junk.ulg"
    p.write_bytes(b"not a ulog at all" * 10)
    with pytest.raises(ValueError, match="junk.ulg"):
        read_ulog(p)


def test_real_tlog_drives_telemetry_cmc(shared_data, sitl_store):
    from dmtrack.geometry.camera import CameraModel
    from dmtrack.geometry.cmc import make_cmc_source

    cam = CameraModel(fx=1000.0, fy=1000.0, cx=640.0, cy=360.0, width=1280, height=720, mount_pitch=-90.0, latency_s=0.03)
    src = make_cmc_source("auto", pose_provider=sitl_store, camera=cam)
    first, last = sitl_store.time_range()
    times = np.arange(first + 1.0, last, 1 / 30.0)
    n_bad = 0
    for k, t in enumerate(times):
        H, name = src.motion_for_frame(k, t)
        if H is not None:
            n_bad += not (np.all(np.isfinite(H)) and abs(np.linalg.det(H)) > 0.5)
    c = src.counts
    assert n_bad == 0
    # most frames compensated from telemetry; the log's 2-3 s drop-outs (and its clock jump) are not
    assert c["telemetry"] > 0.9 * len(times) and 30 < c["none"] < 0.1 * len(times)
    assert any("gap" in r for r in src.reasons) and any("clock_jump" in r for r in src.reasons)


def test_real_tlog_local_position_reset_is_not_interpolated(shared_data, sitl_store):
    # the SITL log's LOCAL_POSITION_NED jumps ~545 m at one sample (EKF origin reset)
    assert sitl_store.counts["LOCAL_POSITION_NED jumps"] == 1
    t, v = sitl_store.local.times, sitl_store.local.values
    i = int(np.argmax(np.linalg.norm(np.diff(v, axis=0), axis=1)))
    mid = 0.5 * (t[i] + t[i + 1])
    pose = sitl_store.pose_at(mid)
    assert pose is not None and pose.position_frame == "global"   # the continuous global track instead
