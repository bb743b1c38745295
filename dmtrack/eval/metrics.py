"""TrackEval's HOTA, CLEAR, Identity and Count metrics computed on in-memory sequences.

A *sequence data* dict is what TrackEval's dataset classes hand to the metrics after their
preprocessing (see trackeval/datasets/mot_challenge_2d_box.py, get_preprocessed_seq_data):

  num_timesteps       int, frames 1..T map to timesteps 0..T-1
  gt_ids[t]           (G_t,) int, gt ids relabelled 0..num_gt_ids-1
  tracker_ids[t]      (K_t,) int, tracker ids relabelled 0..num_tracker_ids-1
  similarity_scores[t] (G_t, K_t) IoU
  num_gt_dets, num_tracker_dets, num_gt_ids, num_tracker_ids   ints

`sequence_data` builds it from two FrameTables, including the MOTChallenge preprocessing step
"remove tracker boxes matched (Hungarian, IoU >= 0.5) to distractor gt boxes, then drop gt boxes
that are not scored". `score` runs the metrics, `combine` sums sequences (TrackEval's
``combine_sequences``: counts summed, then MOTA = 1 - (FN + FP + IDSW) / GT_Dets and
IDF1 = 2 IDTP / (2 IDTP + IDFP + IDFN) recomputed), `summary` flattens to percent.

TrackEval needs only numpy and scipy on this path; its package prints a notice when pycocotools
or tabulate are absent (the BURST dataset), which is swallowed here.
"""
from __future__ import annotations

import contextlib
import io
import logging
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from dmtrack.boxes import iou_matrix
from dmtrack.eval.errors import EvalError
from dmtrack.formats.table import FrameTable

log = logging.getLogger(__name__)

IOU_THRESHOLD = 0.5  # CLEAR / Identity match threshold and the distractor-matching threshold
_EPS = np.finfo(float).eps

RawResult = dict[str, dict[str, Any]]  # metric name -> TrackEval result dict

# summary name -> (metric, TrackEval field, scale); HOTA array fields are averaged over alpha
SUMMARY_FIELDS: dict[str, tuple[str, str, float]] = {
    "HOTA": ("HOTA", "HOTA", 100), "DetA": ("HOTA", "DetA", 100), "AssA": ("HOTA", "AssA", 100),
    "DetRe": ("HOTA", "DetRe", 100), "DetPr": ("HOTA", "DetPr", 100),
    "AssRe": ("HOTA", "AssRe", 100), "AssPr": ("HOTA", "AssPr", 100), "LocA": ("HOTA", "LocA", 100),
    "MOTA": ("CLEAR", "MOTA", 100), "MOTP": ("CLEAR", "MOTP", 100), "MODA": ("CLEAR", "MODA", 100),
    "Rcll": ("CLEAR", "CLR_Re", 100), "Prcn": ("CLEAR", "CLR_Pr", 100),
    "IDF1": ("Identity", "IDF1", 100), "IDP": ("Identity", "IDP", 100), "IDR": ("Identity", "IDR", 100),
    "TP": ("CLEAR", "CLR_TP", 1), "FP": ("CLEAR", "CLR_FP", 1), "FN": ("CLEAR", "CLR_FN", 1),
    "IDSW": ("CLEAR", "IDSW", 1), "Frag": ("CLEAR", "Frag", 1),
    "MT": ("CLEAR", "MT", 1), "PT": ("CLEAR", "PT", 1), "ML": ("CLEAR", "ML", 1),
    "IDTP": ("Identity", "IDTP", 1), "IDFP": ("Identity", "IDFP", 1), "IDFN": ("Identity", "IDFN", 1),
    "GT_IDs": ("Count", "GT_IDs", 1), "IDs": ("Count", "IDs", 1),
    "GT_Dets": ("Count", "GT_Dets", 1), "Dets": ("Count", "Dets", 1), "Frames": ("CLEAR", "CLR_Frames", 1),
}
PERCENT_FIELDS = frozenset(k for k, (_, _, scale) in SUMMARY_FIELDS.items() if scale == 100)

_METRICS: dict[str, Any] | None = None


def _metrics() -> dict[str, Any]:
    """TrackEval metric objects (imported once, quietly)."""
    global _METRICS
    if _METRICS is None:
        notice = io.StringIO()
        try:
            with contextlib.redirect_stdout(notice):
                import trackeval.metrics as tm
        except ImportError as exc:
            raise EvalError(f"evaluation needs TrackEval: pip install trackeval==1.3.0 scipy ({exc})") from exc
        if notice.getvalue().strip():
            log.debug("trackeval import: %s", notice.getvalue().strip())
        quiet = {"PRINT_CONFIG": False, "THRESHOLD": IOU_THRESHOLD}
        _METRICS = {"HOTA": tm.HOTA({"PRINT_CONFIG": False}), "CLEAR": tm.CLEAR(dict(quiet)),
                    "Identity": tm.Identity(dict(quiet)), "Count": tm.Count()}
    return _METRICS


