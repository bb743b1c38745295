"""Geometry of generated recordings: the camera pose recovered from the written tlog (pymavlink,
ATTITUDE / LOCAL_POSITION_NED / GIMBAL_DEVICE_ATTITUDE_STATUS interpolated to the frames.csv
stamp minus the true capture delay) projects the generator's 3-D boxes onto its gt boxes and its
ground control points onto the rendered video, to < 1 px with the noise off."""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from companion.sim import generate, get_preset  # noqa: E402
from companion.sim.targets import box_corners  # noqa: E402
from dmtrack.geometry.camera import GimbalAttitude, load_camera_yaml  # noqa: E402
from dmtrack.geometry.rotations import euler_to_matrix, euler_to_quat, quat_multiply, quat_slerp  # noqa: E402

RECORDINGS = Path(__file__).parent / "recordings"


def read_tlog_poses(path: Path) -> dict:
    """ATTITUDE, LOCAL_POSITION_NED and gimbal samples on UNIX time from SYSTEM_TIME's offset."""
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    att, pos, gim, offsets = [], [], [], []
    while True:
        m = conn.recv_match(type=["SYSTEM_TIME", "ATTITUDE", "LOCAL_POSITION_NED", "GIMBAL_DEVICE_ATTITUDE_STATUS"])
        if m is None:
            break
        t = m.get_type()
        if t == "SYSTEM_TIME":
            offsets.append(m.time_unix_usec * 1e-6 - m.time_boot_ms * 1e-3)
        elif t == "ATTITUDE":
            att.append((m.time_boot_ms * 1e-3, m.roll, m.pitch, m.yaw))
        elif t == "LOCAL_POSITION_NED":
            pos.append((m.time_boot_ms * 1e-3, m.x, m.y, m.z))
        else:
            assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 154)
            gim.append((m.time_boot_ms * 1e-3, m.flags, *m.q))
    conn.close()
    assert np.ptp(offsets) < 1e-5, "SYSTEM_TIME offset must be constant"
    off = float(np.mean(offsets))
    att, pos = np.array(att), np.array(pos)
    att[:, 0] += off
    pos[:, 0] += off
    att[:, 3] = np.unwrap(att[:, 3])
    out = {"att": att, "pos": pos, "gimbal": None}
    if gim:
        g = np.array(gim)
        g[:, 0] += off
        # flag 32 (yaw in vehicle frame): compose with the vehicle yaw at each sample time, then
        # interpolate the (smooth) earth-frame attitude: q_earth = Rz(ψ(t_k)) ⊗ q_k
        vehicle_frame = (g[:, 1].astype(int) & 64) == 0
        if vehicle_frame.any():
            yaw = np.interp(g[:, 0], att[:, 0], att[:, 3])
            qz = euler_to_quat(np.zeros_like(yaw), np.zeros_like(yaw), yaw)
            g[vehicle_frame, 2:6] = quat_multiply(qz, g[:, 2:6])[vehicle_frame]
            g[vehicle_frame, 1] = 64
        out["gimbal"] = g
    return out


def pose_at(tl: dict, t: float, camera):
    att, pos = tl["att"], tl["pos"]
    rpy = [np.interp(t, att[:, 0], att[:, i]) for i in (1, 2, 3)]
    R_body = euler_to_matrix(*rpy)
    c = np.array([np.interp(t, pos[:, 0], pos[:, i]) for i in (1, 2, 3)])
    g = tl["gimbal"]
    gimbal = None
    if g is not None:
        k = int(np.searchsorted(g[:, 0], t)) - 1
        a = (t - g[k, 0]) / (g[k + 1, 0] - g[k, 0])
        q = quat_slerp(g[k, 2:6], g[k + 1, 2:6], a)
        gimbal = GimbalAttitude(q=tuple(q), flags=int(g[k, 1]))
    return c, camera.camera_rotation(R_body, gimbal)


def read_rows(path: Path):
    with open(path) as f:
        return list(csv.DictReader(f))


