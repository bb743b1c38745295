"""The generated tlog is a real MAVLink 2 log: pymavlink and mavlogdump.py read every record;
rates, sources and time bases are as documented in companion/sim/tlog.py."""
from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from companion.sim import generate, get_preset, parse_command  # noqa: E402
from companion.sim.reallog import read_attitude_log  # noqa: E402
from dmtrack.geometry.geodetic import geodetic_to_ned  # noqa: E402


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    cfg = get_preset("aggressive_gimbal", seed=11, frames=90, width=640, height=360, video=False,
                     commands=tuple(parse_command(c) for c in ("10:track_point:1", "40:stop", "50:select:2")))
    return generate(cfg, tmp_path_factory.mktemp("tlog") / "seq")


def count_records(path):
    """Walk the raw tlog framing: 8-byte BE µs + MAVLink 2 packet (0xFD, len, ..., 2 CRC)."""
    data = path.read_bytes()
    i, n, times = 0, 0, []
    while i < len(data):
        times.append(struct.unpack(">Q", data[i:i + 8])[0])
        assert data[i + 8] == 0xFD, "MAVLink 2 magic"
        plen, incompat = data[i + 9], data[i + 10]
        i += 8 + 10 + plen + 2 + (13 if incompat & 1 else 0)
        n += 1
    assert i == len(data)
    return n, np.array(times)


def test_every_record_parses_and_rates(rec):
    meta = json.loads(rec.meta.read_text())
    n_rec, rec_us = count_records(rec.tlog)
    assert np.all(np.diff(rec_us) >= 0), "records sorted by time"
    conn = mavutil.mavlink_connection(str(rec.tlog), dialect="ardupilotmega")
    msgs = []
    while True:
        m = conn.recv_match()
        if m is None:
            break
        msgs.append(m)
    conn.close()
    assert len(msgs) == n_rec
    assert not [m for m in msgs if m.get_type() == "BAD_DATA"]
    by = {}
    for m in msgs:
        by.setdefault(m.get_type(), []).append(m)
    t0, t1 = meta["telemetry_start_unix"], meta["telemetry_end_unix"]
    dur = t1 - t0
    expect = {"ATTITUDE": 100.0, "LOCAL_POSITION_NED": 10.0, "GLOBAL_POSITION_INT": 10.0, "SYSTEM_TIME": 1.0,
              "GIMBAL_DEVICE_ATTITUDE_STATUS": 50.0}
    for name, hz in expect.items():
        assert abs(len(by[name]) - hz * dur) <= 1.5, (name, len(by[name]), hz * dur)
        ms = np.array([m.time_boot_ms for m in by[name]])
        assert np.all(np.diff(ms) > 0)
        assert abs(np.median(np.diff(ms)) - 1000.0 / hz) < 1e-9
    hb = [m for m in by["HEARTBEAT"] if m.get_srcSystem() == 1]
    assert abs(len(hb) - dur) <= 1.5
    assert all(m.type == 2 and m.autopilot == 3 for m in hb)  # MAV_TYPE_QUADROTOR, ArduPilot
    for name in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYSTEM_TIME"):
        assert {(m.get_srcSystem(), m.get_srcComponent()) for m in by[name]} == {(1, 1)}
    g = by["GIMBAL_DEVICE_ATTITUDE_STATUS"]
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in g} == {(1, 154)}
    assert {m.flags for m in g} == {32}
    # time bases: constant SYSTEM_TIME offset = boot time; record time = sample time + link delay
    off = np.array([m.time_unix_usec * 1e-6 - m.time_boot_ms * 1e-3 for m in by["SYSTEM_TIME"]])
    assert np.ptp(off) < 1e-6 and abs(off[0] - meta["boot_unix"]) < 1e-5
    for m in by["ATTITUDE"]:
        lag = m._timestamp - (off[0] + m.time_boot_ms * 1e-3)
        assert 0.0 <= lag < 0.1
    frames = np.loadtxt(rec.frames_csv, delimiter=",", skiprows=1)
    first_exposure = frames[0, 1] - meta["capture_delay_s"]
    att_t = off[0] + np.array([m.time_boot_ms for m in by["ATTITUDE"]]) * 1e-3
    assert att_t[0] < first_exposure - 1.0 and att_t[-1] > frames[-1, 1] + 1.0
    # GLOBAL_POSITION_INT agrees with LOCAL_POSITION_NED through the flat-earth conversion
    home = meta["home"]
    for lp, gp in zip(by["LOCAL_POSITION_NED"][::10], by["GLOBAL_POSITION_INT"][::10]):
        assert lp.time_boot_ms == gp.time_boot_ms
        n, e, d = geodetic_to_ned(gp.lat * 1e-7, gp.lon * 1e-7, gp.alt * 1e-3, home["lat"], home["lon"], home["alt"])
        assert abs(n - lp.x) < 0.05 and abs(e - lp.y) < 0.05 and abs(d - lp.z) < 0.01
        assert abs(gp.relative_alt * 1e-3 + lp.z) < 0.01


