"""Lifecycle behaviour of the tracker on hand-made frames."""
import numpy as np
import pytest

from dmtrack import Detections, Tracker, TrackerConfig, TrackState


def box(cx, cy, w=20.0, h=40.0, score=0.9, cls=0):
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2, score, cls]


def ids(tracks):
    return sorted(t.track_id for t in tracks)


def test_first_frame_tracks_are_confirmed_later_ones_need_a_second_hit():
    tr = Tracker(TrackerConfig())
    assert ids(tr.update(np.array([box(100, 100)]))) == [1]
    out = tr.update(np.array([box(101, 100), box(300, 300)]))
    assert ids(out) == [1]  # the newborn (id 2) is not reported until confirmed
    out = tr.update(np.array([box(102, 100), box(301, 300)]))
    assert ids(out) == [1, 2]


def test_unmatched_newborn_dies_and_its_id_is_never_reused():
    tr = Tracker(TrackerConfig())
    tr.update(np.array([box(100, 100)]))
    tr.update(np.array([box(100, 100), box(400, 400)]))  # id 2 born
    tr.update(np.array([box(100, 100)]))  # id 2 missed once: removed
    tr.update(np.array([box(100, 100), box(400, 400)]))  # new birth gets id 3
    out = tr.update(np.array([box(100, 100), box(400, 400)]))
    assert ids(out) == [1, 3]


def test_lost_track_coasts_then_reactivates_with_the_same_id():
    tr = Tracker(TrackerConfig(frame_rate=30, track_buffer=10))
    for f in range(15):
        tr.update(np.array([box(100 + 5 * f, 100)]))
    for f in range(15, 20):  # occluded for 5 frames
        assert tr.update(np.zeros((0, 6))) == []
        lost = tr.lost_tracks()
        assert [t.state for t in lost] == [TrackState.LOST]
        assert lost[0].time_since_update == f - 14
        # it keeps moving with its estimated velocity while lost (5 px per frame)
        assert (lost[0].xyxy[0] + lost[0].xyxy[2]) / 2 == pytest.approx(100 + 5 * f, abs=2.0)
    out = tr.update(np.array([box(200, 100)]))
    assert ids(out) == [1] and out[0].state == TrackState.TRACKED


def test_lost_track_is_removed_after_the_buffer_scaled_by_frame_rate():
    cfg = TrackerConfig(frame_rate=15, track_buffer=10)  # 15 / 30 * 10 = 5 frames
    assert cfg.max_time_lost == 5
    tr = Tracker(cfg)
    tr.update(np.array([box(100, 100)]))
    for _ in range(5):
        tr.update(np.zeros((0, 6)))
    assert len(tr.lost_tracks()) == 1
    tr.update(np.zeros((0, 6)))
    assert tr.lost_tracks() == []
    tr.update(np.array([box(100, 100)]))
    assert ids(tr.update(np.array([box(100, 100)]))) == [2]  # a new identity, not the old one


def test_low_score_detections_continue_tracks_but_never_start_them():
    tr = Tracker(TrackerConfig())
    tr.update(np.array([box(100, 100)]))
    out = tr.update(np.array([box(101, 100, score=0.3), box(400, 400, score=0.3)]))
    assert ids(out) == [1] and out[0].score == pytest.approx(0.3)
    for _ in range(3):
        tr.update(np.array([box(400, 400, score=0.3)]))
    assert tr.lost_tracks()[0].track_id == 1  # the low box far away never became a track
    assert tr._next_id == 2


def test_pairs_below_the_iou_gate_are_never_matched():
    """Shifted by 15 px of a 20 px wide box: IoU = 5*40 / (2*800 - 200) = 0.14: below the paper's
    0.3 gate, one for every size (no match, the track is lost); above the default gate of this
    20×40 still box, 0.3 lowered by gate_pixel_error 6 px: f = sqrt(0.6/1.3) = 0.679,
    (0.679 − 6/20)(0.679 − 6/40) = 0.201, 0.201 / (2 − 0.201) = 0.112 (the same id continues)."""
    tr = Tracker(TrackerConfig(match_iou=0.3, match_iou_low=0.3, match_iou_new=0.3, gate_pixel_error=0.0,
                               gate_speed_gain=0.0, lost_recovery="none"))   # the gate alone, no σ recovery
    tr.update(np.array([box(100, 100)]))
    out = tr.update(np.array([box(115, 100)]))
    assert out == [] and len(tr.lost_tracks()) == 1
    tr = Tracker(TrackerConfig())
    tr.update(np.array([box(100, 100)]))
    assert ids(tr.update(np.array([box(115, 100)]))) == [1]


