"""A synthetic moving-camera scene for detector tests and benchmarks (no files needed).

A textured "ground" image is viewed through a camera that pans and rotates slightly; small
squares move over the ground. Each frame comes with the true camera-motion homography
(previous → current pixels) and the squares' true boxes.

    scene = SyntheticScene(width=1280, height=720, seed=0)
    for image, H, boxes in scene.frames(30):   # (H, W, 3) uint8, (3, 3), (K, 4) xyxy
        ...
"""
from __future__ import annotations

import math
from typing import Iterator

import cv2
import numpy as np

__all__ = ["SyntheticScene"]


class SyntheticScene:
    """Moving camera over a textured plane with moving squares.

    width, height   frame size
    pan             camera translation per frame in pixels (dx, dy)
    rotation_deg    camera roll per frame (degrees, about the image centre)
    squares         number of moving objects; side `square_size` px, speed `speed` px/frame
    noise           sensor noise sigma (grey levels)
    """

    def __init__(self, width: int = 640, height: int = 360, pan=(6.0, 2.5), rotation_deg: float = 0.15,
                 squares: int = 1, square_size: int = 24, speed: float = 4.0, noise: float = 2.0,
                 seed: int = 0) -> None:
        self.width, self.height = int(width), int(height)
        self.pan = np.asarray(pan, dtype=np.float64)
        self.rotation = math.radians(rotation_deg)
        self.noise = float(noise)
        self.size = int(square_size)
        rng = np.random.default_rng(seed)
        self._rng = rng
        W, H = self.width * 3, self.height * 3
        tex = rng.normal(128, 60, (H // 4, W // 4)).astype(np.float32)
        tex = cv2.resize(tex, (W, H), interpolation=cv2.INTER_CUBIC)
        tex = cv2.GaussianBlur(tex, (0, 0), 1.5)
        fine = cv2.GaussianBlur(rng.normal(0, 25, (H, W)).astype(np.float32), (0, 0), 1.0)
        self.world = np.clip(tex + fine, 0, 255).astype(np.uint8)              # (3H, 3W) ground texture
        self._origin = np.array([self.width, self.height], dtype=np.float64)   # camera start in the world
        cx, cy = self.width / 2, self.height / 2
        self._pos = np.array([[cx + rng.uniform(-0.3, 0.3) * self.width, cy + rng.uniform(-0.3, 0.3) * self.height]
                              for _ in range(squares)])                        # (K, 2) image-space start
        ang = rng.uniform(0, 2 * math.pi, squares)
        self._vel = speed * np.stack([np.cos(ang), np.sin(ang)], axis=1)         # (K, 2) px/frame in the world
        base = rng.integers(0, 2, squares) * 170 + 40                          # dark or bright squares ...
        self._patches = [np.clip(b + cv2.resize(rng.normal(0, 40, (4, 4)), (self.size, self.size),
                                                interpolation=cv2.INTER_LINEAR), 0, 255).astype(np.uint8)
                         for b in base]                                       # ... with their own texture

    def _world_to_image(self, t: int) -> np.ndarray:
        """A_t (3, 3): world pixels -> frame t pixels (translation by the pan, roll about the centre)."""
        o = self._origin + t * self.pan
        c, s = math.cos(t * self.rotation), math.sin(t * self.rotation)
        cx, cy = self.width / 2, self.height / 2
        T = np.array([[1, 0, -o[0]], [0, 1, -o[1]], [0, 0, 1.0]])
        R = np.array([[c, -s, cx - c * cx + s * cy], [s, c, cy - s * cx - c * cy], [0, 0, 1.0]])
        return R @ T

    def frames(self, n: int, color: bool = True) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Yield n frames: (image (H, W, 3) uint8 BGR, H_prev→cur (3, 3), boxes (K, 4) xyxy)."""
        A_prev = None
        world_pos = self._pos + self._origin   # squares live in world coordinates
        for t in range(n):
            A = self._world_to_image(t)
            img = cv2.warpPerspective(self.world, A, (self.width, self.height), flags=cv2.INTER_LINEAR)
            centers = world_pos + t * self._vel                                 # (K, 2) world
            ph = np.concatenate([centers, np.ones((len(centers), 1))], axis=1) @ A.T
            uv = ph[:, :2] / ph[:, 2:3]                                         # (K, 2) image
            half = self.size / 2
            boxes = np.concatenate([uv - half, uv + half], axis=1)              # (K, 4)
            for (x1, y1, _, _), patch in zip(boxes, self._patches):
                x, y = int(round(x1)), int(round(y1))
                xa, ya = max(x, 0), max(y, 0)
                xb, yb = min(x + self.size, self.width), min(y + self.size, self.height)
                if xb > xa and yb > ya:
                    img[ya:yb, xa:xb] = patch[ya - y:yb - y, xa - x:xb - x]
            if self.noise > 0:
                img = np.clip(img + self._rng.normal(0, self.noise, img.shape), 0, 255).astype(np.uint8)
            H = np.eye(3) if A_prev is None else A @ np.linalg.inv(A_prev)
            A_prev = A
            yield (cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if color else img), H, boxes
