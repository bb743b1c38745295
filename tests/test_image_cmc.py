"""dmtrack.geometry.image_cmc: known warps of a textured synthetic scene are recovered."""
from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

from dmtrack.geometry.homography import apply_homography
from dmtrack.geometry.image_cmc import ImageMotionConfig, ImageMotionEstimator

W, H_ = 1280, 720
CORNERS = np.array([[0, 0], [W - 1, 0], [W - 1, H_ - 1], [0, H_ - 1]], dtype=np.float64)


def texture(seed=0, w=W, h=H_):
    rng = np.random.default_rng(seed)
    img = cv2.resize(rng.uniform(0, 255, (h // 8, w // 8)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 1.5)
    return np.clip(0.6 * img + 0.4 * fine, 0, 255).astype(np.uint8)


def warp(img, H):
    return cv2.warpPerspective(img, H, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def known_H(angle_deg=1.5, tx=12.0, ty=-7.0, s=1.01, px=2e-6):
    a = np.radians(angle_deg)
    c, si = np.cos(a) * s, np.sin(a) * s
    T = np.array([[1, 0, -W / 2], [0, 1, -H_ / 2], [0, 0, 1.0]])
    M = np.array([[c, -si, tx], [si, c, ty], [px, 0, 1.0]])
    return np.linalg.inv(T) @ M @ T


def corner_error(Hest, Htrue):
    return np.linalg.norm(apply_homography(Hest, CORNERS) - apply_homography(Htrue, CORNERS), axis=1).max()


def test_recovers_known_homography_to_subpixel():
    est = ImageMotionEstimator()
    f0 = texture()
    Ht = known_H()
    f1 = warp(f0, Ht)
    assert est.update(f0) is None and est.last.reason == "first"
    H = est.update(f1)
    assert H is not None
    assert corner_error(H, Ht) < 1.0
    assert est.last.inliers >= 50 and est.last.inlier_ratio > 0.5 and est.last.rms_px < 1.0


def test_moving_object_is_an_outlier():
    est = ImageMotionEstimator()
    f0 = texture(1)
    Ht = known_H(0.5, 5, 3)
    f1 = warp(f0, Ht)
    patch = texture(9, 240, 200)
    f0 = f0.copy()
    f0[200:400, 300:540] = patch
    f1[230:430, 400:640] = patch   # the object moved 100 px right, 30 down: not the camera
    est.update(f0)
    H = est.update(f1)
    assert H is not None and corner_error(H, Ht) < 1.0


def test_push_then_update_uses_the_pushed_frame_and_color_input():
    est = ImageMotionEstimator()
    f0 = texture(2)
    Ht = known_H(-1.0, -10, 4)
    est.push(cv2.cvtColor(f0, cv2.COLOR_GRAY2BGR))
    H = est.update(cv2.cvtColor(warp(f0, Ht), cv2.COLOR_GRAY2BGR))
    assert H is not None and corner_error(H, Ht) < 1.0


@pytest.mark.parametrize("bad", [None, np.zeros((0, 0), np.uint8), np.zeros((720,), np.uint8), np.full((720, 1280), np.nan)])
def test_corrupt_or_empty_frame_returns_none_and_logs(bad, caplog):
    est = ImageMotionEstimator()
    est.update(texture(3))
    with caplog.at_level(logging.WARNING, logger="dmtrack.geometry.image_cmc"):
        assert est.update(bad) is None
    assert est.last.reason == "bad_frame" and est.counts["bad_frame"] == 1
    assert "image CMC" in caplog.text
    # it keeps working: the next two good frames give an estimate again
    f = texture(4)
    assert est.update(f) is None
    assert est.update(warp(f, known_H())) is not None


def test_textureless_frame_and_size_change_give_none():
    est = ImageMotionEstimator()
    flat = np.full((H_, W), 128, np.uint8)
    est.update(flat)
    assert est.update(flat) is None and "corners" in est.last.reason
    est.update(texture(5))
    assert est.update(texture(5, 640, 480)) is None  # size changed: restart


def test_config_validation():
    with pytest.raises(ValueError, match="scale"):
        ImageMotionConfig(scale=0)
    with pytest.raises(ValueError, match="min_inliers"):
        ImageMotionConfig(min_inliers=0)


def test_distorted_camera_gives_h_in_undistorted_pixels():
    from dmtrack.geometry.camera import CameraModel

    cam = CameraModel(fx=900.0, fy=900.0, cx=640.0, cy=360.0, width=W, height=H_, dist=(-0.2, 0.05, 0.0, 0.0, 0.0))
    # a scene seen through the lens: undistorted image u0 warped by Ht in undistorted pixels, then distorted
    f_und = texture(6)
    Ht = known_H(1.0, 8.0, -5.0, 1.0, 0.0)
    ys, xs = np.mgrid[0:H_, 0:W].astype(np.float64)
    und = cam.undistort_pixels(np.column_stack([xs.ravel(), ys.ravel()])).astype(np.float32)
    mapx, mapy = und[:, 0].reshape(H_, W), und[:, 1].reshape(H_, W)
    f0 = cv2.remap(f_und, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    f1 = cv2.remap(warp(f_und, Ht), mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    est = ImageMotionEstimator(camera=cam)
    est.update(f0)
    H = est.update(f1)
    inner = np.array([[200, 150], [1080, 150], [1080, 570], [200, 570]], float)
    err = np.linalg.norm(apply_homography(H, inner) - apply_homography(Ht, inner), axis=1).max()
    assert err < 1.0, err
    plain = ImageMotionEstimator()
    plain.update(f0)
    Hp = plain.update(f1)
    assert Hp is None or np.linalg.norm(apply_homography(Hp, inner) - apply_homography(Ht, inner), axis=1).max() > err


def test_inliers_are_carried_on_and_a_sequence_stays_accurate():
    """redetect_ratio: the inliers of frame k are frame k+1's points (no corner detection), and over a
    10-frame sequence of known warps every estimate stays within 1 px at the corners. With
    redetect_ratio 0 nothing is carried (corners are detected afresh each frame)."""
    base = texture(4)
    for ratio, carried in ((0.5, True), (0.0, False)):
        est = ImageMotionEstimator(ImageMotionConfig(redetect_ratio=ratio))
        cur, frames, truths = np.eye(3), [base], []
        for k in range(10):
            Hk = known_H(0.4 * (-1) ** k, 6.0, -3.0, 1.0, 0.0)
            cur = Hk @ cur
            frames.append(warp(base, cur))
            truths.append(Hk)
        est.update(frames[0])
        for f, Ht in zip(frames[1:], truths):
            H = est.update(f)
            assert H is not None and corner_error(H, Ht) < 1.0
            assert (est._prev_pts is not None) == carried
            if carried:
                assert len(est._prev_pts) == est.last.inliers


def test_colour_is_reduced_like_grey():
    """A BGR frame gives (within rounding) the grey frame's reduced image: grey conversion after the
    first 2x2 halving commutes with the halving up to uint8 rounding."""
    est = ImageMotionEstimator()
    g = texture(5)
    bgr = np.dstack([g, np.roll(g, 3, axis=1), np.roll(g, 5, axis=0)])
    ref = cv2.resize(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), (320, 180), interpolation=cv2.INTER_AREA)
    out = est._reduce(bgr)
    assert out.shape == (180, 320) and np.abs(out.astype(int) - ref.astype(int)).max() <= 2
