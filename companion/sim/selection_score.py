"""Score a companion run's selected target against a generated recording's ground truth.

Inputs: the recording folder (meta.json ``commands``: the ground station's selections and stops,
``gt/gt.txt`` MOT17 ground truth with visibility, ``det.txt``) and the run's ``target.csv``
(:mod:`companion.outputs.target_log`, one row per processed frame).

A selection window runs from the frame after a selecting command (track_point / track_rect /
select on gt id g) to the frame before the next command (or the last frame). In it:

    visible   frames where g's visibility ≥ ``min_visibility`` and the detector saw it (a row of
              det.txt with IoU ≥ 0.5 with g's box, any score): ACTIVE means confirmed in this
              frame's image, which a frame without a detection of g cannot be — those frames are
              the gaps below, where COASTING is the right answer
    good      visible frames whose state is 'tracking' (ACTIVE without COASTING) and whose box
              has IoU ≥ 0.5 with g's ground-truth box
    share     good / visible                           (issue 13 target: ≥ 0.95 per window)
    share_all good / frames with visibility ≥ min_visibility (detected or not), for reference

Gaps: maximal runs of frames in the window where no detection of det.txt overlaps g's box with
IoU ≥ 0.5 (occluded or undetected), of at most ``max_gap_s``. For each gap: ``coasting`` = the
share of its frames reported 'coasting' (ACTIVE|COASTING), ``recovery_s`` = time from the first
frame g is detected again to the first good frame (inf when never; target ≤ 0.5 s).
"""
from __future__ import annotations

import ast
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dmtrack.boxes import iou_matrix
from dmtrack.formats.mot import read_mot_results

__all__ = ["WindowScore", "score_run", "selection_windows"]

SELECTING = ("track_point", "track_rect", "select")


@dataclass
class WindowScore:
    target_id: int
    first: int
    last: int
    visible: int = 0
    good: int = 0
    visible_all: int = 0
    good_all: int = 0
    gaps: list = field(default_factory=list)   # (first, last, coasting share, recovery_s)

    @property
    def share(self) -> float:
        return self.good / self.visible if self.visible else math.nan

    @property
    def share_all(self) -> float:
        return self.good_all / self.visible_all if self.visible_all else math.nan

    def as_dict(self) -> dict:
        return {"target_id": self.target_id, "frames": [self.first, self.last], "visible": self.visible,
                "good": self.good, "share": self.share, "share_all": self.share_all, "gaps": self.gaps}


def _commands(meta: dict) -> list[dict]:
    cmds = meta.get("commands") or []
    return ast.literal_eval(cmds) if isinstance(cmds, str) else list(cmds)


def selection_windows(rec: Path) -> list[tuple[int, int, int]]:
    """(gt id, first frame, last frame) of each selection window (module docstring)."""
    meta = json.loads((Path(rec) / "meta.json").read_text())
    cmds = sorted(_commands(meta), key=lambda c: c["frame"])
    out = []
    for k, c in enumerate(cmds):
        if c["kind"] not in SELECTING:
            continue
        end = cmds[k + 1]["frame"] - 1 if k + 1 < len(cmds) else int(meta["frames"])
        out.append((int(c["target_id"]), int(c["frame"]) + 1, end))
    return out


def _det_boxes(rec: Path) -> dict[int, np.ndarray]:
    d = np.loadtxt(Path(rec) / "det.txt", delimiter=",", ndmin=2)
    boxes = np.column_stack([d[:, 2], d[:, 3], d[:, 2] + d[:, 4], d[:, 3] + d[:, 5]])
    return {int(f): boxes[d[:, 0] == f] for f in np.unique(d[:, 0])}


def score_run(rec: Path, target_csv: Path, min_visibility: float = 0.5, max_gap_s: float = 2.0) -> list[WindowScore]:
    """One WindowScore per selection window of the recording (module docstring)."""
    from companion.outputs.target_log import read_target_log

    rec = Path(rec)
    meta = json.loads((rec / "meta.json").read_text())
    fps = float(meta["fps"])
    gt = read_mot_results(rec / "gt" / "gt.txt")
    vis = gt.extra["visibility"]
    dets = _det_boxes(rec)
    log = read_target_log(target_csv)
    by_frame = {int(f): i for i, f in enumerate(log["frame"])}
    scores = []
    for gid, first, last in selection_windows(rec):
        w = WindowScore(gid, first, last)
        good_at, detected_at = {}, {}
        for f in range(first, last + 1):
            row = np.flatnonzero((gt.frame == f) & (gt.id == gid))
            if not len(row):
                good_at[f], detected_at[f] = False, False
                continue
            box = gt.xyxy[row[0]][None]
            d = dets.get(f)
            detected_at[f] = bool(d is not None and len(d) and iou_matrix(box, d)[0].max() >= 0.5)
            i = by_frame.get(f)
            good = False
            if i is not None and log["state"][i] == "tracking" and np.all(np.isfinite(log["xyxy"][i])):
                good = iou_matrix(box, log["xyxy"][i][None])[0, 0] >= 0.5
            good_at[f] = bool(good)
            if vis[row[0]] >= min_visibility:
                w.visible_all += 1
                w.good_all += bool(good)
                if detected_at[f]:
                    w.visible += 1
                    w.good += bool(good)
        f = first
        while f <= last:                               # gaps in the detections of g
            if detected_at[f] or f == first:
                f += 1
                continue
            g0 = f
            while f <= last and not detected_at[f]:
                f += 1
            g1 = f - 1
            if f > last or (g1 - g0 + 1) / fps > max_gap_s:
                continue
            states = [log["state"][by_frame[k]] for k in range(g0, g1 + 1) if k in by_frame]
            coasting = float(np.mean([s == "coasting" for s in states])) if states else 0.0
            back = next((k for k in range(f, last + 1) if good_at[k]), None)
            w.gaps.append((g0, g1, coasting, math.inf if back is None else (back - f) / fps))
        scores.append(w)
    return scores
