"""mav.telemetry: the store fed with real MAVLink 2 packets (packed and parsed by pymavlink)."""
from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from dmtrack.geometry.rotations import euler_to_quat, matrix_to_euler, quat_to_matrix, wrap_angle
from mav._pymavlink import mavlink
from mav.telemetry import TelemetryConfig, TelemetryStore
from mav.timesync import TimeSyncConfig

OFFSET = 1.7e9  # UNIX − boot


class Sender:
    """Packs messages as (sys, comp) and parses them back, like a link would deliver them."""

    def __init__(self, sysid=1, compid=1):
        self.enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.dec = mavlink.MAVLink(None)

    def __call__(self, msg, recv):
        buf = msg.pack(self.enc)
        out = self.dec.decode(bytearray(buf))
        out._timestamp = recv
        return out


ap = Sender(1, 1)


def att(boot_ms, roll=0.0, pitch=0.0, yaw=0.0):
    return mavlink.MAVLink_attitude_message(boot_ms, roll, pitch, yaw, 0.0, 0.0, 0.0)


def systime(boot_ms, offset=OFFSET):
    return mavlink.MAVLink_system_time_message(int(round((boot_ms * 1e-3 + offset) * 1e6)), boot_ms)


def feed_flight(store, t0_ms=10_000, seconds=4.0, rate=50, yaw_rate=0.5, delay=0.02, sender=ap, offset=OFFSET):
    for k in range(int(seconds * rate)):
        b = t0_ms + int(1000 * k / rate)
        recv = b * 1e-3 + offset + delay
        if k % rate == 0:
            store.handle(sender(systime(b, offset), recv))
        store.handle(sender(att(b, 0.01, -0.02, yaw_rate * b * 1e-3), recv))
        store.handle(sender(mavlink.MAVLink_local_position_ned_message(b, 0.5 * b * 1e-3, 0.0, -30.0, 0.5, 0, 0), recv))


def test_attitude_interpolated_and_position_height():
    store = TelemetryStore()
    feed_flight(store)
    t = 11.01 + OFFSET   # between samples 11.000 and 11.020
    pose = store.pose_at(t)
    assert pose is not None and store.last_reason == "ok"
    roll, pitch, yaw = matrix_to_euler(pose.R_ned_body)
    assert math.isclose(yaw, wrap_angle(0.5 * 11.01), abs_tol=1e-6)
    assert math.isclose(roll, 0.01, abs_tol=1e-6) and math.isclose(pitch, -0.02, abs_tol=1e-6)
    assert np.allclose(pose.position_ned, [0.5 * 11.01, 0, -30], atol=1e-4)
    assert pose.height_agl == pytest.approx(30.0) and pose.gimbal is None
    assert store.clock.source == "system_time" and abs(store.clock.offset - OFFSET) < 1e-6


def test_reasons_before_after_and_stale():
    store = TelemetryStore()
    assert store.pose_at(OFFSET) is None and store.last_reason == "no_attitude"
    feed_flight(store, seconds=2.0)
    first, last = store.time_range()
    # the one hold rule (mav.series.bracket): the first sample is held max_extrapolate_s (0.25 s)
    # before it as the newest is after it (until the split, any time before it was 'before_data')
    assert store.pose_at(first - 0.1) is not None and store.last_detail == "held"
    assert store.pose_at(first - 0.3) is None and store.last_reason == "before_data"
    assert store.pose_at(last + 0.1) is not None and store.last_detail == "extrapolated"
    assert store.pose_at(last + 0.3) is None and store.last_reason == "stale"
    assert not store.is_stale(now=last + 0.02 + 0.4)   # last received at last + 0.02
    assert store.is_stale(now=last + 0.02 + 0.6)


def test_yaw_wraps_through_180():
    store = TelemetryStore()
    store.handle(ap(systime(1000), 1.0 + OFFSET))
    store.handle(ap(att(1000, yaw=math.radians(179)), 1.0 + OFFSET))
    store.handle(ap(att(1020, yaw=math.radians(-179)), 1.02 + OFFSET))
    pose = store.pose_at(1.01 + OFFSET)
    assert abs(abs(math.degrees(matrix_to_euler(pose.R_ned_body)[2])) - 180.0) < 1e-6


