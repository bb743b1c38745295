"""companion.pipeline.FramePipeline: one pose query per frame, lens mapping in once and out once."""
import numpy as np

from companion.pipeline import FramePipeline, PoseOnce
from dmtrack import Tracker, TrackerConfig
from dmtrack.geometry.camera import CameraModel
from dmtrack.geometry.cmc import make_cmc_source
from dmtrack.geometry.poses import CameraPose
from dmtrack.types import Detections

CAM = CameraModel.from_fov(640, 360, 70.0, dist=(-0.2, 0.05, 0.0, 0.0, 0.0), mount_pitch=-60.0)


class Provider:
    """A hovering camera 30 m up; counts its queries; says why when it has no pose."""

    def __init__(self):
        self.calls = 0
        self.last_reason = "no attitude received yet"

    def pose_at(self, t):
        self.calls += 1
        if t < 0.5:
            return None
        return CameraPose(unix_time=t, R_ned_body=np.eye(3), position_ned=np.array([0.0, 0.0, -30.0]), height_agl=30.0)


def dets(k):
    # a box in the image's own (distorted) pixels drifting right
    return Detections.from_array(np.array([[400.0 + k, 250.0, 440.0 + k, 280.0, 0.9, 0]]))


def test_one_pose_query_per_frame_and_lens_mapped_once_each_way(monkeypatch):
    import companion.detectors.undistort as und

    calls = {"in": 0, "out": 0}
    real_in, real_out = und.undistort_detections, und.distort_boxes

    def count_in(*a, **k):
        calls["in"] += 1
        return real_in(*a, **k)

    def count_out(*a, **k):
        calls["out"] += 1
        return real_out(*a, **k)

    monkeypatch.setattr(und, "undistort_detections", count_in)
    monkeypatch.setattr(und, "distort_boxes", count_out)
    provider = Provider()
    poses = PoseOnce(provider.pose_at)
    cmc = make_cmc_source("telemetry", pose_provider=poses, camera=CAM, latency_s=0.02)
    pipe = FramePipeline(Tracker(TrackerConfig(motion="kalman")), CAM, cmc, poses=poses, latency_s=0.02)
    n, located = 20, 0
    for k in range(1, n + 1):
        r = pipe.step(k, 0.4 + k / 30, detections=dets(k))
        assert (pipe.locate(r) is None) == (r.pose is None)
        if r.tracks and r.pose is not None:
            fix = pipe.locate(r)(r.tracks[0].xyxy)
            assert fix is not None and fix.slant_range > 30
            located += 1
    assert located > 10
    assert provider.calls == n                                   # the CMC and the geolocation share one query
    assert calls["in"] == n and calls["out"] <= n                 # once in, at most once out per frame
    t = r.tracks[0]
    shown = r.display[t.track_id]
    assert np.allclose(shown, dets(n).xyxy[0], atol=3.0)          # the display box is back in the image's pixels
    assert not np.allclose(t.xyxy, shown, atol=3.0)               # while the track's own box is undistorted
    assert cmc.reasons and "no attitude received yet" in cmc.reasons   # the store's reason, through PoseOnce
