"""mav.series: the one bracket / hold / gap rule, and every series of the store read by it.

Expected values are computed here from the rule as written in mav/series.py's docstring (linear
weights from the sample times), not from the code's own helpers.
"""
from __future__ import annotations

import numpy as np
import pytest

from dmtrack.geometry.geodetic import geodetic_to_ned
from mav._pymavlink import mavlink
from mav.series import TimeSeries, bracket
from mav.telemetry import TelemetryConfig, TelemetryStore

RAW = TelemetryConfig(smooth_attitude=False, smooth_position=False, smooth_gimbal=False)


def series(times, gens=None):
    s = TimeSeries(1, 64)
    for k, t in enumerate(times):
        assert s.append(t, [10.0 * t], 0 if gens is None else gens[k]) == "ok"
    return s


@pytest.mark.parametrize("t,expect", [
    (0.95, ("ok", 0, 0, 0.0, "held")),        # before the first sample, within hold
    (0.85, ("before",)),                       # beyond hold
    (1.0, ("ok", 0, 1, 0.0, "")),              # on a sample: still needs the next within max_gap
    (1.05, ("ok", 0, 1, 0.5, "")),
    (1.15, ("ok", 1, 2, 0.25, "")),            # 1.1 … 1.3 (0.2 s ≤ max_gap 0.25)
    (1.5, ("gap",)),                           # 1.3 … 1.8 are 0.5 s apart
    (1.8, ("ok", 3, 3, 0.0, "held")),          # the newest sample itself
    (1.9, ("ok", 3, 3, 0.0, "held")),          # after it, within hold
    (1.95, ("after",)),
])
def test_bracket_rule(t, expect):
    s = series([1.0, 1.1, 1.3, 1.8])
    b = bracket(s, t, max_gap=0.25, hold=0.1)
    assert b.reason == expect[0]
    if b.ok:
        assert (b.i0, b.i1, b.how) == (expect[1], expect[2], expect[4]) and b.a == pytest.approx(expect[3])
    else:
        assert b.i0 == b.i1 == -1 and b.detail


def test_generation_change_is_never_crossed_and_extrapolation_only_after_the_newest():
    s = series([1.0, 1.1, 1.2, 1.3], gens=[0, 0, 1, 1])
    assert bracket(s, 1.15, 1.0, 0.1).reason == "clock_jump"
    b = bracket(s, 1.35, 0.25, 0.1, extrapolate=True)
    assert (b.reason, b.i0, b.i1, b.how) == ("ok", 2, 3, "extrapolated") and b.a == pytest.approx(1.5)
    assert bracket(s, 0.95, 0.25, 0.1, extrapolate=True).how == "held"          # never backwards
    # the newest two across a generation change or further apart than max_gap: held, not extrapolated
    assert bracket(series([1.0, 1.1], gens=[0, 1]), 1.15, 1.0, 0.1, extrapolate=True).how == "held"
    assert bracket(series([1.0, 1.5]), 1.55, 0.25, 0.1, extrapolate=True).how == "held"


def quat_yaw(t):
    """A yaw of 0.5·(t − 100) rad (w, x, y, z): the query value is read back as 100 + yaw / 0.5."""
    return np.cos(0.25 * (t - 100.0)), 0.0, 0.0, np.sin(0.25 * (t - 100.0))