def test_attitude_quaternion_and_duplicates():
    store = TelemetryStore()
    store.handle(ap(systime(1000), 1.0 + OFFSET))
    q = euler_to_quat(0.1, 0.2, 0.3)
    for b in (1000, 1100):
        store.handle(ap(mavlink.MAVLink_attitude_quaternion_message(b, *q, 0, 0, 0, [0, 0, 0, 0]), b * 1e-3 + OFFSET))
        store.handle(ap(att(b, 0.1, 0.2, 0.3), b * 1e-3 + OFFSET))  # same instant: a duplicate
    assert len(store.attitude) == 2 and store.dropped["duplicate"] == 2
    r, p, y = matrix_to_euler(store.pose_at(1.05 + OFFSET).R_ned_body)
    assert np.allclose([r, p, y], [0.1, 0.2, 0.3], atol=1e-9)


def test_bad_samples_are_dropped_counted_and_logged(caplog):
    store = TelemetryStore()
    feed_flight(store, seconds=1.0)
    with caplog.at_level(logging.WARNING, logger="mav.telemetry"):
        assert not store.handle(ap(att(11_000, float("nan"), 0.0, 0.0), 11.0 + OFFSET))
        assert not store.handle(ap(att(10_500, 0.0, 0.0, 0.0), 11.0 + OFFSET))           # out of order
        assert not store.handle(ap(mavlink.MAVLink_local_position_ned_message(11_000, float("inf"), 0, 0, 0, 0, 0), 11.0 + OFFSET))
        q0 = [0.0, 0.0, 0.0, 0.0]
        assert not store.handle(ap(mavlink.MAVLink_attitude_quaternion_message(11_000, *q0, 0, 0, 0, q0), 11.0 + OFFSET))
    assert store.dropped["nan"] == 2 and store.dropped["out_of_order"] == 1 and store.dropped["bad_quaternion"] == 1
    text = caplog.text
    assert "ATTITUDE roll/pitch/yaw" in text and "nan" in text
    assert "time_boot_ms=10500 is earlier" in text and "norm 0.000" in text
    # the store keeps working
    assert store.handle(ap(att(11_000, 0.0, 0.0, 1.0), 11.0 + OFFSET))
    assert store.pose_at(10.99 + OFFSET) is not None


def test_unknown_and_foreign_messages_are_ignored(caplog):
    store = TelemetryStore()
    feed_flight(store, seconds=1.0)
    n = len(store.attitude)
    other = Sender(2, 1)  # another vehicle
    store.handle(other(att(20_000, 1.0, 1.0, 1.0), 20 + OFFSET))
    gcs = Sender(255, 190)
    store.handle(gcs(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), 20 + OFFSET))
    unknown_id = next(i for i in range(100, 400) if i not in mavlink.mavlink_map)
    unk = mavlink.MAVLink_unknown(unknown_id, bytearray(b"\xfd\x00" + bytes(10)))
    with caplog.at_level(logging.WARNING, logger="mav.telemetry"):
        store.handle(unk)
    assert len(store.attitude) == n and not store.vehicle.armed
    assert store.ignored[f"UNKNOWN_{unknown_id}"] == 1 and f"UNKNOWN_{unknown_id}" in caplog.text


def test_heartbeat_armed_and_mode():
    store = TelemetryStore()
    store.handle(ap(mavlink.MAVLink_heartbeat_message(2, 3, 128 | 1, 5, 4, 3), 1.0))  # copter, ArduPilot, LOITER
    assert store.vehicle.armed and store.vehicle.mode == "LOITER"
    store.handle(ap(mavlink.MAVLink_heartbeat_message(2, 3, 1, 4, 3, 3), 2.0))
    assert not store.vehicle.armed


