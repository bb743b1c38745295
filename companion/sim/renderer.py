"""Frame renderer: ground by one homography warp of the pre-rendered texture, targets as shaded
cuboids (painter's order, back faces culled), optional motion blur and sensor noise.

Ground homography. For a ground point X = (n, e, 0) and camera centre c::

    X - c = M [n, e, 1]ᵀ,   M = [[1, 0, -c_n], [0, 1, -c_e], [0, 0, -c_d]]
    [u, v, 1]ᵀ ∝ K R_ned_camᵀ M [n, e, 1]ᵀ = H_img←world [n, e, 1]ᵀ
    H_img←tex = H_img←world · A          (A: texture pixel → world, see scene.GroundTexture)

``cv2.warpPerspective`` evaluates it per output pixel (bilinear). Pixels whose ray does not point
below the horizon (``(R K⁻¹ [u, v, 1]ᵀ)_down ≤ 0``) are painted sky.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from companion.sim.scene import GroundTexture
from dmtrack.geometry.camera import project_with_depth

__all__ = ["Renderer", "ground_homography"]

SHIFT = 4
SKY = (235, 206, 170)
GROUND_FAR = (70, 110, 95)
LIGHT = np.array([0.35, -0.45, -0.82])  # direction toward the sun, NED (up-ish)
LIGHT /= np.linalg.norm(LIGHT)
# faces of the cuboid from box_corners (bottom 0-3, top 4-7), outward normals computed per box
FACES = np.array([[4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])


def ground_homography(K: np.ndarray, cam_pos: np.ndarray, R_ned_cam: np.ndarray) -> np.ndarray:
    """H_img←world (3, 3) for ground points [north, east, 1] on the plane down = 0."""
    c = np.asarray(cam_pos, dtype=np.float64)
    M = np.array([[1.0, 0.0, -c[0]], [0.0, 1.0, -c[1]], [0.0, 0.0, -c[2]]])
    return K @ R_ned_cam.T @ M


class Renderer:
    """Renders (H, W, 3) uint8 BGR frames of the scene.

    texture      GroundTexture (warped once per frame)
    K, width, height   the camera
    sensor_noise σ in grey levels (0 = off); a pool of 6 pre-drawn noise frames is cycled
    """

    def __init__(self, texture: GroundTexture, K: np.ndarray, width: int, height: int, rng: np.random.Generator,
                 sensor_noise: float = 0.0):
        self.tex = texture
        self.K = np.asarray(K, dtype=np.float64)
        self.Kinv = np.linalg.inv(self.K)
        self.W, self.H = int(width), int(height)
        self.noise_pool = []
        off = int(math.ceil(3 * sensor_noise))
        self._noise_offset = (off, off, off, 0)
        if sensor_noise > 0:
            for _ in range(6):
                n = np.clip(np.round(rng.normal(off, sensor_noise, (self.H, self.W, 3))), 0, 2 * off)
                self.noise_pool.append(n.astype(np.uint8))
        self._rng = rng

    # -- ground ---------------------------------------------------------------------------------
    def ground(self, cam_pos: np.ndarray, R_ned_cam: np.ndarray) -> np.ndarray:
        H = ground_homography(self.K, cam_pos, R_ned_cam) @ self.tex.A
        img = cv2.warpPerspective(
            self.tex.image, H, (self.W, self.H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
            borderValue=GROUND_FAR,
        )
        self._paint_sky(img, R_ned_cam)
        return img

    def _paint_sky(self, img: np.ndarray, R_ned_cam: np.ndarray) -> None:
        # down component of the ray through (u, v): l · [u, v, 1], l = (R K⁻¹)[2, :]
        l = (R_ned_cam @ self.Kinv)[2]
        corners = np.array([[0, 0, 1], [self.W, 0, 1], [self.W, self.H, 1], [0, self.H, 1]], float)
        s = corners @ l
        margin = 1e-3 * np.linalg.norm(l[:2]) * self.W  # treat grazing rays as sky
        if np.all(s > margin):
            return
        if np.all(s <= margin):
            img[:] = SKY
            return
        # clip the rectangle to the half-plane s <= margin (Sutherland–Hodgman, one edge)
        poly = []
        for i in range(4):
            a, b = corners[i], corners[(i + 1) % 4]
            sa, sb = s[i] - margin, s[(i + 1) % 4] - margin
            if sa <= 0:
                poly.append(a[:2])
            if (sa <= 0) != (sb <= 0):
                t = sa / (sa - sb)
                poly.append(a[:2] + t * (b[:2] - a[:2]))
        if len(poly) >= 3:
            cv2.fillPoly(img, [np.round(np.array(poly) * (1 << SHIFT)).astype(np.int32)], SKY, cv2.LINE_AA, SHIFT)

    # -- targets --------------------------------------------------------------------------------
    def draw_targets(self, img: np.ndarray, corners: np.ndarray, colors: np.ndarray, cam_pos: np.ndarray,
                     R_ned_cam: np.ndarray) -> None:
        """corners (N, 8, 3) NED cuboids, colors (N, 3) BGR; drawn far to near."""
        if len(corners) == 0:
            return
        N = len(corners)
        uv, depth = project_with_depth(self.K, corners.reshape(-1, 3), cam_pos, R_ned_cam)
        uv = uv.reshape(N, 8, 2)
        depth = depth.reshape(N, 8)
        ok = np.all(depth > 0.5, axis=1)
        ok &= (uv[..., 0].max(1) > -1) & (uv[..., 0].min(1) < self.W + 1) & (uv[..., 1].max(1) > -1) & (uv[..., 1].min(1) < self.H + 1)
        centre = corners.mean(axis=1)
        order = np.argsort(-np.linalg.norm(centre - cam_pos[None], axis=1))
        fc = corners[:, FACES]  # (N, 5, 4, 3)
        fcen = fc.mean(axis=2)
        normals = fcen - centre[:, None, :]
        normals /= np.linalg.norm(normals, axis=2, keepdims=True)
        facing = np.einsum("nfk,nfk->nf", normals, cam_pos[None, None, :] - fcen) > 0
        shade = 0.55 + 0.45 * np.clip(normals @ LIGHT, 0, 1)  # (N, 5)
        pts = np.round(np.nan_to_num(uv, nan=0.0, posinf=0.0, neginf=0.0).clip(-1e5, 1e5) * (1 << SHIFT)).astype(np.int32)
        for i in order:
            if not ok[i]:
                continue
            col = colors[i].astype(float)
            for f in range(len(FACES)):
                if facing[i, f]:
                    c = tuple(int(x) for x in np.clip(col * shade[i, f], 0, 255))
                    cv2.fillConvexPoly(img, pts[i, FACES[f]], c, cv2.LINE_AA, SHIFT)

    # -- post -----------------------------------------------------------------------------------
    @staticmethod
    def motion_blur(img: np.ndarray, motion_px: np.ndarray) -> np.ndarray:
        """Blur by the image motion during the exposure: a box of |dx| × |dy| pixels (cv2.blur,
        O(1) per pixel; a line kernel along the motion would cost ~10× more for little gain)."""
        kx, ky = int(round(abs(motion_px[0]))), int(round(abs(motion_px[1])))
        if kx < 2 and ky < 2:
            return img
        return cv2.blur(img, (max(1, min(kx, 31)), max(1, min(ky, 31))), borderType=cv2.BORDER_REPLICATE)

    def add_noise(self, img: np.ndarray, frame_index: int) -> np.ndarray:
        """img + n - offset with saturation, n from the pool (uint8, offset = 3σ), two cheap passes."""
        if not self.noise_pool:
            return img
        cv2.add(img, self.noise_pool[frame_index % len(self.noise_pool)], dst=img)
        cv2.subtract(img, self._noise_offset, dst=img)
        return img

    def render(self, cam_pos, R_ned_cam, corners, colors, frame_index: int = 0, motion_px=None) -> np.ndarray:
        img = self.ground(cam_pos, R_ned_cam)
        self.draw_targets(img, corners, colors, np.asarray(cam_pos, float), R_ned_cam)
        if motion_px is not None:
            img = self.motion_blur(img, np.asarray(motion_px, float))
        return self.add_noise(img, frame_index)