def test_gcs_commands(rec):
    meta = json.loads(rec.meta.read_text())
    conn = mavutil.mavlink_connection(str(rec.tlog), dialect="ardupilotmega")
    cmds = []
    while True:
        m = conn.recv_match(type="COMMAND_LONG")
        if m is None:
            break
        cmds.append(m)
    conn.close()
    assert [c.command for c in cmds] == [2004, 2010, 31010]
    for c in cmds:
        assert (c.get_srcSystem(), c.get_srcComponent(), c.target_system, c.target_component) == (255, 190, 1, 100)
    assert [c["kind"] for c in meta["commands"]] == ["track_point", "stop", "select"]
    tp = meta["commands"][0]
    box = tp["gt_box_xyxy"]
    assert cmds[0].param1 == pytest.approx((box[0] + box[2]) / 2 / 640, abs=1e-6)
    assert cmds[0].param2 == pytest.approx((box[1] + box[3]) / 2 / 360, abs=1e-6)
    assert cmds[2].param1 == 2.0
    frames = np.loadtxt(rec.frames_csv, delimiter=",", skiprows=1)
    assert cmds[0]._timestamp == pytest.approx(frames[9, 1], abs=0.05)


def test_mavlogdump_reads_it(rec):
    exe = shutil.which("mavlogdump.py")
    if exe is None:
        pytest.skip("mavlogdump.py (pymavlink) not on PATH")
    out = subprocess.run([sys.executable, exe, "--types", "ATTITUDE,GIMBAL_DEVICE_ATTITUDE_STATUS,COMMAND_LONG",
                          str(rec.tlog)], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "MAVLINK20": "1"})
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    counts = json.loads(rec.meta.read_text())["tlog_messages"]
    assert sum("ATTITUDE {" in l for l in lines) == counts["ATTITUDE"]
    assert sum("GIMBAL_DEVICE_ATTITUDE_STATUS" in l for l in lines) == counts["GIMBAL_DEVICE_ATTITUDE_STATUS"]
    assert sum("COMMAND_LONG" in l for l in lines) == 3


def test_real_shared_logs_read_like_the_generator(shared_data):
    tl = read_attitude_log(shared_data / "tlogs" / "quadplane_sitl.tlog")
    assert len(tl.t) == 888 and tl.vel is not None and len(tl.vel) >= 800  # 807 minus repeated stamps
    assert 150 < tl.duration < 230
    for name, n_att in (("px4_auav_x21_real.ulg", 6461), ("px4_cubeorange_real.ulg", 1298)):
        ul = read_attitude_log(shared_data / "ulog" / name)
        assert len(ul.t) == n_att and ul.vel is not None
        assert np.all(np.abs(ul.rpy[:, :2]) < 1.0)
    ul = read_attitude_log(shared_data / "ulog" / "px4_auav_x21_real.ulg")
    assert np.std(np.degrees(ul.rpy[:, 0])) == pytest.approx(2.4, abs=0.5)


def test_attitude_from_real_log_drives_the_tlog(shared_data, tmp_path):
    src = shared_data / "ulog" / "px4_auav_x21_real.ulg"
    cfg = get_preset("nadir", seed=1, frames=30, width=320, height=180, video=False,
                     attitude_from=str(src), attitude_offset_s=10.0).noise_off()
    rec = generate(cfg, tmp_path / "real")
    real = read_attitude_log(src)
    conn = mavutil.mavlink_connection(str(rec.tlog), dialect="ardupilotmega")
    att = []
    while True:
        m = conn.recv_match(type="ATTITUDE")
        if m is None:
            break
        att.append((m.time_boot_ms, m.roll, m.pitch))
    conn.close()
    att = np.array(att)
    t_rel = (att[:, 0] - att[0, 0]) * 1e-3
    # the generator samples the log from offset, starting one second before telemetry
    exp_roll = np.interp(t_rel + 1.0 + 10.0 + real.t[0], real.t, real.rpy[:, 0])
    assert np.max(np.abs(att[:, 1] - exp_roll)) < 1e-3
