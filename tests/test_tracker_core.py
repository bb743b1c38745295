"""The association / lifecycle switches of TrackerConfig (issue 12) and the named profiles.

Each test builds a tiny scene whose right answer is worked out by hand in its docstring, and runs
it under both settings of one switch; the two must differ in the stated way.
"""
from pathlib import Path

import numpy as np
import pytest

from dmtrack import ConfigError, Detections, TrackerConfig, load_tracker_config
from dmtrack.association import innovation_sigma
from dmtrack.kalman import KalmanFilter, KalmanNoise
from dmtrack.tracker import Tracker

PROFILES = Path(__file__).resolve().parents[1] / "configs" / "profiles"
KF = dict(motion="kalman", fusion="none", assoc="iou")
#: one fixed IoU gate of 0.1 for every box (the default before the size / speed-aware gates)
GATE01 = dict(match_iou=0.1, match_iou_low=0.1, match_iou_new=0.1, gate_pixel_error=0.0, gate_speed_gain=0.0)


def det(*rows):
    """rows of (x1, y1, x2, y2, score) -> Detections (class 0)."""
    return Detections.from_array(np.array([[*r, 0] for r in rows], float))


def ids(tracks):
    return sorted(t.track_id for t in tracks)


def test_report_detection_returns_the_matched_box_posterior_smooths_it():
    """A box still for 5 frames, then a detection 2 px to the right: "detection" reports exactly that
    box; "posterior" reports the Kalman update, strictly between the prediction (x1 = 100) and it."""
    for report in ("detection", "posterior"):
        tr = Tracker(TrackerConfig(**KF, report=report))
        for _ in range(5):
            tr.update(det((100, 100, 120, 140, 0.9)))
        (t,) = tr.update(det((102, 100, 122, 140, 0.9)))
        if report == "detection":
            np.testing.assert_array_equal(t.xyxy, [102, 100, 122, 140])
        else:
            assert 100.0 < t.xyxy[0] < 102.0


def test_second_stage_all_recovers_a_lost_track_with_a_low_score_detection():
    """Frames 1-3 matched, frame 4 missed (the track is lost), frame 5 only a 0.3 detection on it.
    "tracked" gives low detections only to tracks matched last frame: nothing is reported at frame 5.
    "all" lets the lost track take it: the same id is reported again."""
    box = (100, 100, 120, 140)
    for stage, expect in (("tracked", []), ("all", [1])):
        tr = Tracker(TrackerConfig(**KF, second_stage=stage))
        for _ in range(3):
            tr.update(det((*box, 0.9)))
        tr.update(Detections.empty())
        assert ids(tr.update(det((*box, 0.3)))) == expect


def test_unconfirmed_first_lets_a_newborn_keep_its_own_detection():
    """A confirmed track A (id 1) sits at x 100-120. In frame 4 a second object B is born at x 112-132
    (id 2; A keeps its own box). In frame 5 only B is detected. IoU(A, det) = 8/32 = 0.25, above the
    0.1 gate. "after": the confirmed A takes the detection in the first stage and B dies; "first":
    A and B compete and B (IoU 1) keeps it."""
    for stage, winner in (("after", 1), ("first", 2)):
        tr = Tracker(TrackerConfig(**KF, unconfirmed_stage=stage, match_iou=0.1))
        for _ in range(3):
            tr.update(det((100, 100, 120, 140, 0.9)))
        tr.update(det((100, 100, 120, 140, 0.9), (112, 100, 132, 140, 0.9)))
        assert ids(tr.update(det((112, 100, 132, 140, 0.9)))) == [winner]


def test_confirm_first_frame_switch():
    """ByteTrack reports tracks born in frame 1 at once; without it they appear from frame 2."""
    box = det((10, 10, 30, 50, 0.9))
    assert ids(Tracker(TrackerConfig(**KF)).update(box)) == [1]
    tr = Tracker(TrackerConfig(**KF, confirm_first_frame=False))
    assert tr.update(box) == []
    assert ids(tr.update(box)) == [1]


