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

**With a prior** (``update(frame, prior=H_p)``, the telemetry homography of the ``auto`` source,
dmtrack.geometry.cmc): the prior steers the search and gates the matches —

a. LK starts at the prior's prediction ``x̂₁ = H_p x₀`` of every corner
   (``cv2.OPTFLOW_USE_INITIAL_FLOW``) and, as the remaining motion is only the prior's error,
   searches ``prior_lk_levels`` pyramid levels instead of ``lk_levels`` (cheaper, and large
   rotations no longer exceed the pyramid's reach);
b. a match farther than ``prior_gate_px`` (full-resolution px) from ``x̂₁`` is an outlier before
   any fit (movers, repeated texture, LK slipping on blur);
c. the fit is RANSAC ``H`` with ≥ ``min_inliers`` gated matches, else a RANSAC similarity
   (``cv2.estimateAffinePartial2D``: rotation, scale, shift; 4 dof, stable with few points) with ≥
   ``min_fit_points``;
d. quality: inliers, inlier ratio (over the LK-tracked points, so a mover filling the view that the
   gate removes lowers it), RMS residual, and ``agreement_px``, the RMS distance between ``H`` and
   ``H_p`` over a 3×3 grid of the frame, and ``prior_support``, the tracked matches ``H_p`` itself
   puts within ``ransac_px``. The caller's fusion rule reads these.
e. ``refit_unguided()`` fits the same frame pair again with the prior out of the search (full
   pyramid, no gate; the prior only measured): where the prior is wrong by more than the gate —
   camera motion telemetry does not see — the guided fit fails while this one explains the
   matches, and ``inliers`` against ``prior_support`` says which of the two the images support.

Where the scene is not a plane (oblique views, buildings, trees) one homography is exact only for
the points of one plane (or for a pure rotation); elsewhere the residual is parallax,
``≈ f · |t_⊥| · |1/Z − 1/Z_plane|`` px for a camera shift ``t_⊥`` between frames (a few px at
30 fps for a drone 50 m up at 10 m/s over 20 m buildings). RANSAC keeps the dominant plane (the
ground, which carries most corners) and ``ransac_px`` (3 px) absorbs the parallax below it; the
prior gate (b) is wide enough (24 px) not to remove it. The telemetry prior is the
ground-plane-induced homography (height above ground, dmtrack.geometry.homography), so prior and
fit describe the same plane and ``agreement_px`` compares like with like; what parallax remains
reaches the tracker as measurement noise, which its association gate covers.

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

from dmtrack.geometry.homography import apply_homography

log = logging.getLogger(__name__)

__all__ = ["ImageMotionConfig", "ImageMotionEstimator", "ImageMotionResult", "grid_distance", "grid_points"]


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
    prior_gate_px     float  with a prior: matches farther than this from the prior's prediction (full-
                             resolution px) are outliers before the fit (module docstring, b); it must
                             exceed the prior's error (latency error × image speed, attitude bias)
    prior_lk_levels   int    pyramid levels above the base when LK starts at the prior's prediction
    min_fit_points    int    with a prior and fewer than min_inliers gated matches, a similarity is
                             fitted from at least this many (fewer → None)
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
    prior_gate_px: float = 24.0
    prior_lk_levels: int = 1
    min_fit_points: int = 8
    redetect_ratio: float = 0.5

    def __post_init__(self) -> None:
        if not 0 < self.scale <= 1:
            raise ValueError(f"ImageMotionConfig.scale must be in (0, 1], got {self.scale!r}")
        for name in ("max_corners", "block_size", "lk_win", "min_inliers", "min_fit_points"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"ImageMotionConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        for name in ("lk_levels", "prior_lk_levels"):
            if getattr(self, name) < 0:
                raise ValueError(f"ImageMotionConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("quality_level", "min_inlier_ratio"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"ImageMotionConfig.{name} must be in (0, 1], got {getattr(self, name)!r}")
        if not 0 <= self.redetect_ratio <= 1:
            raise ValueError(f"ImageMotionConfig.redetect_ratio must be in [0, 1], got {self.redetect_ratio!r}")
        if self.prior_gate_px <= 0:
            raise ValueError(f"ImageMotionConfig.prior_gate_px must be > 0, got {self.prior_gate_px!r}")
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
    model      str            'homography' | 'similarity' (few matches, with a prior) | '' (no fit)
    agreement_px float        RMS distance of H from the prior over a 3×3 grid of the frame, full-
                              resolution px (nan without a prior or without H)
    prior      bool           whether a prior steered this estimate
    prior_support int         tracked matches the prior (when one was given) puts within ransac_px of
                              where LK found them: how well telemetry explains this frame pair, on the
                              same terms as ``inliers`` measures the fit (−1: no prior given)
    """

    H: np.ndarray | None
    corners: int = 0
    tracked: int = 0
    inliers: int = 0
    rms_px: float = float("nan")
    reason: str = "ok"
    model: str = ""
    agreement_px: float = float("nan")
    prior: bool = False
    prior_support: int = -1

    @property
    def inlier_ratio(self) -> float:
        return self.inliers / self.tracked if self.tracked else 0.0


def grid_points(shape: tuple) -> np.ndarray:
    """(9, 2) px: a 3×3 grid at 10/50/90 % of a frame of ``shape`` (h, w, ...), where homographies
    are compared and blended."""
    h, w = shape[:2]
    gx, gy = np.meshgrid(np.array([0.1, 0.5, 0.9]) * w, np.array([0.1, 0.5, 0.9]) * h)
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def grid_distance(H_a: np.ndarray, H_b: np.ndarray, shape: tuple) -> float:
    """RMS distance (px) between where two homographies put the grid_points of a frame of ``shape``:
    how far apart they put the scene, in the units the tracker sees."""
    g = grid_points(shape)
    d = apply_homography(H_a, g) - apply_homography(H_b, g)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


class ImageMotionEstimator:
    """``update(gray) -> H | None`` between consecutive frames (module docstring).

    Attributes
    ----------
    last : ImageMotionResult   quality of the last update
    counts : dict              'ok', 'rejected', 'bad_frame', 'first' counts, per fit (a frame
                               fitted again by refit_unguided counts twice)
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
        self._pair: tuple | None = None                # the last update's inputs, for refit_unguided
        self.last = ImageMotionResult(None, reason="first")
        self.counts = {"ok": 0, "rejected": 0, "bad_frame": 0, "first": 0}
        c = config
        self._lk = dict(
            winSize=(c.lk_win, c.lk_win),
            maxLevel=c.lk_levels,
            criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03),
        )
        self._lk_prior = dict(self._lk, maxLevel=c.prior_lk_levels, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)

    def reset(self) -> None:
        self._prev_small = self._prev_raw = self._prev_pts = self._pair = None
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
    def _predict(self, prior: np.ndarray, pts_small: np.ndarray) -> np.ndarray:
        """The prior's prediction (P, 1, 2) float32, at the processing scale and in the image's own
        (distorted) pixels, of points (P, 1, 2) of the previous frame: LK's initial guesses."""
        s = self.config.scale
        p = pts_small.reshape(-1, 2).astype(np.float64) / s
        if self.camera is not None:
            p = self.camera.undistort_pixels(p)
        q = apply_homography(prior, p)
        if self.camera is not None:
            q = self.camera.distort_pixels(q)
        return (q * s).astype(np.float32).reshape(-1, 1, 2)

    def update(self, gray_frame, prior: np.ndarray | None = None) -> np.ndarray | None:
        """H (3, 3) mapping the previous frame's pixels to this frame's, or None (see ``last.reason``).

        prior: optional (3, 3) guess of H (undistorted full-resolution px, e.g. from telemetry):
        steers LK, gates the matches and allows a similarity fit from few of them (module docstring)."""
        if prior is not None and not np.all(np.isfinite(prior)):
            prior = None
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
            self._pair = None
            self.counts["first"] += 1
            self.last = ImageMotionResult(None, reason="first")
            return None
        self._pair = (prev_small, small, prev_pts, f.shape, prior)
        return self._fit(prev_small, small, prev_pts, f.shape, prior)

    def refit_unguided(self) -> np.ndarray | None:
        """The last ``update``'s frame pair fitted again without steering or gating by its prior
        (full pyramid, every tracked match enters RANSAC), the prior kept only to measure
        ``prior_support`` and ``agreement_px``: the fused source's second try when the guided fit is
        poor because the prior itself is wrong (camera motion the telemetry does not see, e.g. a
        soft mount's wobble, or a latency error at a fast rotation, beyond ``prior_gate_px``).
        Replaces ``last`` and the points carried into the next frame; None when there is no pair."""
        if self._pair is None:
            return None
        prev_small, small, prev_pts, shape, prior = self._pair
        return self._fit(prev_small, small, prev_pts, shape, prior, steer=False)

    def _fit(self, prev_small, small, prev_pts, shape, prior, steer: bool = True) -> np.ndarray | None:
        """One frame pair: LK, (gate), RANSAC, quality (module docstring, 2–4 and a–d). With
        ``steer`` False a prior is used for the quality figures only."""
        cv2 = self._cv2
        c = self.config
        self._prev_pts = None
        n_corners = 0 if prev_pts is None else len(prev_pts)
        guided = prior is not None and steer
        if n_corners < (c.min_fit_points if guided else c.min_inliers):
            return self._reject(n_corners, 0, 0, f"only {n_corners} corners (textureless frame?)")
        if guided:
            guess = self._predict(prior, prev_pts)
            nxt, st, _err = cv2.calcOpticalFlowPyrLK(prev_small, small, prev_pts, guess, **self._lk_prior)
        else:
            nxt, st, _err = cv2.calcOpticalFlowPyrLK(prev_small, small, prev_pts, None, **self._lk)
        ok = st.reshape(-1) == 1
        if c.fb_max_px > 0 and np.any(ok):
            back, st2, _ = cv2.calcOpticalFlowPyrLK(small, prev_small, nxt, None, **self._lk)
            fb = np.linalg.norm((back - prev_pts).reshape(-1, 2), axis=1)
            ok &= (st2.reshape(-1) == 1) & (fb < c.fb_max_px)
        p0 = prev_pts.reshape(-1, 2)[ok]
        p1 = nxt.reshape(-1, 2)[ok]
        n_tracked = len(p0)
        has_prior = guided
        need = c.min_fit_points if has_prior else c.min_inliers
        if n_tracked < need:
            return self._reject(n_corners, n_tracked, 0, f"only {n_tracked} corners tracked", has_prior)
        s = c.scale
        p0 = p0.astype(np.float64) / s                                # (P, 2) full-resolution px
        p1 = p1.astype(np.float64) / s
        if self.camera is not None:
            p0 = self.camera.undistort_pixels(p0)
            p1 = self.camera.undistort_pixels(p1)
        keep = np.ones(n_tracked, bool)                               # matches that enter the fit
        support = -1
        if prior is not None:
            err = np.linalg.norm(apply_homography(prior, p0) - p1, axis=1)
            support = int(np.sum(err <= c.ransac_px))
            if has_prior:
                keep = err <= c.prior_gate_px
        n_keep = int(keep.sum())
        model = "homography"
        if n_keep >= c.min_inliers:
            H, mask = cv2.findHomography(p0[keep], p1[keep], cv2.RANSAC, c.ransac_px)
        elif has_prior and n_keep >= c.min_fit_points:
            model = "similarity"
            A, mask = cv2.estimateAffinePartial2D(p0[keep], p1[keep], method=cv2.RANSAC,
                                                  ransacReprojThreshold=c.ransac_px)
            H = None if A is None else np.vstack([A, [0.0, 0.0, 1.0]])
        else:
            return self._reject(n_corners, n_tracked, 0, f"only {n_keep}/{n_tracked} matches agree with the prior",
                                has_prior)
        if H is None or not np.all(np.isfinite(H)) or abs(H[2, 2]) < 1e-12:
            return self._reject(n_corners, n_tracked, 0, f"RANSAC found no {model}", has_prior)
        inl = np.zeros(n_tracked, bool)
        inl[np.flatnonzero(keep)] = mask.reshape(-1).astype(bool)
        n_in = int(inl.sum())
        min_in = c.min_fit_points if model == "similarity" else c.min_inliers
        if n_in < min_in or n_in / n_tracked < c.min_inlier_ratio:
            return self._reject(n_corners, n_tracked, n_in, f"{n_in}/{n_tracked} inliers", has_prior)
        H = H / H[2, 2]
        if n_in >= c.redetect_ratio * c.max_corners and c.redetect_ratio > 0:
            self._prev_pts = nxt.reshape(-1, 1, 2)[ok][inl]          # tracked on into the next frame
        q = np.concatenate([p0[inl], np.ones((n_in, 1))], axis=1) @ H.T
        res = q[:, :2] / q[:, 2:3] - p1[inl]                          # (n_in, 2) px
        rms = float(np.sqrt(np.mean(np.sum(res * res, axis=1))))
        agree = grid_distance(H, prior, shape) if prior is not None else float("nan")
        self.counts["ok"] += 1
        self.last = ImageMotionResult(H, n_corners, n_tracked, n_in, rms, "ok", model, agree, has_prior, support)
        return H

    def _reject(self, corners, tracked, inliers, why: str, prior: bool = False) -> None:
        self.counts["rejected"] += 1
        n = self.counts["rejected"]
        if n == 1 or n % 100 == 0:
            log.info("image CMC: no estimate (%s) (rejected: %d)", why, n)
        self.last = ImageMotionResult(None, corners, tracked, inliers, float("nan"), why, prior=prior)
        return None
