"""Camera-to-telemetry time offset (``latency_s``): a 1-D search that aligns image and telemetry motion.

A frame stamped ``t_k`` was exposed at ``τ_k = t_k − δ`` (DESIGN.md §2, "Time"); ``δ`` = camera.yaml
``latency_s``. The telemetry homography between two frames at a candidate offset δ is::

    H_tel(δ) = telemetry_homography(pose(t_{k−1} − δ), pose(t_k − δ))        (previous → current px)

and δ is the value that makes it agree best with what the images (or the detections) show.

Observations (one per frame pair k−g → k)
-----------------------------------------
A pair ends at every frame while estimating (``image_every`` / ``det_every`` = 1) and spans g frames
(``image_gap`` 4 / ``det_gap`` 2): overlapping pairs still carry independent telemetry noise, so
they halve the standard error against disjoint ones. Once the estimate has *settled* (observable,
standard error ≤ ``settle_stderr_s`` over ≥ ``settle_min_pairs`` pairs, or a third of both), or the
camera has barely rotated over ``settle_min_pairs`` pairs, a pair ends only every ``settled_every``
(``idle_every``) frames, and a settled pair computes only the candidates within
± ``jackknife_window_s`` of the settled value: a slow refinement at a fraction of the cost, dense and
over the whole range again when that stops being true.
``image``       H_img (3, 3): the sparse-flow homography of the image fallback between frames k−g and k
                (:class:`~dmtrack.geometry.image_cmc.ImageMotionEstimator`). Residuals on a grid of
                G points x_g spread over the image::

                    e_g(δ) = π(H_tel(δ) x_g) − π(H_img x_g)            (G, 2) px
                    c(δ)   = min(median_g |e_g(δ)|², cap²)             px²

``detections``  box centres P (M, 2) of frame k−g and Q (M', 2) of frame k. Most boxes move with
                the camera (static objects; the objects' own motion does not depend on δ), so::

                    d_i(δ) = min_j |π(H_tel(δ) p_i) − q_j|             nearest-neighbour distance
                    c(δ)   = mean_i min(d_i(δ)², gate²)                truncated quadratic, px²

Cost over the pairs kept (``max_pairs``, a sliding window: the estimate follows slow changes)::

    C(δ) = (1/n) Σ_p c_p(δ)

Search
------
1. candidate grid ``δ_j ∈ [min_s, max_s]`` step ``step_s``; every pair's row ``c_p(δ_j)`` is
   computed once, when the pair arrives;
2. boxcar smoothing over ``smooth_s`` (trapezoid weights). Interpolating noisy telemetry samples
   makes the noise part of ``c_p`` depend on where ``t − δ`` falls between two samples: a ripple
   whose period is the sample interval. Frames and samples at fixed rates keep it in phase over
   all pairs, so it would bias the minimum by several ms. A boxcar one period wide removes it and
   leaves a parabola's minimum where it is (a symmetric kernel on ``a (δ − δ*)²`` adds a constant);
3. least-squares parabola to the smoothed C within ``± fit_halfwidth_s`` of its minimum::

       C(δ) ≈ C_min + a (δ − δ̂)²       a: curvature, px² / s²

Confidence
----------
``sensitivity_px = √a · 10 ms`` — by how many pixels (RMS over the pairs) a 10 ms error moves the
image: the signal. A hovering camera barely rotates between frames, so √a ≈ 0 and the offset is
*unobservable* whatever the noise. ``stderr_s``: delete-one-block jackknife over ``jackknife_blocks``
contiguous blocks of pairs, ``σ² = (B−1)/B Σ_b (δ̂_(b) − δ̄)²`` (model-free; covers correlated pairs).
``confidence = 1 / (1 + (stderr_s / confidence_scale_s)²) · min(1, sensitivity_mrad / min_sensitivity_mrad)²``
(``sensitivity_mrad = sensitivity_px / fx``: independent of the resolution).
``observable`` requires ``n ≥ min_pairs``, ``sensitivity_mrad ≥ min_sensitivity_mrad``, a minimum
inside the searched range, no second valley (every leave-one-block-out cost has its *global*
minimum within ``jackknife_window_s`` of the full one) and ``stderr_s ≤ max_stderr_s``; otherwise
``value_s`` is None (the estimator does not invent a value) and ``reason`` says why.

Cost: the provider is queried on a uniform time grid of step ``step_s`` (cached: consecutive frames'
windows ``[t − max_s, t]`` overlap, so a frame costs ≈ (frame interval / step) new queries, not one per
candidate); the camera attitude at ``t − δ_j`` is the normalised lerp of the two grid samples around
it (2 ms apart: equal to slerp to 1e-8), positions linear; the 76 homographies of a pair are one
batched numpy expression. At 640×360 a dense image pair costs ≈ 5 ms (sparse flow ≈ 3, poses and
rows ≈ 2), a settled frame ≈ 0.6 ms on average; see bench/bench_latency.py. A provider must answer
only for times its telemetry has passed (a held or extrapolated pose would be cached: the app feeds
a frame once ``TelemetryStore.newest_complete_time()`` is past it). No MAVLink here: poses come from a
*pose provider* ``provider(unix_time) -> CameraPose | None`` (mav.telemetry.TelemetryStore).
"""
from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np

