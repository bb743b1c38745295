"""Detector-noise models: ground-truth boxes → plausible detector output (MOT det rows).

Two models of different structure, chosen by the type of the spec (ScenarioConfig.detector):

**clean** (:class:`~companion.sim.config.DetectorNoise`). For a gt box of size s = sqrt(w h) (clipped, pixels), occlusion o and truncation τ:

* detection probability  p = p_max · (1 - 2^{-(s / s_half)²}) · (1 - o)^γ · (1 - τ/2);
* dropouts: a track not in a dropout enters one with probability dropout_start · (1 + 4·(1-p))
  per frame and stays out for a geometric number of frames (mean dropout_mean_frames);
* localisation jitter: centre σ = jitter_centre · s · (1 + 6/s), width/height log-normal σ =
  jitter_size · (1 + 6/s);
* score: z = 2.5 · logit(p) + N(0, 0.8) shifted so that a share ``low_score_share`` of the true
  detections falls below 0.5 (small and occluded objects first), score = sigmoid(z) in
  [0.05, 0.99] — ByteTrack's second, low-score stage then has work to do;
* false positives, fp_per_frame rows per frame on average: two thirds last one frame (random
  place, log-normal size around 14 px, score ~ Beta(1.5, 6)), one third come from "ghosts" that
  persist 5–30 frames near a fixed image position (score ~ Beta(2.5, 4)); plus occasional
  duplicate half-boxes on large objects.

**visdrone** (:class:`~companion.sim.config.VisDroneDetector`), what a detector trained on
VisDrone does on UAV video (25–35 % of gt boxes missed, 5–8 false positives per frame):

* per object a hardness h ~ N(0, hardness_sigma²) drawn once; the stationary detection
  probability is p = σ(logit(p_max · p_size · (1 - o)^γ · (1 - τ/2)) + h) with
  p_size = 1 / (1 + (s_half / s)^k);
* misses are a two-state Markov chain per object with stationary share p and persistence ρ:
  P(det_t | det_{t-1}) = p + ρ(1 - p), P(det_t | miss_{t-1}) = p(1 - ρ) (mean run of misses
  1 / (p(1 - ρ)) frames: long gaps on small, hard objects);
* jitter: an AR(1) state e_t = c e_{t-1} + sqrt(1 - c²) ξ per object (4 values), centre offset
  e · (jitter_rel · s + jitter_px), log width/height e · (size_rel + size_px / s): the relative
  error grows as the object shrinks and is correlated over frames (a detector's bias);
* score = σ(score_true + score_size_gain · log2(s / 20) + h / 2 + N(0, score_sigma²)) for true
  boxes and σ(score_fp + N(0, score_sigma²)) for false ones: the two overlap, so no score
  threshold separates them;
* false positives, fp_per_frame per frame: a share fp_ground_share on fixed ground clutter sites
  (trees, roof objects; projected by the caller, they move with the camera), each site a Markov
  chain (persistence ρ) firing with the probability that gives that share, with a per-site
  score offset; the rest random boxes of log-normal size around fp_size_px, one frame each.
"""
from __future__ import annotations

import math

import numpy as np

from companion.sim.config import DetectorNoise, VisDroneDetector

__all__ = ["simulate_detections"]


GHOST_MIN, GHOST_MAX = 5, 30
GHOST_MEAN_FRAMES = (GHOST_MIN + GHOST_MAX) / 2


