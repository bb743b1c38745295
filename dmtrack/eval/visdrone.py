"""VisDrone-MOT evaluation (the official VisDrone2018-MOT toolkit's protocol, Task 4b).

Layouts: ``GT/annotations/<seq>.txt`` or ``GT/<seq>.txt`` (or one file), results
``RESULTS/<seq>.txt`` (or one file), all in the VisDrone-MOT format (dmtrack.formats.visdrone).

Protocol, per sequence:
1. Ignore regions: the gt boxes of category 0 (ignored region) and 11 (others) in each frame;
   those rows are not evaluated, nor are gt or result rows of categories outside the five
   evaluated classes.
2. Any gt or result box with >= 50 % of its area inside the union of the frame's ignore regions is
   dropped (the area is computed exactly on the union of rectangles; the MATLAB toolkit rasterises
   to whole pixels, which can differ on boxes within a pixel of the threshold).
3. A gt id whose category changes is split: one id per (id, category).
4. Result rows after the last gt frame are dropped.
5. Each class of EVAL_CLASSES is scored on its own (CLEAR and Identity at IoU 0.5, HOTA over
   alpha); a class with no gt rows in a sequence is not scored there (as in the toolkit, so its
   result boxes are not counted).
6. FP, FN, IDSW, IDTP, IDFP, IDFN (and HOTA's counts) are summed over sequence x class before
   MOTA and IDF1 (and HOTA) are computed: `combined`. `sequences` combines each sequence's
   classes; `per_class` combines each class over sequences.
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from dmtrack.boxes import box_area
from dmtrack.eval import metrics
from dmtrack.eval.errors import EvalError
from dmtrack.eval.result import EvalResult
from dmtrack.formats.table import FrameTable
from dmtrack.formats.visdrone import IGNORED_REGION, OTHERS, read_visdrone

log = logging.getLogger(__name__)

EVAL_CLASSES = {"car": 4, "bus": 9, "truck": 6, "pedestrian": 1, "van": 5}  # the toolkit's order
IGNORE_CATEGORIES = (IGNORED_REGION, OTHERS)
IGNORE_FRACTION = 0.5  # a box with at least this fraction of its area in the ignore mask is dropped


def evaluate_visdrone(gt_path: str | Path, res_path: str | Path) -> EvalResult:
    """Score VisDrone-MOT results with the official protocol (module docstring).

    Raises FormatError for a malformed file, EvalError for unusable inputs, FileNotFoundError
    when gt_path does not exist.
    """
    pieces: dict[tuple[str, str], metrics.RawResult] = {}
    info = {}
    for name, gt_file, res_file in find_visdrone_sequences(gt_path, res_path):
        gt = read_visdrone(gt_file)
        res = read_visdrone(res_file) if res_file is not None else FrameTable.empty()
        for cls_name, data in visdrone_sequence_data(gt, res, name).items():
            pieces[(name, cls_name)] = metrics.score(data)
        info[name] = {"gt": str(gt_file), "res": None if res_file is None else str(res_file),
                      "num_frames": gt.num_frames,
                      "classes": [c for (s, c) in pieces if s == name]}
        if not info[name]["classes"]:
            log.warning("%s: no gt box of an evaluated class (%s); sequence not scored", name, ", ".join(EVAL_CLASSES))
    if not pieces:
        raise EvalError(f"{gt_path}: no gt box of an evaluated class in any sequence")

    def combined(keys) -> dict:
        return metrics.summary(metrics.combine({f"{s}/{c}": pieces[(s, c)] for s, c in keys}))

    sequences = {s: combined([k for k in pieces if k[0] == s]) for s in info if info[s]["classes"]}
    per_class = {c: combined([k for k in pieces if k[1] == c]) for c in EVAL_CLASSES
                 if any(k[1] == c for k in pieces)}
    return EvalResult("visdrone", sequences, combined(list(pieces)), per_class, info)


def visdrone_sequence_data(gt: FrameTable, res: FrameTable, name: str = "") -> dict[str, dict]:
    """Class name -> TrackEval data dict of one sequence, after steps 1-4 of the protocol."""
    gt, res = gt.sorted(), res.sorted()
    num_frames = gt.num_frames
    ignore = gt.select(np.isin(gt.cls, IGNORE_CATEGORIES))
    evaluated = list(EVAL_CLASSES.values())
    gt = drop_ignored(gt.select(np.isin(gt.cls, evaluated)), ignore)
    res = res.select(np.isin(res.cls, evaluated) & (res.frame <= num_frames))
    res = drop_ignored(res, ignore)
    gt = split_ids_by_category(gt)
    out = {}
    for cls_name, cls_id in EVAL_CLASSES.items():
        gt_c, res_c = gt.select(gt.cls == cls_id), res.select(res.cls == cls_id)
        if not len(gt_c):
            continue
        metrics.check_unique_ids(gt_c, f"{name} gt {cls_name} {gt.source}".strip())
        metrics.check_unique_ids(res_c, f"{name} results {cls_name} {res.source}".strip())
        out[cls_name] = metrics.sequence_data(gt_c, res_c, num_frames)
    return out


def split_ids_by_category(gt: FrameTable) -> FrameTable:
    """New ids 1..n, one per (id, category) pair: a trajectory that changes category is split."""
    if not len(gt):
        return gt
    _, new_id = np.unique(np.stack([gt.id, gt.cls], axis=1), axis=0, return_inverse=True)
    return gt.replace(id=new_id.reshape(-1) + 1)


def drop_ignored(table: FrameTable, ignore: FrameTable, fraction: float = IGNORE_FRACTION) -> FrameTable:
    """Rows of `table` whose box has less than `fraction` of its area inside the union of the
    same frame's `ignore` boxes."""
    if not len(table) or not len(ignore):
        return table
    keep = np.ones(len(table), bool)
    frames, starts, stops = ignore.sorted().frame_slices()
    regions = ignore.sorted().xyxy
    for f, a, b in zip(frames, starts, stops):
        rows = np.flatnonzero(table.frame == f)
        if len(rows):
            keep[rows] = masked_fraction(table.xyxy[rows], regions[a:b]) < fraction
    return table.select(keep)


def masked_fraction(boxes: np.ndarray, regions: np.ndarray) -> np.ndarray:
    """Fraction of each box's area inside the union of the regions.

    boxes (B, 4) xyxy, regions (K, 4) xyxy -> (B,) in [0, 1] (0 for a zero-area box).
    The regions' edges cut the plane into a grid of cells, each wholly inside or outside the
    union; a box's masked area is the sum over covered cells of its overlap with the cell:
    area_b = sum_ij ox[b, i] * covered[i, j] * oy[b, j].
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    regions = np.asarray(regions, dtype=np.float64).reshape(-1, 4)
    if not len(boxes) or not len(regions):
        return np.zeros(len(boxes))
    xs = np.unique(regions[:, [0, 2]])  # (X,) cell edges
    ys = np.unique(regions[:, [1, 3]])  # (Y,)
    cx = (xs[:-1] + xs[1:]) / 2  # (X-1,) cell centres
    cy = (ys[:-1] + ys[1:]) / 2  # (Y-1,)
    in_x = (regions[:, None, 0] <= cx) & (cx < regions[:, None, 2])  # (K, X-1)
    in_y = (regions[:, None, 1] <= cy) & (cy < regions[:, None, 3])  # (K, Y-1)
    covered = (in_x[:, :, None] & in_y[:, None, :]).any(axis=0).astype(np.float64)  # (X-1, Y-1)
    ox = np.clip(np.minimum(boxes[:, None, 2], xs[1:]) - np.maximum(boxes[:, None, 0], xs[:-1]), 0, None)  # (B, X-1)
    oy = np.clip(np.minimum(boxes[:, None, 3], ys[1:]) - np.maximum(boxes[:, None, 1], ys[:-1]), 0, None)  # (B, Y-1)
    inside = np.einsum("bi,ij,bj->b", ox, covered, oy)  # (B,)
    area = box_area(boxes)
    return np.where(area > 0, inside / np.where(area > 0, area, 1.0), 0.0)


def find_visdrone_sequences(gt_path: str | Path, res_path: str | Path) -> list[tuple[str, Path, Path | None]]:
    """(name, gt file, result file or None) for each sequence, in name order."""
    gt_path, res_path = Path(gt_path), Path(res_path)
    if not gt_path.exists():
        raise FileNotFoundError(f"ground truth {gt_path} does not exist")
    if gt_path.is_file():
        gt_files = {gt_path.stem: gt_path}
    else:
        folder = gt_path / "annotations" if (gt_path / "annotations").is_dir() else gt_path
        gt_files = {f.stem: f for f in sorted(folder.glob("*.txt"))}
        if not gt_files:
            raise EvalError(f"{gt_path}: no ground truth found (expected annotations/<seq>.txt or <seq>.txt)")
    if res_path.is_file() and len(gt_files) > 1:
        raise EvalError(f"{res_path} is one result file but {gt_path} holds {len(gt_files)} sequences; "
                        f"pass a results folder with <seq>.txt files")
    out = []
    for name, gt_file in gt_files.items():
        res = res_path if res_path.is_file() else res_path / f"{name}.txt"
        if not res.is_file():
            log.warning("%s: no result file %s; scored as an empty result", name, res)
            res = None
        out.append((name, gt_file, res))
    return out
