"""Inter-frame homographies from camera poses (DESIGN.md §2, "Camera motion from telemetry").

Frames: camera ``C`` is OpenCV (x right, y down, z forward); ``R_ned_cam`` its attitude in local
NED; ``c`` its position in NED. A scene point X (NED) is seen in camera k at
``X_k = R_ned_ckᵀ (X − c_k)`` and pixel ``x_k ∝ K X_k`` (undistorted pixels).

Between frame 1 and frame 2::

    X2 = R X1 + t,    R = R_c2←c1 = R_ned_c2ᵀ R_ned_c1,    t = R_ned_c2ᵀ (c1 − c2)

Pure rotation (t = 0, or a scene at infinity): ``H = K R K⁻¹``.

A plane ``nᵀ X1 + d = 0`` in camera-1 coordinates (Hartley & Zisserman Result 13.1: n the unit
normal pointing from the plane toward camera 1, d > 0 the camera's distance to it) induces::

    H = K (R − t nᵀ / d) K⁻¹        since  X2 = R X1 + t = (R − t nᵀ/d) X1  for  nᵀX1 = −d

For flat ground at height h below camera 1 (NED down = c1_d + h): ``n = −R_ned_c1ᵀ e_d`` (world
"up" in camera-1 coordinates) and ``d = h``.

Every H maps previous-frame pixels to current-frame pixels (the tracker's ``camera_motion``) and
is scaled so that ``H[2, 2] = 1``.
"""
from __future__ import annotations

import math

import numpy as np

from dmtrack.geometry.camera import C0, camera_rotation
from dmtrack.geometry.poses import quat4_to_matrix

__all__ = [
    "TelemetryHomography",
    "rotation_homography",
    "plane_homography",
    "relative_motion",
    "telemetry_homography",
    "apply_homography",
]

E_DOWN = np.array([0.0, 0.0, 1.0])


def _normalise(H: np.ndarray) -> np.ndarray:
    return H / H[2, 2] if abs(H[2, 2]) > 1e-12 else H


def rotation_homography(K: np.ndarray, R_c2_c1: np.ndarray) -> np.ndarray:
    """H (3, 3) = K R_c2←c1 K⁻¹ for a camera that only rotates."""
    K = np.asarray(K, dtype=np.float64)
    return _normalise(K @ np.asarray(R_c2_c1, dtype=np.float64) @ np.linalg.inv(K))


def plane_homography(K: np.ndarray, R: np.ndarray, t: np.ndarray, n: np.ndarray, d: float) -> np.ndarray:
    """H (3, 3) = K (R − t nᵀ/d) K⁻¹ (module docstring: X2 = R X1 + t, plane nᵀX1 + d = 0, d > 0).

    R (3, 3) = R_c2←c1; t (3,) metres in camera-2 coordinates; n (3,) unit normal in camera-1
    coordinates pointing toward camera 1; d metres.
    """
    if not d > 0:
        raise ValueError(f"plane_homography: plane distance d must be > 0, got {d!r}")
    K = np.asarray(K, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).reshape(3, 1)
    n = np.asarray(n, dtype=np.float64).reshape(1, 3)
    M = np.asarray(R, dtype=np.float64) - (t @ n) / float(d)   # (3,3) Euclidean homography
    return _normalise(K @ M @ np.linalg.inv(K))


def relative_motion(pose1, pose2, camera):
    """(R_c2←c1 (3,3), t (3,) | None, n (3,), d | None) between two CameraPoses.

    t is None when either position is unknown or the poses' positions are in different frames; d is
    the height above ground of camera 1 (None when unknown).
    """
    R1 = pose1.camera_rotation(camera)   # R_ned_c1
    R2 = pose2.camera_rotation(camera)   # R_ned_c2
    R = R2.T @ R1
    t = None
    if (
        pose1.position_ned is not None and pose2.position_ned is not None
        and pose1.position_frame == pose2.position_frame
    ):
        t = R2.T @ (np.asarray(pose1.position_ned, dtype=np.float64) - np.asarray(pose2.position_ned, dtype=np.float64))
    n = -(R1.T @ E_DOWN)                 # world up in camera-1 coordinates
    d = pose1.height_agl
    return R, t, n, d


