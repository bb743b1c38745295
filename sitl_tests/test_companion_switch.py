"""A selection switch without STOP, followed by the vehicle: the new target's velocity never
differences two objects.

orbit_track's tlog (TRACK_POINT on gt 10 at frame 30, STOP at 200) gets a
MAV_CMD_CAMERA_TRACK_RECTANGLE (2005) on gt 24 — the scene's fastest object — at frame 110 from
the same ground station (255/190), as a GCS sends when the operator drags a new rectangle while
tracking: ArduPilot's camera library forwards TRACK_RECTANGLE whatever the tracking state
(ArduPilot/ardupilot libraries/AP_Camera/AP_Camera.cpp, AP_Camera::handle_command:
MAV_CMD_CAMERA_TRACK_RECTANGLE → set_tracking(TrackingType::TRK_RECTANGLE, ...), no STOP needed).
The companion follows in vehicle mode, twice: with the recorded HEARTBEATs (ArduCopter GUIDED:
velocity setpoints only) and with them rewritten to FOLLOW (23: the FOLLOW_TARGET beacon only —
ArduPilot/ardupilot ArduCopter/mode_follow.cpp, ModeFollow::run, flies from AP_Follow's own
estimate, so velocities would fight it). From companion.tlog:

* CAMERA_TRACKING_GEO_STATUS and FOLLOW_TARGET never report a horizontal speed above the fastest
  ground-truth object of the scene (gt_world.csv), before or after the switch;
* after the switch both are at gt 24 (≤ 5 % of the slant range), and the
  SET_POSITION_TARGET_LOCAL_NED velocities point where the control law
  (companion.follow.follow_velocity) sends the vehicle for gt 24's true position and velocity.
"""
from __future__ import annotations

import json
import math
import os
import struct
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from app_helpers import read_tlog, rewrite_heartbeats, run_recording, vehicle_positions  # noqa: E402
from companion.follow import VehicleFollowConfig, follow_velocity  # noqa: E402
from dmtrack.formats.mot import read_mot_results  # noqa: E402
from dmtrack.geometry.geodetic import geodetic_to_ned  # noqa: E402

REC = Path(__file__).parent / "recordings" / "orbit_track"
FIRST, SECOND = 10, 24
SWITCH_FRAME, STOP_FRAME = 110, 200
TIMES = np.loadtxt(REC / "frames.csv", delimiter=",", skiprows=1)[:, 1]
META = json.loads((REC / "meta.json").read_text())
HOME = META["home"]


def frame_of(t: float) -> int:
    return int(np.argmin(np.abs(TIMES - t))) + 1


def with_rectangle(dst: Path) -> None:
    """orbit_track's tlog with a TRACK_RECTANGLE on gt SECOND's box at SWITCH_FRAME's stamp."""
    gt = read_mot_results(REC / "gt" / "gt.txt")
    box = gt.xyxy[(gt.frame == SWITCH_FRAME) & (gt.id == SECOND)][0]
    w, h = META["width"], META["height"]
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    cmd = gcs.command_long_encode(1, 100, mavlink.MAV_CMD_CAMERA_TRACK_RECTANGLE, 0,
                                  box[0] / w, box[1] / h, box[2] / w, box[3] / h, 0, 0, 0)
    t_cmd = TIMES[SWITCH_FRAME - 1] - 0.005
    conn = mavutil.mavlink_connection(str(REC / "flight.tlog"))
    written = False
    with open(dst, "wb") as f:
        while (m := conn.recv_match()) is not None:
            if not written and m._timestamp >= t_cmd:
                f.write(struct.pack(">Q", int(round(t_cmd * 1e6))) + bytes(cmd.pack(gcs)))
                written = True
            f.write(struct.pack(">Q", int(round(m._timestamp * 1e6))) + bytes(m.get_msgbuf()))
    conn.close()
    assert written


def world():
    w = np.genfromtxt(REC / "gt_world.csv", delimiter=",", names=True)
    return w


def scene_max_speed() -> float:
    """The fastest gt object's horizontal speed (m/s), frame to frame."""
    w = world()
    best = 0.0
    for i in np.unique(w["id"]):
        r = w[w["id"] == i]
        if len(r) > 1:
            dt = np.diff(TIMES[r["frame"].astype(int) - 1])
            best = max(best, float(np.max(np.hypot(np.diff(r["north"]), np.diff(r["east"])) / dt)))
    return best


def gt_state(gid: int):
    """frame -> (position NED (3,), velocity NED (3,) by central differences) of a gt object."""
    w = world()
    r = w[w["id"] == gid]
    f = r["frame"].astype(int)
    p = np.column_stack([r["north"], r["east"], r["down"]])
    t = TIMES[f - 1]
    v = np.gradient(p, t, axis=0)
    return {int(k): (p[i], v[i]) for i, k in enumerate(f)}


FOLLOW = 23   # ArduCopter/mode.h enum class Number