def test_pixel_noise_is_the_same_for_every_box_size():
    """scale="pixel": R = diag(0.1, 0.1, 0.01, 0.1) px² and Q's velocity rows 0.01 px² whatever the
    height; scale="height": R's cx entry is (h/20)², 100x larger for a 10x taller box."""
    mean = np.array([[50, 50, 0.5, 10, 0, 0, 0, 0], [50, 50, 0.5, 100, 0, 0, 0, 0]], float)
    pix = KalmanFilter(KalmanNoise(scale="pixel"))
    np.testing.assert_allclose(np.diagonal(pix.measurement_noise(mean), axis1=1, axis2=2),
                               [[0.1, 0.1, 0.01, 0.1]] * 2)
    np.testing.assert_allclose(np.diagonal(pix.process_noise(mean), axis1=1, axis2=2)[:, 4], [0.01, 0.01])
    hgt = KalmanFilter(KalmanNoise())
    r = np.diagonal(hgt.measurement_noise(mean), axis1=1, axis2=2)[:, 0]
    np.testing.assert_allclose(r, [(10 / 20) ** 2, (100 / 20) ** 2])
    with pytest.raises(ValueError, match="scale"):
        KalmanNoise(scale="metre")


def test_innovation_sigma_adds_detector_noise_and_speed():
    """σ² = σ_pred² + σ_R² + (κ v)²: 3-4-12 px -> 13 px on x; a still track keeps sqrt(σp² + σR²)."""
    out = innovation_sigma(np.array([[3.0, 3.0]]), np.array([[4.0, 4.0]]), np.array([[24.0, 0.0]]), 0.5)
    np.testing.assert_allclose(out, [[13.0, 5.0]])


@pytest.mark.parametrize("field, value", [("report", "box"), ("second_stage", "lost"), ("unconfirmed_stage", "last"),
                                          ("kalman_noise", "metre"), ("uam_sigma", "huge")])
def test_new_choice_fields_are_validated(field, value):
    with pytest.raises(ConfigError, match=field):
        TrackerConfig(**{field: value})


def test_negative_speed_gain_is_rejected():
    with pytest.raises(ConfigError, match="uam_speed_gain"):
        TrackerConfig(uam_speed_gain=-0.1)


def test_paper_profile_is_the_paper_and_bytetrack_profile_is_bytetrack():
    """configs/profiles/paper.yaml: DeformMamba + MotionGate, uam 0.7/0.2/0.1, gate 0.3 (DESIGN.md);
    bytetrack.yaml: Kalman + IoU, gates 0.2 / 0.5 / 0.3 (ByteTrack's 1 - 0.8, 1 - 0.5, 1 - 0.7)."""
    paper = load_tracker_config(PROFILES / "paper.yaml")
    assert (paper.motion, paper.fusion, paper.assoc) == ("deform", "gate", "uam")
    assert (paper.w_iou, paper.w_trend, paper.w_penalty, paper.match_iou) == (0.7, 0.2, 0.1, 0.3)
    assert (paper.report, paper.second_stage, paper.unconfirmed_stage) == ("posterior", "tracked", "after")
    bt = load_tracker_config(PROFILES / "bytetrack.yaml")
    assert (bt.motion, bt.assoc, bt.match_iou, bt.match_iou_low, bt.match_iou_new) == ("kalman", "iou", 0.2, 0.5, 0.3)
    assert (bt.high_score, bt.low_score, bt.new_track_score, bt.track_buffer) == (0.5, 0.1, 0.6, 30)


def _centre(track):
    return 0.5 * (track.xyxy[:2] + track.xyxy[2:])


def test_lost_box_buffer_widens_only_coasting_tracks():
    """A still 20×20 box at (100, 100) for 5 frames, missed for 3, then seen 17 px to the right.
    Plain IoU with the coasting prediction is 3·20 / (800 − 60) = 0.081 < the 0.1 gate: a new track.
    With lost_box_buffer 0.2 after k = 3 missed frames the box is 1.6 × 20 = 32 px wide around
    (100, 100): [84, 116] against [107, 127] overlaps 9 × 20 = 180 of 1024 + 400 − 180, IoU 0.145:
    the old identity continues. A track matched in the previous frame (k = 0) is not widened: the
    same 17 px jump without a gap is a new track under both."""
    still = (90, 90, 110, 110, 0.9)
    jumped = (107, 90, 127, 110, 0.9)
    for b, expect in ((0.0, []), (0.2, [1])):
        tr = Tracker(TrackerConfig(**KF, **GATE01, lost_box_buffer=b))
        for _ in range(5):
            tr.update(det(still))
        for _ in range(3):
            tr.update(det())
        assert ids(tr.update(det(jumped))) == expect, b
        tr = Tracker(TrackerConfig(**KF, **GATE01, lost_box_buffer=b))
        for _ in range(5):
            tr.update(det(still))
        assert ids(tr.update(det(jumped))) == [], b