def _fp_size(rng: np.random.Generator, median_px: float = 14.0) -> tuple[float, float]:
    """Clutter box (w, h): log-normal size around median_px, log-normal aspect ratio."""
    size = float(np.exp(rng.normal(math.log(median_px), 0.5)))
    ar = float(np.exp(rng.normal(0, 0.4)))
    return size * math.sqrt(ar), size / math.sqrt(ar)


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def simulate_detections(frames: list, ids_of: list, spec: DetectorNoise | VisDroneDetector, width: int, height: int,
                        rng: np.random.Generator, clutter: list | None = None) -> tuple[np.ndarray, dict]:
    """frames[f] = FrameTruth, ids_of[f] = (M,) gt ids; clutter[f] = (site ids (K,), xyxy (K, 4))
    of the ground clutter sites in view (visdrone model; None: no ground clutter). Returns (rows
    (K, 7) [frame, x, y, w, h, score, is_true], stats)."""
    rows = []
    if not spec.enabled:
        for f, (tr, ids) in enumerate(zip(frames, ids_of)):
            for b in tr.box:
                rows.append([f + 1, b[0], b[1], b[2] - b[0], b[3] - b[1], 1.0, 1])
        arr = np.asarray(rows, float).reshape(-1, 7)
        return arr, {"gt": len(arr), "missed": 0, "true_det": len(arr), "false_pos": 0, "low_score_true": 0}
    if isinstance(spec, VisDroneDetector):
        return _visdrone(frames, ids_of, spec, width, height, rng, clutter)
    dropout: dict[int, int] = {}
    true_rows, logits = [], []
    n_gt = n_missed = 0
    for f, (tr, ids) in enumerate(zip(frames, ids_of)):
        if len(ids) == 0:
            continue
        b = tr.box
        w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
        s = np.sqrt(np.maximum(w * h, 1e-6))
        p = spec.p_max * (1 - 2.0 ** (-(s / spec.size_half_px) ** 2)) * (1 - tr.occlusion) ** spec.occlusion_power
        p *= 1 - 0.5 * tr.truncation
        u = rng.random(len(ids))
        u2 = rng.random(len(ids))
        for k, tid in enumerate(ids):
            n_gt += 1
            left = dropout.get(int(tid), 0)
            if left > 0:
                dropout[int(tid)] = left - 1
                n_missed += 1
                continue
            if u2[k] < spec.dropout_start * (1 + 4 * (1 - p[k])):
                dropout[int(tid)] = int(rng.geometric(1.0 / max(spec.dropout_mean_frames, 1.0)))
                n_missed += 1
                continue
            if u[k] > p[k]:
                n_missed += 1
                continue
            rel = 1 + 6.0 / s[k]
            cx = (b[k, 0] + b[k, 2]) / 2 + rng.normal(0, spec.jitter_centre * s[k] * rel)
            cy = (b[k, 1] + b[k, 3]) / 2 + rng.normal(0, spec.jitter_centre * s[k] * rel)
            ww = w[k] * math.exp(rng.normal(0, spec.jitter_size * rel))
            hh = h[k] * math.exp(rng.normal(0, spec.jitter_size * rel))
            true_rows.append([f + 1, cx - ww / 2, cy - hh / 2, ww, hh])
            pk = min(max(p[k], 1e-3), 1 - 1e-3)
            logits.append(2.5 * math.log(pk / (1 - pk)) + rng.normal(0, 0.8))
        # duplicates on large objects
        for k in np.flatnonzero((s > 40) & (rng.random(len(ids)) < 0.02)):
            x0 = b[k, 0] + rng.uniform(0, 0.4) * w[k]
            y0 = b[k, 1] + rng.uniform(0, 0.4) * h[k]
            rows.append([f + 1, x0, y0, 0.55 * w[k], 0.55 * h[k], float(rng.uniform(0.1, 0.45)), 0])
    n_true = len(true_rows)
    n_low = 0
    if n_true:
        z = np.asarray(logits)
        shift = np.quantile(z, spec.low_score_share) if 0 < spec.low_score_share < 1 else 0.0
        scores = np.clip(_sigmoid(z - shift), 0.05, 0.99)
        n_low = int(np.sum(scores < 0.5))
        for r, sc in zip(true_rows, scores):
            rows.append(r + [float(sc), 1])
    # false positives
    ghosts: list[list] = []
    n_fp = 0
    for f in range(len(frames)):
        for g in list(ghosts):
            g[4] -= 1
            if g[4] <= 0:
                ghosts.remove(g)
                continue
            cx, cy, ww, hh = g[0] + rng.normal(0, 1.0), g[1] + rng.normal(0, 1.0), g[2], g[3]
            rows.append([f + 1, cx - ww / 2, cy - hh / 2, ww, hh, float(np.clip(g[5] + rng.normal(0, 0.05), 0.05, 0.95)), 0])
            n_fp += 1
        # one-frame clutter: Poisson(2/3 λ) per frame
        for _ in range(rng.poisson(spec.fp_per_frame * 2 / 3)):
            ww, hh = _fp_size(rng)
            cx, cy = rng.uniform(0, width), rng.uniform(0, height)
            rows.append([f + 1, cx - ww / 2, cy - hh / 2, ww, hh, float(rng.beta(1.5, 6)), 0])
            n_fp += 1
        # ghosts: births at λ/3 / mean length so they add ≈ λ/3 rows per frame
        for _ in range(rng.poisson(spec.fp_per_frame / 3 / GHOST_MEAN_FRAMES)):
            ww, hh = _fp_size(rng)
            ghosts.append([rng.uniform(0, width), rng.uniform(0, height), ww, hh,
                           int(rng.integers(GHOST_MIN, GHOST_MAX + 1)), float(rng.beta(2.5, 4))])
    stats = {"gt": n_gt, "missed": n_missed, "true_det": n_true, "false_pos": n_fp, "low_score_true": n_low}
    return _finish(rows, width, height), stats


def _finish(rows: list, width: int, height: int) -> np.ndarray:
    """Rows clipped to the image, boxes under 1 px dropped, sorted by frame then score (desc)."""
    arr = np.asarray(rows, float).reshape(-1, 7)
    x0 = np.clip(arr[:, 1], 0, width)
    y0 = np.clip(arr[:, 2], 0, height)
    x1 = np.clip(arr[:, 1] + arr[:, 3], 0, width)
    y1 = np.clip(arr[:, 2] + arr[:, 4], 0, height)
    arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4] = x0, y0, x1 - x0, y1 - y0
    arr = arr[(arr[:, 3] >= 1) & (arr[:, 4] >= 1)]
    return arr[np.lexsort((-arr[:, 5], arr[:, 0]))]