def _run_switch(tmp: Path, follow_mode: bool):
    tlog = tmp / "flight.tlog"
    with_rectangle(tlog)
    if follow_mode:
        rewrite_heartbeats(tlog, tmp / "flight_follow.tlog", custom_mode=FOLLOW)
        tlog = tmp / "flight_follow.tlog"
    summary = run_recording(REC, tmp / "out", mav=str(tlog), latency=0.03, follow="vehicle")
    return summary, read_tlog(tmp / "out" / "companion.tlog")


@pytest.fixture(scope="module")
def switch_run(tmp_path_factory):
    """GUIDED: CAMERA_TRACKING_GEO_STATUS and velocity setpoints."""
    return _run_switch(tmp_path_factory.mktemp("switch"), follow_mode=False)


@pytest.fixture(scope="module")
def switch_run_follow(tmp_path_factory):
    """FOLLOW: the FOLLOW_TARGET beacon."""
    return _run_switch(tmp_path_factory.mktemp("switch_follow"), follow_mode=True)


def test_the_switch_is_acknowledged_and_selects_the_new_object(switch_run):
    summary, msgs = switch_run
    acks = [(m.command, m.result) for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert acks == [(2004, 0), (2005, 0), (2010, 0)]
    assert [e["event"] for e in summary["selection_events"] if e["event"] != "reacquired"] == ["point", "rect", "stop"]


def test_reported_speeds_never_exceed_the_scenes_fastest_object(switch_run, switch_run_follow):
    _, msgs = switch_run
    bound = scene_max_speed()
    assert 5.0 < bound < 20.0, bound
    geo = [m for m in msgs if m.get_type() == "CAMERA_TRACKING_GEO_STATUS" and m.tracking_status & 1]
    speeds = [math.hypot(m.vel_n, m.vel_e) for m in geo if math.isfinite(m.vel_n)]
    assert not [m for m in msgs if m.get_type() == "FOLLOW_TARGET"]          # GUIDED: velocities only
    beacons = [m for m in switch_run_follow[1] if m.get_type() == "FOLLOW_TARGET"]
    beacon_speeds = [math.hypot(m.vel[0], m.vel[1]) for m in beacons if m.est_capabilities & 2]
    around = [math.hypot(m.vel_n, m.vel_e) for m in geo if math.isfinite(m.vel_n)
              and SWITCH_FRAME <= frame_of(m._timestamp) <= SWITCH_FRAME + 30]
    assert len(speeds) >= 15 and len(beacon_speeds) > 100 and around, (len(speeds), len(beacon_speeds))  # 276 at 5 Hz
    assert max(speeds) <= bound, (max(speeds), bound)
    assert max(beacon_speeds) <= bound, (max(beacon_speeds), bound)


def test_after_the_switch_geo_beacon_and_setpoints_are_the_new_targets(switch_run, switch_run_follow):
    _, msgs = switch_run
    second = gt_state(SECOND)
    vehicle = vehicle_positions(REC / "flight.tlog", HOME)
    settle = SWITCH_FRAME + 15          # the velocity fit needs velocity_min_span_s (0.3 s) of the new fixes

    def rel_error(m, lat, lon, alt):
        f = frame_of(m._timestamp)
        if f not in second:
            return None
        n, e, _ = geodetic_to_ned(lat * 1e-7, lon * 1e-7, alt, HOME["lat"], HOME["lon"], HOME["alt"])
        p = second[f][0]
        return math.hypot(n - p[0], e - p[1]) / np.linalg.norm(p - vehicle(m._timestamp))

    geo = [m for m in msgs if m.get_type() == "CAMERA_TRACKING_GEO_STATUS" and m.tracking_status & 1
           and settle <= frame_of(m._timestamp) < STOP_FRAME]
    errs = [e for m in geo if (e := rel_error(m, m.lat, m.lon, m.alt)) is not None]
    assert len(errs) >= 10 and np.percentile(errs, 90) <= 0.05, np.percentile(errs, [50, 90, 100])
    beacons = [m for m in switch_run_follow[1]
               if m.get_type() == "FOLLOW_TARGET" and settle <= frame_of(m._timestamp) < STOP_FRAME]
    errs = [e for m in beacons if (e := rel_error(m, m.lat, m.lon, m.alt)) is not None]
    assert len(errs) > 50 and np.percentile(errs, 90) <= 0.05, np.percentile(errs, [50, 90, 100])
    sps = [m for m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
           and settle <= frame_of(m._timestamp) < STOP_FRAME]
    angles = []
    for m in sps:
        f = frame_of(m._timestamp)
        if f not in second:
            continue
        p, v = second[f]
        want = follow_velocity(p, v, vehicle(m._timestamp), VehicleFollowConfig())[:2]
        got = np.array([m.vx, m.vy])
        assert np.hypot(*got) <= VehicleFollowConfig().max_speed + 1e-6
        if np.hypot(*want) > 1.0:        # a direction to compare
            c = float(got @ want) / (np.hypot(*got) * np.hypot(*want) + 1e-12)
            angles.append(math.degrees(math.acos(max(-1.0, min(1.0, c)))))
    assert len(angles) > 50 and np.percentile(angles, 90) <= 30.0, np.percentile(angles, [50, 90, 100])
