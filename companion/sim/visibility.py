"""Per-frame ground truth: projected 3-D boxes, truncation by the image border, occlusion by
nearer objects, and the ignored regions.

For target i with cuboid corners X_ik (8 × NED) and camera (c, R_ned_cam, K):

* the full image box is the bounding rectangle of the projected corners (all corners must be in
  front of the camera, depth > ``MIN_DEPTH``); the gt box is it clipped to [0, W] × [0, H];
* truncation τ_i = 1 - area(clipped) / area(full);
* occlusion o_i = share of the clipped box covered by the union of the clipped boxes of targets
  nearer to the camera (depth of the cuboid centre), measured on a 12 × 12 grid of sample points;
* visibility (MOT17 column 9) = (1 - τ_i)(1 - o_i).
A target is annotated when its clipped box is at least ``MIN_SIDE_PX`` on both sides and
visibility > 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dmtrack.geometry.camera import project_with_depth

__all__ = ["FrameTruth", "annotate_frame", "project_region", "MIN_DEPTH", "MIN_SIDE_PX"]

MIN_DEPTH = 0.5
MIN_SIDE_PX = 2.0
GRID = 12


@dataclass
class FrameTruth:
    """Annotated targets of one frame (M of them): indices into the TargetSet, boxes xyxy."""

    index: np.ndarray  # (M,) int
    full: np.ndarray  # (M, 4) unclipped xyxy
    box: np.ndarray  # (M, 4) clipped xyxy
    truncation: np.ndarray  # (M,)
    occlusion: np.ndarray  # (M,)
    visibility: np.ndarray  # (M,)
    depth: np.ndarray  # (M,)


def annotate_frame(corners: np.ndarray, index: np.ndarray, K, cam_pos, R_ned_cam, width: int, height: int) -> FrameTruth:
    """corners (N, 8, 3) of the alive targets ``index`` (N,) → FrameTruth of the visible ones."""
    N = len(index)
    if N == 0:
        z = np.zeros((0, 4))
        e = np.zeros(0)
        return FrameTruth(np.zeros(0, int), z, z, e, e, e, e)
    uv, depth = project_with_depth(K, corners.reshape(-1, 3), cam_pos, R_ned_cam)
    uv = uv.reshape(N, 8, 2)
    depth = depth.reshape(N, 8)
    front = np.all(depth > MIN_DEPTH, axis=1)
    uvf = np.where(front[:, None, None], uv, 0.0)
    full = np.concatenate([uvf.min(axis=1), uvf.max(axis=1)], axis=1)
    box = full.copy()
    box[:, [0, 2]] = np.clip(box[:, [0, 2]], 0, width)
    box[:, [1, 3]] = np.clip(box[:, [1, 3]], 0, height)
    wc, hc = box[:, 2] - box[:, 0], box[:, 3] - box[:, 1]
    keep = front & (wc >= MIN_SIDE_PX) & (hc >= MIN_SIDE_PX)
    area_full = np.maximum((full[:, 2] - full[:, 0]) * (full[:, 3] - full[:, 1]), 1e-9)
    trunc = 1.0 - np.clip(wc * hc / area_full, 0, 1)
    centre_depth = depth.mean(axis=1)
    k = np.flatnonzero(keep)
    occ = np.zeros(N)
    if len(k) > 1:
        b = box[k]
        g = (np.arange(GRID) + 0.5) / GRID
        px = b[:, 0:1] + g[None] * (b[:, 2:3] - b[:, 0:1])  # (M, G)
        py = b[:, 1:2] + g[None] * (b[:, 3:4] - b[:, 1:2])
        PX = np.repeat(px, GRID, axis=1)  # (M, G*G)
        PY = np.tile(py, (1, GRID))
        inside = (
            (PX[:, :, None] >= b[None, None, :, 0]) & (PX[:, :, None] <= b[None, None, :, 2])
            & (PY[:, :, None] >= b[None, None, :, 1]) & (PY[:, :, None] <= b[None, None, :, 3])
        )  # (M, P, M): sample p of box i inside box j
        d = centre_depth[k]
        nearer = d[None, :] < d[:, None]  # (M, M): j nearer than i
        covered = np.any(inside & nearer[:, None, :], axis=2)  # (M, P)
        occ[k] = covered.mean(axis=1)
    vis = (1.0 - trunc) * (1.0 - occ)
    keep &= vis > 0
    k = np.flatnonzero(keep)
    return FrameTruth(
        index=np.asarray(index)[k], full=full[k], box=box[k], truncation=trunc[k], occlusion=occ[k],
        visibility=vis[k], depth=centre_depth[k],
    )


def project_region(poly_ne: np.ndarray, K, cam_pos, R_ned_cam, width: int, height: int) -> np.ndarray | None:
    """Clipped xyxy of a ground polygon (P, 2) NE, or None when behind the camera / off-image."""
    pts = np.concatenate([poly_ne, np.zeros((len(poly_ne), 1))], axis=1)
    uv, depth = project_with_depth(K, pts, cam_pos, R_ned_cam)
    if np.any(depth <= MIN_DEPTH):
        return None
    b = np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])
    b[[0, 2]] = np.clip(b[[0, 2]], 0, width)
    b[[1, 3]] = np.clip(b[[1, 3]], 0, height)
    if b[2] - b[0] < MIN_SIDE_PX or b[3] - b[1] < MIN_SIDE_PX:
        return None
    return b
