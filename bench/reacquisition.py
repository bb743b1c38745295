"""Re-acquisition after a gap (issue 16): do tracks keep their identity through occlusions and missed detections?

An *event* is a ground-truth object that vanishes — not detected (no det.txt box with IoU >= 0.5)
or absent from the ground truth (occluded, out of view) — for a gap of G frames with
min_gap_s·fps <= G <= max_gap_s·fps, inside its lifetime, and is detected again. The event counts
when the tracker reported a box matched to it (IoU >= 0.5, one-to-one per frame by maximum IoU) on
the last frame before the gap; it is *re-acquired* when the first id matched to it within
after_s seconds from its first detected frame after the gap equals the id before the gap (no match
in that window: not re-acquired).

    share = re-acquired events / events

A missed event is one of: no match in the window (`no_match_after`), a *new* id (`new_track`:
first reported after the last frame before the gap — a track born during or after the gap), or
an id the tracker already had then (`other_track`: another object's track took it).

    python bench/reacquisition.py GT.txt DET.txt RESULT.txt --fps 30
    python bench/reacquisition.py --suite bench/out/suite_test --results bench/out/coast_results/test/kalman ...
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MATCH_IOU = 0.5


def _match(frames_a, boxes_a, frames_b, boxes_b) -> np.ndarray:
    """For every row of a: the index of its one-to-one IoU >= 0.5 match in b on the same frame, -1 if none."""
    from dmtrack.association import assign
    from dmtrack.boxes import iou_matrix

    out = np.full(len(frames_a), -1, dtype=np.int64)
    rows_b = {f: np.flatnonzero(frames_b == f) for f in np.unique(frames_b)}
    for f in np.unique(frames_a):
        ra, rb = np.flatnonzero(frames_a == f), rows_b.get(f)
        if rb is None or not len(rb):
            continue
        iou = iou_matrix(boxes_a[ra], boxes_b[rb])
        pairs, _, _ = assign(iou, iou >= MATCH_IOU)
        out[ra[pairs[:, 0]]] = rb[pairs[:, 1]]
    return out


def reacquisition(gt: tuple, det: tuple, res: tuple, fps: float, min_gap_s: float = 0.33, max_gap_s: float = 2.0,
                  after_s: float = 0.5) -> dict:
    """gt (frame (N,), id (N,), xyxy (N, 4)); det (frame (D,), xyxy (D, 4)); res (frame (R,), id (R,), xyxy (R, 4)).
    -> {"events", "reacquired", "share", "no_match_after", "new_track", "other_track"}."""
    g_frame, g_id, g_box = (np.asarray(a) for a in gt)
    d_frame, d_box = (np.asarray(a) for a in det)
    r_frame, r_id, r_box = (np.asarray(a) for a in res)
    seen = _match(g_frame, g_box, d_frame, d_box) >= 0  # gt row detected
    to_res = _match(g_frame, g_box, r_frame, r_box)  # gt row -> result row
    lo, hi, after = int(np.ceil(min_gap_s * fps - 1e-9)), int(np.floor(max_gap_s * fps + 1e-9)), after_s * fps
    events = reacq = no_after = new = 0
    order = np.argsort(r_frame, kind="stable")
    ids_u, first_row = np.unique(r_id[order], return_index=True)
    born = dict(zip(ids_u.tolist(), r_frame[order][first_row].tolist()))  # id -> first reported frame
    for oid in np.unique(g_id):
        rows = np.flatnonzero(g_id == oid)
        rows = rows[np.argsort(g_frame[rows])]
        obs = rows[seen[rows]]  # detected frames of this object, in order
        if len(obs) < 2:
            continue
        f = g_frame[obs]
        for i in np.flatnonzero(np.diff(f) > 1):
            gap = int(f[i + 1] - f[i] - 1)
            if not lo <= gap <= hi:
                continue
            before = to_res[obs[i]]
            if before < 0:
                continue  # the tracker did not have it before the gap
            events += 1
            window = rows[(g_frame[rows] >= f[i + 1]) & (g_frame[rows] <= f[i + 1] + after)]
            hit = [to_res[r] for r in window if to_res[r] >= 0]
            if not hit:
                no_after += 1
            elif r_id[hit[0]] == r_id[before]:
                reacq += 1
            elif born[int(r_id[hit[0]])] > f[i]:
                new += 1
    return {"events": events, "reacquired": reacq, "share": reacq / events if events else float("nan"),
            "no_match_after": no_after, "new_track": new, "other_track": events - reacq - no_after - new}


def read_files(gt_path, det_path, res_path):
    from dmtrack.formats import read_mot_detections, read_mot_results

    g, d, r = read_mot_results(gt_path), read_mot_detections(det_path), read_mot_results(res_path)
    keep = g.score != 0
    return (g.frame[keep], g.id[keep], g.xyxy[keep]), (d.frame, d.xyxy), (r.frame, r.id, r.xyxy)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("gt", nargs="?")
    ap.add_argument("det", nargs="?")
    ap.add_argument("result", nargs="?")
    ap.add_argument("--fps", type=float)
    ap.add_argument("--suite", help="a suite folder (bench/make_suite.py): sum over its recordings")
    ap.add_argument("--results", nargs="+", help="with --suite: result folders (<recording>.txt each)")
    a = ap.parse_args(argv)
    if a.suite:
        import json

        keys = ("events", "reacquired", "no_match_after", "new_track", "other_track")
        for res_dir in a.results or ap.error("--suite needs --results"):
            tot = dict.fromkeys(keys, 0)
            for d in sorted(p for p in Path(a.suite).iterdir() if (p / "meta.json").is_file()):
                fps = float(json.loads((d / "meta.json").read_text())["fps"])
                r = reacquisition(*read_files(d / "gt" / "gt.txt", d / "det.txt", Path(res_dir) / f"{d.name}.txt"), fps)
                for k in keys:
                    tot[k] += r[k]
            ev = max(tot["events"], 1)
            print(f"{Path(res_dir).name}: {tot['events']} events, re-acquired {tot['reacquired'] / ev:.1%}, "
                  f"new track {tot['new_track'] / ev:.1%}, other track {tot['other_track'] / ev:.1%}, "
                  f"no match {tot['no_match_after'] / ev:.1%}")
        return 0
    if not (a.gt and a.det and a.result and a.fps):
        ap.error("give GT DET RESULT --fps, or --suite and --results")
    print(reacquisition(*read_files(a.gt, a.det, a.result), a.fps))
    return 0


if __name__ == "__main__":
    sys.exit(main())
