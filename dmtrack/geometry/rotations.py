"""Rotation matrices, ZYX Euler angles and unit quaternions (DESIGN.md §2).

Conventions
-----------
* Every matrix here is an *active* rotation that maps a vector's coordinates in a rotated frame
  into the reference frame: ``v_ref = R @ v_rot``. For the vehicle, ``R_ned_body`` maps body FRD
  coordinates into local NED.
* Vehicle attitude is MAVLink ATTITUDE roll φ, pitch θ, yaw ψ (radians), the aerospace ZYX
  sequence::

      R_ned_body = Rz(ψ) · Ry(θ) · Rx(φ)

* Quaternions are Hamilton, scalar first ``(w, x, y, z)``, as in MAVLink
  (GIMBAL_DEVICE_ATTITUDE_STATUS.q, ATTITUDE_QUATERNION). ``quat_to_matrix(q)`` gives the same
  active rotation ``R`` as above, so the quaternion of ``euler_to_matrix(φ, θ, ψ)`` is the
  MAVLink quaternion of that attitude.

Every function accepts scalars or arrays; array inputs broadcast and give matrices of shape
``(..., 3, 3)``.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "rot_x",
    "rot_y",
    "rot_z",
    "euler_to_matrix",
    "matrix_to_euler",
    "quat_to_matrix",
    "matrix_to_quat",
    "euler_to_quat",
    "quat_multiply",
    "quat_slerp",
    "quat_conj",
    "quat_log",
    "quat_exp",
    "wrap_angle",
]


def _stack(rows) -> np.ndarray:
    """Build (..., 3, 3) from a 3×3 nested list of broadcastable arrays."""
    arr = np.broadcast_arrays(*[np.asarray(v, dtype=np.float64) for row in rows for v in row])
    out = np.stack(arr, axis=-1)
    return out.reshape(out.shape[:-1] + (3, 3))


def rot_x(angle: float | np.ndarray) -> np.ndarray:
    """Rotation by ``angle`` (rad) about +x: y turns toward z.

    Rx(a) = [[1, 0, 0], [0, cos a, -sin a], [0, sin a, cos a]]
    """
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return _stack([[o, z, z], [z, c, -s], [z, s, c]])


def rot_y(angle: float | np.ndarray) -> np.ndarray:
    """Rotation by ``angle`` (rad) about +y: z turns toward x (positive pitch raises the nose).

    Ry(a) = [[cos a, 0, sin a], [0, 1, 0], [-sin a, 0, cos a]]
    """
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return _stack([[c, z, s], [z, o, z], [-s, z, c]])


def rot_z(angle: float | np.ndarray) -> np.ndarray:
    """Rotation by ``angle`` (rad) about +z: x turns toward y (in NED, north toward east).

    Rz(a) = [[cos a, -sin a, 0], [sin a, cos a, 0], [0, 0, 1]]
    """
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return _stack([[c, -s, z], [s, c, z], [z, z, o]])


def euler_to_matrix(roll, pitch, yaw) -> np.ndarray:
    """ZYX Euler (rad) → rotation: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (body → NED).

    Written out (c = cos, s = sin, φ roll, θ pitch, ψ yaw)::

        [[cθcψ, sφsθcψ - cφsψ, cφsθcψ + sφsψ],
         [cθsψ, sφsθsψ + cφcψ, cφsθsψ - sφcψ],
         [-sθ,  sφcθ,          cφcθ         ]]
    """
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def matrix_to_euler(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`euler_to_matrix`: ``R (..., 3, 3) -> (roll, pitch, yaw)`` in radians.

    roll = atan2(R32, R33), pitch = -asin(R31), yaw = atan2(R21, R11); yaw in (-π, π].
    At pitch = ±90° (gimbal lock) roll is set to 0 and the remaining rotation goes to yaw.
    """
    R = np.asarray(R, dtype=np.float64)
    sp = np.clip(-R[..., 2, 0], -1.0, 1.0)
    pitch = np.arcsin(sp)
    cp = np.sqrt(R[..., 2, 1] ** 2 + R[..., 2, 2] ** 2)
    locked = cp < 1e-9
    roll = np.where(locked, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    # gimbal lock: R = Rz(ψ) Ry(±90°) gives R12 = -sin ψ·(1), R22 = cos ψ ... use R[0,1], R[1,1]
    yaw_locked = np.arctan2(-R[..., 0, 1], R[..., 1, 1])
    yaw = np.where(locked, yaw_locked, np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    if np.ndim(roll) == 0:
        return float(roll), float(pitch), float(yaw)
    return roll, pitch, yaw


def quat_to_matrix(w, x=None, y=None, z=None) -> np.ndarray:
    """Unit quaternion (w, x, y, z) → rotation matrix (normalised first).

    Accepts four scalars/arrays or one array ``q (..., 4)`` as the first argument::

        R = [[1-2(y²+z²), 2(xy-wz),   2(xz+wy)],
             [2(xy+wz),   1-2(x²+z²), 2(yz-wx)],
             [2(xz-wy),   2(yz+wx),   1-2(x²+y²)]]
    """
    if x is None:
        q = np.asarray(w, dtype=np.float64)
        if q.shape[-1] != 4:
            raise ValueError(f"quaternion must have shape (..., 4) (w, x, y, z); got {q.shape}")
        w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    w, x, y, z = (np.asarray(v, dtype=np.float64) for v in (w, x, y, z))
    n = np.sqrt(w * w + x * x + y * y + z * z)
    if np.any(n < 1e-12):
        raise ValueError("quaternion has zero norm")
    w, x, y, z = w / n, x / n, y / n, z / n
    return _stack(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix ``(..., 3, 3)`` → unit quaternion ``(..., 4)`` (w, x, y, z) with w ≥ 0.

    Shepperd's method: pick the largest of (trace, R11, R22, R33) for numerical stability.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"rotation must have shape (..., 3, 3); got {R.shape}")
    flat = R.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        tr = m[0, 0] + m[1, 1] + m[2, 2]
        k = int(np.argmax([tr, m[0, 0], m[1, 1], m[2, 2]]))
        if k == 0:
            s = 2.0 * np.sqrt(1.0 + tr)
            q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        elif k == 1:
            s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
            q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
        elif k == 2:
            s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
            q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
        else:
            s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
            q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
        q = np.asarray(q)
        q /= np.linalg.norm(q)
        out[i] = -q if q[0] < 0 else q
    return out.reshape(R.shape[:-2] + (4,))


def euler_to_quat(roll, pitch, yaw) -> np.ndarray:
    """ZYX Euler (rad) → quaternion (..., 4) (w, x, y, z): q = qz(ψ) ⊗ qy(θ) ⊗ qx(φ)."""
    hr, hp, hy = (np.asarray(a, dtype=np.float64) / 2 for a in (roll, pitch, yaw))
    cr, sr, cp, sp, cy, sy = np.cos(hr), np.sin(hr), np.cos(hp), np.sin(hp), np.cos(hy), np.sin(hy)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    return np.stack(np.broadcast_arrays(w, x, y, z), axis=-1)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of (..., 4) quaternions; matrix(a ⊗ b) = matrix(a) @ matrix(b)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_slerp(q0: np.ndarray, q1: np.ndarray, t) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions (..., 4) at fraction t ∈ [0, 1].

    q(t) = sin((1-t)Ω)/sin Ω · q0 + sin(tΩ)/sin Ω · q1, cos Ω = |q0·q1| (shortest arc; q1 is
    negated when q0·q1 < 0). Falls back to normalised linear interpolation for Ω → 0.
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    omega = np.arccos(np.clip(dot, -1.0, 1.0))
    so = np.sin(omega)
    small = so < 1e-9
    safe = np.where(small, 1.0, so)
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * omega) / safe)
    w1 = np.where(small, t, np.sin(t * omega) / safe)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (w, −x, −y, −z) of (..., 4) quaternions: the inverse rotation of a unit quaternion."""
    return np.asarray(q, dtype=np.float64) * np.array([1.0, -1.0, -1.0, -1.0])


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector r = θ·n (..., 3) of unit quaternions (..., 4), |θ| ≤ π (shortest arc).

    q = (cos(θ/2), sin(θ/2)·n)  →  r = 2·atan2(|v|, w)·v/|v|  with v = (x, y, z); q and −q give the
    same r (w < 0 is flipped first); r → 2·v as |v| → 0.
    """
    q = np.asarray(q, dtype=np.float64)
    q = np.where(q[..., :1] < 0.0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    k = np.where(s > 1e-12, 2.0 * np.arctan2(s, q[..., :1]) / np.maximum(s, 1e-300), 2.0)
    return v * k


def quat_exp(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation vectors r = θ·n (..., 3): (cos(θ/2), sin(θ/2)·n); inverse of quat_log."""
    r = np.asarray(r, dtype=np.float64)
    a = np.linalg.norm(r, axis=-1, keepdims=True)
    k = np.where(a > 1e-12, np.sin(0.5 * a) / np.maximum(a, 1e-300), 0.5)
    return np.concatenate([np.cos(0.5 * a), r * k], axis=-1)


def wrap_angle(angle):
    """Wrap angle(s) in radians to [-π, π)."""
    return (np.asarray(angle, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi
