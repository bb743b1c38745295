"""Follow mode in replays of orbit_track (TRACK_POINT on gt target 10 at frame 30, STOP at 200).

The recording's autopilot is an ArduCopter (HEARTBEAT autopilot 3, type QUADROTOR) armed in
GUIDED (base_mode 153, custom_mode 4). Variants rewrite a copy of the tlog (disarmed; LOITER;
FOLLOW; HEARTBEATs changed part-way; ATTITUDE cut off; a ground station's gimbal command
injected) or of det.txt (the detections end) to check the safety gate and every way following
ends. Everything the companion sends is read back from companion.tlog:
GIMBAL_MANAGER_SET_PITCHYAW (287), FOLLOW_TARGET (144), SET_POSITION_TARGET_LOCAL_NED (84),
STATUSTEXT (253).

ArduPilot behaviour these tests rely on: ArduCopter/mode.h ``enum class Number`` (GUIDED 4,
LOITER 5, FOLLOW 23); the guided-mode velocity is flown until GUID_TIMEOUT (3 s,
ArduCopter/mode_guided.cpp) and a MAVLink gimbal rate target is kept until replaced
(libraries/AP_Mount/AP_Mount_Backend.cpp, set_rate_target), which is why a stop must send zeros.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from app_helpers import read_tlog, rewrite_heartbeats, rewrite_tlog, run_recording, vehicle_positions  # noqa: E402
from dmtrack.formats.mot import read_mot_results  # noqa: E402
from dmtrack.geometry.geodetic import geodetic_to_ned  # noqa: E402

REC = Path(__file__).parent / "recordings" / "orbit_track"
TARGET = 10
SELECT_FRAME, STOP_FRAME = 30, 200
FOLLOW_TYPES = ("GIMBAL_MANAGER_SET_PITCHYAW", "FOLLOW_TARGET", "SET_POSITION_TARGET_LOCAL_NED")
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
GUIDED, LOITER, FOLLOW = 4, 5, 23
EVENT_FRAME = 70           # where the variants below change something mid-follow (they stop at frame 95-115)
TIMES = np.loadtxt(REC / "frames.csv", delimiter=",", skiprows=1)[:, 1]


def frame_of(t: float) -> int:
    return int(np.argmin(np.abs(TIMES - t))) + 1


def run(out: Path, follow: str, tlog: Path = REC / "flight.tlog", **kw) -> tuple[dict, list]:
    summary = run_recording(REC, out, mav=str(tlog), latency=0.03, follow=follow, **kw)
    return summary, read_tlog(out / "companion.tlog")


def follow_msgs(msgs) -> list:
    return [m for m in msgs if m.get_type() in FOLLOW_TYPES]


@pytest.fixture(scope="module")
def gimbal_run(tmp_path_factory):
    return run(tmp_path_factory.mktemp("gimbal"), "gimbal")


@pytest.fixture(scope="module")
def vehicle_run(tmp_path_factory):
    return run(tmp_path_factory.mktemp("vehicle"), "vehicle")


@pytest.fixture(scope="module")
def beacon_run(tmp_path_factory):
    """ArduCopter in FOLLOW (23): the beacon only, ArduPilot computes its own velocity."""
    tmp = tmp_path_factory.mktemp("beacon")
    rewrite_heartbeats(REC / "flight.tlog", tmp / "flight.tlog", custom_mode=FOLLOW)
    return run(tmp / "out", "vehicle", tmp / "flight.tlog")


@pytest.fixture(scope="module")
def gt_target():
    gt = read_mot_results(REC / "gt" / "gt.txt")
    sel = gt.id == TARGET
    return {int(f): box for f, box in zip(gt.frame[sel], gt.xyxy[sel])}


def moving(m) -> bool:
    """A follow message that moves something (a non-zero rate or velocity, or a beacon)."""
    if m.get_type() == "GIMBAL_MANAGER_SET_PITCHYAW":
        return m.pitch_rate != 0 or m.yaw_rate != 0
    if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
        return (m.vx, m.vy, m.vz) != (0, 0, 0)
    return True


def check_stopped(msgs, reason: str, t_event: float, within_s: float, zeros: set, resumes: bool = False) -> float:
    """Following ended for ``reason``: STATUSTEXT "follow stopped: <reason>" within ``within_s`` of
    the event, the zero commands of ``zeros`` at that step, nothing moving from then on (unless
    ``resumes``: a new target is followed after the stop)."""
    texts = [m for m in msgs if m.get_type() == "STATUSTEXT" and m.text == f"follow stopped: {reason}"]
    assert len(texts) == 1, [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    t_stop = texts[0]._timestamp
    assert t_event - 0.05 <= t_stop <= t_event + within_s, (t_event, t_stop)
    idx = next(i for i, m in enumerate(msgs) if m is texts[0])
    before = follow_msgs(msgs[:idx])
    assert any(moving(m) for m in before), "nothing was started"
    stop_msgs = before[len(before) - len(zeros):] if zeros else []      # sent just before the STATUSTEXT
    assert {m.get_type() for m in stop_msgs} == zeros and not any(moving(m) for m in stop_msgs)
    assert all(m._timestamp == t_stop for m in stop_msgs)
    if not zeros:
        assert not [m for m in before if m._timestamp == t_stop and not moving(m)]
    after = follow_msgs(msgs[idx + 1:])
    if not resumes:
        assert not [m for m in after if moving(m)], [(m.get_type(), frame_of(m._timestamp)) for m in after if moving(m)]
    return t_stop


# -- (a) nothing follow-related without the conditions; a stop after STOP ---------------------------
@pytest.mark.parametrize("follow", ["gimbal", "vehicle"])
def test_nothing_before_the_selection_and_zeros_after_stop(follow, gimbal_run, vehicle_run):
    summary, msgs = gimbal_run if follow == "gimbal" else vehicle_run
    sent = follow_msgs(msgs)
    assert sent, f"{follow}: nothing sent at all (follow counters {summary['follow']})"
    frames = [frame_of(m._timestamp) for m in sent]
    assert min(frames) >= SELECT_FRAME, f"{follow}: follow output at frame {min(frames)}, before the selection"
    stop_cmd = [m for m in _gcs_commands() if m.command == mavlink.MAV_CMD_CAMERA_STOP_TRACKING][0]
    zeros = {"GIMBAL_MANAGER_SET_PITCHYAW"} if follow == "gimbal" else {"SET_POSITION_TARGET_LOCAL_NED"}
    t_stop = check_stopped(msgs, "stopped by the operator", stop_cmd._timestamp, 1.0, zeros)
    assert frame_of(t_stop) <= STOP_FRAME + 1
    assert summary["follow"].get("NO_TARGET", 0) >= (SELECT_FRAME - 1) + (240 - STOP_FRAME) - 2, summary["follow"]


def _gcs_commands():
    conn = mavutil.mavlink_connection(str(REC / "flight.tlog"))
    out = []
    while (m := conn.recv_match(type="COMMAND_LONG")) is not None:
        out.append(m)
    conn.close()
    return out


def _drop_detections_after(src: Path, dst: Path, frame: int) -> None:
    lines = [ln for ln in src.read_text().splitlines() if ln and int(float(ln.split(",")[0])) <= frame]
    dst.write_text("\n".join(lines) + "\n")


def _inject(src: Path, dst: Path, t_event: float, msg, mav) -> None:
    """Copy a tlog with ``msg`` (packed by ``mav``) recorded right after the first record at t_event."""
    done = []

    def edit(m, buf):
        if not done and m._timestamp >= t_event:
            done.append(True)
            return [buf, msg.pack(mav)]
        return [buf]

    rewrite_tlog(src, dst, edit)
    assert done


@pytest.mark.parametrize("case", ["mode changed", "vehicle disarmed", "telemetry stale", "target lost", "shutdown",
                                  "gimbal taken", "selection released", "selection replaced", "autopilot silent",
                                  "link stale"])
def test_every_way_following_ends_sends_its_stop(tmp_path, case):
    """A stop per reason, each within 1 s of following ending and nothing moving after it.

    "link stale" and "autopilot silent": the tlog loses every record from the event on, for longer
    than the run lasts (a radio out of range). With the default timeouts the first check that fails is the telemetry's
    (SafetyConfig.telemetry_timeout_s 0.5 s, before LinkConfig.link_timeout_s 3 s): following
    stops then, reason "telemetry stale" (then the heartbeat's 3 s, then the link's 3 s after the
    last record). With telemetry_timeout_s and heartbeat_timeout_s raised to 4 s the link's
    silence on the replay clock (3 s) stops it: "link stale". Either way nothing moves during the
    gap: ArduCopter flies the last guided velocity until GUID_TIMEOUT (ArduCopter/mode_guided.cpp,
    ModeGuided::velaccel_control_run: ``uint32_t tnow = millis(); if (tnow - update_time_ms >
    get_timeout_ms()) { guided_vel_target_cms.zero(); guided_accel_target_cmss.zero(); ...}``,
    get_timeout_ms = ``MAX(guided_timeout, 0.1) * 1000``, GUID_TIMEOUT default 3 s), and a MAVLink
    rate target stays the mount's target until replaced (libraries/AP_Mount/AP_Mount_Backend.cpp,
    AP_Mount_Backend::set_rate_target: ``mnt_target.target_type = MountTargetType::RATE; ...
    set_mode(MAV_MOUNT_MODE_MAVLINK_TARGETING);`` — nothing times it out).
    "selection released": with lost_timeout_s = coast_timeout_s (1 s) the target goes straight
    from COASTING to released, and the gate's NO_TARGET ends following. "selection replaced": a
    ground station's TRACK_POINT on another target (gt id 24) ends the old target's following at
    once; the new target's following starts after the stop.
    """
    from mav.follow import SafetyConfig

    t_event = float(TIMES[EVENT_FRAME - 1])
    tlog, kw, within, follow = tmp_path / "flight.tlog", {}, 1.0, "vehicle"
    resumes = False
    if case == "mode changed":
        rewrite_heartbeats(REC / "flight.tlog", tlog, custom_mode=LOITER, after=t_event)
    elif case == "vehicle disarmed":
        rewrite_heartbeats(REC / "flight.tlog", tlog, base_mode=89, after=t_event)
    elif case == "telemetry stale":
        follow = "gimbal"
        rewrite_tlog(REC / "flight.tlog", tlog, lambda m, buf: [] if m.get_type() == "ATTITUDE" and m._timestamp > t_event else [buf])
        within = 0.5 + 1.0                    # SafetyConfig.telemetry_timeout_s, then the next step
    elif case == "target lost":
        _drop_detections_after(REC / "det.txt", tmp_path / "det.txt", EVENT_FRAME)
        kw["detector"] = f"dets:{tmp_path / 'det.txt'}"
        within = 2.0 + 1.0                    # TargetConfig.coast_timeout_s (then ERROR), then the next step
        tlog, kw["max_frames"] = REC / "flight.tlog", EVENT_FRAME + 100
    elif case == "shutdown":
        follow, tlog, kw["max_frames"] = "gimbal", REC / "flight.tlog", EVENT_FRAME
        t_event = float(TIMES[EVENT_FRAME - 1])
    elif case == "gimbal taken":
        follow = "gimbal"
        gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        manual = gcs.gimbal_manager_set_pitchyaw_encode(1, 1, 0, 0, math.nan, math.nan, 0.2, 0.0)
        done = []

        def inject(m, buf):
            if not done and m._timestamp >= t_event:
                done.append(True)
                return [buf, manual.pack(gcs)]
            return [buf]

        rewrite_tlog(REC / "flight.tlog", tlog, inject)
    elif case == "selection released":
        _drop_detections_after(REC / "det.txt", tmp_path / "det.txt", EVENT_FRAME)
        kw.update(detector=f"dets:{tmp_path / 'det.txt'}", lost_timeout_s=1.0, coast_timeout_s=1.0, max_frames=EVENT_FRAME + 60)
        tlog, within = REC / "flight.tlog", 1.0 + 1.0     # the lost timeout, then the next step
    elif case == "selection replaced":
        gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        w, h = _camera()["width"], _camera()["height"]
        x1, y1, x2, y2 = gt_box(24, EVENT_FRAME)
        point = gcs.command_long_encode(1, 100, mavlink.MAV_CMD_CAMERA_TRACK_POINT, 0,
                                        (x1 + x2) / 2 / w, (y1 + y2) / 2 / h, 0.01, 0, 0, 0, 0)
        _inject(REC / "flight.tlog", tlog, t_event, point, gcs)
        resumes = True
    elif case in ("autopilot silent", "link stale"):
        rewrite_tlog(REC / "flight.tlog", tlog, lambda m, buf: [] if t_event < m._timestamp < t_event + 5.0 else [buf])
        if case == "link stale":
            kw["safety"] = SafetyConfig(telemetry_timeout_s=4.0, heartbeat_timeout_s=4.0)
            within = 3.0 + 1.0                # LinkConfig.link_timeout_s, then the next step
        else:
            within = 0.5 + 1.0
        kw["max_frames"] = EVENT_FRAME + 130      # 4.3 s: the run ends inside the gap
    summary, msgs = run(tmp_path / "out", follow, tlog, **{"max_frames": EVENT_FRAME + 25, **kw})
    reason = {"gimbal taken": "gimbal taken by 255/190", "autopilot silent": "telemetry stale"}.get(case, case)
    zeros = {"gimbal": {"GIMBAL_MANAGER_SET_PITCHYAW"}, "vehicle": {"SET_POSITION_TARGET_LOCAL_NED"}}[follow]
    if case == "gimbal taken":
        zeros = set()                          # the operator's command must not be overridden by a zero rate
    t_stop = check_stopped(msgs, reason, t_event, within, zeros, resumes)
    if case == "selection replaced":      # the new target is followed after the stop, not before it
        chosen = [e["selected"] for e in summary["selection_events"] if e["event"] == "point"]
        assert len(chosen) == 2 and None not in chosen and chosen[0] != chosen[1], summary["selection_events"]
        assert [m for m in follow_msgs(msgs) if m._timestamp > t_stop and moving(m)], "the new target was not followed"


def gt_box(tid: int, frame: int):
    gt = read_mot_results(REC / "gt" / "gt.txt")
    k = np.flatnonzero((gt.id == tid) & (gt.frame == frame))[0]
    return gt.xyxy[k]


@pytest.mark.parametrize("follow,base_mode,custom_mode,reason", [
    ("vehicle", 89, GUIDED, "NOT_ARMED"),              # 153 without the armed bit
    ("vehicle", 153, LOITER, "WRONG_MODE"),
    ("gimbal", 89, GUIDED, "NOT_ARMED"),
], ids=["vehicle-disarmed", "vehicle-loiter", "gimbal-disarmed"])
def test_nothing_sent_when_disarmed_or_in_another_mode(tmp_path, follow, base_mode, custom_mode, reason):
    tlog = tmp_path / "flight.tlog"
    rewrite_heartbeats(REC / "flight.tlog", tlog, base_mode=base_mode, custom_mode=custom_mode)
    summary, msgs = run(tmp_path / "out", follow, tlog)
    assert summary["commands"]["accepted"] == 2           # the selection itself still works
    sent = follow_msgs(msgs)
    assert not sent, (f"{follow} follow sent {len(sent)} messages ({sent[0].get_type()} at frame "
                      f"{frame_of(sent[0]._timestamp)}) to a vehicle with base_mode {base_mode}, mode {custom_mode}; "
                      f"gate counters {summary['follow']}")
    assert summary["follow"].get(reason, 0) >= STOP_FRAME - SELECT_FRAME - 5, summary["follow"]
    assert not [m for m in msgs if m.get_type() == "STATUSTEXT" and m.text.startswith("follow stopped")]


# -- (b) armed, GUIDED, a selection --------------------------------------------------------------
def test_gimbal_rates_point_towards_the_target(gimbal_run, gt_target):
    _, msgs = gimbal_run
    cam = _camera()
    cmds = [m for m in msgs if m.get_type() == "GIMBAL_MANAGER_SET_PITCHYAW" and moving(m)]
    assert len(cmds) >= 0.9 * (STOP_FRAME - SELECT_FRAME), len(cmds)   # one per frame while selected
    checked = 0
    for m in cmds:
        assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 100)
        assert (m.target_system, m.target_component) == (1, 1)
        assert math.isnan(m.pitch) and math.isnan(m.yaw)                 # rate control only
        assert abs(m.pitch_rate) <= math.radians(30) + 1e-6 and abs(m.yaw_rate) <= math.radians(30) + 1e-6
        box = gt_target.get(frame_of(m._timestamp))
        if box is None:
            continue
        du = (box[0] + box[2]) / 2 - cam["cx"]
        dv = (box[1] + box[3]) / 2 - cam["cy"]
        if abs(du) > 10:
            assert np.sign(m.yaw_rate) == np.sign(du), (frame_of(m._timestamp), du, m.yaw_rate)
        if abs(dv) > 10:
            assert np.sign(m.pitch_rate) == -np.sign(dv), (frame_of(m._timestamp), dv, m.pitch_rate)  # below → down
        checked += 1
    assert checked >= 100


def test_follow_mode_gets_the_beacon_guided_gets_velocities_never_both(vehicle_run, beacon_run):
    """ArduCopter FOLLOW flies to the FOLLOW_TARGET beacon itself (libraries/AP_Follow): no velocity
    setpoints there; GUIDED takes velocity setpoints and no beacon."""
    _, guided = vehicle_run
    _, follow = beacon_run
    assert not [m for m in guided if m.get_type() == "FOLLOW_TARGET"]
    assert [m for m in guided if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert [m for m in follow if m.get_type() == "FOLLOW_TARGET"]
    assert not [m for m in follow if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and moving(m)]


def test_follow_target_beacon_from_another_sysid_near_the_target(beacon_run):
    _, msgs = beacon_run
    meta = json.loads((REC / "meta.json").read_text())
    home = meta["home"]
    world = np.genfromtxt(REC / "gt_world.csv", delimiter=",", names=True)
    vehicle = vehicle_positions(REC / "flight.tlog", home)
    beacons = [m for m in msgs if m.get_type() == "FOLLOW_TARGET"]
    assert len(beacons) >= 0.8 * (STOP_FRAME - SELECT_FRAME), len(beacons)
    rel = []
    for m in beacons:
        assert m.get_srcSystem() == 2 and m.get_srcSystem() != 1, m.get_srcSystem()   # ArduPilot drops its own sysid
        assert m.est_capabilities & 1
        f = frame_of(m._timestamp)
        row = world[(world["frame"] == f) & (world["id"] == TARGET)]
        if not len(row):
            continue
        n, e, d = geodetic_to_ned(m.lat * 1e-7, m.lon * 1e-7, m.alt, home["lat"], home["lon"], home["alt"])
        target = np.array([row["north"][0], row["east"][0], row["down"][0]])
        slant = np.linalg.norm(target - vehicle(m._timestamp))
        rel.append(math.hypot(n - target[0], e - target[1]) / slant)
    assert len(rel) > 100
    assert np.median(rel) <= 0.05 and np.percentile(rel, 90) <= 0.05, np.percentile(rel, [50, 90, 100])


def test_velocity_setpoints_are_bounded_and_steady(vehicle_run):
    _, msgs = vehicle_run
    sps = [m for m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and moving(m)]
    assert len(sps) >= 0.8 * (STOP_FRAME - SELECT_FRAME), len(sps)
    for m in sps:
        assert (m.target_system, m.target_component) == (1, 1) and m.get_srcSystem() == 1
        assert m.type_mask == 0x0DC7 and m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
        v = np.array([m.vx, m.vy, m.vz])
        assert np.all(np.isfinite(v)) and math.hypot(m.vx, m.vy) <= 5.0 + 1e-6 and abs(m.vz) <= 1.0
    t = np.array([m._timestamp for m in sps])
    assert np.max(np.diff(t)) < 0.5          # > 2 Hz: no GUID_TIMEOUT, PX4 offboard happy


def _camera() -> dict:
    import yaml

    return yaml.safe_load((REC / "camera.yaml").read_text())


