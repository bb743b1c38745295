"""mav.clock.RunClock and mav.streams.StreamRequests: schedules on the interval clock survive a wall
clock step; time_boot_ms counts from the companion's start; the streams the companion needs are
asked for with SET_MESSAGE_INTERVAL and reported when they do not come."""
from __future__ import annotations

import pytest

from mav._pymavlink import mavlink
from mav.camera_protocol import MessageSchedule
from mav.clock import RunClock
from mav.streams import StreamRequestConfig, StreamRequests


class FakeTime:
    def __init__(self):
        self.mono, self.wall = 1000.0, 1.7e9

    def step(self, dt, wall_jump=0.0):
        self.mono += dt
        self.wall += dt + wall_jump


def test_live_schedule_keeps_its_rate_through_a_wall_clock_step():
    """A companion without RTC gets its time from NTP mid-run: the wall clock jumps by years, the
    heartbeat schedule must neither stall nor burst."""
    ft = FakeTime()
    clock = RunClock(replay=False, monotonic=lambda: ft.mono, wall=lambda: ft.wall)
    sched = MessageSchedule({0: 1.0})
    beats = 0
    for k in range(1000):                                   # 10 s at 100 Hz
        ft.step(0.01, wall_jump=-3.0e8 if k == 500 else 0.0)
        beats += 0 in sched.due(clock.now())
    assert beats == 10
    assert clock.boot_ms() == pytest.approx(10_000, abs=1)                     # since the companion's start
    assert clock.unix() == pytest.approx(1.7e9 + 10.0 - 3.0e8)                 # stamps follow the wall clock


def test_replay_clock_is_the_frame_time_and_boot_is_its_first_frame():
    clock = RunClock(replay=True)
    clock.advance(1_700_000_100.0)
    clock.advance(1_700_000_102.5)
    clock.advance(1_700_000_101.0)                         # never backwards
    assert clock.now() == clock.unix() == 1_700_000_102.5
    assert clock.boot_ms() == 2500
    assert RunClock(replay=True).boot_ms(5.0) == 0


def cmd_intervals(cmds):
    return {int(c.param1): c.param2 for c in cmds if c.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}


def msg_from(mtype, src):
    enc = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    if mtype == "ATTITUDE":
        m = enc.attitude_encode(0, 0, 0, 0, 0, 0, 0)
    elif mtype == "GLOBAL_POSITION_INT":
        m = enc.global_position_int_encode(0, 0, 0, 0, 0, 0, 0, 0, 0)
    else:
        m = enc.system_time_encode(0, 0)
    return mavlink.MAVLink(None).decode(bytearray(m.pack(enc)))


def test_streams_asked_for_then_checked_and_reported_once():
    cfg = StreamRequestConfig(rates_hz=(("ATTITUDE", 50.0), ("GLOBAL_POSITION_INT", 10.0), ("SYSTEM_TIME", 2.0)))
    sr = StreamRequests(cfg, (1, 1))
    assert sr.tick(0.0) == ([], [])                          # no autopilot heard yet: nothing asked, nothing reported
    sr.observe(msg_from("SYSTEM_TIME", (1, 1)), 0.0)
    cmds, reports = sr.tick(0.0)
    assert cmd_intervals(cmds) == {30: pytest.approx(20_000), 33: pytest.approx(100_000), 2: pytest.approx(500_000)}
    assert all((c.target_system, c.target_component) == (1, 1) for c in cmds) and reports == []
    att, pos, st = msg_from("ATTITUDE", (1, 1)), msg_from("GLOBAL_POSITION_INT", (1, 1)), msg_from("SYSTEM_TIME", (1, 1))
    other = msg_from("ATTITUDE", (2, 1))                    # another vehicle's attitude does not count
    t, all_reports, all_cmds = 0.0, [], []
    while t < 12.0:
        t = round(t + 0.02, 6)                              # ATTITUDE only at 25 Hz, the rest as asked
        if round(t / 0.02) % 2 == 0:
            sr.observe(att, t)
        sr.observe(other, t)
        if round(t / 0.02) % 5 == 0:
            sr.observe(pos, t)
        if round(t / 0.02) % 25 == 0:
            sr.observe(st, t)
        c, r = sr.tick(t)
        all_cmds += c
        all_reports += r
    assert all_reports == ["ATTITUDE 25 Hz, asked 50"]                 # once, ≤ 50 bytes
    assert cmd_intervals(all_cmds) == {30: pytest.approx(20_000)}     # asked again, only the short one
    assert sr.rate("GLOBAL_POSITION_INT", t) == pytest.approx(10.0, abs=0.5)


def test_stream_config_validated():
    with pytest.raises(ValueError, match="not a MAVLink message"):
        StreamRequestConfig(rates_hz=(("ATTITUDES", 50.0),))
    with pytest.raises(ValueError, match="Hz"):
        StreamRequestConfig(rates_hz=(("ATTITUDE", 0.0),))
