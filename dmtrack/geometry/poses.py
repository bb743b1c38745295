"""Timed vehicle/camera poses and their interpolation (pure numpy; no MAVLink here).

A :class:`CameraPose` is what the telemetry store answers for one instant: the vehicle attitude
``R_ned_body`` (body FRD → local NED, DESIGN.md §2), the vehicle position in local NED, the
height above ground, and — when the camera sits on a gimbal — the gimbal's reported attitude
(:class:`dmtrack.geometry.camera.GimbalAttitude`). The camera orientation itself is derived with
:func:`dmtrack.geometry.camera.camera_rotation` (``CameraPose.camera_rotation(camera)``).

Interpolation helpers work on sampled series:

* attitude: slerp between the bracketing unit quaternions ``q(t) = slerp(q0, q1, α)``,
  ``α = (t − t0)/(t1 − t0)``; ``α > 1`` extrapolates along the same great circle (constant body
  rate), used for a short hold past the newest sample;
* position/height: linear, ``p(t) = (1 − α) p0 + α p1``.

:func:`slerp4` and :func:`quat4_to_matrix` are scalar (one quaternion) versions of
``rotations.quat_slerp`` / ``rotations.quat_to_matrix`` in plain ``math``: the per-frame path
queries one pose at a time, where numpy's per-call overhead dominates (≈ 60 µs → ≈ 5 µs). They are
tested equal to the array versions to 1e-12.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dmtrack.geometry.camera import GimbalAttitude, camera_rotation
from dmtrack.geometry.rotations import quat_slerp, quat_to_matrix

__all__ = ["CameraPose", "interp_quat", "interp_linear", "slerp4", "quat4_to_matrix", "quat4_multiply"]


@dataclass(frozen=True)
class CameraPose:
    """Vehicle (and gimbal) pose at one UNIX time.

    unix_time       float          seconds (the autopilot's UNIX time base)
    R_ned_body      (3, 3) float   body FRD → local NED
    position_ned    (3,) float | None   vehicle position, local NED metres (None: unknown)
    height_agl      float | None   height of the camera above the ground plane, metres (> 0 up)
    gimbal          GimbalAttitude | None   gimbal attitude (replaces the fixed mount when set)
    position_frame  str            'local' (LOCAL_POSITION_NED) or 'global' (GLOBAL_POSITION_INT
                                   converted around the first fix); translation between two poses
                                   is only meaningful within one frame
    """

    unix_time: float
    R_ned_body: np.ndarray
    position_ned: np.ndarray | None = None
    height_agl: float | None = None
    gimbal: GimbalAttitude | None = None
    position_frame: str = "local"

    def camera_rotation(self, camera) -> np.ndarray:
        """R_ned_cam (3, 3) for a :class:`~dmtrack.geometry.camera.CameraModel` (mount or gimbal)."""
        return camera_rotation(self.R_ned_body, camera.R_body_cam, self.gimbal)

    @classmethod
    def from_quaternion(cls, unix_time: float, q, **kw) -> "CameraPose":
        """Pose from a (w, x, y, z) body → NED quaternion."""
        return cls(unix_time=float(unix_time), R_ned_body=quat_to_matrix(np.asarray(q, dtype=np.float64)), **kw)


def interp_quat(t0: float, q0: np.ndarray, t1: float, q1: np.ndarray, t: float) -> np.ndarray:
    """Slerp (4,) quaternions sampled at t0 < t1 to time t (α = (t−t0)/(t1−t0); α > 1 extrapolates)."""
    if t1 <= t0:
        return np.asarray(q1, dtype=np.float64)
    return quat_slerp(q0, q1, (t - t0) / (t1 - t0))


def interp_linear(t0: float, v0: np.ndarray, t1: float, v1: np.ndarray, t: float) -> np.ndarray:
    """Linear interpolation of (k,) vectors sampled at t0 < t1 to time t."""
    v0 = np.asarray(v0, dtype=np.float64)
    if t1 <= t0:
        return np.asarray(v1, dtype=np.float64)
    a = (t - t0) / (t1 - t0)
    return (1.0 - a) * v0 + a * np.asarray(v1, dtype=np.float64)


def slerp4(q0, q1, a: float) -> tuple[float, float, float, float]:
    """Slerp of two unit (w, x, y, z) quaternions at fraction a (a > 1 extrapolates), shortest arc.

    q(a) = sin((1−a)Ω)/sin Ω · q0 + sin(aΩ)/sin Ω · q1, cos Ω = |q0·q1|; normalised lerp when Ω → 0.
    """
    w0, x0, y0, z0 = (float(v) for v in q0)
    w1, x1, y1, z1 = (float(v) for v in q1)
    dot = w0 * w1 + x0 * x1 + y0 * y1 + z0 * z1
    if dot < 0.0:
        w1, x1, y1, z1, dot = -w1, -x1, -y1, -z1, -dot
    dot = min(dot, 1.0)
    omega = math.acos(dot)
    so = math.sin(omega)
    if so < 1e-9:
        k0, k1 = 1.0 - a, a
    else:
        k0, k1 = math.sin((1.0 - a) * omega) / so, math.sin(a * omega) / so
    w, x, y, z = k0 * w0 + k1 * w1, k0 * x0 + k1 * x1, k0 * y0 + k1 * y1, k0 * z0 + k1 * z1
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


def quat4_to_matrix(q) -> np.ndarray:
    """(3, 3) rotation of one (w, x, y, z) quaternion (normalised first); = rotations.quat_to_matrix."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n < 1e-12:
        raise ValueError("quaternion has zero norm")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat4_multiply(a, b) -> tuple[float, float, float, float]:
    """Hamilton product a ⊗ b of two (w, x, y, z) quaternions; = rotations.quat_multiply."""
    aw, ax, ay, az = (float(v) for v in a)
    bw, bx, by, bz = (float(v) for v in b)
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )
