"""The tracker asks a horizon-conditioned motion model for lost tracks, and recovers lost tracks with
its predicted box and σ (issue 16; dmtrack.tracker._predict and the lost-track gate)."""
import numpy as np

from dmtrack import Tracker
from dmtrack.config import TrackerConfig
from dmtrack.motion.base import MotionModel


class Probe(MotionModel):
    """Records what the tracker passes; predicts `fixed` (a box) or the Kalman prior, with σ `sigma` px."""

    history_length = 8
    name = "probe"

    def __init__(self, conditioned=True, fixed=None, sigma=None):
        self.conditioned = conditioned
        self.fixed, self.sigma, self.calls = fixed, sigma, []

    def predict(self, histories, lengths, kalman_state, kalman_sigma, since=None, missing=None):
        assert (since is not None) == self.conditioned  # an unconditioned model gets the 4-argument call
        since = np.ones(len(histories), int) if since is None else np.asarray(since).copy()
        self.calls.append((since, None if missing is None else np.asarray(missing).copy()))
        state, sig = kalman_state.copy(), kalman_sigma.copy()
        if self.fixed is not None:
            state[:, :4] = self.fixed
        if self.sigma is not None:
            sig[:, :2] = self.sigma
        return state, sig


def _det(cx, cy=100.0, s=20.0):
    return np.array([[cx - s / 2, cy - s / 2, cx + s / 2, cy + s / 2, 0.9, 0]])


def _run(model, cfg, reappear_cx, gap=(11, 15)):
    """An object moving +10 px/frame on frames 1..10 stops there, is undetected on the gap and is
    detected again at reappear_cx; -> (id before the gap, id after)."""
    tr = Tracker(cfg, motion_model=model)
    ids = []
    for f in range(1, 17):
        if f <= 10:
            dets = _det(100 + 10 * f)
        elif gap[0] <= f <= gap[1]:
            dets = np.zeros((0, 6))
        else:
            dets = _det(reappear_cx)
        ids.append([t.track_id for t in tr.update(dets)])
    return ids[9][0], (ids[15] or [None])[0]


def test_conditioned_model_gets_lost_age_and_mask():
    cfg = TrackerConfig(model_max_since=30, frame_rate=30)
    probe = Probe()
    _run(probe, cfg, 200.0)
    since = [c[0].tolist() for c in probe.calls]
    # frames 2..11 the track was matched in the previous frame; frame 12 is k = 2 ... frame 16 is k = 6
    assert since[-5:] == [[2], [3], [4], [5], [6]]
    np.testing.assert_array_equal(probe.calls[-1][1][0], [0, 0, 0, 1, 1, 1, 1, 1])  # 5 coasted entries
    # model_max_since = 3: no call for k = 4..6; an unconditioned model only ever gets k = 1
    probe = Probe()
    _run(probe, cfg.replace(model_max_since=3), 200.0)
    assert max(int(c[0].max()) for c in probe.calls) == 3
    probe = Probe(conditioned=False)
    _run(probe, cfg, 200.0)
    assert {int(c[0].max()) for c in probe.calls} == {1}


def test_model_box_reacquires_where_the_kalman_box_drifted_away():
    """The object stopped at cx = 200 during the gap: the Kalman prior has moved on 60 px (IoU 0 with
    a 20 px box), a model that predicts the stop keeps the identity."""
    cfg = TrackerConfig(model_max_since=30, frame_rate=30)
    stop = np.array([200.0, 100.0, 1.0, 20.0])
    before, after = _run(Probe(fixed=stop), cfg, 200.0)
    assert after == before
    before, after = _run(Probe(fixed=stop), cfg.replace(model_max_since=1), 200.0)
    assert after != before  # only the Kalman box for the lost track: not re-acquired (a newborn is unreported)


def test_sigma_gate_uses_the_predicted_sigma():
    """Kalman-drifted box (IoU 0), σ from the model: 100 px lets the detection in (d² = 0.36 + ...),
    10 px does not (d² > 9.21), and lost_gate="iou" never does."""
    cfg = TrackerConfig(model_max_since=30, frame_rate=30, lost_gate="sigma", lost_recovery="none")
    before, after = _run(Probe(sigma=100.0), cfg, 200.0)
    assert after == before
    before, after = _run(Probe(sigma=10.0), cfg, 200.0)
    assert after != before
    before, after = _run(Probe(sigma=100.0), cfg.replace(lost_gate="iou"), 200.0)
    assert after != before


