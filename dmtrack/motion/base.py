"""The motion-model interface the tracker calls once per frame for all live tracks.

Glossary: N live tracks, T history length (8), D = 8 state dimensions
[cx, cy, a, h, vx, vy, va, vh] (pixels, aspect ratio w/h, pixels; velocities per frame).
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class MotionModel(ABC):
    """Predicts every track's next state from its recent history and the Kalman prior.

    predict(histories (N, T, 8), lengths (N,), kalman_state (N, 8), kalman_sigma (N, 8),
            since (N,) | None, missing (N, T) | None) -> (state (N, 8), sigma (N, 8))

    histories[:, -1] is the most recent entry (the frame before the one being predicted); entries
    older than lengths[i] are padding (the oldest real entry repeated with zero velocity, see
    dmtrack.motion.history). kalman_state is the Kalman prior mean and kalman_sigma the square root
    of the diagonal of its covariance (after k predict steps for a track lost k - 1 frames).
    since: frames since each track's last observation k >= 1 (None: all 1, i.e. every track was
    matched in the previous frame); missing: 1 on coasted entries (None:
    dmtrack.motion.history.missing_mask(since, T)). A horizon-conditioned model reads both and
    predicts the state k frames after the last observation in the same forward pass as the
    others. The returned state and σ are what association sees (dmtrack.tracker._predict); σ's
    first two entries (σ_cx, σ_cy) feed the Penalty and the lost-track gate.
    """

    history_length: int = 8
    name: str = "base"
    conditioned: bool = False  # reads since / missing: may predict lost tracks (dmtrack.tracker._predict)

    @abstractmethod
    def predict(
        self,
        histories: np.ndarray,
        lengths: np.ndarray,
        kalman_state: np.ndarray,
        kalman_sigma: np.ndarray,
        since: np.ndarray | None = None,
        missing: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        ...


class KalmanMotion(MotionModel):
    """The Kalman filter alone: returns the Kalman prior and its sigma unchanged."""

    name = "kalman"

    def __init__(self, history_length: int = 8) -> None:
        self.history_length = history_length

    def predict(self, histories, lengths, kalman_state, kalman_sigma, since=None, missing=None):
        return kalman_state, kalman_sigma