@pytest.mark.parametrize("flags, earth", [(64, True), (32, False), (16, True), (0, False)])
def test_gimbal_only_from_configured_device(flags, earth):
    store = TelemetryStore(TelemetryConfig(gimbal_clock="autopilot"))
    gimbal, impostor = Sender(1, 154), Sender(1, 155)
    gq = euler_to_quat(0.0, -1.0, 0.2)
    for k in range(50):
        b = 10_000 + 20 * k
        recv = b * 1e-3 + OFFSET
        if k == 0:
            store.handle(ap(systime(b), recv))
        store.handle(ap(att(b, yaw=0.5), recv))
        store.handle(gimbal(mavlink.MAVLink_gimbal_device_attitude_status_message(0, 0, b, flags, list(gq), 0, 0, 0, 0), recv))
        store.handle(impostor(mavlink.MAVLink_gimbal_device_attitude_status_message(0, 0, b, flags, [1, 0, 0, 0], 0, 0, 0, 0), recv))
        store.handle(ap(mavlink.MAVLink_gimbal_device_attitude_status_message(0, 0, b, flags, [1, 0, 0, 0], 0, 0, 0, 0), recv))
    pose = store.pose_at(10.5 + OFFSET)
    # the pose's gimbal attitude is always earth-frame; vehicle-frame samples get the vehicle's yaw
    assert pose.gimbal is not None and pose.gimbal.flags == 64
    expect = gq if earth else euler_to_quat(0.0, -1.0, 0.2 + 0.5)
    assert np.allclose(pose.gimbal.q, expect, atol=1e-6)
    assert store.counts["GIMBAL_DEVICE_ATTITUDE_STATUS"] == 50
    # the gimbal stops while the autopilot goes on: the camera's attitude is unknown
    for k in range(50, 100):
        b = 10_000 + 20 * k
        store.handle(ap(att(b, yaw=0.5), b * 1e-3 + OFFSET))
    assert store.pose_at(11.9 + OFFSET) is None and store.last_reason == "gimbal_stale"


def test_gimbal_own_clock_is_put_in_autopilot_time():
    store = TelemetryStore()  # gimbal_clock='own': mapped through receive times + the measured skew
    gimbal = Sender(1, 154)
    gimbal_boot_offset = -123.456  # the gimbal booted 123 s before the autopilot
    for k in range(150):
        b = 10_000 + 20 * k
        recv = b * 1e-3 + OFFSET + 0.01 + (0.005 if k % 3 else 0.0)
        if k % 50 == 0:
            store.handle(ap(systime(b), recv))
        store.handle(ap(att(b), recv))
        gq = euler_to_quat(0.0, -1.0, 0.001 * k)
        gb = int(b - gimbal_boot_offset * 1000)
        store.handle(gimbal(mavlink.MAVLink_gimbal_device_attitude_status_message(0, 0, gb, 64, list(gq), 0, 0, 0, 0), recv))
    pose = store.pose_at(12.0 + OFFSET)
    yaw = matrix_to_euler(quat_to_matrix(pose.gimbal.q))[2]
    assert abs(yaw - 0.001 * 100) < 0.001 * 2   # within ~2 samples (the link delay differences)


def test_reboot_resets_mapping_and_nothing_is_interpolated_across(caplog):
    store = TelemetryStore()
    feed_flight(store, t0_ms=100_000, seconds=3.0)
    last = store.time_range()[1]
    # reboot 0.3 s later (shorter than stale_after_s): the boot clock restarts at 0.2 s
    reboot_unix = last + 0.3
    new_offset = reboot_unix - 0.2
    with caplog.at_level(logging.WARNING, logger="mav.timesync"):
        b = 200
        store.handle(ap(att(b, 0.0, 0.0, 2.0), b * 1e-3 + new_offset + 0.02))
    assert "reboot" in caplog.text and store.clock.reboots == 1
    # the first post-reboot sample is placed at once with the carried skew (within 1 s, no SYSTEM_TIME)
    assert store.clock.ready
    assert abs(store.attitude.times[-1] - reboot_unix) < 0.005
    # between the last pre-reboot and the first post-reboot sample: never interpolated
    assert store.pose_at(last + 0.15) is None and store.last_reason == "clock_jump"
    feed_flight(store, t0_ms=220, seconds=2.0, offset=new_offset)
    assert abs(store.clock.offset - new_offset) < 1e-6 and store.clock.source == "system_time"
    assert store.pose_at(reboot_unix + 0.5) is not None


