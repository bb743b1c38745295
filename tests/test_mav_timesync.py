"""mav.timesync: boot → UNIX mapping under jitter, reboots and source switches."""
from __future__ import annotations

import numpy as np
import pytest

from mav.timesync import AutopilotClock, TimeSyncConfig

OFFSET = 1.7e9 + 0.123456  # true UNIX − boot


def test_system_time_median_recovers_offset_under_jitter_and_outliers():
    rng = np.random.default_rng(1)
    clk = AutopilotClock()
    for k in range(40):
        boot_ms = 10_000 + 250 * k
        unix = boot_ms * 1e-3 + OFFSET + rng.normal(0, 0.003)  # 3 ms jitter
        if k % 7 == 3:
            unix += 0.08  # an occasional late-sampled time field
        recv = boot_ms * 1e-3 + OFFSET + 0.02 + rng.exponential(0.03)
        clk.add_system_time(int(round(unix * 1e6)), boot_ms, recv)
    assert clk.source == "system_time"
    assert abs(clk.offset - OFFSET) <= 0.002
    assert abs(clk.to_unix(20.0) - (20.0 + OFFSET)) <= 0.002


def test_receive_minimum_recovers_offset_with_one_way_delays():
    rng = np.random.default_rng(2)
    clk = AutopilotClock(TimeSyncConfig(source="receive"))
    base_delay = 0.004
    for k in range(200):
        boot = 5.0 + 0.02 * k
        clk.observe(boot, boot + OFFSET + base_delay + rng.exponential(0.015))
    assert clk.source == "receive"
    assert abs(clk.offset - (OFFSET + base_delay)) <= 0.002


def test_timesync_round_trip():
    rng = np.random.default_rng(3)
    clk = AutopilotClock(TimeSyncConfig(source="timesync"))
    for k in range(20):
        sent = 1.7e9 + k
        up, down = 0.01 + rng.exponential(0.01), 0.01 + rng.exponential(0.01)
        boot_at_autopilot = sent + up - OFFSET
        status = clk.add_timesync(int(boot_at_autopilot * 1e9), int(round(sent * 1e9)), sent + up + down)
        assert status in ("ok",)
    # the min-RTT sample's error is |up - down| / 2
    assert abs(clk.offset - OFFSET) <= 0.01
    assert clk.add_timesync(0, 123, 1.7e9) == "request"  # the autopilot's own request is not a sample


def test_unix_zero_is_ignored_and_auto_waits_then_uses_receive():
    clk = AutopilotClock(TimeSyncConfig(mapping_wait_s=1.0))
    assert clk.add_system_time(0, 1000, 1000 * 1e-3 + OFFSET) == "no_unix"
    assert not clk.ready  # waits for SYSTEM_TIME with a UNIX time up to mapping_wait_s of boot time
    clk.observe(1.5, 1.5 + OFFSET + 0.01)
    assert not clk.ready
    clk.observe(2.1, 2.1 + OFFSET + 0.01)
    assert clk.ready and clk.source == "receive"
    gen = clk.generation
    clk.add_system_time(int((2.2 + OFFSET - 0.5) * 1e6), 2200, 2.2 + OFFSET + 0.01)  # GPS time appears, 0.5 s away
    assert clk.source == "system_time" and clk.generation == gen + 1


def test_reboot_resets_mapping_at_once_with_carried_skew():
    clk = AutopilotClock()
    skew = -3.0  # autopilot UNIX clock 3 s behind the receive clock
    for k in range(50):
        boot_ms = 100_000 + 100 * k
        clk.observe(boot_ms * 1e-3, boot_ms * 1e-3 + OFFSET - skew + 0.005)
        if k % 10 == 0:
            clk.add_system_time(int((boot_ms * 1e-3 + OFFSET) * 1e6), boot_ms, boot_ms * 1e-3 + OFFSET - skew + 0.005)
    assert abs(clk.skew - skew) < 0.01
    gen, epoch = clk.generation, clk.epoch
    # reboot: 4 s later, boot clock restarts at 0.3 s; the new boot epoch has a new offset
    new_offset = OFFSET + 104.9 + 4.0 - 0.3
    status = clk.observe(0.3, 0.3 + new_offset - skew + 0.005)
    assert status == "reboot" and clk.epoch == epoch + 1 and clk.generation > gen
    assert clk.ready and clk.source == "receive"  # mapping right away, no SYSTEM_TIME needed
    assert abs(clk.to_unix(0.3) - (0.3 + new_offset)) < 0.01
    clk.add_system_time(int((0.5 + new_offset) * 1e6), 500, 0.5 + new_offset - skew + 0.005)
    assert clk.source == "system_time" and abs(clk.offset - new_offset) < 1e-5


