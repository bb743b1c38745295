"""Weight-free motion detector: camera-motion-compensated frame differencing + a warped
running background.

Per frame t (work scale s, e.g. 1/2; ``H`` = camera_motion, previous → current pixels):

1. ``I_t``  = blur(resize(gray_t, s))  — with a distorted camera, an undistorting remap instead
   of the resize, so everything below (and the boxes) is in undistorted pixels;
2. residual alignment (``refine_iters``): a translation d fitted (robust Gauss-Newton at s/2)
   between ``I_t`` and the background (or ``I_t-1``) warped by ``S H S⁻¹``; ``H' = T(d) S H S⁻¹``
   (telemetry homographies are off by 1-7 px at 1280x720, which frame differencing shows along
   every high-contrast edge);
3. a ring buffer of the last 2k (k = ``gap``) work-scale frames, each with its homography to the
   current frame (chained: ``H_i→t = H' H_i→t-1``); ``D = min(|I_t - W(I_t-k)|, |I_t - W(I_t-2k)|)``
   (three-frame mode; ``|I_t - W(I_t-k)|`` in two-frame mode) keeps only the object's current
   position (no "ghost" at the old one); while the history fills up k is shorter;
4. pixels outside the warped images (and ``border_margin`` around them) are zeroed;
5. threshold ``τ = max(min_threshold, k_mad · 1.4826 · median(D))`` (robust noise sigma);
6. with ``background_rate`` α > 0: a background B (float, warped by H' every frame; pixels new to
   the view start from ``I_t``) gives ``|I_t - B|``, whose blobs are whole silhouettes even of
   flat-coloured objects that moved less than their length; a blob is kept only when it holds
   ``gate_px`` pixels of ``D > τ`` (it moves now: ghosts and parked objects do not), and B is
   updated ``B += α (I_t - B)`` everywhere but on the kept blobs (dilated by ``protect_px``);
   without background the blobs are those of D;
7. opening (speckle) then closing (join fragments), connected components with stats;
8. per blob: area filter (``min_area`` … ``max_area_frac`` of the image), box scaled back to
   full resolution (less the blur radius, by which the blur widened it), score ``(1 - exp(-c / score_contrast)) (1 - exp(-A / score_area))`` with
   ``c`` = mean difference in the blob / τ and ``A`` the full-resolution area.

9. size limits (with a ``pose`` holding height_agl and a camera model): the bottom edge of a
   blob's box, back-projected to the flat ground, must be ``min_width_m`` … ``max_width_m`` wide;
10. temporal persistence (``confirm_hits`` > 1; :mod:`companion.detectors.persistence`): a blob is
   reported only when its short internal track was seen in k of its last n frames and travels
   (``min_travel_px`` per frame once the camera motion is removed): residual motion explained by
   the camera motion — parallax of tall static objects against the ground-plane homography,
   misregistration along edges — flickers in place and is not confirmed; the box is the blob's
   centre with the short track's median size;
11. score: with ``score_weights`` the probability that the blob is a true detection,
   σ(w₀ + w·φ) over φ = (raw score, hits / n, log(1 + travel), size deviation, log10 area),
   fitted on tune recordings (bench/bench_motion_detector.py --calibrate; a tracker threshold on
   it is a threshold on precision); blobs below ``min_confirmed_score`` are not reported.

What it sees: objects that move on the ground. A parked car, a standing person, anything still
is background (stationary objects need a learned detector, ``onnx:``). The homography of the
ground plane (telemetry, image or fused) leaves tall static structures with residual parallax;
steps 10 (no travel) and 9 (no plausible footprint) are what keep it out of the reports.

The first frame (two frames in three-frame mode) gives no detections, as does the frame after a
reset: a change of resolution, a corrupt frame or an invalid homography resets the history
(counted in ``stats``). Without ``camera_motion`` the previous frame is used unwarped, so a
moving camera shows its whole textured background as motion.
"""
from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from companion.detectors.base import Detector, FrameLike, register_detector
from companion.detectors.config import N_SCORE_FEATURES, DetectorConfig, MotionConfig
from companion.detectors.persistence import Persistence
from companion.sources.base import Frame
from dmtrack.geometry.camera import CameraModel, intersect_ground
from dmtrack.types import Detections