def test_lost_velocity_decay_fades_the_coasting_speed_geometrically():
    """A box moving 5 px/frame for 15 frames, then missed: the first coasting frame moves by the last
    posterior velocity v (the track was still 'tracked' when predicted); each later one by
    v·γ^(j−1) (decay 0.5: 1, 0.5, 0.25, ...). With decay 1 the step stays v (constant velocity)."""
    for gamma in (1.0, 0.5):
        tr = Tracker(TrackerConfig(**KF, lost_velocity_decay=gamma))
        for f in range(15):
            out = tr.update(det((100 + 5 * f, 100, 120 + 5 * f, 140, 0.9)))
        v0 = out[0].velocity.copy()
        assert v0[0] == pytest.approx(5.0, abs=0.5)
        prev = None
        for j in range(1, 6):
            tr.update(det())
            lost = tr.lost_tracks()[0]
            np.testing.assert_allclose(lost.velocity, v0 * gamma ** (j - 1), atol=1e-9)
            if prev is not None:
                np.testing.assert_allclose(_centre(lost) - prev, v0 * gamma ** (j - 1), atol=1e-6)
            prev = _centre(lost)


@pytest.mark.parametrize("field, value", [("lost_box_buffer", -0.1), ("lost_velocity_decay", 1.5),
                                          ("lost_velocity_decay", -0.1)])
def test_coasting_fields_are_validated(field, value):
    with pytest.raises(ConfigError, match=field):
        TrackerConfig(**{field: value})


def test_gate_pixel_error_lowers_the_gate_of_small_boxes_only():
    """Gate 0.3; a still box for 5 frames, then its detection shifted diagonally by 40 % of its size:
    IoU 0.6² / (2 − 0.6²) = 0.2195 for the 20 px box (8, 8 px) and the 200 px box (80, 80 px) alike.
    With gate_pixel_error p = 4 the gate is (f − p/s)² / (2 − (f − p/s)²), f = sqrt(0.6 / 1.3) = 0.6794:
    0.1298 for s = 20 (matched: the id continues), 0.2778 for s = 200 (refused, as with p = 0)."""
    for size, p, expect in ((20, 0.0, []), (20, 4.0, [1]), (200, 4.0, []), (200, 0.0, [])):
        tr = Tracker(TrackerConfig(**KF, match_iou=0.3, match_iou_low=0.3, gate_pixel_error=p, gate_speed_gain=0.0))
        for _ in range(5):
            tr.update(det((100, 100, 100 + size, 100 + size, 0.9)))
        d = 0.4 * size
        assert ids(tr.update(det((100 + d, 100 + d, 100 + size + d, 100 + size + d, 0.9)))) == expect, (size, p)


def test_gate_floor_never_allows_a_pair_without_overlap():
    """A 4×4 box with p = 4 px: f − p/s < 0, the size-lowered gate would be 0 and admit any pair; it
    stays at gate_floor (0.05), so a detection 5 px away (IoU 0) starts a new track (not reported)."""
    tr = Tracker(TrackerConfig(**KF, match_iou=0.3, gate_pixel_error=4.0, gate_speed_gain=0.0))
    for _ in range(5):
        tr.update(det((100, 100, 104, 104, 0.9)))
    assert ids(tr.update(det((109, 100, 113, 104, 0.9)))) == []
    assert tr.tracks_created == 2