# --- the recovery stage (lost_recovery="sigma", dmtrack.tracker._recover) -------------------------
_REC = TrackerConfig(model_max_since=30, frame_rate=30, lost_recovery="sigma", recovery_tracks="lost",
                     recovery_newborn=False, track_buffer=30)   # the stage alone; each test adds its option


def _run_dets(model, cfg, after):
    """As _run, but the detections after the gap (frame 16) are the rows `after` (K, 6);
    -> (id before the gap, {id: box} reported on frame 16)."""
    tr = Tracker(cfg, motion_model=model)
    out = None
    for f in range(1, 17):
        dets = _det(100 + 10 * f) if f <= 10 else (np.zeros((0, 6)) if f <= 15 else after)
        tracks = tr.update(dets)
        if f == 10:
            before = tracks[0].track_id
        out = {t.track_id: t.xyxy for t in tracks}
    return before, out


def test_recovery_gate_in_sigma_units_by_hand():
    """Model box at cx = 200, σ = 10 px per axis (no R: the model's σ); a 20 px detection 25 px to
    the right has IoU 0 (no main-stage match) and d² = 25² / 10² = 6.25 <= 9.21: recovered; at
    35 px d² = 12.25 > 9.21: a new track. With lost_recovery="none" neither is recovered."""
    stop = np.array([200.0, 100.0, 1.0, 20.0])
    before, out = _run_dets(Probe(fixed=stop, sigma=10.0), _REC, _det(225.0))
    assert list(out) == [before]
    before, out = _run_dets(Probe(fixed=stop, sigma=10.0), _REC, _det(235.0))
    assert before not in out
    before, out = _run_dets(Probe(fixed=stop, sigma=10.0), _REC.replace(lost_recovery="none"), _det(225.0))
    assert before not in out
    # the bound is recovery_chi2: 12.25 passes at 13
    before, out = _run_dets(Probe(fixed=stop, sigma=10.0), _REC.replace(recovery_chi2=13.0), _det(235.0))
    assert list(out) == [before]


def test_recovery_size_ratio_by_hand():
    """Same gate, d² = 6.25; heights 28 / 20 = 1.4 <= 1.5 pass, 32 / 20 = 1.6 does not (IoU of the
    32 px box with the predicted one 20 / 1404 < 0.1, so the main stage cannot take it either)."""
    stop = np.array([200.0, 100.0, 1.0, 20.0])
    before, out = _run_dets(Probe(fixed=stop, sigma=10.0), _REC, _det(225.0, s=28.0))
    assert list(out) == [before]
    before, out = _run_dets(Probe(fixed=stop, sigma=10.0), _REC, _det(225.0, s=32.0))
    assert before not in out


class AnisoProbe(Probe):
    """Kalman prior for tracks matched last frame; lost ones (k > 1) at `fixed` with σ = (σx, σy)."""

    def __init__(self, fixed, sigma_xy):
        super().__init__(fixed=fixed)
        self.sigma_xy = np.asarray(sigma_xy, float)

    def predict(self, histories, lengths, kalman_state, kalman_sigma, since=None, missing=None):
        state, sig = kalman_state.copy(), kalman_sigma.copy()
        lost = np.asarray(since) > 1
        state[lost, :4] = self.fixed
        sig[lost, :2] = self.sigma_xy
        return state, sig


def test_recovery_takes_the_nearest_in_sigma_units_not_pixels():
    """σ = (10, 40) px: a detection 25 px right (d² = 6.25) and one 40 px down (d² = 1.0), both IoU 0
    with the predicted box; the one 40 px away in pixels is nearest in σ units and continues the id."""
    stop = np.array([200.0, 100.0, 1.0, 20.0])
    after = np.concatenate([_det(225.0), _det(200.0, cy=140.0)])
    before, out = _run_dets(AnisoProbe(stop, (10.0, 40.0)), _REC, after)
    assert list(out) == [before]
    np.testing.assert_allclose(out[before], [190.0, 130.0, 210.0, 150.0])


