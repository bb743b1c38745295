"""Motion detector quality (MOVING_CAMERA_PROFILE, and the plain frame difference): a slow flat-coloured target on a panning textured ground (true
homographies), no false positives on a static textured scene under pure camera motion, and a
recall floor for moving targets on the shipped demo recording (telemetry camera motion), which
must fail when the camera motion is withheld (H = identity while the camera moves)."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from companion.detectors import MotionConfig, MotionDetector
from companion.detectors.motion import MOVING_CAMERA_PROFILE, PLAIN_FRAME_DIFFERENCE
from companion.sources import Frame
from dmtrack.boxes import iou_matrix

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "companion" / "data" / "demo"


def ground(seed: int, w: int, h: int) -> np.ndarray:
    """A textured ground (coarse blobs + fine grain + a few high-contrast lines), (3h, 3w) uint8."""
    rng = np.random.default_rng(seed)
    W, H = 3 * w, 3 * h
    tex = cv2.resize(rng.normal(128, 45, (H // 8, W // 8)).astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC)
    tex += cv2.GaussianBlur(rng.normal(0, 20, (H, W)).astype(np.float32), (0, 0), 1.0)
    img = np.clip(tex, 0, 255).astype(np.uint8)
    for _ in range(12):   # lane-marking-like lines: strong edges that a misregistration would show
        p = rng.uniform([0, 0], [W, H], (2, 2)).astype(int)
        cv2.line(img, tuple(int(v) for v in p[0]), tuple(int(v) for v in p[1]), 235, 3)
    return img


def scene(seed: int, n: int, w: int = 320, h: int = 240, target: bool = True, speed: float = 1.5,
          size: int = 22, pan=(4.0, 1.5), roll_deg: float = 0.2):
    """Frames (gray, H prev→cur, box or None): camera pan + roll over the ground; one flat square
    (uniform grey 40, i.e. no texture inside) moving `speed` px/frame across the image."""
    world = ground(seed, w, h)
    rng = np.random.default_rng(seed + 100)
    ang = rng.uniform(0, 2 * math.pi)
    start = np.array([1.5 * w, 1.5 * h]) + rng.uniform(-0.15, 0.15, 2) * [w, h]
    # world velocity = the camera's pan + `speed` px/frame: the target moves `speed` px/frame in the
    # image (and stays in view) while the ground behind it pans
    vel = np.asarray(pan, float) + speed * np.array([math.cos(ang), math.sin(ang)])
    A_prev = None
    for t in range(n):
        o = np.array([w, h]) + t * np.asarray(pan)
        c, s = math.cos(math.radians(roll_deg) * t), math.sin(math.radians(roll_deg) * t)
        T = np.array([[1, 0, -o[0]], [0, 1, -o[1]], [0, 0, 1.0]])
        R = np.array([[c, -s, w / 2 - c * w / 2 + s * h / 2], [s, c, h / 2 - s * w / 2 - c * h / 2], [0, 0, 1.0]])
        A = R @ T
        img = cv2.warpPerspective(world, A, (w, h), flags=cv2.INTER_LINEAR)
        box = None
        if target:
            ctr = start + t * vel
            sq = ctr + size / 2 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
            uv = np.column_stack([sq, np.ones(4)]) @ A.T
            uv = uv[:, :2] / uv[:, 2:]
            cv2.fillConvexPoly(img, np.round(uv * 16).astype(np.int32), 40, cv2.LINE_AA, 4)
            box = np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])
        img = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
        yield img, (np.eye(3) if A_prev is None else A @ np.linalg.inv(A_prev)), box
        A_prev = A


@pytest.mark.parametrize("seed", [3, 4])
def test_finds_slow_flat_target_with_true_homography(seed):
    det = MotionDetector(MotionConfig(**MOVING_CAMERA_PROFILE))
    hits = fps = frames = 0
    for i, (img, H, box) in enumerate(scene(seed, 40)):
        out = det.detect(Frame(i + 1, i / 30, img), H)
        if i < 15:     # history filling up (gap frames) and the background settling
            continue
        frames += 1
        iou = iou_matrix(box[None], out.xyxy)[0] if len(out) else np.zeros(0)
        hits += bool(len(iou) and iou.max() >= 0.5)
        fps += int((iou < 0.1).sum())
    assert hits / frames >= 0.5, f"hit rate {hits / frames:.2f}"   # measured 0.80 (seed 3), 0.64 (seed 4)
    assert fps / frames <= 0.3, f"false positives per frame {fps / frames:.2f}"


@pytest.mark.parametrize("profile", [PLAIN_FRAME_DIFFERENCE, MOVING_CAMERA_PROFILE])
def test_static_textured_scene_under_camera_motion_gives_few_false_positives(profile):
    det = MotionDetector(MotionConfig(**profile))
    n_fp = frames = 0
    for i, (img, H, _) in enumerate(scene(7, 40, target=False, pan=(5.0, -2.0), roll_deg=0.3)):
        out = det.detect(Frame(i + 1, i / 30, img), H)
        if i >= 3:
            frames += 1
            n_fp += len(out)
    assert n_fp / frames <= 0.2, f"{n_fp / frames:.2f} false positives per frame on a static scene"


# -- regression on the shipped demo recording ------------------------------------------------------

def _demo_moving_gt() -> dict[int, np.ndarray]:
    """{frame: (K, 4) xyxy} of gt rows whose target moves >= 0.5 m/s on the ground (gt_world.csv,
    central difference over ±3 frames), boxes cut by the image border left out."""
    meta = json.loads((DEMO / "meta.json").read_text())
    fps, W, H = float(meta["fps"]), meta["width"], meta["height"]
    pos: dict[int, dict[int, np.ndarray]] = {}
    with open(DEMO / "gt_world.csv") as f:
        for r in csv.DictReader(f):
            pos.setdefault(int(r["id"]), {})[int(r["frame"])] = np.array([float(r["north"]), float(r["east"])])
    out: dict[int, list] = {}
    for line in (DEMO / "gt" / "gt.txt").read_text().split():
        fr, tid, x, y, w, h = (float(v) for v in line.split(",")[:6])
        fr, tid = int(fr), int(tid)
        p = pos.get(tid, {})
        a = max((g for g in range(fr - 3, fr) if g in p), default=fr)
        b = max((g for g in range(fr, fr + 4) if g in p), default=fr)
        if a == b or np.linalg.norm(p[b] - p[a]) / ((b - a) / fps) < 0.5:
            continue
        if x < 2 or y < 2 or x + w > W - 2 or y + h > H - 2:
            continue
        out.setdefault(fr, []).append([x, y, x + w, y + h])
    return {k: np.array(v) for k, v in out.items()}


def _demo_recall(use_h: bool, profile: dict, thr: float = 0.3, skip: int = 10) -> float:
    from companion.sources import FileSource
    from dmtrack.geometry.camera import load_camera_yaml
    from dmtrack.geometry.cmc import make_cmc_source
    from mav.logs import load_tlog_store

    meta = json.loads((DEMO / "meta.json").read_text())
    store = load_tlog_store(DEMO / "flight.tlog")
    cmc = make_cmc_source("telemetry", pose_provider=store.pose_at, camera=load_camera_yaml(DEMO / "camera.yaml"),
                          latency_s=meta["capture_delay_s"])
    gt = _demo_moving_gt()
    det = MotionDetector(MotionConfig(**profile))
    src = FileSource(DEMO / "video.mp4", frame_times=DEMO / "frames.csv")
    hit = total = 0
    while (fr := src.read()) is not None:
        H, _ = cmc.motion_for_frame(fr.index, fr.time, fr.gray)
        out = det.detect(fr, H if use_h else None)
        if fr.index <= skip or fr.index not in gt:
            continue
        g = gt[fr.index]
        total += len(g)
        if len(out):
            from scipy.optimize import linear_sum_assignment

            iou = iou_matrix(g, out.xyxy)
            r, c = linear_sum_assignment(-np.where(iou >= thr, iou, 0.0))
            hit += int((iou[r, c] >= thr).sum())
    return hit / max(total, 1)


# Measured (telemetry CMC, MOVING_CAMERA_PROFILE, this test's matching): recall of moving targets
# at IoU 0.3 on the demo = 0.238 (the orbit demo of issue 13, sitl_tests/recordings/MAKE.md; on the
# earlier hover demo: 0.278, the plain frame difference 0.050, the detector before this work 0.023).
# The floor sits 0.05 below that measurement. Withholding the camera motion (H = identity) gives
# 0.108 (the orbit's motion is larger than the hover's: the residual alignment recovers less), below it.
DEMO_RECALL_FLOOR = 0.19


@pytest.mark.skipif(not (DEMO / "video.mp4").is_file(), reason="needs companion/data/demo/video.mp4")
def test_demo_recording_recall_of_moving_targets_above_floor():
    pytest.importorskip("av")
    r = _demo_recall(True, MOVING_CAMERA_PROFILE)
    assert r >= DEMO_RECALL_FLOOR, f"recall of moving targets {r:.3f} < floor {DEMO_RECALL_FLOOR}"
    # withholding the camera motion (H = identity while the camera moves) must break it
    r0 = _demo_recall(False, MOVING_CAMERA_PROFILE)
    assert r0 < DEMO_RECALL_FLOOR, f"recall without camera motion {r0:.3f} should fall below the floor"
