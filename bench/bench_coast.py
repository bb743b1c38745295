"""Who predicts a lost track better, by lost age: the Kalman filter or a learned motion model (issue 16).

    python bench/bench_coast.py --split tune [--weights dmtrack/weights/deform.pt,...] [--fusion gate]

Every ground-truth track of the split's suite recordings (bench/make_suite.py, det.txt + gt) is
replayed as the tracker sees it (dmtrack.train.windows: the recording's own detections matched to
the gt, so both detector models' jitter and misses; the tracker's history rule with coasted
entries; the tracker's Kalman filter, a lost track's height frozen). At every frame where the
object is detected again, k frames after its last detection, both predict that frame: the Kalman
prior after k predict steps, and the model in one forward pass given the history, its missing
mask and k. Per lost-age bucket and detector model it prints the mean IoU of the predicted box
with the true box, the median centre error in % of the box height, and the share of predictions
whose IoU with the detection itself is >= 0.1 (the tracker's fixed IoU gate: the chance that
detection can re-acquire the track at all). No camera motion compensation (as bench_suite).

The bucket where the model's IoU beats the Kalman filter's is where `TrackerConfig.model_lost_ages`
lets the model predict (the table's last column says which).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_motion import _pairwise_iou as _iou  # noqa: E402  row-wise IoU of [cx, cy, a, h] states

BUCKETS = [(1, 1), (2, 2), (3, 3), (4, 5), (6, 10), (11, 20), (21, 30), (31, 60)]


def suite_tracks(folder: Path, split: str) -> dict[str, list[np.ndarray]]:
    """Observed (L, 8) tracks of every recording in folder, grouped by detector model."""
    from dmtrack.splits import recording_split
    from dmtrack.train.data import _read, observed_boxes, tracks_from_rows

    out: dict[str, list[np.ndarray]] = {}
    for d in sorted(p for p in folder.iterdir() if (p / "det.txt").is_file() and (p / "gt" / "gt.txt").is_file()):
        if recording_split(d) != split:
            raise SystemExit(f"bench_coast: {d} is not in split {split}")
        frame, ids, xyxy = _read("sim", d / "gt" / "gt.txt")
        model = json.loads((d / "meta.json").read_text()).get("detector_model", "clean")
        out.setdefault(model, []).extend(tracks_from_rows(frame, ids, xyxy, obs=observed_boxes(frame, xyxy, d / "det.txt")))
    if not out:
        raise SystemExit(f"bench_coast: no recordings with det.txt in {folder}; run bench/make_suite.py --split {split}")
    return out


def model_predictions(ws, weights: str, fusion: str) -> np.ndarray:
    """The learned model's state (M, 8) in pixels for every window (the exported path, batched)."""
    import torch

    from dmtrack.motion.learned import LearnedMotion
    from dmtrack.motion.normalize import denormalize
    from dmtrack.motion.weights_file import load_weights

    net, _ = load_weights(weights)
    lm = LearnedMotion(net, fusion, backend="auto", threads=1)
    out = []
    for i in range(0, len(ws), 4096):
        sl = slice(i, i + 4096)
        xs = tuple(torch.from_numpy(np.ascontiguousarray(a[sl]))
                   for a in (ws.history, ws.cv, ws.kalman, ws.kalman_sigma, ws.missing, ws.since))
        with torch.inference_mode():
            s, sg = lm._run(*xs)
        out.append(denormalize(s.numpy(), sg.numpy(), ws.offset[sl], ws.scale[sl])[0])
    return np.concatenate(out)


def table(ws, preds: dict[str, np.ndarray], obs_abs: np.ndarray) -> tuple[str, dict]:
    names = list(preds)
    head = "| lost age k | windows | " + " | ".join(f"{n} IoU / err % h / gate" for n in names) + " | best IoU |"
    lines = [head, "|" + " --- |" * (3 + len(names))]
    res = {}
    gt = ws.target_abs
    h = np.maximum(gt[:, 3], 1.0)
    for lo, hi in BUCKETS:
        sel = (ws.since >= lo) & (ws.since <= hi)
        if not sel.any():
            continue
        cells, ious = [], {}
        for n in names:
            p = preds[n][sel]
            iou = float(_iou(p, gt[sel]).mean())
            err = float(np.median(np.linalg.norm(p[:, :2] - gt[sel, :2], axis=1) / h[sel]) * 100)
            gate = float((_iou(p, obs_abs[sel]) >= 0.1).mean())
            ious[n] = iou
            cells.append(f"{iou:.3f} / {err:.1f} / {gate:.1%}")
            res[f"{lo}-{hi}/{n}"] = {"iou": iou, "err_pct_h": err, "gate": gate, "n": int(sel.sum())}
        label = f"{lo}" if lo == hi else f"{lo}–{hi}"
        lines.append(f"| {label} | {int(sel.sum())} | " + " | ".join(cells) + f" | {max(ious, key=ious.get)} |")
    return "\n".join(lines), res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", choices=("tune", "test"), default="tune")
    ap.add_argument("--suite", help="default bench/out/suite_<split>")
    ap.add_argument("--weights", default=str(ROOT / "dmtrack" / "weights" / "deform.pt"), help="comma-separated files")
    ap.add_argument("--fusion", default="gate")
    ap.add_argument("--T", type=int, default=8)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    from dmtrack.train.windows import AugmentConfig, WindowSet, build_windows

    folder = Path(a.suite) if a.suite else ROOT / "bench" / "out" / f"suite_{a.split}"
    groups = suite_tracks(folder, a.split)
    print(f"# Prediction by lost age, split {a.split} ({folder}), T = {a.T}, fusion {a.fusion}\n")
    print("cells: mean IoU with the true box / median centre error in % of its height / share with IoU >= 0.1 "
          "against the detection (the fixed gate)\n")
    allres = {}
    parts = []
    for model, tracks in sorted(groups.items()) + [("both", None)]:
        if tracks is None:
            ws = WindowSet.concat(parts)
        else:
            ws = build_windows(tracks, a.T, AugmentConfig(max_since=60), seed=0)
            parts.append(ws)
        preds = {"kalman": ws.kalman_abs}
        for w in a.weights.split(","):
            preds[Path(w).stem] = model_predictions(ws, w, a.fusion)
        obs_abs = ws.target_obs.astype(np.float64) * ws.scale + ws.offset
        text, res = table(ws, preds, obs_abs)
        allres[model] = res
        print(f"## detector model {model}: {len(ws)} windows, {len(tracks) if tracks else sum(len(g) for g in groups.values())} tracks\n")
        print(text + "\n", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(allres, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
