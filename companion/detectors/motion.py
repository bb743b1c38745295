"""Weight-free motion detector: camera-motion-compensated frame differencing.

Per frame t (work scale s, e.g. 1/2; ``H`` = camera_motion, previous → current pixels):

1. ``I_t``  = blur(resize(gray_t, s))  — with a distorted camera, an undistorting remap instead
   of the resize, so everything below (and the boxes) is in undistorted pixels;
2. ``W1``   = warp(I_t-1, S H S⁻¹) (S = diag(s, s, 1)), ``D = |I_t - W1|``;
   three-frame mode: ``W2`` = warp(I_t-2 already warped into t-1, S H S⁻¹),
   ``D = min(|I_t - W1|, |I_t - W2|)`` — the old positions ("ghosts") differ only from one of the
   two, the object's current position from both;
3. pixels outside the warped image (and ``border_margin`` around it) are zeroed;
4. threshold ``τ = max(min_threshold, k_mad · 1.4826 · median(D))`` (robust noise sigma);
5. opening (speckle) then closing (join fragments), connected components with stats;
6. per blob: area filter (``min_area`` … ``max_area_frac`` of the image), box scaled back to
   full resolution (less the blur radius, by which the blur widened it), score ``(1 - exp(-c / score_contrast)) (1 - exp(-A / score_area))`` with
   ``c`` = mean D in the blob / τ and ``A`` the full-resolution area.

The first frame (two frames in three-frame mode) gives no detections, as does the frame after a
reset: a change of resolution, a corrupt frame or an invalid homography resets the history
(counted in ``stats``). Without ``camera_motion`` the previous frame is used unwarped, so a
moving camera shows its whole textured background as motion.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from companion.detectors.base import Detector, FrameLike, register_detector
from companion.detectors.config import DetectorConfig, MotionConfig
from companion.sources.base import Frame
from dmtrack.geometry.camera import CameraModel
from dmtrack.types import Detections

log = logging.getLogger(__name__)

__all__ = ["MotionDetector", "MotionStats"]


@dataclass
class MotionStats:
    """frames seen; resets (history dropped: new resolution, bad frame, bad homography);
    bad_frames (not a uint8 image); bad_motion (camera_motion not a finite invertible 3x3)."""

    frames: int = 0
    resets: int = 0
    bad_frames: int = 0
    bad_motion: int = 0


class MotionDetector(Detector):
    """Compensated frame difference → connected components (module docstring).

    config   MotionConfig
    camera   optional CameraModel; with lens distortion the detector undistorts (at work scale)
             and reports boxes in undistorted pixels (``pixels == "undistorted"``); camera_motion
             must then be in undistorted pixels too (as telemetry homographies are)
    threshold  the last frame's threshold τ (grey levels), for diagnostics
    """

    name = "motion"

    def __init__(self, config: MotionConfig | None = None, camera: CameraModel | None = None) -> None:
        self.config = config or MotionConfig()
        self.camera = camera if camera is not None and camera.has_distortion else None
        self.pixels = "undistorted" if self.camera is not None else "image"
        self.class_names = {self.config.class_id: "moving"}
        self.stats = MotionStats()
        self.threshold = float("nan")
        c = self.config
        self._open_k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (c.morph_open,) * 2) if c.morph_open > 1 else None
        self._close_k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (c.morph_close,) * 2) if c.morph_close > 1 else None
        self._shape: tuple[int, int] | None = None
        self.reset()

    # -- state ------------------------------------------------------------------------------------
    def reset(self) -> None:
        self._prev1 = None        # (hs, ws) uint8, I_t-1
        self._valid1 = None       # (hs, ws) uint8 0/255, valid pixels of I_t-1
        self._prev2 = None        # I_t-2 warped into t-1
        self._valid2 = None

    def _hard_reset(self, why: str) -> None:
        if self._prev1 is not None:
            self.stats.resets += 1
            log.info("motion detector: history reset (%s)", why)
        self.reset()

    def _setup(self, h: int, w: int) -> None:
        """Work size, scale matrices and (with distortion) the undistortion maps for (h, w) frames."""
        s = self.config.scale
        self._shape = (h, w)
        self._ws, self._hs = max(8, int(round(w * s))), max(8, int(round(h * s)))
        sx, sy = self._ws / w, self._hs / h
        self._S = np.diag([sx, sy, 1.0])
        self._Sinv = np.diag([1.0 / sx, 1.0 / sy, 1.0])
        self._maps = None
        full_valid = np.full((self._hs, self._ws), 255, np.uint8)
        if self.camera is not None:
            cam = self.camera
            if (cam.width, cam.height) != (w, h):
                log.warning("motion detector: frames are %dx%d but camera.yaml says %dx%d; intrinsics "
                            "scaled to the frame", w, h, cam.width, cam.height)
            kx, ky = w / cam.width, h / cam.height
            K = np.diag([kx, ky, 1.0]) @ cam.K
            Ks = self._S @ K
            self._maps = cv2.initUndistortRectifyMap(K, np.asarray(cam.dist, np.float64), None, Ks,
                                                     (self._ws, self._hs), cv2.CV_16SC2)
            ones = np.full((h, w), 255, np.uint8)
            full_valid = cv2.remap(ones, *self._maps, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        b = int(round(self.config.border_margin * min(sx, sy)))
        self._margin = b
        if b > 0:
            full_valid[:b] = 0
            full_valid[-b:] = 0
            full_valid[:, :b] = 0
            full_valid[:, -b:] = 0
        self._erode_k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * b + 1,) * 2) if b > 0 else None
        if self._maps is not None and self._erode_k is not None:
            full_valid = cv2.erode(full_valid, self._erode_k)  # margin along the undistorted image's edge
        self._valid_cur = full_valid                             # (hs, ws) 0/255
        self._blur = self.config.blur_ksize

    # -- per frame --------------------------------------------------------------------------------
    def _gray(self, frame: FrameLike) -> np.ndarray | None:
        img = frame.image if isinstance(frame, Frame) else frame
        if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.size == 0 or img.ndim not in (2, 3):
            return None
        if img.ndim == 2:
            return img
        if img.shape[2] == 3:
            return frame.gray if isinstance(frame, Frame) else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        if img.shape[2] == 4:
            return cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
        if img.shape[2] == 1:
            return img[:, :, 0]
        return None

    def _small(self, gray: np.ndarray) -> np.ndarray:
        if self._maps is not None:
            small = cv2.remap(gray, *self._maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        elif (self._ws, self._hs) != (gray.shape[1], gray.shape[0]):
            small = cv2.resize(gray, (self._ws, self._hs), interpolation=cv2.INTER_AREA)
        else:
            small = gray
        if self._blur > 1:
            small = cv2.GaussianBlur(small, (self._blur, self._blur), 0)
        return small

    def _small_homography(self, camera_motion) -> np.ndarray | None | bool:
        """S H S⁻¹ (3, 3), None for identity, False when H is unusable."""
        if camera_motion is None:
            return None
        H = np.asarray(camera_motion, dtype=np.float64)
        if H.shape != (3, 3) or not np.all(np.isfinite(H)) or abs(H[2, 2]) < 1e-12:
            return False
        H = H / H[2, 2]
        if abs(np.linalg.det(H)) < 1e-9:
            return False
        if np.allclose(H, np.eye(3), atol=1e-9):
            return None
        return self._S @ H @ self._Sinv

    def _warp(self, img: np.ndarray, Hs: np.ndarray | None, nearest: bool = False) -> np.ndarray:
        if Hs is None:
            return img
        flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        return cv2.warpPerspective(img, Hs, (self._ws, self._hs), flags=flags, borderMode=cv2.BORDER_CONSTANT,
                                   borderValue=0)

    def detect(self, frame: FrameLike, camera_motion: np.ndarray | None = None) -> Detections:
        """Moving blobs in this frame (see the module docstring); xyxy in full-resolution pixels."""
        self.stats.frames += 1
        gray = self._gray(frame)
        if gray is None:
            self.stats.bad_frames += 1
            self._hard_reset("corrupt frame")
            return Detections.empty()
        h, w = gray.shape
        if self._shape != (h, w):
            if self._shape is not None:
                self._hard_reset(f"resolution {self._shape[1]}x{self._shape[0]} -> {w}x{h}")
            self._setup(h, w)
        Hs = self._small_homography(camera_motion)
        cur = self._small(gray)
        if Hs is False:
            self.stats.bad_motion += 1
            self._hard_reset("invalid camera_motion")
        if Hs is False or self._prev1 is None:
            self._push(cur, None, None)
            return Detections.empty()
        w1 = self._warp(self._prev1, Hs)
        m1 = self._warp(self._valid1, Hs, nearest=True)
        diff = cv2.absdiff(cur, w1)
        if self.config.frames == 3:
            if self._prev2 is None:
                self._push(cur, w1, m1)
                return Detections.empty()
            w2 = self._warp(self._prev2, Hs)
            m2 = self._warp(self._valid2, Hs, nearest=True)
            diff = cv2.min(diff, cv2.absdiff(cur, w2))
            mask = cv2.bitwise_and(cv2.bitwise_and(m1, m2), self._valid_cur)
        else:
            mask = cv2.bitwise_and(m1, self._valid_cur)
        self._push(cur, w1, m1)
        if Hs is not None and self._erode_k is not None:
            mask = cv2.erode(mask, self._erode_k)  # margin along the warped-in edges
        diff = cv2.bitwise_and(diff, mask)
        return self._blobs(diff, mask)

    def _push(self, cur: np.ndarray, w1: np.ndarray | None, m1: np.ndarray | None) -> None:
        """Shift the history: I_t-1 warped into t becomes the next frame's 'I_t-2 in t-1'."""
        self._prev2, self._valid2 = w1, m1
        self._prev1, self._valid1 = cur, self._valid_cur

    def _blobs(self, diff: np.ndarray, mask: np.ndarray) -> Detections:
        c = self.config
        sub_d, sub_m = diff[::4, ::4], mask[::4, ::4]
        vals = sub_d[sub_m > 0]
        if vals.size == 0:
            return Detections.empty()
        med = float(np.median(vals))
        tau = max(c.min_threshold, c.k_mad * 1.4826 * med)
        self.threshold = tau
        _, binary = cv2.threshold(diff, tau, 255, cv2.THRESH_BINARY)
        if self._open_k is not None:
            binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, self._open_k)
        if self._close_k is not None:
            binary = cv2.morphologyEx(binary, cv2.MORPH_CLOSE, self._close_k)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
        if n <= 1:
            return Detections.empty()
        sx, sy = self._S[0, 0], self._S[1, 1]
        area = stats[1:, cv2.CC_STAT_AREA].astype(np.float64) / (sx * sy)     # (n-1,) full-res px²
        keep = (area >= c.min_area) & (area <= c.max_area_frac * self._shape[0] * self._shape[1])
        if not keep.any():
            return Detections.empty()
        sums = np.bincount(labels.ravel(), weights=diff.ravel(), minlength=n)[1:]  # (n-1,)
        mean = sums / stats[1:, cv2.CC_STAT_AREA]
        contrast = mean / tau
        score = (1.0 - np.exp(-contrast / c.score_contrast)) * (1.0 - np.exp(-area / c.score_area))
        keep &= score >= c.min_score
        idx = np.flatnonzero(keep)
        if idx.size == 0:
            return Detections.empty()
        idx = idx[np.argsort(-score[idx], kind="stable")][: c.max_detections]
        st = stats[1:][idx].astype(np.float64)                                  # (M, 5) x, y, w, h, area
        # the blur spreads a blob by about its radius on each side: take it back (keeping >= 1 px)
        r = np.minimum(self._blur // 2, (np.minimum(st[:, 2], st[:, 3]) - 1) / 2)[:, None]  # (M, 1)
        x1, y1 = st[:, :1] + r, st[:, 1:2] + r
        x2, y2 = st[:, :1] + st[:, 2:3] - r, st[:, 1:2] + st[:, 3:4] - r
        xyxy = np.concatenate([x1 / sx, y1 / sy, x2 / sx, y2 / sy], axis=1)    # (M, 4) full-res
        return Detections(xyxy, score[idx], np.full(len(idx), c.class_id, np.int64))


def _factory(arg: str | None, config: DetectorConfig, camera: CameraModel | None) -> MotionDetector:
    return MotionDetector(config.motion, camera=camera)


register_detector("motion", _factory, needs_arg=False, usage="motion")
