"""Pinhole camera model, its mount on the vehicle, camera.yaml, projection and pixel rays.

Frames (DESIGN.md §2)
---------------------
* World ``W``: local NED, metres. Vehicle body ``B``: FRD. ``R_ned_body`` from MAVLink ATTITUDE,
  ``R_ned_body = Rz(yaw) Ry(pitch) Rx(roll)`` (see :mod:`dmtrack.geometry.rotations`).
* Camera ``C`` (OpenCV): x right, y down, z forward (optical axis), pixels ``u = fx x/z + cx``,
  ``v = fy y/z + cy``.
* Nominal camera frame: optical axis = body +x, image right = body +y, image down = body +z.
  The matrix whose columns are the camera axes written in body coordinates is::

      C0 = [[0, 0, 1],     # camera x (right)   -> body +y
            [1, 0, 0],     # camera y (down)    -> body +z
            [0, 1, 0]]     # camera z (forward) -> body +x

  so ``v_body = C0 @ v_cam`` for the unrotated mount.
* Mount (camera.yaml ``mount`` degrees): ``R_mount = Rz(yaw) Ry(pitch) Rx(roll)`` rotates that
  nominal frame inside the body, ``R_body_cam = R_mount @ C0``. ``pitch: -90`` looks straight
  down (optical axis body +z), ``yaw: 90`` looks to the right (optical axis body +y).
* Gimbal (GIMBAL_DEVICE_ATTITUDE_STATUS quaternion q, rotating the same nominal frame) replaces
  the fixed mount:

      flag 64 (yaw in earth frame):   R_ned_cam = R(q) @ C0
      flag 32 (yaw in vehicle frame): R_ned_cam = Rz(ψ_vehicle) @ R(q) @ C0

  (never the full vehicle attitude × q: roll and pitch of q are relative to the horizon).
  Without a gimbal ``R_ned_cam = R_ned_body @ R_body_cam``.

Distortion: ``dist = [k1, k2, p1, p2, k3]`` (OpenCV). :func:`project` and :func:`pixel_ray` work
in *undistorted* pixels; :meth:`CameraModel.distort_pixels` / :meth:`CameraModel.undistort_pixels`
convert to and from the image's own pixels.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dmtrack.geometry.rotations import euler_to_matrix, quat_to_matrix, rot_z

__all__ = [
    "C0",
    "GIMBAL_FLAG_YAW_IN_VEHICLE_FRAME",
    "GIMBAL_FLAG_YAW_IN_EARTH_FRAME",
    "CameraConfigError",
    "GimbalAttitude",
    "CameraModel",
    "load_camera_yaml",
    "save_camera_yaml",
    "camera_rotation",
    "project",
    "project_with_depth",
    "pixel_ray",
    "intersect_ground",
]

#: camera axes (x right, y down, z forward) as columns in body FRD coordinates, nominal mount
C0 = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

#: GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
GIMBAL_FLAG_YAW_IN_VEHICLE_FRAME = 32
#: GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
GIMBAL_FLAG_YAW_IN_EARTH_FRAME = 64


class CameraConfigError(ValueError):
    """A camera.yaml problem; ``file`` and ``field`` name where."""

    def __init__(self, file: str | Path | None, field_name: str, message: str):
        self.file = None if file is None else str(file)
        self.field = field_name
        where = f"{self.file}: " if self.file else ""
        super().__init__(f"{where}field '{field_name}': {message}")


@dataclass(frozen=True)
class GimbalAttitude:
    """A gimbal's reported attitude (GIMBAL_DEVICE_ATTITUDE_STATUS).

    q      (4,) float  (w, x, y, z), rotates the nominal camera frame (see module docstring)
    flags  int         GIMBAL_DEVICE_FLAGS; 64 = yaw in earth frame, 32 = yaw in vehicle frame.
                       When neither bit is set the MAVLink default (vehicle frame) is used.
    """

    q: tuple[float, float, float, float]
    flags: int = GIMBAL_FLAG_YAW_IN_EARTH_FRAME

    @property
    def earth_frame(self) -> bool:
        return bool(self.flags & GIMBAL_FLAG_YAW_IN_EARTH_FRAME)


def camera_rotation(
    R_ned_body: np.ndarray, R_body_cam: np.ndarray, gimbal: GimbalAttitude | None = None
) -> np.ndarray:
    """Camera → NED rotation ``R_ned_cam (3, 3)`` (columns: camera axes in NED).

    No gimbal: ``R_ned_body @ R_body_cam``; gimbal: see the module docstring (flags 64 / 32).
    """
    R_ned_body = np.asarray(R_ned_body, dtype=np.float64)
    if gimbal is None:
        return R_ned_body @ np.asarray(R_body_cam, dtype=np.float64)
    Rq = quat_to_matrix(np.asarray(gimbal.q, dtype=np.float64))
    if gimbal.earth_frame:
        return Rq @ C0
    vehicle_yaw = math.atan2(R_ned_body[1, 0], R_ned_body[0, 0])
    return rot_z(vehicle_yaw) @ Rq @ C0


def project_with_depth(
    K: np.ndarray, points_ned: np.ndarray, cam_pos_ned: np.ndarray, R_ned_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Project NED points: ``p_cam = R_ned_camᵀ (p - c)``, ``[u, v, 1]ᵀ ∝ K p_cam``.

    points_ned (N, 3); cam_pos_ned (3,); R_ned_cam (3, 3). Returns (pixels (N, 2), depth (N,)),
    depth = p_cam.z in metres; pixels are NaN where depth ≤ 0 (behind the camera).
    """
    P = np.asarray(points_ned, dtype=np.float64).reshape(-1, 3)
    pc = (P - np.asarray(cam_pos_ned, dtype=np.float64).reshape(1, 3)) @ np.asarray(R_ned_cam)  # (N,3) = Rᵀ(p-c)
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uvw = pc @ np.asarray(K, dtype=np.float64).T  # (N,3)
        uv = uvw[:, :2] / z[:, None]
    uv[z <= 0] = np.nan
    return uv, z


