import numpy as np
import pytest

from dmtrack import boxes


def test_round_trips():
    xyxy = np.array([[10.0, 20.0, 30.0, 60.0], [0.0, 0.0, 5.0, 5.0]])
    np.testing.assert_allclose(boxes.xyxy_to_xywh(xyxy), [[10, 20, 20, 40], [0, 0, 5, 5]])
    np.testing.assert_allclose(boxes.xyxy_to_state(xyxy), [[20, 40, 0.5, 40], [2.5, 2.5, 1.0, 5]])
    np.testing.assert_allclose(boxes.state_to_xyxy(boxes.xyxy_to_state(xyxy)), xyxy)
    np.testing.assert_allclose(boxes.xywh_to_xyxy(boxes.xyxy_to_xywh(xyxy)), xyxy)
    np.testing.assert_allclose(boxes.state_to_xywh(boxes.xywh_to_state([[1, 2, 3, 4]])), [[1, 2, 3, 4]])


def test_zero_height_box_has_zero_aspect():
    assert boxes.xyxy_to_state([0, 0, 4, 0])[2] == 0.0


def test_iou_matrix_hand_computed():
    a = np.array([[0, 0, 10, 10], [100, 100, 110, 110]])
    b = np.array([[5, 0, 15, 10], [0, 0, 10, 10], [50, 50, 60, 60]])
    iou = boxes.iou_matrix(a, b)
    assert iou.shape == (2, 3)
    assert iou[0, 0] == pytest.approx(50 / 150)  # overlap 5x10, union 100 + 100 - 50
    assert iou[0, 1] == pytest.approx(1.0)
    assert iou[0, 2] == 0.0 and iou[1].sum() == 0.0


def test_homography_jacobian_matches_finite_differences():
    H = np.array([[1.02, 0.03, 5.0], [-0.01, 0.98, -3.0], [1e-5, -2e-5, 1.0]])
    p = np.array([[320.0, 240.0], [10.0, 700.0]])
    J = boxes.homography_jacobian(H, p)
    eps = 1e-4
    for k in range(2):
        d = np.zeros(2)
        d[k] = eps
        num = (boxes.warp_points(H, p + d) - boxes.warp_points(H, p - d)) / (2 * eps)
        np.testing.assert_allclose(J[:, :, k], num, rtol=1e-6, atol=1e-8)
