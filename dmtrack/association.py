"""Uncertainty-aware association: which detection continues which track.

For N predicted tracks and M detections every function returns an (N, M) matrix.

    IoU(i, j)       overlap of the predicted box of track i and detection j
    TrendSim(i, j)  cos(v_track, v_det) on (cx, cy), with
                      v_track = x̂_t − x̂_{t−1}   the motion the prediction implies
                      v_det   = x_det − x̂_{t−1}  the motion the match would imply.
                    The paper writes v_det = x̂_t − x_det, which is zero for a perfect match and
                    points the wrong way; we use the reading above. The cosine is taken as
                    a·b / (|a||b| + σ̄_i²): the direction of a displacement smaller than the
                    track's own position uncertainty σ̄ carries no information, so the term fades
                    smoothly to 0 (neutral) for slow or stationary tracks (and is defined for a
                    zero vector) instead of letting detection jitter pick the match.
    Penalty(i, j)   exp(−‖p̂_i − p_det,j‖² / σ̄_i²),  σ̄ = (σ_cx + σ_cy) / 2   (Gaussian on the centre)

    score = w_iou · IoU + w_trend · TrendSim + w_penalty · Penalty      (paper: 0.7, 0.2, 0.1)

Pairs with IoU below the stage's threshold are never matched; the rest are assigned by maximising
the total score (Hungarian, scipy.optimize.linear_sum_assignment).

σ̄ for fast apparent motion (TrackerConfig.uam_sigma = "innovation"): the paper's σ̄ is the
prediction's own spread. Where the detection can land is wider: the detector's noise adds (the
Kalman innovation S = H P Hᵀ + R), and a constant-velocity prediction is off by a share κ of the
per-frame displacement when the object or the camera accelerates (turns, yaw steps), so

    σ_k² = σ_pred,k² + σ_R,k² + (κ · v_k)²        k ∈ {x, y},  v = x̂_t − x̂_{t−1} (px/frame)

(`innovation_sigma`). At 20 px/frame and κ = 0.5 the true detection of a turning track is then
within ~1 σ̄ instead of ~10, so the Penalty separates it from a neighbour again, and TrendSim's
fade-out (which ignores displacements below σ̄) stays out of the way of fast tracks.

Ablation modes (`assoc`): "iou" scores by IoU only, "sigma" by the Penalty only, "uam" the full
score; the IoU gate applies in every mode.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from dmtrack.boxes import iou_matrix

ASSOC_MODES = ("iou", "sigma", "uam")


def trend_similarity(prev_centre: np.ndarray, pred_centre: np.ndarray, det_centre: np.ndarray,
                     sigma_bar: np.ndarray | float = 1.0) -> np.ndarray:
    """prev_centre, pred_centre (N, 2); det_centre (M, 2); sigma_bar (N,) px -> cosines (N, M) in [−1, 1]."""
    trend, _ = _trend_and_distance(prev_centre, pred_centre, det_centre, np.broadcast_to(sigma_bar, (len(pred_centre),)))
    return trend


def innovation_sigma(sigma_pred: np.ndarray, sigma_meas: np.ndarray, velocity: np.ndarray, gain: float) -> np.ndarray:
    """σ per centre axis for fast apparent motion (module docstring): sigma_pred, sigma_meas,
    velocity (N, 2) px, px, px/frame; gain κ >= 0 -> (N, 2) px."""
    return np.sqrt(sigma_pred**2 + sigma_meas**2 + (gain * velocity) ** 2)


def gaussian_penalty(pred_centre: np.ndarray, sigma_centre: np.ndarray, det_centre: np.ndarray) -> np.ndarray:
    """pred_centre (N, 2), sigma_centre (N, 2) [σ_cx, σ_cy] px, det_centre (M, 2) -> (N, M) in (0, 1]."""
    d2 = ((pred_centre[:, None, :] - det_centre[None, :, :]) ** 2).sum(axis=2)  # (N, M)
    sigma_bar = _sigma_bar(sigma_centre)[:, None]  # (N, 1)
    return np.exp(-d2 / sigma_bar**2)


def _sigma_bar(sigma_centre: np.ndarray) -> np.ndarray:
    """σ̄ = (σ_cx + σ_cy) / 2, floored away from zero: (N, 2) -> (N,)."""
    return np.maximum((sigma_centre[:, 0] + sigma_centre[:, 1]) / 2, 1e-6)


def _trend_and_distance(prev_centre, pred_centre, det_centre, sigma_bar):
    """TrendSim (N, M) and the squared centre distance ‖p̂ − p_det‖² (N, M), sharing temporaries:
    p̂ − p_det = v_track − v_det, so ‖p̂ − p_det‖² = |v_track|² − 2 v_track·v_det + |v_det|²."""
    vt = pred_centre - prev_centre  # (N, 2)
    vdx = det_centre[None, :, 0] - prev_centre[:, None, 0]  # (N, M)
    vdy = det_centre[None, :, 1] - prev_centre[:, None, 1]
    dot = vdx * vt[:, 0:1] + vdy * vt[:, 1:2]
    nd2 = vdx * vdx + vdy * vdy
    nt2 = (vt * vt).sum(axis=1)[:, None]  # (N, 1)
    trend = dot / (np.sqrt(nt2 * nd2) + (sigma_bar**2)[:, None])
    d2 = np.maximum(nt2 - 2 * dot + nd2, 0.0)
    return trend, d2


def association_score(
    mode: str,
    pred_xyxy: np.ndarray,
    prev_centre: np.ndarray,
    sigma_centre: np.ndarray,
    det_xyxy: np.ndarray,
    weights: tuple[float, float, float] = (0.7, 0.2, 0.1),
) -> tuple[np.ndarray, np.ndarray]:
    """Score matrix (N, M) for the given mode, and the IoU matrix (N, M) used for gating."""
    if mode not in ASSOC_MODES:
        raise ValueError(f"unknown association mode {mode!r}; valid: {', '.join(ASSOC_MODES)}")
    iou = iou_matrix(pred_xyxy, det_xyxy)
    if mode == "iou":
        return iou, iou
    pred_centre = (pred_xyxy[:, :2] + pred_xyxy[:, 2:]) / 2
    det_centre = (det_xyxy[:, :2] + det_xyxy[:, 2:]) / 2
    sigma_bar = _sigma_bar(sigma_centre)
    trend, d2 = _trend_and_distance(prev_centre, pred_centre, det_centre, sigma_bar)
    penalty = np.exp(-d2 / (sigma_bar**2)[:, None])
    if mode == "sigma":
        return penalty, iou
    w_iou, w_trend, w_pen = weights
    return w_iou * iou + w_trend * trend + w_pen * penalty, iou


def assign(score: np.ndarray, allowed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximum-score one-to-one assignment over the allowed pairs.

    score, allowed (N, M). Returns (matches (K, 2) [track, det], unmatched tracks, unmatched dets).
    """
    n, m = score.shape
    if n == 0 or m == 0 or not allowed.any():
        return np.zeros((0, 2), dtype=np.int64), np.arange(n), np.arange(m)
    # Forbidden pairs get a cost no allowed pair can reach, then are dropped after solving.
    cost = np.where(allowed, -score, 1e6)
    rows, cols = linear_sum_assignment(cost)
    keep = allowed[rows, cols]
    matches = np.stack([rows[keep], cols[keep]], axis=1).astype(np.int64)
    track_free = np.ones(n, bool)
    track_free[matches[:, 0]] = False
    det_free = np.ones(m, bool)
    det_free[matches[:, 1]] = False
    return matches, np.flatnonzero(track_free), np.flatnonzero(det_free)