def check_boxes(root: Path, max_err_px: float = 1.0) -> float:
    meta = json.loads((root / "meta.json").read_text())
    cam = load_camera_yaml(root / "camera.yaml")
    delay = meta["capture_delay_s"]
    frames = {int(r["frame"]): float(r["unix_time"]) for r in read_rows(root / "frames.csv")}
    tl = read_tlog_poses(root / "flight.tlog")
    gt = {}
    for line in (root / "gt" / "gt.txt").read_text().splitlines():
        v = line.split(",")
        gt[(int(v[0]), int(v[1]))] = np.array([float(x) for x in v[2:6]])
    b3 = read_rows(root / "gt_boxes3d.csv")
    assert len(b3) == len(gt)
    worst = 0.0
    poses = {}
    checked = 0
    for r in b3:
        fr, tid = int(r["frame"]), int(r["id"])
        if fr not in poses:
            poses[fr] = pose_at(tl, frames[fr] - delay, cam)
        c, R = poses[fr]
        corners = box_corners(np.array([[float(r["north"]), float(r["east"])]]), np.array([float(r["yaw"])]),
                              np.array([[float(r["length"]), float(r["width"]), float(r["height"])]]))[0]
        uv = cam.project(corners, c, R)
        x0, y0 = np.clip(uv.min(0), 0, [cam.width, cam.height])
        x1, y1 = np.clip(uv.max(0), 0, [cam.width, cam.height])
        box = gt[(fr, tid)]
        err = np.abs(np.array([x0, y0, x1 - x0, y1 - y0]) - box).max()
        worst = max(worst, err)
        checked += 1
    assert checked > 100
    assert worst < max_err_px, f"{root.name}: worst box error {worst:.3f} px"
    return worst


@pytest.mark.parametrize("preset", ["nadir", "orbit", "aggressive", "orbit_gimbal", "aggressive_gimbal"])
def test_tlog_pose_reproduces_gt_boxes(tmp_path, preset):
    cfg = get_preset(preset, seed=5, frames=45, width=640, height=360, video=False).noise_off()
    rec = generate(cfg, tmp_path / preset)
    check_boxes(rec.root, max_err_px=1.0)


def test_tlog_pose_projects_gcps_onto_rendered_video(tmp_path):
    """Static ground points (the GCP checkerboards' saddle points) in the decoded video."""
    import cv2

    cfg = get_preset("hover", seed=3, frames=12, width=640, height=360).noise_off()
    cfg = cfg.with_(render=cfg.render.__class__(crf=12, sensor_noise=0.0))
    rec = generate(cfg, tmp_path / "hover")
    meta = json.loads(rec.meta.read_text())
    cam = load_camera_yaml(rec.camera_yaml)
    tl = read_tlog_poses(rec.tlog)
    frames = {int(r["frame"]): float(r["unix_time"]) for r in read_rows(rec.frames_csv)}
    gcps = np.array(meta["landmarks_ned"])
    cap = cv2.VideoCapture(str(rec.video))
    errs = []
    for fr in range(1, cfg.frames + 1):
        ok, img = cap.read()
        assert ok
        if fr % 4:
            continue
        grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        c, R = pose_at(tl, frames[fr] - meta["capture_delay_s"], cam)
        uv = cam.project(gcps, c, R)
        inside = np.all((uv > 20) & (uv < np.array([cam.width - 20, cam.height - 20])), axis=1)
        if not inside.any():
            continue
        pts = uv[inside].astype(np.float32).reshape(-1, 1, 2)
        ref = cv2.cornerSubPix(grey, pts.copy(), (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3))
        errs.extend(np.linalg.norm(ref - pts, axis=2).ravel())
    cap.release()
    assert len(errs) >= 3
    assert np.median(errs) < 0.5 and np.max(errs) < 1.0, errs


@pytest.mark.parametrize("name", sorted(p.name for p in RECORDINGS.glob("*") if (p / "meta.json").is_file()) or ["none"])
def test_committed_recordings_geometry(name):
    root = RECORDINGS / name
    if not (root / "meta.json").is_file():
        pytest.skip("no committed recordings")
    meta = json.loads((root / "meta.json").read_text())
    noisy = meta["noise"]["telemetry"]["enabled"]
    # with telemetry noise on (σ 0.05° attitude, 5 cm position) a few px are expected
    check_boxes(root, max_err_px=6.0 if noisy else 1.0)