def test_recovery_never_takes_a_tracked_tracks_detection():
    """A static object A at cx = 120 is detected every frame; B's lost prediction lands 15 px from A's
    detection with σ = 20 px (d² = 0.56: inside the gate). A keeps its detection (main stage, IoU),
    B stays lost; with recovery_tracks="confirmed" too."""
    stop = np.array([135.0, 300.0, 1.0, 20.0])
    a = _det(120.0, cy=300.0)
    for cfg in (_REC, _REC.replace(recovery_tracks="confirmed")):
        tr = Tracker(cfg, motion_model=AnisoProbe(stop, (20.0, 20.0)))
        for f in range(1, 17):
            b = _det(100 + 10 * f) if f <= 10 else np.zeros((0, 6))
            tracks = tr.update(np.concatenate([a, b]))
            if f == 10:
                id_a = [t.track_id for t in tracks if t.xyxy[1] > 200][0]
        assert [t.track_id for t in tracks] == [id_a]
        assert len(tr.lost_tracks()) == 1


class GrowingSigmaProbe(Probe):
    """Box at `fixed` for lost tracks (k > 1) with σ = 5 k px on both axes; the Kalman prior otherwise."""

    def predict(self, histories, lengths, kalman_state, kalman_sigma, since=None, missing=None):
        state, sig = kalman_state.copy(), kalman_sigma.copy()
        k = np.asarray(since, float)
        lost = k > 1
        state[lost, :4] = self.fixed
        sig[lost, :2] = 5.0 * k[lost, None]
        return state, sig


def _ids_after_gap(model, cfg, after):
    """Frames 1..10 as in _run, 11..15 undetected, then one frame per row-array in `after`;
    -> (id before the gap, [ids reported on each frame after it])."""
    tr = Tracker(cfg, motion_model=model)
    for f in range(1, 16):
        tracks = tr.update(_det(100 + 10 * f) if f <= 10 else np.zeros((0, 6)))
        if f == 10:
            before = tracks[0].track_id
    return before, [[t.track_id for t in tr.update(d)] for d in after]


def test_recovery_newborn_takes_the_detection_back_from_a_one_frame_old_track():
    """Box at cx = 200, σ = 5 k: the object reappears 100 px away. Frame 16 (k = 6, σ = 30):
    d² = 100² / 30² = 11.1 > 9.21, so it is born as a new track; frame 17 (k = 7, σ = 35):
    d² = 8.16 <= 9.21, but the newborn holds the detection by IoU. With recovery_newborn the lost
    identity takes it and the newborn dies; without, the newborn is confirmed and reported."""
    stop = np.array([200.0, 100.0, 1.0, 20.0])
    after = [_det(300.0)] * 3
    before, ids = _ids_after_gap(GrowingSigmaProbe(fixed=stop), _REC.replace(recovery_newborn=True), after)
    assert ids == [[], [before], [before]]
    before, ids = _ids_after_gap(GrowingSigmaProbe(fixed=stop), _REC, after)
    assert ids[0] == [] and ids[1] == ids[2] and ids[1][0] != before


def test_recovery_low_takes_a_low_score_detection():
    """d² = 6.25 (as above) with a detection scored 0.3 (< high_score 0.6): no IoU match, no birth;
    recovery_low lets the lost track take it."""
    stop = np.array([200.0, 100.0, 1.0, 20.0])
    low = _det(225.0)
    low[:, 4] = 0.3
    before, ids = _ids_after_gap(Probe(fixed=stop, sigma=10.0), _REC.replace(recovery_low=True), [low])
    assert ids == [[before]]
    before, ids = _ids_after_gap(Probe(fixed=stop, sigma=10.0), _REC, [low])
    assert ids == [[]]


def test_recovery_unique_leaves_a_detection_two_gates_claim():
    """Two objects vanish together and both lost predictions land at (200, 100) with σ = 10 px: the
    reappearing detection 25 px away is in both gates (d² = 6.25 each). Without recovery_unique one of
    the two identities takes it; with it, neither does (it is born as a new, unreported track)."""
    stop = np.array([200.0, 100.0, 1.0, 20.0])

    def run(cfg):
        tr = Tracker(cfg, motion_model=AnisoProbe(stop, (10.0, 10.0)))
        for f in range(1, 17):
            if f <= 10:
                dets = np.concatenate([_det(100 + 10 * f), _det(100 + 10 * f, cy=300.0)])
            else:
                dets = np.zeros((0, 6)) if f <= 15 else _det(225.0)
            tracks = tr.update(dets)
            if f == 10:
                before = {t.track_id for t in tracks}
        return before, [t.track_id for t in tracks]

    before, ids = run(_REC)
    assert len(before) == 2 and len(ids) == 1 and ids[0] in before
    before, ids = run(_REC.replace(recovery_unique=True))
    assert ids == []