def test_reboot_gap_in_real_time_without_skew_waits_at_most_mapping_wait():
    store = TelemetryStore(TelemetryConfig(time=TimeSyncConfig(source="auto")))
    # no SYSTEM_TIME at all: the mapping comes from receive times after mapping_wait_s (1 s) of boot time
    for k in range(100):
        b = 5000 + 20 * k
        store.handle(ap(att(b, yaw=0.01 * k), b * 1e-3 + OFFSET + 0.01))
        if k == 49:
            assert not store.clock.ready and len(store.attitude) == 0
    assert store.clock.ready and store.clock.source == "receive"
    assert len(store.attitude) == 100   # the queued samples were placed
    assert abs(store.attitude.times[0] - (5.0 + OFFSET + 0.01)) < 1e-6


def test_ring_buffer_is_bounded():
    store = TelemetryStore(TelemetryConfig(capacity=64))
    feed_flight(store, seconds=4.0)
    assert len(store.attitude) == 64
    t = store.attitude.times
    assert np.all(np.diff(t) > 0) and store.pose_at(t[-10]) is not None
    assert store.pose_at(t[0] - 0.01) is None


def test_config_validation_names_field():
    with pytest.raises(ValueError, match="stale_after_s"):
        TelemetryConfig(stale_after_s=-1)
    with pytest.raises(ValueError, match="autopilot"):
        TelemetryConfig(autopilot=(1,))
    with pytest.raises(ValueError, match="height_source"):
        TelemetryConfig(height_source="baro")


def test_config_from_yaml_validates_fields(tmp_path):
    from dmtrack.config import ConfigError
    from mav.telemetry import load_telemetry_config, telemetry_config_from_dict

    p = tmp_path / "mavlink.yaml"
    p.write_text("telemetry:\n  stale_after_s: 0.8\n  gimbal: [1, 155]\n  time: {source: receive, receive_window: 32}\n")
    c = load_telemetry_config(p)
    assert c.stale_after_s == 0.8 and c.gimbal == (1, 155) and c.time.source == "receive" and c.time.receive_window == 32
    with pytest.raises(ConfigError, match=r"telemetry\.stale_after: unknown key"):
        telemetry_config_from_dict({"stale_after": 1})
    with pytest.raises(ConfigError, match=r"x\.yaml: telemetry\.time: TimeSyncConfig\.source"):
        telemetry_config_from_dict({"time": {"source": "gps"}}, file="x.yaml")
    with pytest.raises(ConfigError, match=r"x\.yaml: telemetry\.capacity: expected a number"):
        telemetry_config_from_dict({"capacity": "big"}, file="x.yaml")


def test_global_position_only_gives_global_frame_and_relative_alt():
    store = TelemetryStore()
    store.handle(ap(systime(1000), 1.0 + OFFSET))
    for k in range(20):
        b = 1000 + 100 * k
        lat = int((47.0 + 1e-5 * k) * 1e7)   # ≈ 1.11 m north per sample
        store.handle(ap(mavlink.MAVLink_global_position_int_message(b, lat, int(8.5e7), 540_000, 40_000 + k, 0, 0, 0, 0), b * 1e-3 + OFFSET))
        store.handle(ap(att(b), b * 1e-3 + OFFSET))
    pose = store.pose_at(1.55 + OFFSET)
    assert pose.position_frame == "global" and pose.height_agl == pytest.approx(40.0055, abs=1e-6)
    assert pose.position_ned[0] == pytest.approx(5.5 * 1.1119, rel=2e-3) and abs(pose.position_ned[1]) < 1e-6
    assert store.home[0] == pytest.approx(47.0)
    # no GPS fix (0, 0) is not a position
    assert not store.handle(ap(mavlink.MAVLink_global_position_int_message(3100, 0, 0, 0, 0, 0, 0, 0, 0), 3.1 + OFFSET))
    assert store.dropped["no_fix"] == 1