def _markov(prev: bool | None, p: float, rho: float, u: float) -> bool:
    """One step of the two-state chain with stationary share p and persistence rho."""
    if prev is None:
        return u < p
    return u < (p + rho * (1 - p) if prev else p * (1 - rho))


def _logit(p):
    p = np.clip(p, 1e-4, 1 - 1e-4)
    return np.log(p / (1 - p))


def _visdrone(frames: list, ids_of: list, spec: VisDroneDetector, width: int, height: int,
              rng: np.random.Generator, clutter: list | None) -> tuple[np.ndarray, dict]:
    """The visdrone model (module docstring)."""
    rows = []
    hard: dict[int, float] = {}
    state: dict[int, bool] = {}
    jit: dict[int, np.ndarray] = {}
    c = spec.jitter_corr
    n_gt = n_missed = n_true = n_low = n_fp = 0
    for f, (tr, ids) in enumerate(zip(frames, ids_of)):
        if len(ids) == 0:
            continue
        b = tr.box
        w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
        s = np.sqrt(np.maximum(w * h, 1e-6))
        p_size = 1.0 / (1.0 + (spec.size_half_px / s) ** spec.size_power)
        base = _logit(spec.p_max * p_size * (1 - tr.occlusion) ** spec.occlusion_power * (1 - 0.5 * tr.truncation))
        u = rng.random(len(ids))
        for k, tid in enumerate(int(t) for t in ids):
            n_gt += 1
            if tid not in hard:
                hard[tid] = float(rng.normal(0, spec.hardness_sigma))
                jit[tid] = rng.normal(0, 1, 4)
            else:
                jit[tid] = c * jit[tid] + math.sqrt(1 - c * c) * rng.normal(0, 1, 4)
            p = float(_sigmoid(base[k] + hard[tid]))
            det = _markov(state.get(tid), p, spec.persistence, u[k])
            state[tid] = det
            if not det:
                n_missed += 1
                continue
            e = jit[tid]
            sc = spec.jitter_rel * s[k] + spec.jitter_px
            ss = spec.size_rel + spec.size_px / s[k]
            cx = (b[k, 0] + b[k, 2]) / 2 + e[0] * sc
            cy = (b[k, 1] + b[k, 3]) / 2 + e[1] * sc
            ww, hh = w[k] * math.exp(e[2] * ss), h[k] * math.exp(e[3] * ss)
            z = spec.score_true + spec.score_size_gain * math.log2(s[k] / 20.0) + 0.5 * hard[tid] + rng.normal(0, spec.score_sigma)
            score = float(np.clip(_sigmoid(z), 0.02, 0.98))
            n_true += 1
            n_low += score < 0.5
            rows.append([f + 1, cx - ww / 2, cy - hh / 2, ww, hh, score, 1])
        # ids not in view this frame restart their chain when they come back
        for tid in set(state) - set(int(t) for t in ids):
            del state[tid]
    lam_ground = spec.fp_per_frame * spec.fp_ground_share if clutter is not None else 0.0
    lam_random = spec.fp_per_frame - lam_ground
    fire: dict[int, bool] = {}
    site_score: dict[int, float] = {}
    for f in range(len(frames)):
        for _ in range(rng.poisson(lam_random)):
            ww, hh = _fp_size(rng, spec.fp_size_px)
            cx, cy = rng.uniform(0, width), rng.uniform(0, height)
            rows.append([f + 1, cx - ww / 2, cy - hh / 2, ww, hh, float(np.clip(_sigmoid(rng.normal(spec.score_fp, spec.score_sigma)), 0.02, 0.98)), 0])
            n_fp += 1
        if lam_ground <= 0:
            continue
        sites, boxes = clutter[f]
        if len(sites) == 0:
            fire.clear()
            continue
        q = min(1.0, lam_ground / len(sites))
        u = rng.random(len(sites))
        now = {}
        for k, sid in enumerate(int(x) for x in sites):
            on = _markov(fire.get(sid), q, spec.persistence, u[k])
            now[sid] = on
            if not on:
                continue
            if sid not in site_score:
                site_score[sid] = float(rng.normal(spec.score_fp, spec.score_sigma))
            bx = boxes[k] + rng.normal(0, 1.0, 4)
            z = site_score[sid] + rng.normal(0, 0.5)
            rows.append([f + 1, bx[0], bx[1], bx[2] - bx[0], bx[3] - bx[1], float(np.clip(_sigmoid(z), 0.02, 0.98)), 0])
            n_fp += 1
        fire = now
    stats = {"gt": n_gt, "missed": n_missed, "true_det": n_true, "false_pos": n_fp, "low_score_true": int(n_low)}
    return _finish(rows, width, height), stats
