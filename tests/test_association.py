import numpy as np
import pytest

from dmtrack.association import assign, association_score, gaussian_penalty, trend_similarity


def test_trend_similarity_hand_computed():
    prev = np.array([[0.0, 0.0]])
    pred = np.array([[10.0, 0.0]])  # the track is predicted to move +x by 10 px
    dets = np.array([[20.0, 0.0], [0.0, 20.0], [-20.0, 0.0], [0.0, 0.0]])
    cos = trend_similarity(prev, pred, dets)[0]
    # a.b / (|a||b| + 1): along, perpendicular, opposite, and a zero vector (neutral)
    np.testing.assert_allclose(cos, [200 / 201, 0.0, -200 / 201, 0.0])


def test_trend_fades_below_the_tracks_uncertainty():
    prev, pred = np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]])  # moving 1 px/frame
    dets = np.array([[1.0, 0.0]])
    sure = trend_similarity(prev, pred, dets, sigma_bar=np.array([0.1]))[0, 0]
    vague = trend_similarity(prev, pred, dets, sigma_bar=np.array([3.0]))[0, 0]
    assert sure == pytest.approx(1 / 1.01) and vague == pytest.approx(1 / 10)


def test_gaussian_penalty_hand_computed():
    pen = gaussian_penalty(np.array([[0.0, 0.0]]), np.array([[2.0, 4.0]]), np.array([[3.0, 0.0], [0.0, 0.0]]))
    # sigma_bar = 3: exp(-9/9), exp(0)
    np.testing.assert_allclose(pen[0], [np.exp(-1.0), 1.0])


def test_uam_score_is_the_weighted_sum():
    pred = np.array([[0.0, 0.0, 10.0, 10.0]])
    det = np.array([[2.0, 0.0, 12.0, 10.0]])
    prev = np.array([[3.0, 5.0]])  # predicted centre (5, 5): v_track = (2, 0); v_det = (4, 0)
    sigma = np.array([[2.0, 2.0]])
    score, iou = association_score("uam", pred, prev, sigma, det)
    expected_iou = 80 / 120
    # TrendSim = a.b / (|a||b| + sigma_bar^2) with sigma_bar = 2
    expected = 0.7 * expected_iou + 0.2 * (8 / (2 * 4 + 4)) + 0.1 * np.exp(-4 / 4)
    assert iou[0, 0] == pytest.approx(expected_iou)
    assert score[0, 0] == pytest.approx(expected)
    assert association_score("sigma", pred, prev, sigma, det)[0][0, 0] == pytest.approx(np.exp(-1))
    assert association_score("iou", pred, prev, sigma, det)[0][0, 0] == pytest.approx(expected_iou)
    with pytest.raises(ValueError, match="iou, sigma, uam"):
        association_score("bogus", pred, prev, sigma, det)


def test_assign_maximises_total_score_and_respects_the_gate():
    score = np.array([[0.9, 0.8], [0.85, 0.1]])
    allowed = np.ones_like(score, bool)
    m, ut, ud = assign(score, allowed)
    # greedy would take (0,0) then (1,1) = 1.0; optimal is (0,1) + (1,0) = 1.65
    assert sorted(map(tuple, m)) == [(0, 1), (1, 0)]
    allowed[0, 1] = False
    allowed[1, 1] = False
    m, ut, ud = assign(score, allowed)
    assert sorted(map(tuple, m)) == [(0, 0)] and list(ut) == [1] and list(ud) == [1]
    m, ut, ud = assign(np.zeros((0, 3)), np.zeros((0, 3), bool))
    assert len(m) == 0 and list(ud) == [0, 1, 2]
