"""Camera motion from the images alone (``--cmc image``): corners + pyramidal LK + RANSAC.

Per frame, at a reduced resolution ``s`` (``scale``, default 0.25; grey conversion after the
first 2×2 halving, see ``_reduce``):

1. points in the previous frame: that frame's RANSAC inliers, tracked on, while at least
   ``redetect_ratio × max_corners`` of them are left; else corners ``cv2.goodFeaturesToTrack``
   (Shi–Tomasi), at most ``max_corners``, spaced ``min_distance`` px apart;
2. track them into the current frame with pyramidal Lucas–Kanade (``cv2.calcOpticalFlowPyrLK``);
   keep points whose status is 1, optionally with a forward–backward check (``fb_max_px``);
3. scale the matches back to full resolution (``x = x_s / s``) and, when a camera with lens
   distortion is given, undistort them (the tracker works in undistorted pixels, DESIGN.md §2);
4. fit ``H`` with RANSAC (``cv2.findHomography``, threshold ``ransac_px`` full-resolution pixels).

Accepted when ≥ ``min_inliers`` inliers and an inlier ratio ≥ ``min_inlier_ratio``; otherwise
``None`` (the caller then uses no compensation). Moving objects are the outliers RANSAC removes;
the estimate assumes the background dominates the image.

A frame costs two halvings, one LK pass, one RANSAC and now and then a corner detection: a few
ms at 1280×720 on one thread, about a sixth of the previous 0.5-scale, 300-corner, every-frame
detection settings (bench/bench_cmc.py --image-only, bench/RESULTS_core.md). ``push(frame)`` stores a frame without
estimating (used by the ``auto`` source while telemetry is fresh) so that the first fallback
frame already has a predecessor.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["ImageMotionConfig", "ImageMotionEstimator", "ImageMotionResult"]


@dataclass(frozen=True)
class ImageMotionConfig:
    """Image CMC settings.

    scale             float  processing resolution relative to the frame (0.25: 1280×720 → 320×180; LK
                             is sub-pixel, so ≈ 0.1 processing px is ≈ 0.4 full-resolution px)
    max_corners       int    corners per frame (more: steadier H, slower)
    quality_level     float  Shi–Tomasi quality relative to the best corner
    min_distance      float  px at the processing scale between corners
    block_size        int    corner detector window
    lk_win            int    LK window (px at processing scale); must cover the inter-frame motion / 2^levels
    lk_levels         int    pyramid levels above the base
    fb_max_px         float  forward–backward error limit (processing px); 0 disables the check (faster)
    ransac_px         float  RANSAC reprojection threshold in full-resolution pixels
    min_inliers       int    fewer inliers → None
    min_inlier_ratio  float  inliers / tracked below this → None
    redetect_ratio    float  the RANSAC inliers of this frame are the next frame's points (tracked on,
                             not detected again) while at least redetect_ratio × max_corners remain;
                             below that, corners are detected afresh. 0 detects every frame (slower:
                             Shi–Tomasi is the largest cost); higher values re-detect more often,
                             which keeps the points spread as the view moves
    """

    scale: float = 0.25
    max_corners: int = 100
    quality_level: float = 0.01
    min_distance: float = 5.0
    block_size: int = 3
    lk_win: int = 9
    lk_levels: int = 3
    fb_max_px: float = 0.0
    ransac_px: float = 3.0
    min_inliers: int = 20
    min_inlier_ratio: float = 0.25
    redetect_ratio: float = 0.5

    def __post_init__(self) -> None:
        if not 0 < self.scale <= 1:
            raise ValueError(f"ImageMotionConfig.scale must be in (0, 1], got {self.scale!r}")
        for name in ("max_corners", "block_size", "lk_win", "min_inliers"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"ImageMotionConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        if self.lk_levels < 0:
            raise ValueError(f"ImageMotionConfig.lk_levels must be >= 0, got {self.lk_levels!r}")
        for name in ("quality_level", "min_inlier_ratio"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"ImageMotionConfig.{name} must be in (0, 1], got {getattr(self, name)!r}")
        if not 0 <= self.redetect_ratio <= 1:
            raise ValueError(f"ImageMotionConfig.redetect_ratio must be in [0, 1], got {self.redetect_ratio!r}")
        for name in ("min_distance", "fb_max_px", "ransac_px"):
            if getattr(self, name) < 0:
                raise ValueError(f"ImageMotionConfig.{name} must be >= 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class ImageMotionResult:
    """Quality of the last estimate.

    H          (3, 3) | None  previous → current full-resolution pixels
    corners    int            corners detected in the previous frame
    tracked    int            corners LK tracked
    inliers    int            RANSAC inliers
    rms_px     float          RMS reprojection error of the inliers, full-resolution px (nan if none)
    reason     str            'ok' or why H is None
    """

    H: np.ndarray | None
    corners: int = 0
    tracked: int = 0
    inliers: int = 0
    rms_px: float = float("nan")
    reason: str = "ok"

    @property
    def inlier_ratio(self) -> float:
        return self.inliers / self.tracked if self.tracked else 0.0


class ImageMotionEstimator:
    """``update(gray) -> H | None`` between consecutive frames (module docstring).

    Attributes
    ----------
    last : ImageMotionResult   quality of the last update
    counts : dict              'ok', 'rejected', 'bad_frame', 'first' counts
    """

    def __init__(self, config: ImageMotionConfig = ImageMotionConfig(), camera=None) -> None:
        """camera: optional CameraModel; with distortion, H is in undistorted pixels."""
        import cv2

        self._cv2 = cv2
        self.config = config
        self.camera = camera if (camera is not None and getattr(camera, "has_distortion", False)) else None
        self._prev_small: np.ndarray | None = None     # (h_s, w_s) uint8
        self._prev_raw: np.ndarray | None = None       # pushed, not yet reduced
        self._prev_shape: tuple | None = None
        self._prev_pts: np.ndarray | None = None       # (P, 1, 2) float32 corners of _prev_small
        self.last = ImageMotionResult(None, reason="first")
        self.counts = {"ok": 0, "rejected": 0, "bad_frame": 0, "first": 0}
        c = config
        self._lk = dict(
            winSize=(c.lk_win, c.lk_win),
            maxLevel=c.lk_levels,
            criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03),
        )

    def reset(self) -> None:
        self._prev_small = self._prev_raw = self._prev_pts = None
        self._prev_shape = None

    # -- frames ---------------------------------------------------------------------------------------
    def _check(self, frame) -> np.ndarray | None:
        """A uint8 frame, grey (H, W) or colour (H, W, 3|4) BGR(A), or None (logged) when the frame is
        empty/corrupt. Colour is converted to grey in _reduce, after the first halving (cheaper)."""
        if frame is None:
            return self._bad("no frame (None)")
        f = np.asarray(frame)
        if f.size == 0 or f.ndim not in (2, 3) or min(f.shape[:2]) < 8:
            return self._bad(f"empty or malformed frame, shape {f.shape}")
        if f.ndim == 3:
            if f.shape[2] == 1:
                f = f[:, :, 0]
            elif f.shape[2] not in (3, 4):
                return self._bad(f"frame has {f.shape[2]} channels (expected 1, 3 or 4)")
        if f.dtype != np.uint8:
            if not np.all(np.isfinite(f)):
                return self._bad("frame has NaN/inf pixels")
            f = np.clip(f, 0, 255).astype(np.uint8)
        return f

    def _bad(self, why: str) -> None:
        self.counts["bad_frame"] += 1
        n = self.counts["bad_frame"]
        if n == 1 or n % 100 == 0:
            log.warning("image CMC: %s; no estimate for this frame and the next (bad frames: %d)", why, n)
        self.reset()
        self.last = ImageMotionResult(None, reason="bad_frame")
        return None

    def _reduce(self, frame: np.ndarray) -> np.ndarray:
        """Grey frame at the processing scale: halvings by a 2×2 mean (INTER_LINEAR at exactly half
        size averages each 2×2 block: a box filter, so no aliasing, at a fraction of INTER_AREA's
        cost) while the target is at most half the current size, then one INTER_AREA resize for the
        rest; a colour frame turns grey after the first halving (a quarter of the pixels)."""
        cv2 = self._cv2
        h, w = frame.shape[:2]
        size = (max(8, int(round(w * self.config.scale))), max(8, int(round(h * self.config.scale))))
        f = frame
        while f.shape[1] >= 2 * size[0] and f.shape[0] >= 2 * size[1]:
            f = cv2.resize(f, (f.shape[1] // 2, f.shape[0] // 2), interpolation=cv2.INTER_LINEAR)
            if f.ndim == 3:
                f = cv2.cvtColor(f, cv2.COLOR_BGR2GRAY if f.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
        if f.ndim == 3:
            f = cv2.cvtColor(f, cv2.COLOR_BGR2GRAY if f.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
        if (f.shape[1], f.shape[0]) != size:
            f = cv2.resize(f, size, interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(f)

    def _corners(self, small: np.ndarray) -> np.ndarray | None:
        c = self.config
        return self._cv2.goodFeaturesToTrack(
            small, maxCorners=c.max_corners, qualityLevel=c.quality_level, minDistance=c.min_distance, blockSize=c.block_size
        )

    def push(self, gray_frame) -> None:
        """Remember a frame as the predecessor without estimating (cheap: no resize, no corners)."""
        f = self._check(gray_frame)
        if f is None:
            return
        self._prev_raw, self._prev_small, self._prev_pts, self._prev_shape = f, None, None, f.shape[:2]

    # -- estimate -------------------------------------------------------------------------------------
    def update(self, gray_frame) -> np.ndarray | None:
        """H (3, 3) mapping the previous frame's pixels to this frame's, or None (see ``last.reason``)."""
        cv2 = self._cv2
        c = self.config
        f = self._check(gray_frame)
        if f is None:
            return None
        if self._prev_shape is not None and self._prev_shape != f.shape[:2]:
            log.warning("image CMC: frame size changed %s -> %s; restarting", self._prev_shape, f.shape)
            self.reset()
        small = self._reduce(f)
        if self._prev_small is None and self._prev_raw is not None:
            self._prev_small = self._reduce(self._prev_raw)
        prev_small, prev_pts = self._prev_small, self._prev_pts
        if prev_small is not None and prev_pts is None:
            prev_pts = self._corners(prev_small)
        # this frame becomes the predecessor; its points are detected once it is the predecessor
        # (below), or are this frame's inliers carried on (redetect_ratio)
        self._prev_small, self._prev_raw, self._prev_shape = small, None, f.shape[:2]
        self._prev_pts = None
        if prev_small is None:
            self.counts["first"] += 1
            self.last = ImageMotionResult(None, reason="first")
            return None
        n_corners = 0 if prev_pts is None else len(prev_pts)
        if n_corners < c.min_inliers:
            return self._reject(n_corners, 0, 0, f"only {n_corners} corners (textureless frame?)")
        nxt, st, _err = cv2.calcOpticalFlowPyrLK(prev_small, small, prev_pts, None, **self._lk)
        ok = st.reshape(-1) == 1
        if c.fb_max_px > 0 and np.any(ok):
            back, st2, _ = cv2.calcOpticalFlowPyrLK(small, prev_small, nxt, None, **self._lk)
            fb = np.linalg.norm((back - prev_pts).reshape(-1, 2), axis=1)
            ok &= (st2.reshape(-1) == 1) & (fb < c.fb_max_px)
        p0 = prev_pts.reshape(-1, 2)[ok]
        p1 = nxt.reshape(-1, 2)[ok]
        n_tracked = len(p0)
        if n_tracked < c.min_inliers:
            return self._reject(n_corners, n_tracked, 0, f"only {n_tracked} corners tracked")
        s = c.scale
        p0 = p0.astype(np.float64) / s                                # (P, 2) full-resolution px
        p1 = p1.astype(np.float64) / s
        if self.camera is not None:
            p0 = self.camera.undistort_pixels(p0)
            p1 = self.camera.undistort_pixels(p1)
        H, mask = cv2.findHomography(p0, p1, cv2.RANSAC, c.ransac_px)
        if H is None or not np.all(np.isfinite(H)) or abs(H[2, 2]) < 1e-12:
            return self._reject(n_corners, n_tracked, 0, "RANSAC found no homography")
        inl = mask.reshape(-1).astype(bool)
        n_in = int(inl.sum())
        if n_in < c.min_inliers or n_in / n_tracked < c.min_inlier_ratio:
            return self._reject(n_corners, n_tracked, n_in, f"{n_in}/{n_tracked} inliers")
        H = H / H[2, 2]
        if n_in >= c.redetect_ratio * c.max_corners and c.redetect_ratio > 0:
            self._prev_pts = nxt.reshape(-1, 1, 2)[ok][inl]          # tracked on into the next frame
        q = np.concatenate([p0[inl], np.ones((n_in, 1))], axis=1) @ H.T
        res = q[:, :2] / q[:, 2:3] - p1[inl]                          # (n_in, 2) px
        rms = float(np.sqrt(np.mean(np.sum(res * res, axis=1))))
        self.counts["ok"] += 1
        self.last = ImageMotionResult(H, n_corners, n_tracked, n_in, rms, "ok")
        return H

    def _reject(self, corners, tracked, inliers, why: str) -> None:
        self.counts["rejected"] += 1
        n = self.counts["rejected"]
        if n == 1 or n % 100 == 0:
            log.info("image CMC: no estimate (%s) (rejected: %d)", why, n)
        self.last = ImageMotionResult(None, corners, tracked, inliers, float("nan"), why)
        return None