def project(K, points_ned, cam_pos_ned, R_ned_cam) -> np.ndarray:
    """Undistorted pixels (N, 2) of NED points (NaN behind the camera); see project_with_depth."""
    return project_with_depth(K, points_ned, cam_pos_ned, R_ned_cam)[0]


def pixel_ray(K: np.ndarray, pixels: np.ndarray, R_ned_cam: np.ndarray) -> np.ndarray:
    """Unit rays (N, 3) in NED through undistorted pixels (N, 2): ``r ∝ R_ned_cam K⁻¹ [u, v, 1]ᵀ``."""
    uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    h = np.concatenate([uv, np.ones((uv.shape[0], 1))], axis=1)
    d_cam = np.linalg.solve(np.asarray(K, dtype=np.float64), h.T).T  # (N,3) K⁻¹ [u v 1]
    d = d_cam @ np.asarray(R_ned_cam, dtype=np.float64).T
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def intersect_ground(
    K: np.ndarray, pixels: np.ndarray, cam_pos_ned: np.ndarray, R_ned_cam: np.ndarray, ground_down: float = 0.0
) -> np.ndarray:
    """Back-project pixels to the horizontal plane ``down = ground_down`` (NED metres).

    p = c + s·r with s = (ground_down - c_d) / r_d; rows are NaN where the ray does not hit the
    plane in front of the camera (s ≤ 0 or r_d ≈ 0). Returns (N, 3).
    """
    c = np.asarray(cam_pos_ned, dtype=np.float64).reshape(3)
    r = pixel_ray(K, pixels, R_ned_cam)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (ground_down - c[2]) / r[:, 2]
    bad = ~np.isfinite(s) | (s <= 0) | (np.abs(r[:, 2]) < 1e-12)
    s = np.where(bad, 0.0, s)
    p = c[None, :] + s[:, None] * r
    p[bad] = np.nan
    return p


@dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics, lens distortion, mount and (optional) calibrated latency.

    fx, fy, cx, cy   float   pixels (undistorted pinhole)
    width, height    int     image size in pixels
    dist             (5,)    OpenCV k1, k2, p1, p2, k3 (zeros: no distortion)
    mount_roll, mount_pitch, mount_yaw   float  degrees, R_mount = Rz(yaw) Ry(pitch) Rx(roll)
    latency_s        float | None  exposure = frame stamp - latency_s; None = unknown
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    mount_roll: float = 0.0
    mount_pitch: float = 0.0
    mount_yaw: float = 0.0
    latency_s: float | None = None

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float, **kw) -> "CameraModel":
        """Square pixels, principal point at the image centre, horizontal field of view hfov_deg.

        fx = fy = (width / 2) / tan(hfov / 2), cx = width / 2, cy = height / 2.
        """
        f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(fx=f, fy=f, cx=width / 2.0, cy=height / 2.0, width=int(width), height=int(height), **kw)

    def with_mount(self, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> "CameraModel":
        return replace(self, mount_roll=float(roll), mount_pitch=float(pitch), mount_yaw=float(yaw))

    # -- matrices -------------------------------------------------------------------------------
    @property
    def K(self) -> np.ndarray:
        """Intrinsic matrix (3, 3) [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def R_mount(self) -> np.ndarray:
        """Rz(yaw) Ry(pitch) Rx(roll) of the mount angles (degrees)."""
        return euler_to_matrix(
            math.radians(self.mount_roll), math.radians(self.mount_pitch), math.radians(self.mount_yaw)
        )

    @property
    def R_body_cam(self) -> np.ndarray:
        """Camera → body rotation ``R_mount @ C0`` (3, 3)."""
        return self.R_mount @ C0

    @property
    def has_distortion(self) -> bool:
        return any(abs(k) > 0 for k in self.dist)

    # -- pose and projection ----------------------------------------------------------------------
    def camera_rotation(self, vehicle_R_ned_body: np.ndarray, gimbal: GimbalAttitude | None = None) -> np.ndarray:
        """R_ned_cam from the vehicle attitude and, when present, the gimbal's (see module doc)."""
        return camera_rotation(vehicle_R_ned_body, self.R_body_cam, gimbal)

    def project(self, points_ned, cam_pos_ned, R_ned_cam) -> np.ndarray:
        """Undistorted pixels (N, 2) of NED points; NaN behind the camera."""
        return project(self.K, points_ned, cam_pos_ned, R_ned_cam)

    def project_with_depth(self, points_ned, cam_pos_ned, R_ned_cam):
        return project_with_depth(self.K, points_ned, cam_pos_ned, R_ned_cam)

    def pixel_ray(self, pixels, R_ned_cam) -> np.ndarray:
        """Unit NED rays (N, 3) through undistorted pixels (N, 2)."""
        return pixel_ray(self.K, pixels, R_ned_cam)

    def intersect_ground(self, pixels, cam_pos_ned, R_ned_cam, ground_down: float = 0.0) -> np.ndarray:
        """NED points (N, 3) where undistorted pixels' rays meet the plane down = ground_down."""
        return intersect_ground(self.K, pixels, cam_pos_ned, R_ned_cam, ground_down)

    # -- distortion -----------------------------------------------------------------------------
    def distort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Undistorted → image pixels (N, 2) with the OpenCV model (identity when dist is zero)."""
        uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion:
            return uv.copy()
        k1, k2, p1, p2, k3 = self.dist
        x = (uv[:, 0] - self.cx) / self.fx
        y = (uv[:, 1] - self.cy) / self.fy
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 ** 3
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd * self.fx + self.cx, yd * self.fy + self.cy], axis=1)

    def undistort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Image → undistorted pixels (N, 2) (fixed-point iteration, as cv2.undistortPoints)."""
        uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion:
            return uv.copy()
        # fixed-point iteration (as cv2.undistortPoints): x = (x_d - tangential(x)) / radial(x)
        k1, k2, p1, p2, k3 = self.dist
        xd = (uv[:, 0] - self.cx) / self.fx
        yd = (uv[:, 1] - self.cy) / self.fy
        x, y = xd.copy(), yd.copy()
        for _ in range(50):
            r2 = x * x + y * y
            radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 ** 3
            dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
            dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
            x, y = (xd - dx) / radial, (yd - dy) / radial
        return np.stack([x * self.fx + self.cx, y * self.fy + self.cy], axis=1)

    # -- camera.yaml ----------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """camera.yaml mapping (DESIGN.md schema); latency_s only when known, dist only when set."""
        d = {
            "width": int(self.width),
            "height": int(self.height),
            "fx": float(self.fx),
            "fy": float(self.fy),
            "cx": float(self.cx),
            "cy": float(self.cy),
            "mount": {"roll": float(self.mount_roll), "pitch": float(self.mount_pitch), "yaw": float(self.mount_yaw)},
        }
        if self.latency_s is not None:
            d["latency_s"] = float(self.latency_s)
        if self.has_distortion:
            d["dist"] = [float(k) for k in self.dist]
        return d

    @classmethod
    def from_dict(cls, data: dict, file: str | Path | None = None) -> "CameraModel":
        """Validate a camera.yaml mapping; raises CameraConfigError naming the field."""
        if not isinstance(data, dict):
            raise CameraConfigError(file, "<root>", f"expected a mapping, got {type(data).__name__}")

        def num(name, value, positive=False):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise CameraConfigError(file, name, f"expected a number, got {value!r}")
            if not math.isfinite(float(value)):
                raise CameraConfigError(file, name, f"must be finite, got {value!r}")
            if positive and value <= 0:
                raise CameraConfigError(file, name, f"must be > 0, got {value!r}")
            return float(value)

        kw = {}
        for name in ("width", "height"):
            if name not in data:
                raise CameraConfigError(file, name, "missing")
            v = data[name]
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise CameraConfigError(file, name, f"expected a positive integer, got {v!r}")
            kw[name] = v
        for name in ("fx", "fy"):
            if name not in data:
                raise CameraConfigError(file, name, "missing")
            kw[name] = num(name, data[name], positive=True)
        for name in ("cx", "cy"):
            if name not in data:
                raise CameraConfigError(file, name, "missing")
            kw[name] = num(name, data[name])
        mount = data.get("mount", {}) or {}
        if not isinstance(mount, dict):
            raise CameraConfigError(file, "mount", f"expected a mapping {{roll, pitch, yaw}}, got {mount!r}")
        unknown = set(mount) - {"roll", "pitch", "yaw"}
        if unknown:
            raise CameraConfigError(file, "mount", f"unknown keys {sorted(unknown)} (valid: roll, pitch, yaw)")
        for axis in ("roll", "pitch", "yaw"):
            kw[f"mount_{axis}"] = num(f"mount.{axis}", mount.get(axis, 0.0))
        if data.get("latency_s") is not None:
            lat = num("latency_s", data["latency_s"])
            if lat < 0 or lat > 2.0:
                raise CameraConfigError(file, "latency_s", f"must be in [0, 2] s, got {lat!r}")
            kw["latency_s"] = lat
        if data.get("dist") is not None:
            dist = data["dist"]
            if not isinstance(dist, (list, tuple)) or len(dist) not in (4, 5):
                raise CameraConfigError(file, "dist", f"expected [k1, k2, p1, p2, k3], got {dist!r}")
            vals = [num(f"dist[{i}]", v) for i, v in enumerate(dist)]
            kw["dist"] = tuple(vals + [0.0] * (5 - len(vals)))
        return cls(**kw)


def load_camera_yaml(path: str | Path) -> CameraModel:
    """Read camera.yaml (DESIGN.md §2 schema; extra keys are ignored)."""
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CameraConfigError(path, "<file>", f"cannot read: {exc}") from exc
    except UnicodeDecodeError as exc:  # binary or mis-encoded: a clear error, not a codec traceback
        raise CameraConfigError(path, "<file>", f"not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CameraConfigError(path, "<yaml>", f"not valid YAML: {exc}") from exc
    return CameraModel.from_dict(data, file=path)


def save_camera_yaml(camera: CameraModel, path: str | Path, extra: dict | None = None) -> None:
    """Write camera.yaml; ``extra`` keys are appended (tools ignore keys they do not know)."""
    import yaml

    d = camera.to_dict()
    if extra:
        d.update(extra)
    Path(path).write_text(yaml.safe_dump(d, sort_keys=False, default_flow_style=None))