def check_unique_ids(table: FrameTable, what: str) -> None:
    """Raise EvalError when an id appears twice in one frame (TrackEval refuses such data)."""
    if len(table) < 2:
        return
    pairs, counts = np.unique(np.stack([table.frame, table.id], axis=1), axis=0, return_counts=True)
    if (counts > 1).any():
        frame, tid = pairs[np.argmax(counts > 1)]
        raise EvalError(f"{what}: frame {frame} has id {tid} {counts.max()} times; ids must be unique per frame")


def sequence_data(gt: FrameTable, trk: FrameTable, num_timesteps: int,
                  gt_scored: np.ndarray | None = None, gt_distractor: np.ndarray | None = None
                  ) -> dict[str, Any]:
    """TrackEval's preprocessed data dict for one sequence (and one class).

    gt, trk         FrameTables with frames in 1..num_timesteps
    gt_scored       (N_gt,) bool, gt rows that count (default all); the others only serve step 2
    gt_distractor   (N_gt,) bool, gt rows whose matched tracker boxes are removed (default none)
    """
    gt, trk = gt.sorted(), trk.sorted()
    scored = np.ones(len(gt), bool) if gt_scored is None else np.asarray(gt_scored, bool)
    distractor = np.zeros(len(gt), bool) if gt_distractor is None else np.asarray(gt_distractor, bool)
    g_lo, g_hi = _frame_bounds(gt, num_timesteps)
    k_lo, k_hi = _frame_bounds(trk, num_timesteps)

    gt_ids, trk_ids, sims = [], [], []
    for t in range(num_timesteps):
        g, k = slice(g_lo[t], g_hi[t]), slice(k_lo[t], k_hi[t])
        sim = iou_matrix(gt.xyxy[g], trk.xyxy[k])  # (G_t, K_t)
        keep_trk = np.ones(sim.shape[1], bool)
        if distractor[g].any() and sim.shape[1]:
            # 2) Hungarian match at IoU >= 0.5 against every gt box; drop tracker boxes on distractors
            match = np.where(sim < IOU_THRESHOLD - _EPS, 0.0, sim)
            rows, cols = linear_sum_assignment(-match)
            real = match[rows, cols] > _EPS
            keep_trk[cols[real & distractor[g][rows]]] = False
        keep_gt = scored[g]  # 4) drop gt boxes that are not scored
        gt_ids.append(gt.id[g][keep_gt])
        trk_ids.append(trk.id[k][keep_trk])
        sims.append(sim[keep_gt][:, keep_trk])

    gt_ids, n_gt_ids = _relabel(gt_ids)
    trk_ids, n_trk_ids = _relabel(trk_ids)
    return {
        "num_timesteps": num_timesteps, "gt_ids": gt_ids, "tracker_ids": trk_ids, "similarity_scores": sims,
        "num_gt_dets": int(sum(len(x) for x in gt_ids)), "num_tracker_dets": int(sum(len(x) for x in trk_ids)),
        "num_gt_ids": n_gt_ids, "num_tracker_ids": n_trk_ids,
    }


def _frame_bounds(table: FrameTable, num_timesteps: int) -> tuple[np.ndarray, np.ndarray]:
    """Start/stop row of each frame 1..T in a frame-sorted table, each (T,)."""
    frames = np.arange(1, num_timesteps + 1)
    return np.searchsorted(table.frame, frames, "left"), np.searchsorted(table.frame, frames, "right")


def _relabel(ids: list[np.ndarray]) -> tuple[list[np.ndarray], int]:
    """Map ids to 0..n-1 over all timesteps (TrackEval's "no empty ids" relabelling)."""
    if not ids:
        return ids, 0
    unique = np.unique(np.concatenate(ids))
    return [np.searchsorted(unique, x).astype(int) for x in ids], len(unique)


def score(data: dict[str, Any]) -> RawResult:
    """Run HOTA, CLEAR, Identity and Count on one sequence data dict."""
    return {name: metric.eval_sequence(data) for name, metric in _metrics().items()}


def combine(results: dict[str, RawResult]) -> RawResult:
    """Combine sequences (or sequence x class pieces) as TrackEval's combine_sequences does."""
    if not results:
        raise EvalError("nothing to combine: no sequence was evaluated")
    return {name: metric.combine_sequences({k: r[name] for k, r in results.items()})
            for name, metric in _metrics().items()}


def summary(raw: RawResult) -> dict[str, float | int]:
    """Flat summary: percentages (HOTA, MOTA, IDF1, ... averaged over HOTA's alphas) and counts."""
    out: dict[str, float | int] = {}
    for key, (metric, fld, scale) in SUMMARY_FIELDS.items():
        value = raw[metric][fld]
        if scale == 1:
            out[key] = int(np.round(np.mean(value)))
        else:
            out[key] = float(np.mean(value)) * scale
    return out