def test_newest_complete_time_is_the_oldest_series_end():
    store = TelemetryStore()
    assert store.newest_complete_time() is None
    for k in range(11):
        store.add_attitude(100.0 + 0.01 * k, (1.0, 0.0, 0.0, 0.0))     # 100 Hz up to 100.10
    assert store.newest_complete_time() == pytest.approx(100.10)
    store.add_local_position(100.0, (0.0, 0.0, -30.0))
    store.add_local_position(100.05, (1.0, 0.0, -30.0))                 # 10-20 Hz position ends earlier
    assert store.newest_complete_time() == pytest.approx(100.05)
    # poses up to it are interpolated, past it the position is held
    assert store.pose_at(100.05).position_ned[0] == pytest.approx(1.0)
    # a position series that stopped (newest sample > position_max_gap_s behind) no longer holds it back
    for k in range(1, 301):
        store.add_attitude(100.10 + 0.01 * k, (1.0, 0.0, 0.0, 0.0))     # up to 103.10
    assert store.newest_complete_time() == pytest.approx(103.10)


# -- smoothing (TelemetryConfig.smooth_*; dmtrack.geometry.smoothing) ----------------------------------

RAW = TelemetryConfig(smooth_attitude=False, smooth_position=False, smooth_gimbal=False)


def _vibrating_attitude(t):
    """Truth: 20°/s yaw turn, 0.35° roll/pitch vibration at 9 and 12 Hz; body rates on a fine grid."""
    vib = math.radians(0.35)

    def q_at(tt):
        return euler_to_quat(vib * np.sin(2 * math.pi * 12 * tt), 0.05 + vib * np.sin(2 * math.pi * 9 * tt + 1),
                             math.radians(20) * tt)

    tf = np.linspace(t[0] - 0.01, t[-1] + 0.01, 40 * len(t))
    qf = q_at(tf)
    from dmtrack.geometry.rotations import quat_conj, quat_log, quat_multiply

    wf = quat_log(quat_multiply(quat_conj(qf[:-1]), qf[1:])) / np.diff(tf)[:, None]
    w = np.stack([np.interp(t, tf[:-1] + 0.5 * np.diff(tf), wf[:, i]) for i in range(3)], axis=1)
    return q_at, w


def _feed_noisy(store, n=600, rate=100, seed=0, angle_noise=0.05, with_rates=True):
    rng = np.random.default_rng(seed)
    b = 10_000 + np.round(np.arange(n) * 1000 / rate).astype(int)
    t_boot = b * 1e-3
    q_at, w = _vibrating_attitude(t_boot)
    r, p, y = (np.asarray(a) for a in matrix_to_euler(quat_to_matrix(q_at(t_boot))))
    s = math.radians(angle_noise)
    r, p, y = r + rng.normal(0, s, n), p + rng.normal(0, s, n), y + rng.normal(0, 2 * s, n)
    w = w + rng.normal(0, math.radians(0.3), w.shape)
    for k in range(n):
        recv = t_boot[k] + OFFSET + 0.01
        if k % rate == 0:
            store.handle(ap(systime(int(b[k])), recv))
        rates = w[k] if with_rates else (0.0, 0.0, 0.0)
        store.handle(ap(mavlink.MAVLink_attitude_message(int(b[k]), r[k], p[k], wrap_angle(y[k]), *map(float, rates)), recv))
    return q_at, t_boot


def _err_deg(store, q_at, times_boot):
    out = []
    for tb in times_boot:
        pose = store.pose_at(tb + OFFSET)
        R_true = quat_to_matrix(q_at(tb))
        c = (np.trace(R_true.T @ pose.R_ned_body) - 1) / 2
        out.append(math.degrees(math.acos(min(1.0, c))))
    return np.sqrt(np.mean(np.square(out)))


