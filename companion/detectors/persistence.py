"""Temporal persistence of motion blobs: a short internal track per blob, confirmed before it is
reported (companion.detectors.motion, step 9).

A frame-difference blob is reported only when it belongs to a *candidate* that was seen in at
least ``k`` of its last ``n`` frames (``confirm_hits`` / ``confirm_window``) and that *travels*:
its centre, carried into the current frame by the camera motion, has moved at least
``min_travel_px`` per frame on average since the candidate was born (``min_travel_px · age``,
full-resolution pixels). Residual motion that the camera motion explains — parallax of tall
static objects, misregistration along edges, compression flicker — appears and disappears in
place; it is not confirmed. A moving object keeps appearing and moves steadily.

Per frame t, with ``H`` (3, 3) the camera motion t-1 → t in full-resolution pixels (None =
identity) and the blobs D_t (M, 4) xyxy:

1. predict: every candidate's centre c and its birth point c₀ are mapped by H; c += v (its
   velocity, px/frame in the current frame's coordinates);
2. associate: one-to-one (Hungarian) on IoU(predicted box, D_t) ≥ ``match_iou``;
3. matched: v ← (1 - β) v + β (c_new - c_prev) with β = ``velocity_gain``; the box becomes the
   blob's box; a hit is recorded; unmatched candidates record a miss and are dropped after
   ``max_misses`` in a row; unmatched blobs start candidates;
4. report the blobs of the candidates that are confirmed (above) this frame, with the candidate's
   hit count and mean travel (px/frame); the reported box is centred on the blob with the
   median width and height of the candidate's last ``size_frames`` blobs (a blob that is one
   frame a fragment and the next merged with a neighbour keeps a steady size).

State is owned here (the detector holds one ``Persistence``); ``reset`` drops every candidate.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from dmtrack.boxes import iou_matrix

__all__ = ["Persistence", "Confirmed"]


@dataclass
class _Candidate:
    box: np.ndarray           # (4,) xyxy, current frame
    birth: np.ndarray         # (2,) centre at the first sighting, carried into the current frame
    v: np.ndarray = field(default_factory=lambda: np.zeros(2))   # (2,) px/frame
    hits: list = field(default_factory=list)                    # 1/0 per frame since birth (last n kept)
    sizes: list = field(default_factory=list)                   # (w, h) of the last matched blobs
    age: int = 0              # frames since birth
    misses: int = 0           # misses in a row


@dataclass
class Confirmed:
    """Per reported blob: index into the frame's blobs, hits in the window, mean travel px/frame,
    and the box to report (the blob's centre, with the median size of the track's last blobs)."""

    index: np.ndarray         # (K,) int
    boxes: np.ndarray         # (K, 4) xyxy
    size_dev: np.ndarray      # (K,) |log(w / w_median)| + |log(h / h_median)| of the blob
    hits: np.ndarray          # (K,) int
    travel: np.ndarray        # (K,) float px/frame


def _centre(b: np.ndarray) -> np.ndarray:
    return np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2])


def _map(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    q = H @ np.array([p[0], p[1], 1.0])
    return q[:2] / q[2] if abs(q[2]) > 1e-12 else p


class Persistence:
    """k-of-n confirmation with a travel test (module docstring).

    confirm_hits k, confirm_window n, min_travel_px (px/frame), match_iou, velocity_gain β,
    max_misses, size_frames: the MotionConfig fields of the same names.
    """

    def __init__(self, confirm_hits: int, confirm_window: int, min_travel_px: float, match_iou: float,
                 velocity_gain: float, max_misses: int, size_frames: int = 1) -> None:
        self.size_frames = max(int(size_frames), 1)
        self.k, self.n = int(confirm_hits), int(confirm_window)
        self.min_travel = float(min_travel_px)
        self.match_iou = float(match_iou)
        self.beta = float(velocity_gain)
        self.max_misses = int(max_misses)
        self.cands: list[_Candidate] = []

    def reset(self) -> None:
        self.cands = []

    def update(self, boxes: np.ndarray, H: np.ndarray | None) -> Confirmed:
        """boxes (M, 4) xyxy of this frame's blobs; H previous → current (full-res) or None."""
        for c in self.cands:                        # 1. predict
            ctr = _centre(c.box)
            if H is not None:
                new = _map(H, ctr)
                c.birth = _map(H, c.birth)
            else:
                new = ctr
            shift = new - ctr + c.v
            c.box = c.box + np.array([shift[0], shift[1], shift[0], shift[1]])
            c.age += 1
        m = len(boxes)
        matched_c = np.full(m, -1)
        if self.cands and m:                        # 2. associate
            pred = np.array([c.box for c in self.cands])
            iou = iou_matrix(pred, boxes)
            r, k = linear_sum_assignment(-iou)
            ok = iou[r, k] >= self.match_iou
            matched_c[k[ok]] = r[ok]
        seen = set(int(i) for i in matched_c if i >= 0)
        for j, ci in enumerate(matched_c):          # 3. update
            if ci < 0:
                continue
            c = self.cands[ci]
            step = _centre(boxes[j]) - (_centre(c.box) - c.v)
            c.v = (1 - self.beta) * c.v + self.beta * step
            c.box = np.asarray(boxes[j], float).copy()
            c.sizes.append(c.box[2:] - c.box[:2])
            del c.sizes[:-self.size_frames]
            c.hits.append(1)
            c.misses = 0
        keep = []
        for i, c in enumerate(self.cands):
            if i not in seen:
                c.hits.append(0)
                c.misses += 1
            del c.hits[:-self.n]
            if c.misses <= self.max_misses:
                keep.append(c)
        # confirmed: judged before unmatched blobs start new candidates
        idx, hits, travel, out, dev = [], [], [], [], []
        for j, ci in enumerate(matched_c):
            if ci < 0:
                continue
            c = self.cands[ci]
            h = int(sum(c.hits))
            tr = float(np.linalg.norm(_centre(c.box) - c.birth)) / max(c.age, 1)
            if h >= self.k and tr >= self.min_travel:
                idx.append(j)
                med = np.median(np.array(c.sizes), axis=0)
                half = med / 2
                dev.append(float(np.abs(np.log(np.maximum(c.sizes[-1], 1e-3) / np.maximum(med, 1e-3))).sum()))
                ctr = _centre(c.box)
                out.append(np.concatenate([ctr - half, ctr + half]))
                hits.append(h)
                travel.append(tr)
        self.cands = keep
        for j in np.flatnonzero(matched_c < 0):
            b = np.asarray(boxes[j], float).copy()
            self.cands.append(_Candidate(b, _centre(b), hits=[1], sizes=[b[2:] - b[:2]]))
        return Confirmed(np.array(idx, int), np.array(out, float).reshape(-1, 4), np.array(dev, float),
                         np.array(hits, int), np.array(travel, float))