@pytest.mark.parametrize("which", ["attitude", "local", "gimbal"])
def test_every_series_of_the_store_follows_the_one_rule(which):
    """The store's answers for each series are the rule's, with that series' parameters
    (TelemetryConfig: attitude stale_after_s / max_extrapolate_s, position position_max_gap_s /
    max_extrapolate_s, gimbal gimbal_max_gap_s for both)."""
    c = TelemetryConfig(stale_after_s=0.5, max_extrapolate_s=0.2, position_max_gap_s=0.5, gimbal_max_gap_s=0.3,
                        smooth_attitude=False, smooth_position=False, smooth_gimbal=False)
    store = TelemetryStore(c)
    dense = np.round(np.arange(99.0, 103.0001, 0.1), 6)      # the other series: wider, never the cause
    sparse = [100.0, 100.1, 100.2, 101.0, 101.1, 101.2]        # a 0.8 s hole, wider than every max gap
    for t in dense:
        if which != "attitude":
            store.add_attitude(t, (1.0, 0.0, 0.0, 0.0))
        if which != "local":
            store.add_local_position(t, (t, 0.0, -30.0))
    for t in sparse if which == "attitude" else []:
        store.add_attitude(t, quat_yaw(t))
    for t in sparse if which == "local" else []:
        store.add_local_position(t, (t, 0.0, -30.0))
    if which == "gimbal":
        g = store.gimbal
        for t in sparse:
            assert g.append(t, (*quat_yaw(t), 64.0), 0) == "ok"
    hold = {"attitude": 0.2, "local": 0.2, "gimbal": 0.3}[which]

    def value(pose):
        if which == "attitude":
            return 100.0 + np.arctan2(pose.R_ned_body[1, 0], pose.R_ned_body[0, 0]) / 0.5
        if which == "local":
            return None if pose.position_ned is None else pose.position_ned[0]       # x = t
        w, x, y, z = pose.gimbal.q
        return 100.0 + 2.0 * np.arctan2(z, w) / 0.5

    def answer(t):
        q = store.query(t)
        if q.pose is None:
            return None
        return value(q.pose)

    assert answer(100.15) == pytest.approx(100.15, abs=1e-9)          # interpolated
    assert answer(100.6) is None                                        # inside the hole: never interpolated
    assert answer(100.0 - 0.5 * hold) == pytest.approx(100.0)           # held before the first sample …
    assert answer(100.0 - 1.5 * hold) is None                           # … only within hold
    past = answer(101.2 + 0.5 * hold)
    if which == "attitude":
        assert past == pytest.approx(101.2 + 0.5 * hold, abs=1e-9)     # continued at constant rate
    else:
        assert past == pytest.approx(101.2)                             # held
    assert answer(101.2 + 1.5 * hold) is None


def test_positions_in_the_frame_of_home():
    """LOCAL_POSITION_NED is around the EKF origin, GLOBAL_POSITION_INT is stored around ``home``
    (the first fix): position_in_home gives a local pose's position in home's frame, which is the
    geodetic conversion of the global fix at that time (the frame lat/lon are converted in)."""
    store = TelemetryStore(RAW)
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    dec = mavlink.MAVLink(None)
    offset = 1.7e9
    lat0, lon0, alt0 = 47.0, 8.0, 540.0                 # the first fix: home
    origin = np.array([-12.0, 7.0, 3.0])             # the EKF origin in home's NED frame
    fixes = []
    for k in range(200):                             # 20 s at 10 Hz, north-east at 5 m/s, 40 m up (level)
        b = 10_000 + 100 * k
        p = np.array([0.3 * k, 0.4 * k, 0.0])          # NED around home
        lat = lat0 + p[0] / 111_195.0
        lon = lon0 + p[1] / (111_195.0 * np.cos(np.radians(lat0)))
        msgs = [mavlink.MAVLink_system_time_message(int((b * 1e-3 + offset) * 1e6), b),
                mavlink.MAVLink_attitude_message(b, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                mavlink.MAVLink_local_position_ned_message(b, *(p - origin), 0.0, 0.0, 0.0),
                mavlink.MAVLink_global_position_int_message(b, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                            int(round((alt0 - p[2]) * 1e3)), 40_000, 0, 0, 0, 0)]
        for m in msgs:
            out = dec.decode(bytearray(m.pack(enc)))
            store.handle(out, b * 1e-3 + offset + 0.01)
        fixes.append((b * 1e-3 + offset, geodetic_to_ned(out.lat * 1e-7, out.lon * 1e-7, out.alt * 1e-3, lat0, lon0, alt0)))
    assert store.home == pytest.approx((lat0, lon0, alt0))
    t = fixes[120][0] + 0.03
    pose = store.pose_at(t)
    assert pose.position_frame == "local"
    ft = np.array([f[0] for f in fixes])
    fp = np.array([f[1] for f in fixes], dtype=float)
    truth = np.array([np.interp(t, ft, fp[:, i]) for i in range(3)])
    home_p = store.position_in_home(pose)
    assert home_p == pytest.approx(truth, abs=0.01)                         # degE7 / mm rounding
    # the shift is the EKF origin (up to the test's spherical degrees-to-metres, 0.3 % of 60 m)
    assert np.linalg.norm(home_p - np.asarray(pose.position_ned) - origin) < 0.3
    # a pose already in the global frame is returned as it is
    glob = TelemetryStore(RAW)
    glob.home = store.home
    assert glob.position_in_home(type(pose)(unix_time=t, R_ned_body=np.eye(3), position_ned=truth,
                                            position_frame="global")) == pytest.approx(truth)
