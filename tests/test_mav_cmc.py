"""Telemetry store → CMC sources end to end: accuracy with latency, a 5 s telemetry gap, fallback."""
from __future__ import annotations

import logging
import math

import cv2
import numpy as np
import pytest

from dmtrack.geometry.camera import CameraModel, project
from dmtrack.geometry.cmc import AutoMotionSource, cmc_source_names, make_cmc_source
from dmtrack.geometry.homography import apply_homography
from dmtrack.geometry.rotations import euler_to_matrix
from mav._pymavlink import mavlink
from mav.telemetry import TelemetryStore

OFFSET = 1.7e9
LATENCY = 0.03
CAM = CameraModel(fx=300.0, fy=300.0, cx=160.0, cy=120.0, width=320, height=240, mount_pitch=-90.0, latency_s=LATENCY)


def truth(t):
    """Vehicle attitude (roll, pitch, yaw) and NED position at boot time t."""
    return (0.05 * math.sin(2 * t), 0.03 * math.cos(1.5 * t), 0.3 * math.sin(0.5 * t) + 0.2 * t), np.array([2.0 * t, 0.5 * t, -50.0])


def telemetry_stream(t_end=20.0, gap=(8.0, 13.0), rate=50, delay=0.02):
    """(recv_unix, message) from autopilot 1/1, time-sorted; nothing inside the gap."""
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    dec = mavlink.MAVLink(None)
    out = []
    for k in range(int(t_end * rate)):
        b_ms = 1000 + int(1000 * k / rate)
        t = b_ms * 1e-3
        if gap[0] <= t < gap[1]:
            continue
        (r, p, y), pos = truth(t)
        msgs = [
            mavlink.MAVLink_attitude_message(b_ms, r, p, y, 0, 0, 0),
            mavlink.MAVLink_local_position_ned_message(b_ms, *pos, 0, 0, 0),
        ]
        if k % rate == 0:
            msgs.append(mavlink.MAVLink_system_time_message(int(round((t + OFFSET) * 1e6)), b_ms))
        for m in msgs:
            d = dec.decode(bytearray(m.pack(enc)))
            d._timestamp = t + OFFSET + delay
            out.append((t + OFFSET + delay, d))
    return out


def ground_error(H, t_prev, t_cur):
    """Max transfer error (px) of H on static ground points, against the true poses at exposure."""
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-30, 30, 40), rng.uniform(-30, 30, 40), np.zeros(40)])
    P = P + truth(t_prev - OFFSET)[1] * [1, 1, 0]   # static points below the vehicle
    uv = []
    for t in (t_prev, t_cur):
        (r, p, y), pos = truth(t - OFFSET - LATENCY)
        R = CAM.camera_rotation(euler_to_matrix(r, p, y))
        uv.append(project(CAM.K, P, pos, R))
    ok = np.all(np.isfinite(uv[0]), axis=1) & np.all(np.isfinite(uv[1]), axis=1)
    return np.linalg.norm(apply_homography(H, uv[0][ok]) - uv[1][ok], axis=1).max()


BIG = None


def frame(k):
    global BIG
    if BIG is None:
        rng = np.random.default_rng(5)
        BIG = cv2.GaussianBlur(rng.uniform(0, 255, (600, 1200)).astype(np.float32), (0, 0), 2.0)
        BIG = cv2.normalize(BIG, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    x, y = 50 + 3 * k, 40 + k
    return BIG[y:y + 240, x:x + 320]


@pytest.mark.parametrize("with_video", [True, False])
def test_gap_goes_stale_falls_back_and_recovers(with_video, caplog):
    store = TelemetryStore()
    cmc = make_cmc_source("auto", pose_provider=store, camera=CAM)
    assert isinstance(cmc, AutoMotionSource)
    stream = telemetry_stream()
    j = 0
    fps = 10.0
    sources, stale = {}, {}
    with caplog.at_level(logging.INFO, logger="dmtrack.geometry.cmc"):
        for k in range(1, int(19.5 * fps)):
            t_frame = OFFSET + 1.0 + k / fps          # stamped at capture; exposure LATENCY earlier
            now = t_frame + 0.005                     # processed 5 ms after the stamp (live)
            while j < len(stream) and stream[j][0] <= now:
                store.handle(stream[j][1])
                j += 1
            H, src = cmc.motion_for_frame(k, t_frame, frame(k) if with_video else None)
            sources[k] = (t_frame - OFFSET, src)
            stale[k] = store.is_stale(now)
            interpolated = not (7.9 < t_frame - OFFSET < 8.6)   # else held/extrapolated past the last sample
            if src == "telemetry" and k > 1 and sources[k - 1][1] == "telemetry" and interpolated:
                assert ground_error(H, t_frame - 1 / fps, t_frame) < 0.5
    # with video and fresh telemetry the image fit, steered by telemetry, is used ('fused': the
    # crops' shift agrees with the telemetry prior within its gate)
    fallback = "image" if with_video else "none"
    fresh = "fused" if with_video else "telemetry"
    for k, (t, src) in sources.items():
        if 1.2 < t < 7.9:
            assert src == fresh, (t, src)
        elif 8.6 <= t < 13.0:
            assert src == fallback and stale[k], (t, src)
        elif t >= 14.0:
            assert src == fresh, (t, src)
    # back within 1 s of telemetry returning (at boot 13.0 s, received 13.02)
    back = min(t for t, s in sources.values() if t > 13.0 and s == fresh)
    assert back - 13.0 < 1.0
    # stale within the timeout after the last attitude (≈ 7.98 s): frames from 8.5 s on
    first_stale = min(sources[k][0] for k in stale if stale[k] and sources[k][0] > 5)
    assert first_stale <= 7.98 + 0.02 + 0.5 + 1 / fps
    assert "falling back to " + fallback in caplog.text and "telemetry back" in caplog.text
    assert cmc.counts[fresh] > 100 and cmc.counts[fallback] >= 40
    assert sum(cmc.summary()["frames"].values()) == len(sources)


def test_registry_and_errors():
    assert cmc_source_names() == ["auto", "image", "none", "telemetry"]
    with pytest.raises(ValueError, match="valid: auto, image, none, telemetry"):
        make_cmc_source("orb")
    with pytest.raises(ValueError, match="pose provider"):
        make_cmc_source("telemetry", camera=CAM)
    none = make_cmc_source("none")
    assert none.motion_for_frame(1, 0.0) == (None, "none") and none.counts["none"] == 1
    img = make_cmc_source("image")
    assert img.motion_for_frame(1, 0.0, frame(1)) == (None, "none")
    H, src = img.motion_for_frame(2, 0.1, frame(2))
    assert src == "image" and np.allclose(apply_homography(H, [[100, 100]]), [[97, 99]], atol=0.3)


def test_latency_matters():
    """Ignoring a 30 ms latency on a yawing vehicle costs pixels; using it, sub-pixel."""
    store = TelemetryStore()
    for _, m in telemetry_stream(t_end=6.0, gap=(99, 99)):
        store.handle(m)
    good = make_cmc_source("telemetry", pose_provider=store, camera=CAM)
    bad = make_cmc_source("telemetry", pose_provider=store, camera=CAM, latency_s=0.0)
    errs_good, errs_bad = [], []
    for k in range(30, 50):
        t = OFFSET + k / 10.0
        Hg, _ = good.motion_for_frame(k, t)
        Hb, _ = bad.motion_for_frame(k, t)
        if k > 30:
            errs_good.append(ground_error(Hg, t - 0.1, t))
            errs_bad.append(ground_error(Hb, t - 0.1, t))
    assert max(errs_good) < 0.5 and max(errs_bad) > 2 * max(errs_good)


def test_store_pose_provider_frame_clocks():
    from mav.poses import StorePoseProvider

    store = TelemetryStore()
    skew = -2.5   # the autopilot's UNIX clock runs 2.5 s behind this computer's
    for recv, m in telemetry_stream(t_end=4.0, gap=(99, 99), delay=0.02):
        m._timestamp = recv - skew
        store.handle(m)
    assert abs(store.clock.skew - (skew - 0.02)) < 1e-6   # includes the 20 ms minimum link delay
    auto = StorePoseProvider(store)
    recv = StorePoseProvider(store, frame_clock="receive")
    t_ap = OFFSET + 2.5
    assert np.allclose(auto(t_ap).R_ned_body, recv(t_ap - skew + 0.02).R_ned_body, atol=1e-12)
    assert auto(t_ap - skew + 10) is None and auto.last_reason == "stale"
    with pytest.raises(ValueError, match="frame_clock"):
        StorePoseProvider(store, frame_clock="gps")
    src = make_cmc_source("telemetry", pose_provider=recv, camera=CAM)
    src.motion_for_frame(1, t_ap - skew)
    H, name = src.motion_for_frame(2, t_ap - skew + 0.1)
    assert name == "telemetry" and ground_error(H, t_ap - 0.02, t_ap + 0.08) < 0.05   # store time = frame + measured skew


def test_bound_pose_at_also_reports_reasons():
    store = TelemetryStore()
    src = make_cmc_source("telemetry", pose_provider=store.pose_at, camera=CAM)
    assert src.motion_for_frame(1, OFFSET) == (None, "none")
    assert src.reasons["no_attitude"] == 1