def test_gate_speed_gain_widens_the_gate_of_fast_tracks_only():
    """A 20 px box moving 8 px/frame along x for 15 frames (the filter's vx ≈ 8), then a detection
    (8, 8) px off its constant-velocity prediction: IoU 0.2195 < gate 0.3. With gate_speed_gain 1 the
    x slack is |vx| ≈ 8 px: fx = 0.6794 − 8/20 = 0.279, fy = 0.6794 (vy ≈ 0), gate
    0.190 / 1.810 = 0.105: matched. A still box with the same offset keeps the 0.3 gate: refused."""
    for speed, kappa, expect in ((8, 0.0, []), (8, 1.0, [1]), (0, 1.0, [])):
        tr = Tracker(TrackerConfig(**KF, match_iou=0.3, match_iou_low=0.3, gate_pixel_error=0.0, gate_speed_gain=kappa))
        for f in range(15):
            out = tr.update(det((100 + speed * f, 100, 120 + speed * f, 120, 0.9)))
        if speed:
            assert out[0].velocity[0] == pytest.approx(speed, abs=0.3)
        x = 100 + speed * 15 + 8
        assert ids(tr.update(det((x, 108, x + 20, 128, 0.9)))) == expect, (speed, kappa)


def test_report_consistent_smooths_agreeing_detections_and_keeps_outliers():
    """A still 100 px box for 8 frames. A detection 2 px to the right agrees with the prior (innovation
    d² ≈ 2² / (σ_P² + σ_R²) with σ_R = 5 px: far below 9.49): "consistent" reports the posterior,
    strictly between 100 and 102. A 40 px jump (IoU 60·100 / 14000 = 0.43, matched) has d² ≫ 9.49:
    the detection itself is reported, as with report="detection"."""
    for shift, smoothed in ((2, True), (40, False)):
        tr = Tracker(TrackerConfig(**KF, report="consistent"))
        for _ in range(8):
            tr.update(det((100, 100, 200, 200, 0.9)))
        (t,) = tr.update(det((100 + shift, 100, 200 + shift, 200, 0.9)))
        if smoothed:
            assert 100.0 < t.xyxy[0] < 102.0
        else:
            np.testing.assert_array_equal(t.xyxy, [140, 100, 240, 200])


def test_fuse_score_prefers_the_confident_of_two_overlapping_detections():
    """A still track at x 100-120. Two detections: A 3 px right (IoU 17/23 = 0.739, score 0.65) and
    B 4 px left (IoU 16/24 = 0.667, score 0.95). Plain IoU continues the track with A; with
    fuse_score 0.667·0.95 = 0.633 > 0.739·0.65 = 0.480: with B (the reported box is the detection's)."""
    for fuse, x1 in ((False, 103), (True, 96)):
        tr = Tracker(TrackerConfig(**KF, fuse_score=fuse, report="detection"))
        for _ in range(5):
            tr.update(det((100, 100, 120, 120, 0.9)))
        out = tr.update(det((103, 100, 123, 120, 0.65), (96, 100, 116, 120, 0.95)))
        (t,) = [t for t in out if t.track_id == 1]
        assert t.xyxy[0] == x1, fuse


def test_noise_fps_exponent_scales_process_noise_not_measurement_noise():
    """At 15 fps with exponent 2 a frame is twice as long: Q's standard deviations ×(30/15)² = 4
    (cx row: (4 · h/20)²), R unchanged ((h/20)²); exponent 0 leaves Q as at 30 fps."""
    mean = np.array([[50, 50, 0.5, 40, 0, 0, 0, 0]], float)
    for e, k in ((2.0, 4.0), (0.0, 1.0)):
        kf = Tracker(TrackerConfig(**KF, frame_rate=15.0, noise_fps_exponent=e)).kf
        q = np.diagonal(kf.process_noise(mean), axis1=1, axis2=2)[0]
        np.testing.assert_allclose(q[[0, 4]], [(k * 40 / 20) ** 2, (k * 40 / 160) ** 2])
        np.testing.assert_allclose(np.diagonal(kf.measurement_noise(mean), axis1=1, axis2=2)[0, 0], (40 / 20) ** 2)


@pytest.mark.parametrize("field, value", [("gate_pixel_error", -1.0), ("gate_speed_gain", -0.5), ("gate_floor", 1.5),
                                          ("gate_pad_px", -2.0), ("report_chi2", 0.0), ("noise_fps_exponent", 4.0),
                                          ("report", "smooth")])
def test_gate_and_report_fields_are_validated(field, value):
    with pytest.raises(ConfigError, match=field):
        TrackerConfig(**{field: value})