from dmtrack.geometry.homography import TelemetryHomography
from dmtrack.geometry.rotations import quat_to_matrix

log = logging.getLogger(__name__)

__all__ = ["LatencyConfig", "LatencyEstimate", "LatencyEstimator", "KINDS", "online_value"]

KINDS = ("image", "detections")


@dataclass(frozen=True)
class LatencyConfig:
    """Latency search settings (module docstring for the maths).

    min_s, max_s          float  searched offsets, seconds (exposure = stamp − δ)
    step_s                float  candidate grid step (every pair's row of costs is computed once)
    smooth_s              float  boxcar width applied to C(δ) before the fit: a multiple of the telemetry
                                 sample intervals (20 ms: 50 Hz gimbal, 100 Hz attitude) removes the ripple
                                 that interpolating noisy samples puts on C with that period; 0 disables
    fit_halfwidth_s       float  the parabola is fitted to the smoothed C within ± this of its minimum
    image_every           int    image path: a pair ends every ``image_every`` frames (the stride). Pairs
                                 may overlap (every < gap): each has its own telemetry noise, so dense
                                 pairs cut the standard error ~2× against every = gap (bench_latency.py)
    image_gap             int    image path: a pair spans this many frames (k−gap → k); the rotation
                                 *change* over a longer baseline carries more signal than one frame's
    image_width_px        int    image path: sparse flow at about this width (scale ≤ 0.5; an explicit
                                 ``image_config`` overrides it)
    det_every, det_gap    int    the same for detection pairs (objects' own motion grows with the gap)
    settle_stderr_s       float  once the estimate is observable with a standard error at most this,
    settle_min_pairs      int    over at least this many pairs (or the camera barely rotated over them), ...
    settled_every         int    ... pairs end only every ``settled_every`` frames: slow refinement at a
                                 fraction of the cost (a third of both also settles a sharp estimate)
    idle_every            int    the same for a camera that barely rotated (only watching for motion)
    max_pairs             int    sliding window of pairs kept (older ones are dropped: slow refinement)
    min_pairs             int    fewer pairs → unobservable
    grid                  (int, int)  image path: points per row / column of the comparison grid
    grid_margin           float  image path: grid inset from the borders (fraction of width/height)
    cap_px                float  image path: per-pair truncation of the median error (wrong H_img)
    gate_px               float  detections path: nearest-neighbour truncation, px (0: 2 % of the image diagonal)
    min_score             float  detections path: boxes with a lower score are ignored
    min_boxes             int    detections path: fewer boxes in either frame → pair skipped
    max_boxes             int    detections path: at most this many highest-score boxes per frame
    min_sensitivity_mrad  float  RMS image motion per 10 ms error, as an angle (px / fx), below this →
                                 unobservable (hover: the camera barely rotates)
    max_stderr_s          float  jackknife standard error above this → unobservable
    max_provisional_stderr_s float  ... but up to this, when every other test passes, the cost minimum is
                                 offered as ``provisional_s``: a better guess than none for compensation
    confidence_scale_s    float  stderr at which confidence is 0.5 (before the sensitivity factor)
    jackknife_blocks      int    blocks of contiguous pairs for the jackknife
    jackknife_window_s    float  each leave-one-block-out minimum is searched within ± this of the full one
                                 (the local precision; one odd block must not jump to another valley)
    use_translation       bool   plane-induced H_tel (as the CMC source), else rotation only
    """

    min_s: float = 0.0
    max_s: float = 0.150
    step_s: float = 0.002
    smooth_s: float = 0.020
    fit_halfwidth_s: float = 0.006
    image_every: int = 1
    image_gap: int = 4
    image_width_px: int = 320
    det_every: int = 1
    det_gap: int = 2
    settle_stderr_s: float = 0.0015
    settle_min_pairs: int = 300
    settled_every: int = 8
    idle_every: int = 16
    max_pairs: int = 1200
    min_pairs: int = 15
    grid: tuple = (6, 4)
    grid_margin: float = 0.1
    cap_px: float = 40.0
    gate_px: float = 0.0
    min_score: float = 0.3
    min_boxes: int = 3
    max_boxes: int = 200
    min_sensitivity_mrad: float = 0.5
    max_stderr_s: float = 0.004
    max_provisional_stderr_s: float = 0.015
    confidence_scale_s: float = 0.002
    jackknife_blocks: int = 8
    jackknife_window_s: float = 0.025
    use_translation: bool = True

    def __post_init__(self) -> None:
        if not (0.0 <= self.min_s < self.max_s <= 2.0):
            raise ValueError(f"LatencyConfig: need 0 <= min_s < max_s <= 2, got {self.min_s!r}, {self.max_s!r}")
        if self.smooth_s < 0:
            raise ValueError(f"LatencyConfig.smooth_s must be >= 0, got {self.smooth_s!r}")
        for name in ("step_s", "fit_halfwidth_s", "cap_px", "min_sensitivity_mrad",
                     "max_stderr_s", "max_provisional_stderr_s", "confidence_scale_s", "settle_stderr_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"LatencyConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if self.fit_halfwidth_s < self.step_s:
            raise ValueError("LatencyConfig.fit_halfwidth_s must be >= step_s (the parabola needs 3 samples)")
        for name in ("image_every", "image_gap", "image_width_px", "det_every", "det_gap", "settled_every", "idle_every", "settle_min_pairs", "max_pairs", "min_pairs",
                     "min_boxes", "max_boxes", "jackknife_blocks"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"LatencyConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        if len(self.grid) != 2 or min(self.grid) < 2:
            raise ValueError(f"LatencyConfig.grid must be (nx >= 2, ny >= 2), got {self.grid!r}")
        if not 0 <= self.grid_margin < 0.5:
            raise ValueError(f"LatencyConfig.grid_margin must be in [0, 0.5), got {self.grid_margin!r}")
        if self.gate_px < 0:
            raise ValueError(f"LatencyConfig.gate_px must be >= 0, got {self.gate_px!r}")


@dataclass(frozen=True)
class LatencyEstimate:
    """The offset estimate.

    value_s         float | None  δ̂ seconds (exposure = stamp − δ̂); None when not observable
    confidence      float         [0, 1] (module docstring)
    observable      bool
    n               int           pairs used
    kind            str           'image' | 'detections' | 'none'
    stderr_s        float         jackknife standard error (inf when unknown)
    sensitivity_px  float         RMS px moved by a 10 ms error (the signal)
    sensitivity_mrad float        the same as an angle (sensitivity_px / fx), independent of the resolution
    candidate_s     float | None  the cost minimum even when not observable (diagnostics only)
    provisional_s   float | None  value_s when observable; else the cost minimum when the standard
                                  error alone failed and is ≤ max_provisional_stderr_s (to compensate
                                  with, flagged low confidence; never reported as the estimate)
    cost_min        float         C(δ̂), px²
    reason          str           'ok' or why it is not observable
    """

    value_s: float | None
    confidence: float
    observable: bool
    n: int
    kind: str = "none"
    stderr_s: float = math.inf
    sensitivity_px: float = 0.0
    sensitivity_mrad: float = 0.0
    candidate_s: float | None = None
    provisional_s: float | None = None
    cost_min: float = math.nan
    reason: str = "no pairs"

    def describe(self) -> str:
        """One line for logs and the run summary."""
        if self.observable:
            return (f"{1000 * self.value_s:.1f} ms ± {1000 * self.stderr_s:.1f} ms (confidence {self.confidence:.2f}, "
                    f"{self.n} {self.kind} pairs, sensitivity {self.sensitivity_px:.2f} px = {self.sensitivity_mrad:.2f} mrad per 10 ms)")
        cand = "" if self.candidate_s is None else f"; cost minimum at {1000 * self.candidate_s:.1f} ms"
        return (f"unobservable ({self.reason}; confidence {self.confidence:.2f}, {self.n} {self.kind} pairs{cand})")


@dataclass
class _Pair:
    t_prev: float
    t_cur: float
    kind: str
    src: np.ndarray          # (G, 2) grid points or (M, 2) previous centres
    dst: np.ndarray          # (G, 2) H_img grid points or (M', 2) current centres
    row: np.ndarray          # (n_grid,) c_p on the candidate grid


class _PoseGrid:
    """Camera states on the uniform time grid t_i = i · step, each queried from the provider once.

    Ring arrays of ``size`` slots (slot = i mod size; ``idx`` says which i a slot holds): a frame's
    candidate window [t − max_s, t] overlaps the previous frame's, so only ≈ frame interval / step
    samples are new per frame, and a window is one fancy-indexing slice, not a Python loop.
    ``frame``: 0 local / 1 global position frame, −1 no position or no height.
    """

    _FRAMES = {"local": 0, "global": 1}

    def __init__(self, provider: Callable, homography: TelemetryHomography, step: float, size: int = 8192) -> None:
        self.provider, self._H, self.step, self.size = provider, homography, step, size
        self.idx = np.full(size, np.iinfo(np.int64).min, dtype=np.int64)
        self.ok = np.zeros(size, dtype=bool)
        self.q = np.zeros((size, 4))
        self.c = np.zeros((size, 3))
        self.h = np.zeros(size)
        self.frame = np.full(size, -1, dtype=np.int64)

    def _fill(self, i: int, slot: int) -> None:
        pose = self.provider(i * self.step)
        self.idx[slot] = i
        self.ok[slot] = pose is not None
        if pose is None:
            return
        self.q[slot] = _quat(self._H.camera_rotation(pose))                    # R_ned_cam as (w, x, y, z)
        has_pos = pose.position_ned is not None and pose.height_agl is not None
        self.frame[slot] = self._FRAMES.get(pose.position_frame, -1) if has_pos else -1
        if has_pos:
            self.c[slot] = pose.position_ned
            self.h[slot] = float(pose.height_agl)

    def fetch(self, lo: int, hi: int):
        """(q (S, 4), c (S, 3), h (S,), frame (S,)) for grid indices lo..hi, or None when a pose is missing."""
        ids = np.arange(lo, hi + 1)
        slots = ids % self.size
        for k in np.flatnonzero(self.idx[slots] != ids):
            self._fill(int(ids[k]), int(slots[k]))
        if not self.ok[slots].all():
            return None
        return self.q[slots], self.c[slots], self.h[slots], self.frame[slots]


class LatencyEstimator:
    """Online estimate of ``latency_s`` from image pairs or detection pairs (module docstring).

    Parameters
    ----------
    pose_provider : callable(unix_time) -> CameraPose | None    (e.g. mav.telemetry.TelemetryStore)
    camera : CameraModel   K, mount (or gimbal); detections are undistorted with it
    config : LatencyConfig
    image_config : ImageMotionConfig | None   for :meth:`add_frame` (the image fallback's settings)

    Feed either frames (:meth:`add_frame` / :meth:`add_pair`) or detections
    (:meth:`add_detections` / :meth:`add_detection_pair`), not both. :attr:`estimate` is recomputed
    when pairs were added since the last read (cheap: the rows are cached).

    Attributes
    ----------
    grid : (n_grid,) s        candidate offsets
    pairs_seen : int          pairs offered (including skipped ones)
    pairs_added : int         pairs used so far (the window keeps the last ``max_pairs``)
    skipped : dict            reason → count of pairs not used
    """

    def __init__(self, pose_provider: Callable, camera, config: LatencyConfig = LatencyConfig(), image_config=None) -> None:
        if pose_provider is None or not callable(pose_provider):
            raise ValueError("LatencyEstimator needs a pose provider: a callable unix_time -> CameraPose | None")
        if camera is None:
            raise ValueError("LatencyEstimator needs a CameraModel")
        self.provider = pose_provider
        self.camera = camera
        self.config = c = config
        self._H = TelemetryHomography(camera, use_translation=c.use_translation)
        n = int(math.floor((c.max_s - c.min_s) / c.step_s + 1e-9)) + 1
        self.grid = c.min_s + c.step_s * np.arange(n)
        self._kernel = _boxcar(c.smooth_s, c.step_s)
        self._poses = _PoseGrid(pose_provider, self._H, c.step_s)
        self._pairs: deque[_Pair] = deque(maxlen=int(c.max_pairs))
        self._kind: str | None = None
        self._cached: LatencyEstimate | None = None
        self.pairs_seen = 0
        self.skipped: dict[str, int] = {}
        gx, gy = c.grid
        xs = np.linspace(c.grid_margin, 1 - c.grid_margin, gx) * camera.width
        ys = np.linspace(c.grid_margin, 1 - c.grid_margin, gy) * camera.height
        self._grid = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)          # (G, 2) px
        self._gate = c.gate_px or 0.02 * math.hypot(camera.width, camera.height)
        self._image_config = image_config
        self._image = None                 # ImageMotionEstimator, made on the first add_frame
        self._frames = 0
        self._chain_time: list = []        # image path: per flow chain, the stamp of its anchor frame
        self._recent: dict = {}            # detections path: frame index → (stamp, centres) of pair starts
        self._settled: LatencyEstimate | None = None   # the estimate that settled it (None: dense pairs)
        self._window: np.ndarray | None = None          # settled: candidate indices new pairs compute
        self._checked_at = 0
        self.pairs_added = 0               # pairs added so far (the window keeps the last max_pairs)

    # -- feeding ----------------------------------------------------------------------------------
    @property
    def kind(self) -> str:
        return self._kind or "none"

    def _set_kind(self, kind: str) -> None:
        if self._kind is None:
            self._kind = kind
        elif self._kind != kind:
            raise ValueError(f"LatencyEstimator: already fed {self._kind} pairs; use a second estimator for {kind}")

    def _skip(self, why: str) -> bool:
        self.skipped[why] = self.skipped.get(why, 0) + 1
        return False

    def _stride(self, every: int) -> int:
        """Frames between pair ends: ``every`` while estimating, ``settled_every`` once settled,
        ``idle_every`` while idle.

        Settled = observable, standard error ≤ ``settle_stderr_s`` and at least ``settle_min_pairs``
        pairs (a jackknife over few pairs is optimistic), or a third of both (a sharp estimate, e.g.
        aggressive flight: ~3 s of dense pairs instead of 10). New pairs then compute only the
        candidates within ± ``jackknife_window_s`` of the settled value (``_window``). A settled
        estimate whose standard error grows past 2 × ``settle_stderr_s``, or that becomes
        unobservable (e.g. its minimum reaches the window's edge), goes back to dense pairs over the
        whole range. Idle = the camera barely rotated over ``settle_min_pairs`` pairs (hover,
        stabilised gimbal), until the sliding window shows enough motion again."""
        c = self.config
        if c.settled_every != every and self.pairs_added != self._checked_at and self.pairs_added % 16 == 0:
            self._checked_at = self.pairs_added            # re-checked every 16 pairs added
            e = self.estimate
            precise = e.observable and ((e.stderr_s <= c.settle_stderr_s and e.n >= c.settle_min_pairs) or (
                e.stderr_s <= c.settle_stderr_s / 3 and e.n >= c.settle_min_pairs // 3))   # very precise: sooner
            still = e.n >= c.settle_min_pairs and e.sensitivity_mrad < c.min_sensitivity_mrad
            if self._settled is None and (precise or still):
                self._settled = e
                if precise:   # new pairs: only the candidates around the value (its poses are most of the cost)
                    self._window = np.flatnonzero(np.abs(self.grid - e.value_s) <= c.jackknife_window_s + 1e-9)
                log.info("latency estimate %s: %s; a new pair every %d frames from now",
                         "settled" if precise else "idle (too little motion)", e.describe(),
                         c.settled_every if precise else c.idle_every)
            elif self._settled is not None:
                was_still = not self._settled.observable
                if (was_still and e.sensitivity_mrad >= c.min_sensitivity_mrad) or (
                        not was_still and not (e.observable and e.stderr_s <= 2 * c.settle_stderr_s)):
                    self._settled = None
                    if self._window is not None:   # back to the whole range: drop the pairs that lack it
                        self._window = None
                        self._pairs = deque((p for p in self._pairs if np.all(np.isfinite(p.row))), maxlen=c.max_pairs)
                        self._cached = None
                    log.info("latency estimate: %s; dense pairs again", e.describe())
        if self._settled is None:
            return every
        return c.settled_every if self._settled.observable else c.idle_every

    def add_frame(self, unix_time: float, gray) -> bool:
        """A video frame (stamp, gray (H, W) uint8), every frame in order. Frame k ends the pair
        (k − ``image_gap``, k) when k is a multiple of the stride (``image_every``; ``settled_every``
        once settled): ``image_gap`` sparse-flow chains, each seeing every ``image_gap``-th frame, so a
        frame costs one corner detection + one flow at most. Returns True when a pair was added."""
        c = self.config
        if self._image is None:
            from dmtrack.geometry.image_cmc import ImageMotionConfig, ImageMotionEstimator

            # the offset needs the global motion on 24 grid points, not the CMC's precision: flow at
            # ≈ image_width_px wide (1280×720: 8.4 → 4 ms per pair, same estimates; bench_latency.py)
            cfg = self._image_config or ImageMotionConfig(scale=min(0.5, c.image_width_px / self.camera.width))
            self._image = [ImageMotionEstimator(cfg, self.camera) for _ in range(c.image_gap)]
            self._chain_time = [None] * c.image_gap
        f = self._frames
        self._frames += 1
        j = f % c.image_gap                          # chain j sees frames j, j + gap, j + 2 gap, ...
        stride = self._stride(c.image_every)
        chain, t_prev = self._image[j], self._chain_time[j]
        is_end = t_prev is not None and f % stride == 0
        starts = (f + c.image_gap) % stride == 0     # a pair ends gap frames later: keep this frame
        if not (is_end or starts):
            self._chain_time[j] = None
            return False
        if not is_end:
            chain.push(gray)
            self._chain_time[j] = float(unix_time)
            return False
        H = chain.update(gray)                       # also keeps this frame as the chain's next anchor
        self._chain_time[j] = float(unix_time) if starts else None
        if H is None:
            return self._skip(f"image: {chain.last.reason}")
        return self.add_pair(t_prev, unix_time, H)

    def add_pair(self, t_prev: float, t_cur: float, H_img: np.ndarray) -> bool:
        """An image homography (3, 3) measured between frames stamped t_prev and t_cur (undistorted px)."""
        self._set_kind("image")
        self.pairs_seen += 1
        H_img = np.asarray(H_img, dtype=np.float64)
        if H_img.shape != (3, 3) or not np.all(np.isfinite(H_img)):
            raise ValueError(f"add_pair: H_img must be a finite (3, 3) array, got shape {H_img.shape}")
        dst = _apply(H_img[None], self._grid)[0]                               # (G, 2)
        return self._add(_Pair(float(t_prev), float(t_cur), "image", self._grid, dst, np.empty(0)))

    def add_detections(self, unix_time: float, xyxy: np.ndarray, scores: np.ndarray | None = None) -> bool:
        """One frame's boxes (M, 4) xyxy in image pixels (undistorted here when the camera has
        ``dist``), every frame in order. Frame k ends the pair (k − ``det_gap``, k) when k is a
        multiple of the stride (``det_every``; ``settled_every`` once settled). Returns True when a
        pair was added."""
        c = self.config
        f = self._frames
        self._frames += 1
        stride = self._stride(c.det_every)
        is_end, starts = f % stride == 0, (f + c.det_gap) % stride == 0
        prev = self._recent.get(f - c.det_gap)
        self._recent = {k: v for k, v in self._recent.items() if k > f - c.det_gap}
        if not (starts or (is_end and prev is not None)):
            return False
        boxes = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4)
        if scores is not None:
            s = np.asarray(scores, dtype=np.float64).reshape(-1)
            keep = s >= c.min_score
            boxes, s = boxes[keep], s[keep]
            if len(boxes) > c.max_boxes:
                boxes = boxes[np.argsort(-s)[: c.max_boxes]]
        centres = 0.5 * (boxes[:, :2] + boxes[:, 2:])                          # (M, 2)
        if getattr(self.camera, "has_distortion", False) and len(centres):
            centres = self.camera.undistort_pixels(centres)
        if starts:
            self._recent[f] = (float(unix_time), centres)
        if is_end and prev is not None:
            return self.add_detection_pair(prev[0], prev[1], unix_time, centres)
        return False

    def add_detection_pair(self, t_prev: float, centres_prev: np.ndarray, t_cur: float, centres_cur: np.ndarray) -> bool:
        """Box centres (M, 2) / (M', 2) (undistorted px) of two consecutive frames."""
        self._set_kind("detections")
        self.pairs_seen += 1
        P = np.asarray(centres_prev, dtype=np.float64).reshape(-1, 2)
        Q = np.asarray(centres_cur, dtype=np.float64).reshape(-1, 2)
        if min(len(P), len(Q)) < self.config.min_boxes:
            return self._skip("too few boxes")
        return self._add(_Pair(float(t_prev), float(t_cur), "detections", P, Q, np.empty(0)))

    def _add(self, pair: _Pair) -> bool:
        row = self._rows(pair)
        if row is None:
            return self._skip("no telemetry pose")
        pair.row = row
        self._pairs.append(pair)
        self.pairs_added += 1
        self._cached = None
        return True

    # -- cost -------------------------------------------------------------------------------------
    def _states(self, t: float, deltas: np.ndarray):
        """Camera states at t − δ_j for the candidates δ (n,): q (n, 4), c (n, 3), h (n,), position
        frame, interpolated between the cached grid samples (nlerp; the grid is the candidates' step).
        c and h are None when a sample has no position or the samples mix position frames."""
        step = self.config.step_s
        x = (t - deltas) / step                                                # (n,) grid coordinates
        i0 = np.floor(x).astype(np.int64)
        a = x - i0
        lo = int(i0.min())
        g = self._poses.fetch(lo, int(i0.max()) + 1)
        if g is None:
            return None
        Q, C, Hh, frames = g                                                   # (S, 4), (S, 3), (S,), (S,)
        k0 = i0 - lo
        q0, q1 = Q[k0], Q[k0 + 1]
        q1 = np.where(np.sum(q0 * q1, axis=1, keepdims=True) < 0, -q1, q1)   # shortest arc
        q = (1 - a)[:, None] * q0 + a[:, None] * q1
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        if frames[0] < 0 or np.any(frames != frames[0]):
            return q, None, None, None
        c = (1 - a)[:, None] * C[k0] + a[:, None] * C[k0 + 1]
        h = (1 - a) * Hh[k0] + a * Hh[k0 + 1]
        return q, c, h, int(frames[0])

    def homographies(self, t_prev: float, t_cur: float, deltas: np.ndarray | None = None) -> np.ndarray | None:
        """H_tel(δ_j) (n, 3, 3) for every candidate (or the offsets ``deltas``), or None when a pose is missing.

        Same maths as :class:`~dmtrack.geometry.homography.TelemetryHomography`, batched over δ::

            R = R_c2ᵀ R_c1,  t = R_c2ᵀ (c1 − c2),  n = −R_c1ᵀ e_d,  H = K (R − t nᵀ / h1) K⁻¹
        """
        deltas = self.grid if deltas is None else deltas
        s0 = self._states(t_prev, deltas)
        s1 = self._states(t_cur, deltas) if s0 is not None else None
        if s1 is None:
            return None
        R1 = quat_to_matrix(s0[0])                                             # (n, 3, 3) R_ned_c1
        R2 = quat_to_matrix(s1[0])
        M = np.einsum("nji,njk->nik", R2, R1)                                  # R2ᵀ R1
        if (self.config.use_translation and s0[1] is not None and s1[1] is not None and s0[3] == s1[3]):
            ok = s0[2] >= self._H.min_height_m                                 # (n,)
            tr = np.einsum("nji,nj->ni", R2, s0[1] - s1[1])                    # R2ᵀ (c1 − c2)
            nrm = -R1[:, 2, :]                                                 # world up in camera 1
            d = np.where(ok, s0[2], 1.0)
            M = M - np.where(ok[:, None, None], tr[:, :, None] * nrm[:, None, :] / d[:, None, None], 0.0)
        Hs = self._H.K @ M @ self._H.K_inv
        return Hs / Hs[:, 2:3, 2:3]

    def _rows(self, pair: _Pair) -> np.ndarray | None:
        """c_p(δ_j) (n_grid,) on the candidate grid, or None when a pose is missing. Once settled,
        only the candidates of ``_window`` are computed (NaN elsewhere): a third of the poses."""
        cols = np.arange(len(self.grid)) if self._window is None else self._window
        Hs = self.homographies(pair.t_prev, pair.t_cur, self.grid[cols])
        if Hs is None:
            return None
        warped = _apply(Hs, pair.src)                                          # (n, P, 2)
        row = np.full(len(self.grid), np.nan)
        if pair.kind == "image":
            e2 = np.sum((warped - pair.dst[None]) ** 2, axis=2)                # (n, G) |e_g|²
            row[cols] = np.minimum(np.median(e2, axis=1), self.config.cap_px ** 2)
            return row
        from scipy.spatial import cKDTree

        n, m = warped.shape[:2]
        d, _ = cKDTree(pair.dst).query(warped.reshape(-1, 2), k=1, distance_upper_bound=self._gate)
        d2 = np.minimum(d.reshape(n, m) ** 2, self._gate ** 2)                 # (n, M) nearest neighbour², truncated
        row[cols] = d2.mean(axis=1)
        return row

    # -- estimate ---------------------------------------------------------------------------------
    @property
    def n_pairs(self) -> int:
        return len(self._pairs)

    def cost_curve(self, smoothed: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(δ (n_grid,), C(δ) (n_grid,)): the mean cost over the pairs kept (diagnostics, plots)."""
        if not self._pairs:
            return self.grid.copy(), np.full(len(self.grid), np.nan)
        F = np.array([p.row for p in self._pairs])
        ok = np.all(np.isfinite(F), axis=0)                                   # the columns every pair has
        C = np.full(len(self.grid), np.nan)
        C[ok] = F[:, ok].mean(axis=0)
        if smoothed:
            C[ok] = _smooth(C[ok], self._kernel)
        return self.grid.copy(), C

    @property
    def estimate(self) -> LatencyEstimate:
        """The current :class:`LatencyEstimate` over the pairs kept."""
        if self._cached is None:
            self._cached = self._estimate()
        return self._cached

    def _fit(self, C: np.ndarray, grid: np.ndarray, near: float | None = None) -> tuple[float, float, float, bool]:
        Cs = _smooth(C, self._kernel)
        if near is not None:   # the jackknife: the local minimum within ± jackknife_window_s of the full estimate
            Cs = np.where(np.abs(grid - near) <= self.config.jackknife_window_s, Cs, np.inf)
        return _parabola_min(grid, Cs, self.config.fit_halfwidth_s)

    def _estimate(self) -> LatencyEstimate:
        c = self.config
        n = len(self._pairs)
        kind = self.kind
        if n == 0:
            return LatencyEstimate(None, 0.0, False, 0, kind, reason="no pairs")
        F = np.array([p.row for p in self._pairs])                              # (n, n_grid)
        ok = np.all(np.isfinite(F), axis=0)          # settled pairs have the window's columns only
        if ok.sum() < 3:
            return LatencyEstimate(None, 0.0, False, n, kind, reason="no candidate common to the pairs")
        grid, F = self.grid[ok], F[:, ok]
        value, a, cmin, interior = self._fit(F.mean(axis=0), grid)
        sens = math.sqrt(max(a, 0.0)) * 0.010                                  # RMS px per 10 ms
        sens_mrad = 1000.0 * sens / self._H.K[0, 0]                            # the same as an angle
        # delete-one-block jackknife over contiguous blocks of pairs
        B = min(c.jackknife_blocks, n)
        stderr, far = math.inf, []
        if B >= 2:
            blocks = np.array_split(np.arange(n), B)
            total = F.sum(axis=0)
            loo = [(total - F[b].sum(axis=0)) / (n - len(b)) for b in blocks]
            vals = np.array([self._fit(C, grid, near=value)[0] for C in loo])
            stderr = float(math.sqrt((B - 1) / B * np.sum((vals - vals.mean()) ** 2)))
            # a second valley: some leave-one-block-out cost has its global minimum elsewhere
            far = [g for g in (self._fit(C, grid)[0] for C in loo) if abs(g - value) > c.jackknife_window_s]
        conf = 1.0 / (1.0 + (stderr / c.confidence_scale_s) ** 2) * min(1.0, sens_mrad / c.min_sensitivity_mrad) ** 2
        if n < c.min_pairs:
            reason = f"only {n} pairs (< {c.min_pairs})"
        elif sens_mrad < c.min_sensitivity_mrad:
            reason = (f"the camera barely rotates: a 10 ms error moves the image {sens:.2f} px = {sens_mrad:.2f} mrad "
                      f"(< {c.min_sensitivity_mrad} mrad): hovering, or a gimbal holding the view steady")
        elif not interior:
            reason = f"cost minimum at the edge of the searched range [{1000 * grid[0]:.0f}, {1000 * grid[-1]:.0f}] ms"
        elif far:
            reason = (f"ambiguous: without one block of pairs the cost minimum moves to {1000 * far[0]:.1f} ms "
                      f"(vs {1000 * value:.1f} ms)")
        elif not stderr <= c.max_stderr_s:
            reason = f"standard error {1000 * stderr:.1f} ms > {1000 * c.max_stderr_s:.1f} ms"
        else:
            reason = "ok"
        ok = reason == "ok"
        provisional = float(value) if ok or (reason.startswith("standard error") and stderr <= c.max_provisional_stderr_s) else None
        return LatencyEstimate(
            value_s=float(value) if ok else None, confidence=float(conf if ok else min(conf, 0.2)), observable=ok,
            n=n, kind=kind, stderr_s=stderr, sensitivity_px=sens, sensitivity_mrad=sens_mrad, candidate_s=float(value), cost_min=float(cmin),
            provisional_s=provisional,
            reason=reason,
        )

    def summary(self) -> dict:
        """The estimate and the pair counts, for a run summary (JSON-friendly)."""
        e = self.estimate
        return {"kind": e.kind, "value_s": e.value_s, "confidence": e.confidence, "observable": e.observable,
                "pairs": e.n, "pairs_seen": self.pairs_seen, "skipped": dict(self.skipped), "stderr_s": e.stderr_s,
                "sensitivity_px": e.sensitivity_px, "sensitivity_mrad": e.sensitivity_mrad, "candidate_s": e.candidate_s,
                "provisional_s": e.provisional_s, "reason": e.reason}


def _apply(Hs: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (P, 2) through homographies (n, 3, 3) → (n, P, 2)."""
    ph = np.concatenate([pts, np.ones((len(pts), 1))], axis=1)                 # (P, 3)
    q = np.einsum("nij,pj->npi", Hs, ph)                                       # (n, P, 3)
    return q[..., :2] / q[..., 2:3]


def _quat(R: np.ndarray) -> tuple[float, float, float, float]:
    """(w, x, y, z) of one rotation matrix (Shepperd's method in plain math; = rotations.matrix_to_quat
    up to sign, ≈ 10× faster for one matrix)."""
    m00, m01, m02 = float(R[0, 0]), float(R[0, 1]), float(R[0, 2])
    m10, m11, m12 = float(R[1, 0]), float(R[1, 1]), float(R[1, 2])
    m20, m21, m22 = float(R[2, 0]), float(R[2, 1]), float(R[2, 2])
    tr = m00 + m11 + m22
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        return 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    if m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        return (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    if m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        return (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
    return (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s


def _boxcar(width_s: float, step_s: float) -> np.ndarray:
    """Trapezoid weights (K,) of a boxcar ``width_s`` wide on a grid of ``step_s`` (sum 1)."""
    m = int(round(width_s / step_s / 2))
    if m < 1:
        return np.ones(1)
    w = np.ones(2 * m + 1)
    w[0] = w[-1] = 0.5
    return w / w.sum()


def _smooth(C: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """C (n,) convolved with a symmetric kernel, the ends padded with the end values."""
    m = len(kernel) // 2
    if m == 0:
        return C
    padded = np.concatenate([np.full(m, C[0]), C, np.full(m, C[-1])])
    return np.convolve(padded, kernel, mode="valid")


def _parabola_min(deltas: np.ndarray, C: np.ndarray, halfwidth: float) -> tuple[float, float, float, bool]:
    """Least-squares parabola C ≈ C_min + a (δ − δ̂)² to the samples within ± halfwidth of argmin C.

    Returns (δ̂, a px²/s², C_min, interior): δ̂ is clamped to the samples used; interior is False
    when the minimum is at either end of ``deltas`` or the fit is not convex.
    """
    j = int(np.argmin(C))
    n = len(C)
    interior = 0 < j < n - 1
    sel = np.flatnonzero((np.abs(deltas - deltas[j]) <= halfwidth + 1e-12) & np.isfinite(C))
    if len(sel) < 3:
        return float(deltas[j]), 0.0, float(C[j]), False
    x = deltas[sel] - deltas[j]
    A = np.stack([x * x, x, np.ones_like(x)], axis=1)
    (qa, qb, qc), *_ = np.linalg.lstsq(A, C[sel], rcond=None)
    if qa <= 0:
        return float(deltas[j]), 0.0, float(C[j]), False
    xm = float(np.clip(-qb / (2 * qa), x.min(), x.max()))
    return float(deltas[j] + xm), float(qa), float(qc - qb * qb / (4 * qa)), interior


#: pairs before an online estimate is used: a provisional one (not observable: only its standard error
#: too large) from ONLINE_MIN_PAIRS, an observable one from ONLINE_MIN_PAIRS_OBSERVABLE
ONLINE_MIN_PAIRS = 60
ONLINE_MIN_PAIRS_OBSERVABLE = 16


def online_value(est: LatencyEstimate, in_use_s: float, adopted: bool, camera_latency_s: float | None) -> float | None:
    """The latency an online user (dmtrack-companion, ``dmtrack track --latency auto``) should switch
    to now, or None to keep ``in_use_s``.

    Observable estimates are adopted from ``ONLINE_MIN_PAIRS_OBSERVABLE`` pairs on: every frame
    before that is compensated with a guessed delay (0 s), and on a turning camera those frames
    cost identities (tune split, jerky: +3.8 HOTA against waiting for 60 pairs; bench/RESULTS_suite.md).
    "Observable" already demands the camera's rotation to make δ visible, one valley under every
    leave-one-block-out cost and a small standard error. A merely provisional value (no
    camera.yaml latency_s to fall back on) waits for ``ONLINE_MIN_PAIRS``: early estimates from a few
    pairs on a nearly still camera can have a spurious minimum (the hover demo at 17–20 image pairs),
    and there a wrong δ costs little anyway. A change is made only by more than the standard error.
    """
    value = est.provisional_s if (est.observable or camera_latency_s is None) else None
    if value is None or est.n < (ONLINE_MIN_PAIRS_OBSERVABLE if est.observable else ONLINE_MIN_PAIRS):
        return None
    if adopted and abs(value - in_use_s) < max(1e-3, est.stderr_s):
        return None
    return float(value)
