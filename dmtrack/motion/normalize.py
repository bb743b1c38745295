"""State normalisation shared, byte for byte, by training (dmtrack.train) and inference (learned.py).

Pure numpy (no torch), so the tracker's preallocated arrays go in without per-track work.

Every track gets an affine frame taken from the most recent history entry X_T = [cx0, cy0, a0, h0, ...]:
    offset = [cx0, cy0, a0, h0, 0, 0, 0, 0]          (N, 8)
    scale  = [s,   s,   r,  s,  s, s, r, s],  s = max(h0, MIN_HEIGHT), r = max(a0, MIN_ASPECT)   (N, 8)
    x_n    = (x - offset) / scale
i.e. positions relative to the last box centre and height, in units of the box height; the aspect
ratio relative to the last one; velocities per frame in box heights per
frame; the aspect ratio and its velocity relative to the last aspect ratio. The same transform applies to the history, the Kalman prior mean and the target; σ is only
divided by the scale and floored at SIGMA_MIN (the gate's σ head has the same ε, so σ_fuse ≥ 5e-3
box heights and the NLL stays bounded). Normalised history and Kalman inputs are clipped to ±CLIP so an outlier
(a wild detection, a tiny box) cannot blow up the network.

The learned predictor outputs a residual on top of the constant-velocity guess from the last entry:
    x_cv = [cx0 + vx0, cy0 + vy0, a0 + va0, h0 + vh0, vx0, vy0, va0, vh0]
so x_mam = x_cv,n + residual, and an untrained (zero-head) model is exactly constant velocity.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NORMALIZATION_VERSION = 1  # bump when anything below changes; weights record it
MIN_HEIGHT = 1.0  # px, floor on the scale
MIN_ASPECT = 0.1  # floor on the aspect-ratio scale
CLIP = 20.0  # box heights (normalised units)
SIGMA_MIN = 5e-3  # floor on the normalised Kalman σ (its va entry is ~1e-5: an unbounded NLL otherwise)
_PIXEL_DIMS = np.array([1, 1, 0, 1, 1, 1, 0, 1], dtype=bool)  # dims measured in pixels


@dataclass(frozen=True)
class Normalized:
    """Network inputs (float32) and the per-track frame to map outputs back.

    history (N, T, 8), cv (N, 8) constant-velocity guess, kalman (N, 8), kalman_sigma (N, 8);
    offset (N, 8), scale (N, 8) float64.
    """

    history: np.ndarray
    cv: np.ndarray
    kalman: np.ndarray
    kalman_sigma: np.ndarray
    offset: np.ndarray
    scale: np.ndarray


def frame_of(last: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """last (N, 8) most recent history entries -> (offset (N, 8), scale (N, 8))."""
    n = len(last)
    offset = np.zeros((n, 8))
    offset[:, :4] = last[:, :4]
    s = np.maximum(last[:, 3], MIN_HEIGHT)
    r = np.maximum(last[:, 2], MIN_ASPECT)
    scale = np.where(_PIXEL_DIMS, s[:, None], r[:, None])
    return offset, scale


def constant_velocity(last: np.ndarray) -> np.ndarray:
    """x_cv (N, 8) in absolute units from the last entries (N, 8)."""
    return np.concatenate([last[:, :4] + last[:, 4:], last[:, 4:]], axis=1)


def normalize(histories: np.ndarray, kalman_state: np.ndarray, kalman_sigma: np.ndarray) -> Normalized:
    """histories (N, T, 8), kalman_state (N, 8), kalman_sigma (N, 8), absolute -> Normalized."""
    histories = np.asarray(histories, dtype=np.float64)
    last = histories[:, -1]  # (N, 8)
    offset, scale = frame_of(last)
    hist = np.clip((histories - offset[:, None]) / scale[:, None], -CLIP, CLIP)  # (N, T, 8)
    cv = (constant_velocity(last) - offset) / scale  # (N, 8)
    kal = np.clip((np.asarray(kalman_state, dtype=np.float64) - offset) / scale, -CLIP, CLIP)
    sig = np.clip(np.asarray(kalman_sigma, dtype=np.float64) / scale, SIGMA_MIN, CLIP)
    f32 = np.float32
    return Normalized(hist.astype(f32), cv.astype(f32), kal.astype(f32), sig.astype(f32), offset, scale)


def normalize_target(target: np.ndarray, offset: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """True next state (N, 8), absolute -> normalised float32 (not clipped: the loss sees the truth)."""
    return ((np.asarray(target, dtype=np.float64) - offset) / scale).astype(np.float32)


def denormalize(state_n: np.ndarray, sigma_n: np.ndarray, offset: np.ndarray, scale: np.ndarray):
    """Network outputs (N, 8) normalised -> (state (N, 8), sigma (N, 8)) absolute float64."""
    state = np.asarray(state_n, dtype=np.float64) * scale + offset
    sigma = np.asarray(sigma_n, dtype=np.float64) * scale
    return state, sigma