def telemetry_homography(pose1, pose2, camera, *, use_translation: bool = True, min_height_m: float = 1.0) -> np.ndarray:
    """Image motion (3, 3) from frame 1's pose to frame 2's (previous → current pixels).

    Plane-induced over flat ground when both positions and the height above ground are known and
    the height is ≥ ``min_height_m`` (below it the ground-plane model is meaningless); otherwise the
    rotation-only ``K R K⁻¹``.

    pose1, pose2: :class:`dmtrack.geometry.poses.CameraPose`; camera:
    :class:`dmtrack.geometry.camera.CameraModel` (its K; mount, or the poses' gimbal attitude).
    For one call per frame use :class:`TelemetryHomography` (caches K, K⁻¹, the mount, and each
    pose's camera rotation).
    """
    return TelemetryHomography(camera, use_translation=use_translation, min_height_m=min_height_m)(pose1, pose2)


class TelemetryHomography:
    """``telemetry_homography`` with the camera's constants cached (the per-frame path).

    K (3, 3), K⁻¹ (3, 3) and R_body_cam (3, 3) are computed once; ``camera_rotation(pose)`` is
    memoised for the last two poses, so frame k's pose is rotated once and reused as frame k+1's
    predecessor.
    """

    def __init__(self, camera, *, use_translation: bool = True, min_height_m: float = 1.0) -> None:
        self.camera = camera
        self.K = np.asarray(camera.K, dtype=np.float64)
        self.K_inv = np.linalg.inv(self.K)
        self.R_body_cam = np.asarray(camera.R_body_cam, dtype=np.float64)
        self.use_translation = use_translation
        self.min_height_m = float(min_height_m)
        self._memo: list = []   # [(pose, R_ned_cam)] for the last two poses

    def camera_rotation(self, pose) -> np.ndarray:
        """R_ned_cam (3, 3) of a pose (fixed mount, or its gimbal attitude; DESIGN.md §2)."""
        for p, R in self._memo:
            if p is pose:
                return R
        g = pose.gimbal
        if g is None:
            R = camera_rotation(pose.R_ned_body, self.R_body_cam, None)
        else:
            # camera.camera_rotation's gimbal rule with the scalar quaternion → matrix (≈ 10× faster
            # for one quaternion; tested equal): earth frame R(q) C0, vehicle frame Rz(ψ) R(q) C0
            R = quat4_to_matrix(g.q) @ C0
            if not g.earth_frame:
                Rb = pose.R_ned_body
                psi = math.atan2(Rb[1, 0], Rb[0, 0])
                c, s_ = math.cos(psi), math.sin(psi)
                R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]) @ R
        self._memo = (self._memo + [(pose, R)])[-2:]
        return R

    def __call__(self, pose1, pose2) -> np.ndarray:
        R1 = self.camera_rotation(pose1)            # R_ned_c1
        R2 = self.camera_rotation(pose2)            # R_ned_c2
        M = R2.T @ R1                               # R_c2←c1
        d = pose1.height_agl
        if (
            self.use_translation and d is not None and d >= self.min_height_m
            and pose1.position_ned is not None and pose2.position_ned is not None
            and pose1.position_frame == pose2.position_frame
        ):
            t = R2.T @ (np.asarray(pose1.position_ned, dtype=np.float64) - np.asarray(pose2.position_ned, dtype=np.float64))
            n = -R1[2]                              # −R1ᵀ e_d: world up in camera-1 coordinates
            M = M - np.outer(t, n) / d              # R − t nᵀ / d
        H = self.K @ M @ self.K_inv
        return H / H[2, 2]


def apply_homography(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map pixels (N, 2) through H (3, 3): x' = (H [x, 1]ᵀ) dehomogenised."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    ph = np.concatenate([p, np.ones((len(p), 1))], axis=1) @ np.asarray(H, dtype=np.float64).T
    return ph[:, :2] / ph[:, 2:3]
