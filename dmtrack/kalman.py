"""Batched constant-velocity Kalman filter on the 8-D box state (ByteTrack's noise model).

State x = [cx, cy, a, h, vx, vy, va, vh]: box centre (px), aspect ratio w/h, height (px) and their
velocities per frame. Measurement z = [cx, cy, a, h].

    F = [[I4, I4],       x' = F x          (each of cx, cy, a, h moves by its velocity per frame)
         [0,  I4]]
    H = [I4, 0]          z  = H x

Process and measurement noise scale with the box height h (ByteTrack), so the filter's trust in
pixels is relative to the object's size:

    Q = diag(σp h, σp h, 1e-2, σp h, σv h, σv h, 1e-5, σv h)²     σp = 1/20, σv = 1/160
    R = diag(σp h, σp h, 1e-1, σp h)²
    P₀ = diag(2σp h, 2σp h, 1e-2, 2σp h, 10σv h, 10σv h, 1e-5, 10σv h)²   (at birth, zero velocity)

`scale="pixel"` uses fixed pixel standard deviations instead, Roboflow trackers' ByteTrack values
(trackers 2.6.1 ByteTrackTracklet._configure_noise: Q = 0.01 I, R = 0.1 I, P₀ = I on its xyxy
state) carried over to the cx, cy, h rows (the a rows keep their floors):

    Q = diag(0.1, 0.1, 1e-2, 0.1, 0.1, 0.1, 1e-5, 0.1)²   R = diag(√0.1, √0.1, 1e-1, √0.1)²   P₀ = diag(1, ..)²

Height-relative noise lets a big box move more than a small one; pixel noise trusts a 10 px and
a 200 px box alike (R ≪ 1 px²: the posterior stays on the detection; Q small: the velocity is a
long average, steady for small objects whose jitter is large relative to their size).

Every method is stateless and works on all N tracks at once: mean (N, 8), cov (N, 8, 8).

    predict:  x⁻ = F x,  P⁻ = F P Fᵀ + Q                                  (prior)
    update:   S = H P⁻ Hᵀ + R,  K = P⁻ Hᵀ S⁻¹,  x⁺ = x⁻ + K (z − H x⁻),  P⁺ = (I − K H) P⁻   (posterior)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DIM_X = 8
DIM_Z = 4
# fixed standard deviations of the aspect ratio (a, va) rows, which do not scale with height
_Q_FLOOR = np.array([0.0, 0.0, 1e-2, 0.0, 0.0, 0.0, 1e-5, 0.0])
_R_FLOOR = np.array([0.0, 0.0, 1e-1, 0.0])


@dataclass(frozen=True)
class KalmanNoise:
    """ByteTrack's height-relative noise weights (σp for position, σv for velocity), or, with
    scale="pixel", the fixed pixel noise of Roboflow trackers (module docstring)."""

    std_weight_position: float = 1.0 / 20
    std_weight_velocity: float = 1.0 / 160
    scale: str = "height"
    process_scale: float = 1.0  # multiplies Q's standard deviations (not R's): frame-rate scaling


    def __post_init__(self) -> None:
        if self.scale not in NOISE_SCALES:
            raise ValueError(f"KalmanNoise.scale must be one of {', '.join(NOISE_SCALES)}, got {self.scale!r}")


NOISE_SCALES = ("height", "pixel")
# fixed pixel standard deviations of scale="pixel", per state dimension [cx, cy, a, h, vx, vy, va, vh]
_Q_PIXEL = np.array([0.1, 0.1, 1e-2, 0.1, 0.1, 0.1, 1e-5, 0.1])
_R_PIXEL = np.array([0.1**0.5, 0.1**0.5, 1e-1, 0.1**0.5])
_P0_PIXEL = np.array([1.0, 1.0, 1e-2, 1.0, 1.0, 1.0, 1e-5, 1.0])


class KalmanFilter:
    """Batched Kalman filter; see the module docstring for the maths.

    F : (8, 8) motion matrix, H : (4, 8) measurement matrix.
    """

    def __init__(self, noise: KalmanNoise = KalmanNoise()) -> None:
        self.noise = noise
        self.F = np.eye(DIM_X)
        self.F[:DIM_Z, DIM_Z:] = np.eye(DIM_Z)  # cx += vx, cy += vy, a += va, h += vh
        self.H = np.eye(DIM_Z, DIM_X)

    # --- noise matrices, (N, 8, 8) and (N, 4, 4) ------------------------------------------------
    # std = h · weight + floor, per state dimension (the a and va rows have fixed floors)
    def _weights(self, pos: float, vel: float) -> np.ndarray:
        p, v = self.noise.std_weight_position, self.noise.std_weight_velocity
        return np.array([pos * p, pos * p, 0.0, pos * p, vel * v, vel * v, 0.0, vel * v])

    def process_noise(self, mean: np.ndarray) -> np.ndarray:
        if self.noise.scale == "pixel":
            return _diag(np.broadcast_to(_Q_PIXEL**2, (len(mean), DIM_X)))
        std = mean[:, 3:4] * self._weights(self.noise.process_scale, self.noise.process_scale) + _Q_FLOOR  # (N, 8)
        return _diag(std**2)

    def measurement_noise(self, mean: np.ndarray) -> np.ndarray:
        if self.noise.scale == "pixel":
            return _diag(np.broadcast_to(_R_PIXEL**2, (len(mean), DIM_Z)))
        std = mean[:, 3:4] * self._weights(1.0, 1.0)[:DIM_Z] + _R_FLOOR  # (N, 4)
        return _diag(std**2)

    # --- filter steps ---------------------------------------------------------------------------
    def initiate(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """New tracks from measurements z (N, 4): zero velocity, wide velocity uncertainty."""
        z = _check(z, DIM_Z, "measurement")
        mean = np.concatenate([z, np.zeros_like(z)], axis=1)
        if self.noise.scale == "pixel":
            std = np.broadcast_to(_P0_PIXEL, (len(z), DIM_X))
        else:
            std = z[:, 3:4] * self._weights(2.0, 10.0) + _Q_FLOOR  # (N, 8)
        return mean, _diag(std**2)

    def predict(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Prior (N, 8), (N, 8, 8). Q is evaluated at the posterior height, as ByteTrack does."""
        mean = _check(mean, DIM_X, "mean")
        Q = self.process_noise(mean)
        mean = mean @ self.F.T  # x⁻ = F x
        cov = self.F @ cov @ self.F.T + Q  # P⁻ = F P Fᵀ + Q
        return mean, cov

    def project(self, mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Measurement-space mean (N, 4) and innovation covariance S = H P Hᵀ + R (N, 4, 4)."""
        R = self.measurement_noise(mean)
        return mean[:, :DIM_Z], cov[:, :DIM_Z, :DIM_Z] + R

    def update(self, mean: np.ndarray, cov: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior given measurements z (N, 4), one per track (row i updates track i)."""
        return self._update(mean, cov, z)[:2]

    def update_with_distance(self, mean: np.ndarray, cov: np.ndarray, z: np.ndarray):
        """update() and the innovation's squared Mahalanobis distance d² = yᵀ S⁻¹ y, y = z − H x⁻ (N,),
        from the same solve: (mean, cov, d²); chi-square with 4 degrees of freedom when the model holds."""
        return self._update(mean, cov, z)

    def _update(self, mean: np.ndarray, cov: np.ndarray, z: np.ndarray):
        z = _check(z, DIM_Z, "measurement")
        if len(z) != len(mean):
            raise ValueError(f"update: {len(mean)} tracks but {len(z)} measurements")
        z_pred, S = self.project(mean, cov)
        PHt = cov[:, :, :DIM_Z]  # P⁻ Hᵀ  (N, 8, 4)
        y = z - z_pred  # innovation (N, 4)
        # K = P⁻ Hᵀ S⁻¹ and S⁻¹ y from one solve: S [Kᵀ | S⁻¹y] = [(P⁻ Hᵀ)ᵀ | y]  (S symmetric positive definite)
        sol = np.linalg.solve(S, np.concatenate([PHt.transpose(0, 2, 1), y[:, :, None]], axis=2))  # (N, 4, 9)
        K = sol[:, :, :DIM_X].transpose(0, 2, 1)  # (N, 8, 4)
        d2 = np.einsum("ni,ni->n", y, sol[:, :, DIM_X])
        mean = mean + np.einsum("nij,nj->ni", K, y)  # x⁺ = x⁻ + K y
        cov = cov - K @ cov[:, :DIM_Z, :]  # P⁺ = P⁻ − K H P⁻
        return mean, cov, d2


def sigma_of(cov: np.ndarray) -> np.ndarray:
    """Per-dimension standard deviation sqrt(diag(P)): (N, 8, 8) -> (N, 8)."""
    return np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0.0, None))


def _diag(v: np.ndarray) -> np.ndarray:
    n, d = v.shape
    out = np.zeros((n, d, d))
    idx = np.arange(d)
    out[:, idx, idx] = v
    return out


def _check(a: np.ndarray, dim: int, what: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != dim:
        raise ValueError(f"{what} must have shape (N, {dim}), got {a.shape}")
    return a