def test_class_aware_matching():
    tr = Tracker(TrackerConfig(class_aware=True))
    tr.update(np.array([box(100, 100, cls=4)]))
    assert tr.update(np.array([box(100, 100, cls=1)])) == []
    tr2 = Tracker(TrackerConfig(class_aware=False))
    tr2.update(np.array([box(100, 100, cls=4)]))
    assert ids(tr2.update(np.array([box(100, 100, cls=1)]))) == [1]


def test_camera_motion_warps_states_and_histories():
    """The camera pans 30 px per frame: objects still in the world jump 30 px in the image.

    Without compensation the 20 px wide boxes never overlap their prediction (IoU gate); with
    the homography given, the track keeps its id and its stored history moves with the image.
    """
    shift = np.array([[1.0, 0, -30.0], [0, 1.0, 0], [0, 0, 1.0]])
    plain, comp = Tracker(), Tracker()
    for f in range(6):
        dets = np.array([box(500 - 30 * f, 200), box(800 - 30 * f, 300)])
        out_plain = plain.update(dets)
        out_comp = comp.update(dets, camera_motion=None if f == 0 else shift)
    assert ids(out_comp) == [1, 2]
    assert plain._next_id > 3  # identities were lost and reborn without compensation
    hist = comp._tracks.hist[0]
    np.testing.assert_allclose(hist[-1, 0], 500 - 30 * 5, atol=1e-6)  # newest entry in this frame's pixels
    np.testing.assert_allclose(hist[-2, 0], 500 - 30 * 5, atol=1e-6)  # older entries warped along
    np.testing.assert_allclose(comp._tracks.mean[0, 4], 0.0, atol=1.0)  # no own motion left


def test_scaling_homography_scales_height_and_velocity():
    tr = Tracker()
    for f in range(4):
        tr.update(np.array([box(100 + 4 * f, 100)]))
    v_before = tr._tracks.mean[0, 4]
    H = np.diag([2.0, 2.0, 1.0])
    tr._warp(H)
    assert tr._tracks.mean[0, 3] == pytest.approx(2 * 40, rel=0.05)
    assert tr._tracks.mean[0, 4] == pytest.approx(2 * v_before)


def test_bad_boxes_are_dropped_and_counted():
    tr = Tracker()
    dets = np.array([box(100, 100), [np.nan, 0, 10, 10, 0.9, 0], [50, 50, 40, 60, 0.9, 0]])
    out = tr.update(dets)
    assert ids(out) == [1] and tr.dropped_detections == 2


def test_frame_time_gap_predicts_over_the_dropped_frames():
    tr = Tracker(TrackerConfig(frame_rate=10))
    for f in range(5):
        tr.update(np.array([box(100 + 6 * f, 100)]), frame_time=f * 0.1)
    # three frames dropped: the object moved 4 * 6 px since the last update
    out = tr.update(np.array([box(100 + 6 * 8, 100)]), frame_time=0.8)
    assert ids(out) == [1]
    assert tr.frame_index == 9


def test_detections_validate_shapes():
    with pytest.raises(ValueError, match=r"\(M, 5\) or \(M, 6\)"):
        Detections.from_array(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="must match"):
        Detections(np.zeros((2, 4)), np.zeros(3), np.zeros(2))


def test_detections_beyond_max_detections_are_dropped_lowest_scores_first():
    tr = Tracker(TrackerConfig(max_detections=2))
    out = tr.update(np.array([box(100, 100, score=0.7), box(300, 100, score=0.95), box(500, 100, score=0.9)]))
    assert tr.dropped_detections == 1
    assert sorted(round((t.xyxy[0] + t.xyxy[2]) / 2) for t in out) == [300, 500]


class _Shifted:
    """A stand-in learned model: the Kalman prior moved by `dx` pixels."""

    history_length = 8

    def __init__(self, dx):
        self.dx = dx
        self.calls = []

    def predict(self, histories, lengths, kalman_state, kalman_sigma):
        self.calls.append(len(histories))
        state = kalman_state.copy()
        state[:, 0] += self.dx
        return state, kalman_sigma


def test_learned_prediction_steers_association_but_not_the_filter():
    frames = [np.array([box(100 + 3 * f, 100)]) for f in range(8)]
    plain, nudged, wild = Tracker(), Tracker(motion_model=_Shifted(2.0)), Tracker(motion_model=_Shifted(40.0))
    for d in frames:
        out_plain, out_nudged, out_wild = plain.update(d), nudged.update(d), wild.update(d)
    # the filter's posterior is the Kalman one: the model's box only chooses the match
    np.testing.assert_allclose(nudged._tracks.mean, plain._tracks.mean)
    assert ids(out_nudged) == [1]
    assert out_wild == []  # predicted 40 px off (box 20 px wide): IoU gate, no match
    # only tracks matched in the previous frame are refined (one track from frame 2 on)
    assert nudged.motion.calls == [1] * 7
