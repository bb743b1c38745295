"""Box formats and their conversions — the only place they are written.

Formats (all float arrays, last axis is the box):
  xyxy   [x1, y1, x2, y2]   top-left and bottom-right corners, pixels (the format at every boundary)
  xywh   [x, y, w, h]       top-left corner and size (MOTChallenge / VisDrone / UAVDT files)
  state  [cx, cy, a, h]     centre, aspect ratio a = w / h, height (the Kalman measurement)
Functions accept any leading batch shape: (4,), (N, 4), (N, T, 4) ...
"""
from __future__ import annotations

import numpy as np

_EPS = 1e-9


def xyxy_to_xywh(b: np.ndarray) -> np.ndarray:
    b = np.asarray(b, dtype=np.float64)
    return np.concatenate([b[..., :2], b[..., 2:4] - b[..., :2]], axis=-1)


def xywh_to_xyxy(b: np.ndarray) -> np.ndarray:
    b = np.asarray(b, dtype=np.float64)
    return np.concatenate([b[..., :2], b[..., :2] + b[..., 2:4]], axis=-1)


def xyxy_to_state(b: np.ndarray) -> np.ndarray:
    """[x1, y1, x2, y2] -> [cx, cy, a, h]; a zero-height box gets a = 0 rather than inf."""
    b = np.asarray(b, dtype=np.float64)
    out = np.empty(b.shape[:-1] + (4,))
    w = b[..., 2] - b[..., 0]
    h = b[..., 3] - b[..., 1]
    out[..., 0] = (b[..., 0] + b[..., 2]) / 2
    out[..., 1] = (b[..., 1] + b[..., 3]) / 2
    out[..., 2] = np.divide(w, h, out=np.zeros_like(w), where=h > _EPS)
    out[..., 3] = h
    return out


def state_to_xyxy(s: np.ndarray) -> np.ndarray:
    """[cx, cy, a, h, ...] -> [x1, y1, x2, y2] (extra trailing entries such as velocities are ignored)."""
    s = np.asarray(s, dtype=np.float64)
    half_w = s[..., 2] * s[..., 3] / 2
    half_h = s[..., 3] / 2
    out = np.empty(s.shape[:-1] + (4,))
    out[..., 0] = s[..., 0] - half_w
    out[..., 1] = s[..., 1] - half_h
    out[..., 2] = s[..., 0] + half_w
    out[..., 3] = s[..., 1] + half_h
    return out


def xywh_to_state(b: np.ndarray) -> np.ndarray:
    return xyxy_to_state(xywh_to_xyxy(b))


def state_to_xywh(s: np.ndarray) -> np.ndarray:
    return xyxy_to_xywh(state_to_xyxy(s))


def box_area(b: np.ndarray) -> np.ndarray:
    """Area of xyxy boxes (negative sizes count as zero)."""
    b = np.asarray(b, dtype=np.float64)
    return np.maximum(b[..., 2] - b[..., 0], 0.0) * np.maximum(b[..., 3] - b[..., 1], 0.0)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over union of every pair: a (N, 4) xyxy, b (M, 4) xyxy -> (N, M) in [0, 1]."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    iw = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])  # (N, M)
    ih = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    np.maximum(iw, 0.0, out=iw)
    np.maximum(ih, 0.0, out=ih)
    inter = iw * ih
    union = box_area(a)[:, None] + box_area(b)[None, :] - inter
    np.maximum(union, _EPS, out=union)
    return inter / union


def warp_points(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a 3x3 homography to points (..., 2) -> (..., 2)."""
    pts = np.asarray(pts, dtype=np.float64)
    flat = pts.reshape(-1, 2)
    hom = flat @ H[:, :2].T + H[:, 2]  # (P, 3)
    w = hom[:, 2:3]
    w = np.where(np.abs(w) > _EPS, w, _EPS)
    return (hom[:, :2] / w).reshape(pts.shape)


def homography_jacobian(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Jacobian d(warp)/d(point) of a homography at points (..., 2) -> (..., 2, 2).

    For p' = (A p + b) / (c·p + 1): J = (A - p' c^T) / (c·p + 1), with A = H[:2,:2], c = H[2,:2].
    """
    pts = np.asarray(pts, dtype=np.float64)
    flat = pts.reshape(-1, 2)
    A, b, c, d = H[:2, :2], H[:2, 2], H[2, :2], H[2, 2]
    den = flat @ c + d  # (P,)
    den = np.where(np.abs(den) > _EPS, den, _EPS)
    warped = (flat @ A.T + b) / den[:, None]  # (P, 2)
    J = (A[None] - warped[:, :, None] * c[None, None, :]) / den[:, None, None]  # (P, 2, 2)
    return J.reshape(pts.shape[:-1] + (2, 2))