def test_small_backward_step_is_late_not_reboot():
    clk = AutopilotClock()
    clk.observe(10.0, OFFSET + 10.0)
    assert clk.observe(9.95, OFFSET + 10.01) == "late"
    assert clk.epoch == 0
    # backwards by less than the threshold but long after: still a reboot (receive time advanced)
    assert clk.observe(9.5, OFFSET + 13.0) == "reboot"


def test_config_validation_names_field():
    with pytest.raises(ValueError, match="source"):
        TimeSyncConfig(source="gps")
    with pytest.raises(ValueError, match="receive_window"):
        TimeSyncConfig(receive_window=0)


def test_timesync_request_reply_fields_round_trip_through_the_clock():
    from mav.timesync import timesync_reply, timesync_request

    req = timesync_request(1.7e9 + 5.0)
    assert req == {"tc1": 0, "ts1": int(round((1.7e9 + 5.0) * 1e9))}
    assert timesync_reply(5, 6, 1.0) is None
    # the autopilot answers with its boot time at reception (0.01 s up), we receive 0.01 s later
    boot_at_rx = 1.7e9 + 5.01 - OFFSET
    clk = AutopilotClock(TimeSyncConfig(source="timesync"))
    clk.add_timesync(int(round(boot_at_rx * 1e9)), req["ts1"], 1.7e9 + 5.02)
    assert abs(clk.offset - OFFSET) < 1e-6
    rep = timesync_reply(0, 123456, 2.0)
    assert rep == {"tc1": 2_000_000_000, "ts1": 123456}


def test_reboot_without_system_time_maps_at_once():
    clk = AutopilotClock()
    for k in range(100):
        clk.observe(50.0 + 0.02 * k, 50.0 + 0.02 * k + OFFSET + 0.01)
    assert clk.source == "receive" and clk.skew is None
    assert clk.observe(0.1, 60.0 + OFFSET) == "reboot"
    assert clk.ready and abs(clk.to_unix(0.1) - (60.0 + OFFSET)) < 1e-9


def test_frames_on_the_receive_clock_map_a_disagreeing_autopilot_on_it_with_one_warning(caplog):
    """A log played back as a live link: SYSTEM_TIME a year behind this computer's clock. Live
    frames are stamped on the receive clock, so the mapping must be the receive one (offset =
    receive − boot), not SYSTEM_TIME's; an agreeing autopilot keeps SYSTEM_TIME."""
    year = 365 * 86400.0
    caplog.set_level("WARNING", logger="mav.timesync")
    for live, want in ((True, "receive"), (False, "system_time")):
        clk = AutopilotClock(TimeSyncConfig(frames_on_receive_clock=live))
        for k in range(20):
            boot = 1.0 + 0.1 * k
            clk.observe(boot, boot + OFFSET + 0.002)
            clk.add_system_time(int((boot + OFFSET - year) * 1e6), int(boot * 1000), boot + OFFSET + 0.002)
        assert clk.source == want
        expected = OFFSET + 0.002 if live else OFFSET - year
        assert clk.to_unix(3.0) == pytest.approx(3.0 + expected, abs=1e-3)
    assert caplog.text.count("mapped on the receive clock") == 1
    agree = AutopilotClock(TimeSyncConfig(frames_on_receive_clock=True))
    for k in range(5):
        boot = 1.0 + 0.1 * k
        agree.observe(boot, boot + OFFSET + 0.002)
        agree.add_system_time(int((boot + OFFSET) * 1e6), int(boot * 1000), boot + OFFSET + 0.002)
    assert agree.source == "system_time"


def test_no_gps_time_on_a_live_link_warns_once(caplog):
    caplog.set_level("WARNING", logger="mav.timesync")
    clk = AutopilotClock(TimeSyncConfig(frames_on_receive_clock=True))
    for k in range(3):
        clk.add_system_time(0, 1000 + 100 * k, 1.0 + 0.1 * k + OFFSET)
    assert caplog.text.count("time_unix_usec 0") == 1
