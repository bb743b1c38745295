"""Boxes between the image's own (distorted) pixels and undistorted pixels.

When camera.yaml has ``dist``, tracking, homographies and rays work in undistorted pixels
(DESIGN.md §2) and boxes go back to the image's pixels only for output. A box is mapped by
sampling its outline — the 4 corners and 4 edge midpoints (``points=8``), or more points per edge —
through the lens model and taking the bounding box of the mapped points. The lens model is
:class:`dmtrack.geometry.camera.CameraModel` (its ``undistort_pixels`` iterates like
cv2.undistortPoints, to convergence).
"""
from __future__ import annotations

import numpy as np

from dmtrack.geometry.camera import CameraModel
from dmtrack.types import Detections

__all__ = ["box_outline", "undistort_boxes", "distort_boxes", "undistort_detections", "distort_detections"]


def box_outline(xyxy: np.ndarray, per_edge: int = 2) -> np.ndarray:
    """Points on each box's outline: xyxy (M, 4) -> (M, 4 * per_edge, 2).

    per_edge = 2: corners and edge midpoints (8 points); larger values sample the edges more
    densely (a straight edge bends under distortion, its extreme is not always at a sample)."""
    b = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4)
    t = np.arange(per_edge) / per_edge                                   # (P,) in [0, 1)
    x1, y1, x2, y2 = (b[:, i:i + 1] for i in range(4))                   # (M, 1) each
    top = np.stack([x1 + (x2 - x1) * t, np.broadcast_to(y1, (len(b), per_edge))], -1)
    right = np.stack([np.broadcast_to(x2, (len(b), per_edge)), y1 + (y2 - y1) * t], -1)
    bottom = np.stack([x2 - (x2 - x1) * t, np.broadcast_to(y2, (len(b), per_edge))], -1)
    left = np.stack([np.broadcast_to(x1, (len(b), per_edge)), y2 - (y2 - y1) * t], -1)
    return np.concatenate([top, right, bottom, left], axis=1)            # (M, 4P, 2)


def _map_boxes(xyxy: np.ndarray, fn, per_edge: int) -> np.ndarray:
    b = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4)
    if len(b) == 0:
        return b.copy()
    pts = box_outline(b, per_edge)                                       # (M, P, 2)
    mapped = fn(pts.reshape(-1, 2)).reshape(pts.shape)
    return np.concatenate([mapped.min(axis=1), mapped.max(axis=1)], axis=1)  # (M, 4)


def undistort_boxes(xyxy: np.ndarray, camera: CameraModel, per_edge: int = 2) -> np.ndarray:
    """Image-pixel boxes (M, 4) -> undistorted-pixel boxes (M, 4); a copy when dist is zero."""
    if not camera.has_distortion:
        return np.array(xyxy, dtype=np.float64).reshape(-1, 4)
    return _map_boxes(xyxy, camera.undistort_pixels, per_edge)


def distort_boxes(xyxy: np.ndarray, camera: CameraModel, per_edge: int = 2) -> np.ndarray:
    """Undistorted-pixel boxes (M, 4) -> image-pixel boxes (M, 4) (for output / drawing)."""
    if not camera.has_distortion:
        return np.array(xyxy, dtype=np.float64).reshape(-1, 4)
    return _map_boxes(xyxy, camera.distort_pixels, per_edge)


def undistort_detections(det: Detections, camera: CameraModel, per_edge: int = 2) -> Detections:
    """Detections with boxes in undistorted pixels (scores and classes unchanged)."""
    if not camera.has_distortion or len(det) == 0:
        return det
    return Detections(undistort_boxes(det.xyxy, camera, per_edge), det.scores, det.classes)


def distort_detections(det: Detections, camera: CameraModel, per_edge: int = 2) -> Detections:
    """Detections with boxes back in the image's own pixels."""
    if not camera.has_distortion or len(det) == 0:
        return det
    return Detections(distort_boxes(det.xyxy, camera, per_edge), det.scores, det.classes)