log = logging.getLogger(__name__)

__all__ = ["MotionDetector", "MotionStats", "MOVING_CAMERA_PROFILE", "PLAIN_FRAME_DIFFERENCE", "NO_CONFIRMATION"]

#: persistence, size limits and the calibrated score off: every blob as found (the profiles below)
NO_CONFIRMATION = {"confirm_hits": 1, "size_frames": 1, "min_width_m": 0.0, "max_width_m": 1000.0,
                   "score_weights": (), "min_confirmed_score": 0.0}
#: The moving-camera profile of issue 17 (MotionConfig's defaults before issue 14's precision
#: stages): a 12-frame gap, residual alignment on top of the homography, the warped running
#: background for whole silhouettes, every blob reported (bench/RESULTS_motion_detector.md).
MOVING_CAMERA_PROFILE = {"gap": 12, "refine_iters": 2, "background_rate": 0.25, **NO_CONFIRMATION}
#: The plain three-frame difference at a 2-frame gap (the default before issue 17)
PLAIN_FRAME_DIFFERENCE = {"gap": 2, "refine_iters": 0, "background_rate": 0.0, **NO_CONFIRMATION}


@dataclass
class MotionStats:
    """frames seen; resets (history dropped: new resolution, bad frame, bad homography);
    bad_frames (not a uint8 image); bad_motion (camera_motion not a finite invertible 3x3)."""

    frames: int = 0
    candidates: int = 0
    size_rejected: int = 0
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
    uses_pose = True      # the pipeline passes the frame's pose (size limits from the geometry)

    def __init__(self, config: MotionConfig | None = None, camera: CameraModel | None = None) -> None:
        self.config = config or MotionConfig()
        self.camera = camera if camera is not None and camera.has_distortion else None
        self._geom_camera = camera        # intrinsics and mount for the size limits (any camera)
        self.pixels = "undistorted" if self.camera is not None else "image"
        self.class_names = {self.config.class_id: "moving"}
        self.stats = MotionStats()
        self.threshold = float("nan")
        self.features = np.zeros((0, N_SCORE_FEATURES))   # of the last reported detections (with persistence)
        c = self.config
        self._open_k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (c.morph_open,) * 2) if c.morph_open > 1 else None
        self._close_k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (c.morph_close,) * 2) if c.morph_close > 1 else None
        self._tol_k = (cv2.getStructuringElement(cv2.MORPH_RECT, (2 * c.tolerance + 1,) * 2)
                       if c.tolerance > 0 else None)
        self._protect_k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * c.protect_px + 1,) * 2)
        self._shape: tuple[int, int] | None = None
        self.reset()

    # -- state ------------------------------------------------------------------------------------
    def reset(self) -> None:
        # ring of the last 2k (k = gap) work-scale frames, oldest first: [image (hs, ws) uint8,
        # valid (hs, ws) uint8 0/255, homography to the current frame (3, 3) or None = identity,
        # the image at half the work scale (made when first needed by the refinement)]
        self._ring: deque = deque(maxlen=self._history_len())
        self._bg = None           # (hs, ws) float32 background warped into the current frame
        self._cur_lo = None
        c = self.config
        self._persist = (Persistence(c.confirm_hits, c.confirm_window, c.min_travel_px, c.match_iou,
                                     c.velocity_gain, c.max_misses, c.size_frames) if c.confirm_hits > 1 else None)

    def _history_len(self) -> int:
        return self.config.gap * (2 if self.config.frames == 3 else 1)

    def _hard_reset(self, why: str) -> None:
        if self._ring:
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

    def _warp_valid(self, valid: np.ndarray, H: np.ndarray) -> np.ndarray:
        """valid (0/255) warped by H; without undistortion maps the valid area is the image
        rectangle, so its warp is a filled quadrilateral (much cheaper than a warp)."""
        if self._maps is not None:
            return self._warp(valid, H, nearest=True)
        return self._quad(H)

    def _quad(self, H: np.ndarray | None) -> np.ndarray:
        """0/255 (hs, ws): the work-scale image rectangle mapped by H."""
        out = np.zeros((self._hs, self._ws), np.uint8)
        w, h = self._ws, self._hs
        c = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float64)
        if H is not None:
            p = np.column_stack([c, np.ones(4)]) @ H.T
            if np.any(p[:, 2] <= 1e-9):
                return self._warp(np.full((h, w), 255, np.uint8), H, nearest=True)
            c = p[:, :2] / p[:, 2:]
        pts = np.round((c - 0.5) * 16).astype(np.int32)
        cv2.fillConvexPoly(out, pts, 255, cv2.LINE_8, 4)
        return out

    def _tol_diff(self, cur: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """|cur - ref|, or with tolerance the distance of cur to the min..max of ref's neighbourhood."""
        if self._tol_k is None:
            return cv2.absdiff(cur, ref)
        hi = cv2.dilate(ref, self._tol_k)
        lo = cv2.erode(ref, self._tol_k)
        return cv2.max(cv2.subtract(cur, hi), cv2.subtract(lo, cur))

    def detect(self, frame: FrameLike, camera_motion: np.ndarray | None = None, pose=None) -> Detections:
        """Moving blobs in this frame (see the module docstring); xyxy in full-resolution pixels.
        ``pose`` (a CameraPose at the exposure, with height_agl; optional) enables the size limits."""
        self._H_full = None
        blobs = self._detect_blobs(frame, camera_motion)
        if len(blobs) and pose is not None and self._geom_camera is not None:
            ok = self._plausible_size(blobs.xyxy, pose)
            self.stats.size_rejected += int((~ok).sum())
            blobs = blobs.subset(ok) if not ok.all() else blobs
        if self._persist is None:
            return blobs
        conf = self._persist.update(blobs.xyxy, self._H_full)
        self.stats.candidates += len(blobs)
        if conf.index.size == 0:
            self.features = np.zeros((0, N_SCORE_FEATURES))
            return Detections.empty()
        i = conf.index
        boxes = conf.boxes
        wh = np.clip(boxes[:, 2:] - boxes[:, :2], 1.0, None)
        # (K, 5) the calibrated score's features (MotionConfig.score_weights)
        self.features = np.column_stack([blobs.scores[i], conf.hits / self.config.confirm_window,
                                         np.log1p(conf.travel), conf.size_dev, np.log10(wh[:, 0] * wh[:, 1])])
        score = self._calibrated(self.features, blobs.scores[i])
        order = np.argsort(-score, kind="stable")
        keep = order[score[order] >= self.config.min_confirmed_score]
        self.features = self.features[keep]
        return Detections(boxes[keep], score[keep], blobs.classes[i][keep])

    def _plausible_size(self, xyxy: np.ndarray, pose) -> np.ndarray:
        """(M,) bool: the box's bottom edge, back-projected to the flat ground (height_agl below
        the camera), is between min_width_m and max_width_m wide; True where the geometry is
        unknown (no height, ray above the horizon)."""
        c = self.config
        h_agl = getattr(pose, "height_agl", None)
        if not h_agl or h_agl <= 0:
            return np.ones(len(xyxy), bool)
        cam = self._geom_camera
        w, h = self._shape[1], self._shape[0]
        K = np.diag([w / cam.width, h / cam.height, 1.0]) @ cam.K
        R = pose.camera_rotation(cam)
        px = np.concatenate([xyxy[:, [0, 3]], xyxy[:, [2, 3]]])              # (2M, 2) bottom corners
        g = intersect_ground(K, px, np.zeros(3), R, ground_down=float(h_agl))  # (2M, 3)
        m = len(xyxy)
        width_m = np.linalg.norm(g[:m, :2] - g[m:, :2], axis=1)
        return ~np.isfinite(width_m) | ((width_m >= c.min_width_m) & (width_m <= c.max_width_m))

    def _calibrated(self, features: np.ndarray, raw: np.ndarray) -> np.ndarray:
        """σ(w₀ + features · w) (MotionConfig.score_weights), or the raw score without weights."""
        w = self.config.score_weights
        if not w:
            return raw
        return 1.0 / (1.0 + np.exp(-(w[0] + features @ np.asarray(w[1:], float))))

    def _detect_blobs(self, frame: FrameLike, camera_motion: np.ndarray | None) -> Detections:
        """Steps 1-8: the blobs of this frame; sets self._H_full (the refined camera motion,
        full-resolution pixels, None = identity or unknown)."""
        self.stats.frames += 1
        self._cur_lo = None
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
            self._push(cur)
            if self.config.background_rate > 0:
                self._update_background_warp(cur, None)
            return Detections.empty()
        if self.config.refine_iters > 0 and self._ring:
            # one residual-translation fit per frame, against the background (or I_t-1) warped by
            # H: every stored image is aligned with the previous frame, so one correction serves all
            if self._bg is not None:
                ref_lo = cv2.pyrDown(cv2.convertScaleAbs(self._bg))
            else:
                last = self._ring[-1]
                ref_lo = last[3] = last[3] if last[3] is not None else cv2.pyrDown(last[0])
            Hs = self._refine_lo(cur, ref_lo, Hs)
        if Hs is not None:
            self._H_full = self._Sinv @ Hs @ self._S
            for e in self._ring:          # chain: H_{i→t} = H_{t-1→t} H_{i→t-1}
                e[2] = Hs if e[2] is None else Hs @ e[2]
        if self.config.background_rate > 0:
            self._update_background_warp(cur, Hs)
        three = self.config.frames == 3
        n = len(self._ring)
        if n < (2 if three else 1):
            self._push(cur)
            return Detections.empty()
        # gap k, shorter while the history fills up (after the start or a reset)
        k = min(self.config.gap, n // 2 if three else n)
        refs = [self._ring[-k]] + ([self._ring[-2 * k]] if three else [])
        mask = self._valid_cur
        diff = None
        for img, valid, H, _ in refs:
            wimg = self._warp(img, H)
            d = self._tol_diff(cur, wimg)
            diff = d if diff is None else cv2.min(diff, d)
            if H is not None:
                mask = cv2.bitwise_and(mask, self._warp_valid(valid, H))
        moved = any(e[2] is not None for e in refs)
        self._push(cur)
        if moved and self._erode_k is not None:
            mask = cv2.erode(mask, self._erode_k)  # margin along the warped-in edges
        diff = cv2.bitwise_and(diff, mask)
        if self._bg is None or self.config.background_rate <= 0:
            return self._blobs(diff, mask)
        # background difference (whole silhouettes), kept where the frame difference shows motion
        bmask = mask
        dbg = cv2.bitwise_and(cv2.convertScaleAbs(cv2.absdiff(cur.astype(np.float32), self._bg)), bmask)
        _, mov = cv2.threshold(diff, self._threshold(diff, mask), 255, cv2.THRESH_BINARY)
        det, fg = self._blobs(dbg, bmask, gate=mov)
        if len(self._ring) < self._history_len():
            return det     # B stays the first frame until the full gap is available (bootstrap)
        # neither kept blobs nor any pixel of current motion is learnt into B
        protect = cv2.dilate(mov if fg is None else cv2.bitwise_or(fg, mov), self._protect_k)
        # consecutive frames each pixel has been kept out of the background (in image coordinates,
        # not warped: a slow drift of the count is harmless); after protect_frames it is learnt
        # anyway, so a "ghost" attached to a moving object (B still holding it at its start
        # position) or a stale patch cannot keep itself alive
        if protect is None:
            self._age[:] = 0
            upd = None
        else:
            self._age = cv2.bitwise_and(cv2.add(self._age, 1), protect)   # +1 where protected, else 0
            upd = cv2.bitwise_or(cv2.bitwise_not(protect),
                                 cv2.compare(self._age, self.config.protect_frames, cv2.CMP_GT))
        cv2.accumulateWeighted(cur, self._bg, self.config.background_rate, mask=upd)
        return det

    def _update_background_warp(self, cur: np.ndarray, Hs) -> None:
        """Warp the background into this frame (refined like the references); pixels new to the
        view start from this frame."""
        if self._bg is None:
            self._bg = cur.astype(np.float32)
            self._age = np.zeros(cur.shape, np.uint8)
            return
        H = Hs
        if H is None:
            return
        self._bg = cv2.warpPerspective(self._bg, H, (self._ws, self._hs), flags=cv2.INTER_CUBIC,
                                       borderMode=cv2.BORDER_REPLICATE)
        new = cv2.bitwise_not(self._quad(H))
        cv2.copyTo(cur.astype(np.float32), new, self._bg)

    def _push(self, cur: np.ndarray) -> None:
        self._ring.append([cur, self._valid_cur, None, None])

    def _refine_lo(self, cur: np.ndarray, lo: np.ndarray, H: np.ndarray | None) -> np.ndarray | None:
        """H (previous → current, work scale; None = identity) corrected by a residual translation
        d: minimise sum w (R(x - d) - C(x))² over half-work-scale images C (current) and R (lo, the
        reference at half the work scale, warped by H), Gauss-Newton, w = 0 off the valid area and
        where |R - C| is large (moving objects, occlusions). Returns T(d) H (work scale)."""
        c_lo = self._cur_lo if self._cur_lo is not None else cv2.pyrDown(cur)
        self._cur_lo = c_lo
        hl, wl = c_lo.shape
        P = np.diag([0.5, 0.5, 1.0])
        Hl = np.eye(3) if H is None else P @ H @ np.linalg.inv(P)
        C = c_lo.astype(np.float32)
        gxc = cv2.Sobel(C, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8)
        gyc = cv2.Sobel(C, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8)
        m = self._margin // 2 + 2
        inner = np.zeros((hl, wl), np.float32)
        inner[m:hl - m, m:wl - m] = 1.0
        R0 = lo.astype(np.float32) if H is None else cv2.warpPerspective(
            lo, Hl, (wl, hl), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
        if H is not None:
            inner = inner * (cv2.resize(self._quad(H), (wl, hl), interpolation=cv2.INTER_NEAREST) > 0)
        d = np.zeros(2)
        for it in range(self.config.refine_iters):
            R = R0 if it == 0 else cv2.warpAffine(R0, np.array([[1, 0, d[0]], [0, 1, d[1]]]), (wl, hl),
                                                  flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            gx = 0.5 * (cv2.Sobel(R, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8) + gxc)
            gy = 0.5 * (cv2.Sobel(R, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8) + gyc)
            e = R - C
            w = inner * (np.abs(e) < 25.0)
            # R(x - d - dd) ≈ R(x - d) - g·dd  →  (Σ w g gᵀ) dd = Σ w g e
            wgx, wgy = w * gx, w * gy
            A = np.array([[float((wgx * gx).sum()), float((wgx * gy).sum())],
                          [float((wgx * gy).sum()), float((wgy * gy).sum())]])
            b = np.array([float((wgx * e).sum()), float((wgy * e).sum())])
            if np.linalg.cond(A) > 1e6 or A[0, 0] <= 0:
                break
            dd = np.linalg.solve(A, b)
            d += dd
            if np.abs(dd).max() < 0.02:
                break
        dw = 2.0 * d                                   # work-scale px
        sx = self._S[0, 0]
        if not np.all(np.isfinite(dw)) or np.hypot(*dw) / sx > self.config.refine_max_px:
            return H
        Tw = np.array([[1, 0, dw[0]], [0, 1, dw[1]], [0, 0, 1]])
        return Tw if H is None else Tw @ H

    def _threshold(self, diff: np.ndarray, mask: np.ndarray) -> float:
        """τ = max(min_threshold, k_mad 1.4826 median(diff)) over the valid pixels (inf: none)."""
        c = self.config
        sub_d, sub_m = diff[::4, ::4], mask[::4, ::4]
        vals = sub_d[sub_m > 0]
        if vals.size == 0:
            return float("inf")
        return max(c.min_threshold, c.k_mad * 1.4826 * float(np.median(vals)))

    def _blobs(self, diff: np.ndarray, mask: np.ndarray, gate: np.ndarray | None = None):
        """Detections of the blobs of diff > τ (with gate: only blobs holding >= gate_px moving
        pixels of gate, and then also the 0/255 mask of the kept blobs, or None)."""
        c = self.config
        tau = self._threshold(diff, mask)
        empty = (Detections.empty(), None) if gate is not None else Detections.empty()
        if not np.isfinite(tau):
            return empty
        self.threshold = tau
        _, binary = cv2.threshold(diff, tau, 255, cv2.THRESH_BINARY)
        if self._open_k is not None:
            binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, self._open_k)
        if self._close_k is not None:
            binary = cv2.morphologyEx(binary, cv2.MORPH_CLOSE, self._close_k)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
        if n <= 1:
            return empty
        sx, sy = self._S[0, 0], self._S[1, 1]
        area = stats[1:, cv2.CC_STAT_AREA].astype(np.float64) / (sx * sy)     # (n-1,) full-res px²
        keep = (area >= c.min_area) & (area <= c.max_area_frac * self._shape[0] * self._shape[1])
        if gate is not None:
            moving = np.bincount(labels[gate > 0], minlength=n)[1:]
            keep &= moving >= c.gate_px
        if not keep.any():
            return empty
        fg = binary > 0
        sums = np.bincount(labels[fg], weights=diff[fg], minlength=n)[1:]  # (n-1,)
        mean = sums / stats[1:, cv2.CC_STAT_AREA]
        contrast = mean / tau
        score = (1.0 - np.exp(-contrast / c.score_contrast)) * (1.0 - np.exp(-area / c.score_area))
        keep &= score >= c.min_score
        idx = np.flatnonzero(keep)
        if idx.size == 0:
            return empty
        idx = idx[np.argsort(-score[idx], kind="stable")][: c.max_detections]
        st = stats[1:][idx].astype(np.float64)                                  # (M, 5) x, y, w, h, area
        # the blur spreads a blob by about its radius on each side: take it back (keeping >= 1 px)
        r = np.minimum(self._blur // 2, (np.minimum(st[:, 2], st[:, 3]) - 1) / 2)[:, None]  # (M, 1)
        x1, y1 = st[:, :1] + r, st[:, 1:2] + r
        x2, y2 = st[:, :1] + st[:, 2:3] - r, st[:, 1:2] + st[:, 3:4] - r
        xyxy = np.concatenate([x1 / sx, y1 / sy, x2 / sx, y2 / sy], axis=1)    # (M, 4) full-res
        det = Detections(xyxy, score[idx], np.full(len(idx), c.class_id, np.int64))
        if gate is None:
            return det
        lut = np.zeros(n, np.uint8)
        lut[idx + 1] = 255
        return det, lut[labels]


def _factory(arg: str | None, config: DetectorConfig, camera: CameraModel | None) -> MotionDetector:
    return MotionDetector(config.motion, camera=camera)


register_detector("motion", _factory, needs_arg=False, usage="motion")
