"""The motion detector's precision stages (issue 14): temporal persistence of blobs (k-of-n short
tracks with a travel test, carried by the camera motion), size limits from the camera geometry,
and the calibrated score."""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.detectors import MotionConfig, MotionDetector
from companion.detectors.persistence import Persistence
from dmtrack.config import ConfigError
from dmtrack.geometry.camera import CameraModel
from dmtrack.geometry.poses import CameraPose


def box(cx, cy, w=20.0, h=12.0):
    return np.array([[cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]])


def make(k=3, n=5, travel=0.5, size_frames=1):
    return Persistence(confirm_hits=k, confirm_window=n, min_travel_px=travel, match_iou=0.2, velocity_gain=0.5,
                       max_misses=2, size_frames=size_frames)


def test_steady_mover_confirmed_after_k_hits_and_a_blob_in_place_never():
    p = make(k=3)
    first = None
    for t in range(8):
        c = p.update(box(100 + 2.0 * t, 50), None)      # 2 px/frame
        if len(c.index) and first is None:
            first = t
    assert first == 2, f"confirmed at frame {first}, expected the 3rd sighting (k=3)"
    assert c.travel[0] == pytest.approx(2.0, abs=0.01)  # mean travel px/frame since birth
    p = make(k=3)
    for t in range(8):                                  # jitters in place (parallax, misregistration)
        c = p.update(box(100 + (0.6 if t % 2 else -0.6), 50), None)
        assert len(c.index) == 0


def test_travel_is_measured_after_removing_the_camera_motion():
    """A world-static blob that moves in the image only because the camera moves (H shifts the
    image 3 px/frame) is not confirmed; withholding H makes it look like a mover."""
    H = np.array([[1.0, 0, 3.0], [0, 1, 0], [0, 0, 1]])
    with_h, without_h = make(), make()
    n_with = n_without = 0
    for t in range(10):
        b = box(100 + 3.0 * t, 60)
        n_with += len(with_h.update(b, H).index)
        n_without += len(without_h.update(b, None).index)
    assert n_with == 0
    assert n_without >= 6


def test_k_of_n_tolerates_a_miss_and_reported_box_is_the_median_size():
    p = make(k=3, n=5, travel=0.0, size_frames=5)
    sizes = [(20, 12), (20, 12), (20, 12), (40, 12)]   # the last blob merged with a neighbour
    out = None
    for t, (w, h) in enumerate(sizes):
        out = p.update(box(100 + t, 50, w, h), None)
    assert len(out.index) == 1
    np.testing.assert_allclose(out.boxes[0], box(103, 50, 20, 12)[0])
    out = p.update(np.zeros((0, 4)), None)               # a miss: the candidate survives
    out = p.update(box(105, 50), None)                    # 4 hits in the last 5 frames
    assert len(out.index) == 1 and out.hits[0] == 4


def nadir_pose_camera(height_m: float):
    cam = CameraModel.from_fov(640, 480, 60.0).with_mount(pitch=-90.0)
    return cam, CameraPose(unix_time=0.0, R_ned_body=np.eye(3), position_ned=np.zeros(3), height_agl=height_m)


def test_size_limits_from_geometry_match_the_pinhole_width():
    """Nadir camera at 50 m: a box w px wide at the centre is w·50/f metres (independent of the
    detector's back-projection)."""
    cam, pose = nadir_pose_camera(50.0)
    f = cam.fx
    det = MotionDetector(MotionConfig(min_width_m=1.0, max_width_m=10.0), camera=cam)
    det._shape = (480, 640)
    w_px = np.array([0.5, 2.0, 9.0, 12.0]) * f / 50.0       # 0.5 m, 2 m, 9 m, 12 m
    xyxy = np.column_stack([320 - w_px / 2, np.full(4, 230.0), 320 + w_px / 2, np.full(4, 250.0)])
    assert det._plausible_size(xyxy, pose).tolist() == [False, True, True, False]
    # no height: the geometry is unknown, nothing is rejected
    assert det._plausible_size(xyxy, CameraPose(0.0, np.eye(3))).all()