def test_smoothing_removes_attitude_noise_through_mavlink():
    raw, smooth = TelemetryStore(RAW), TelemetryStore()
    q_at, tb = _feed_noisy(raw)
    _feed_noisy(smooth)
    frames = np.arange(tb[0] + 0.5, tb[-1] - 0.5, 1 / 30.0) + 0.0037   # between samples
    e_raw, e_smooth = _err_deg(raw, q_at, frames), _err_deg(smooth, q_at, frames)
    # raw ≈ 0.05°·√6 at the samples, less between them (slerp averages two)
    assert 0.06 < e_raw < 0.13
    assert e_smooth < 0.4 * e_raw                     # measured 0.031° against 0.105°
    # zero rates in the messages (an autopilot that does not fill them): the angles alone are
    # smoothed — the yaw noise goes, the vibration stays (measured 0.060°)
    zero = TelemetryStore()
    _feed_noisy(zero, with_rates=False)
    assert 1.5 * e_smooth < _err_deg(zero, q_at, frames) < 0.8 * e_raw


def test_noise_free_attitude_and_position_are_answered_as_sampled():
    raw, smooth = TelemetryStore(RAW), TelemetryStore()
    for s in (raw, smooth):
        feed_flight(s, seconds=4.0)
    for t in np.linspace(10.5, 13.5, 37) + OFFSET:
        a, b = raw.pose_at(t), smooth.pose_at(t)
        assert np.allclose(a.R_ned_body, b.R_ned_body, atol=1e-12) and np.allclose(a.position_ned, b.position_ned, atol=1e-9)


def test_newest_samples_are_smoothed_one_sided_and_settle():
    store = TelemetryStore()
    q_at, tb = _feed_noisy(store, n=300)
    sm = store._att_smoother
    newest = tb[-1] + OFFSET
    # the newest sample has a (one-sided) smoothed answer at once: nothing waits for later samples
    first = store.pose_at(newest)
    assert first is not None and store.last_reason == "ok" and np.all(np.isfinite(first.R_ned_body))
    final_before = sm.final_time()
    assert final_before is not None and final_before < newest
    # more samples: the answer moves (by a fraction of the noise) and becomes final
    store2 = TelemetryStore()
    _feed_noisy(store2, n=420)
    later = store2.pose_at(newest)
    moved = math.degrees(math.acos(min(1.0, (np.trace(first.R_ned_body.T @ later.R_ned_body) - 1) / 2)))
    assert 0.0 < moved < 0.1
    assert store2._att_smoother.final_time() > newest


def test_repeated_queries_reuse_cached_blocks():
    store = TelemetryStore()
    _, tb = _feed_noisy(store, n=400)
    times = np.arange(tb[0], tb[-1], 1 / 30.0) + OFFSET
    for t in times:
        store.pose_at(t)
    sm = store._att_smoother
    counts = (sm.blocks_computed, sm.tails_computed)
    assert counts[0] > 0 and counts[1] >= 1
    for t in times[::-1]:
        store.pose_at(t)
    assert (sm.blocks_computed, sm.tails_computed) == counts


