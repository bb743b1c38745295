"""Detector-noise model: ground-truth boxes → plausible detector output (MOT det rows).

For a gt box of size s = sqrt(w h) (clipped, pixels), occlusion o and truncation τ:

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
"""
from __future__ import annotations

import math

import numpy as np

from companion.sim.config import DetectorNoise

__all__ = ["simulate_detections"]


GHOST_MIN, GHOST_MAX = 5, 30
GHOST_MEAN_FRAMES = (GHOST_MIN + GHOST_MAX) / 2


def _fp_size(rng: np.random.Generator) -> tuple[float, float]:
    """Clutter box (w, h): log-normal size around 14 px, log-normal aspect ratio."""
    size = float(np.exp(rng.normal(math.log(14.0), 0.5)))
    ar = float(np.exp(rng.normal(0, 0.4)))
    return size * math.sqrt(ar), size / math.sqrt(ar)


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def simulate_detections(frames: list, ids_of: list, spec: DetectorNoise, width: int, height: int,
                        rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """frames[f] = FrameTruth, ids_of[f] = (M,) gt ids. Returns (rows (K, 7) [frame, x, y, w, h,
    score, is_true], stats)."""
    rows = []
    if not spec.enabled:
        for f, (tr, ids) in enumerate(zip(frames, ids_of)):
            for b in tr.box:
                rows.append([f + 1, b[0], b[1], b[2] - b[0], b[3] - b[1], 1.0, 1])
        arr = np.asarray(rows, float).reshape(-1, 7)
        return arr, {"gt": len(arr), "missed": 0, "true_det": len(arr), "false_pos": 0, "low_score_true": 0}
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
    arr = np.asarray(rows, float).reshape(-1, 7)
    # clip to the image
    x0 = np.clip(arr[:, 1], 0, width)
    y0 = np.clip(arr[:, 2], 0, height)
    x1 = np.clip(arr[:, 1] + arr[:, 3], 0, width)
    y1 = np.clip(arr[:, 2] + arr[:, 4], 0, height)
    arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4] = x0, y0, x1 - x0, y1 - y0
    arr = arr[(arr[:, 3] >= 1) & (arr[:, 4] >= 1)]
    arr = arr[np.lexsort((-arr[:, 5], arr[:, 0]))]
    stats = {"gt": n_gt, "missed": n_missed, "true_det": n_true, "false_pos": n_fp, "low_score_true": n_low}
    return arr, stats