def test_calibrated_score_and_its_validation():
    w = (-1.0, 2.0, 0.5, 0.0, -1.0, 0.25)
    det = MotionDetector(MotionConfig(score_weights=w))
    phi = np.array([[0.9, 0.8, 0.7, 0.1, 2.5], [0.2, 0.6, 0.0, 1.2, 1.0]])
    z = np.array([-1 + 2 * 0.9 + 0.5 * 0.8 - 0.1 + 0.25 * 2.5, -1 + 2 * 0.2 + 0.5 * 0.6 - 1.2 + 0.25 * 1.0])
    np.testing.assert_allclose(det._calibrated(phi, phi[:, 0]), 1 / (1 + np.exp(-z)))
    np.testing.assert_allclose(MotionDetector(MotionConfig(score_weights=()))._calibrated(phi, phi[:, 0]), phi[:, 0])
    with pytest.raises(ConfigError, match="score_weights"):
        MotionConfig(score_weights=(1.0, 2.0))
    with pytest.raises(ConfigError, match="score_weights"):
        MotionConfig(score_weights=(float("nan"),) * 6)
    with pytest.raises(ConfigError, match="confirm_hits"):
        MotionConfig(confirm_hits=6, confirm_window=5)
    with pytest.raises(ConfigError, match="min_width_m"):
        MotionConfig(min_width_m=5.0, max_width_m=2.0)


def test_detector_with_persistence_reports_a_mover_not_a_static_scene():
    """End to end on a synthetic pan: a flat square moving 2 px/frame over a textured ground
    (true homographies) is reported; the same scene without it gives (almost) nothing."""
    from test_detectors_motion_quality import scene

    from companion.sources import Frame

    cfg = MotionConfig(confirm_hits=3, confirm_window=5, min_travel_px=0.5)
    for target, lo, hi in [(True, 0.5, math.inf), (False, -1, 0.05)]:
        det = MotionDetector(cfg)
        frames = hits = 0
        for i, (img, H, b) in enumerate(scene(3, 40, target=target, speed=2.0)):
            out = det.detect(Frame(i + 1, i / 30, img), H)
            if i < 15:
                continue
            frames += 1
            hits += len(out) > 0
        assert lo < hits / frames <= hi, f"target={target}: frames with a detection {hits / frames:.2f}"


def test_pipeline_passes_the_exposure_pose_to_a_detector_that_uses_it():
    """companion.pipeline.FramePipeline: the pose at t − latency reaches detect(pose=...) of a
    detector with ``uses_pose`` (the motion detector's size limits), and plain detectors keep the
    two-argument call."""
    from companion.detectors.base import SafeDetector
    from companion.pipeline import FramePipeline, PoseOnce
    from companion.sources import Frame
    from dmtrack.types import Detections

    class Tracker:
        def update(self, dets, frame_time=None, camera_motion=None):
            return []

        def lost_tracks(self):
            return []

    class WithPose:
        uses_pose, pixels, seen = True, "image", []

        def detect(self, frame, camera_motion=None, pose=None):
            self.seen.append(pose)
            return Detections.empty()

    class Plain:
        pixels, calls = "image", 0

        def detect(self, frame, camera_motion=None):
            self.calls += 1
            return Detections.empty()

    queried = []
    poses = PoseOnce(lambda t: queried.append(t) or ("pose at", round(t, 3)))
    img = np.zeros((8, 8, 3), np.uint8)
    for det in (WithPose(), SafeDetector(WithPose())):
        WithPose.seen = []
        FramePipeline(Tracker(), detector=det, poses=poses, latency_s=0.05).step(1, 10.0, frame=Frame(1, 10.0, img))
        assert WithPose.seen == [("pose at", 9.95)]
    plain = Plain()
    FramePipeline(Tracker(), detector=plain, poses=poses).step(1, 11.0, frame=Frame(1, 11.0, img))
    assert plain.calls == 1