def test_clock_step_drops_the_smoothed_values_it_touched():
    # generation 0 up to 104 s; then generation 1 restarts at 103 s (the time base stepped back):
    # the samples from 103 s on are removed, and answers equal a store fed only what remains
    rng = np.random.default_rng(1)
    t0 = 100.0 + 0.01 * np.arange(400)
    t1 = 103.0 + 0.01 * np.arange(300)
    q0 = euler_to_quat(rng.normal(0, 1e-3, 400), 0.0, 0.3 * t0)
    q1 = euler_to_quat(rng.normal(0, 1e-3, 300), 0.0, -0.2 * t1)
    a, b = TelemetryStore(), TelemetryStore()
    for t, q in zip(t0, q0):
        a.add_attitude(t, q, generation=0)
    for t in np.linspace(100.0, 103.99, 50):
        a.pose_at(t)                      # caches blocks that the step then invalidates
    for t, q in zip(t1, q1):
        a.add_attitude(t, q, generation=1)
    keep = t0 < 103.0
    for t, q in zip(t0[keep], q0[keep]):
        b.add_attitude(t, q, generation=0)
    for t, q in zip(t1, q1):
        b.add_attitude(t, q, generation=1)
    assert a.attitude.cuts == 1 and len(a.attitude) == len(b.attitude)
    for t in np.linspace(100.0, 105.99, 61):
        pa, pb = a.pose_at(t), b.pose_at(t)
        assert (pa is None) == (pb is None)
        if pa is not None:
            assert np.allclose(pa.R_ned_body, pb.R_ned_body, atol=1e-12)


def test_ring_buffer_wrap_keeps_absolute_indices():
    small, big = TelemetryStore(TelemetryConfig(capacity=256)), TelemetryStore()
    for s in (small, big):
        _feed_noisy(s, n=1000, seed=3)
    assert len(small.attitude) == 256 and small.attitude.end_index - small.attitude.first_index == 256
    t = small.attitude.times
    # rows with their whole window and scoring context still in the small ring answer alike
    for tq in np.linspace(t[150], t[-1], 40):
        assert np.allclose(small.pose_at(tq).R_ned_body, big.pose_at(tq).R_ned_body, atol=1e-12)


def test_gimbal_attitude_noise_is_smoothed():
    rng = np.random.default_rng(2)
    gimbal = Sender(1, 154)
    stores = TelemetryStore(TelemetryConfig(gimbal_clock="autopilot")), TelemetryStore(TelemetryConfig(gimbal_clock="autopilot", smooth_gimbal=False))
    truth = lambda k: euler_to_quat(0.0, -1.0, 0.2 + 0.004 * k)   # noqa: E731  a slow pan
    noisy = [euler_to_quat(*(np.array([0.0, -1.0, 0.2 + 0.004 * k]) + rng.normal(0, math.radians(0.05), 3))) for k in range(300)]
    for store in stores:
        for k in range(300):
            b = 10_000 + 20 * k
            recv = b * 1e-3 + OFFSET
            if k % 50 == 0:
                store.handle(ap(systime(b), recv))
            store.handle(ap(att(b), recv))
            store.handle(gimbal(mavlink.MAVLink_gimbal_device_attitude_status_message(0, 0, b, 64, list(noisy[k]), 0, 0, 0, 0), recv))
    errs = []
    for store in stores:
        e = []
        for k in range(40, 260):
            g = store.pose_at((10_000 + 20 * k + 7) * 1e-3 + OFFSET).gimbal
            R = quat_to_matrix(np.asarray(g.q)).T @ quat_to_matrix((truth(k) + truth(k + 1)) / 2)
            e.append(math.degrees(math.acos(min(1.0, (np.trace(R) - 1) / 2))))
        errs.append(np.sqrt(np.mean(np.square(e))))
    assert errs[0] < 0.6 * errs[1]


def test_smoothing_settings_are_validated_and_read_from_yaml():
    from dmtrack.config import ConfigError
    from mav.telemetry import telemetry_config_from_dict

    with pytest.raises(ValueError, match="smooth_block"):
        TelemetryConfig(smooth_block=2)
    with pytest.raises(ValueError, match="smooth_max_halfwidth"):
        TelemetryConfig(smooth_max_halfwidth=0)
    with pytest.raises(ValueError, match="smooth_rates"):
        TelemetryConfig(smooth_rates=1)
    c = telemetry_config_from_dict({"smooth_attitude": False, "smooth_block": 16})
    assert c.smooth_attitude is False and c.smooth_block == 16 and c.smooth_position is True
    assert TelemetryStore(c)._att_smoother is None
    with pytest.raises(ConfigError, match=r"telemetry\.smooth_gimbal: expected bool"):
        telemetry_config_from_dict({"smooth_gimbal": "yes"})
