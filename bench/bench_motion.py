"""Motion-model bench: prediction quality on held-out synthetic trajectories and per-frame speed.

    python bench/bench_motion.py --test bench/out/motion_data/test [--weights-dir dmtrack/weights]
                                 [--quality-only | --speed-only] [--tracks 50]

Quality: every held-out ground-truth track is replayed as the tracker sees it (detector-like
jitter, misses and occlusion gaps, the tracker's Kalman filter; dmtrack.train.windows, seed 123),
and each model predicts the next box from the same histories and Kalman priors. Reported: mean
next-frame centre error (px) and mean IoU of the predicted box with the true box, overall and on
non-linear segments (TURN, SPEED = braking/accelerating, GAP = a miss in the window or at the
target frame, i.e. coasting / just after an occlusion).

Speed: MotionModel.predict (normalisation + one forward + back to pixels) for --tracks live tracks
(about 20 % of them lost 2–29 frames, given with their lost age),
one torch thread, median of repeated runs, per predictor × execution path; plus start-up (trace /
export) time. Writes bench/out/motion_bench.json and prints Markdown tables.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dmtrack.boxes import state_to_xyxy  # noqa: E402


def _pairwise_iou(a, b):
    a, b = state_to_xyxy(a), state_to_xyxy(b)
    ix = np.clip(np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0]), 0, None)
    iy = np.clip(np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1]), 0, None)
    inter = ix * iy
    area = lambda x: (x[:, 2] - x[:, 0]) * (x[:, 3] - x[:, 1])  # noqa: E731
    return inter / np.maximum(area(a) + area(b) - inter, 1e-9)


def quality(test_dirs, weights_dir, max_windows):
    import torch

    from dmtrack.motion.learned import LearnedMotion
    from dmtrack.motion.weights_file import load_weights
    from dmtrack.train.data import load_tracks
    from dmtrack.train.windows import GAP, SPEED, TURN, AugmentConfig, build_windows

    torch.set_num_threads(1)
    specs = [f"sim:{d}" for d in test_dirs]
    tracks, files = load_tracks(specs)
    ws = build_windows(tracks, 8, AugmentConfig(), seed=123)
    if max_windows and len(ws) > max_windows:
        ws = ws.subset(np.sort(np.random.default_rng(0).choice(len(ws), max_windows, replace=False)))
    hist_abs = ws.history.astype(np.float64) * ws.scale[:, None] + ws.offset[:, None]
    sig_abs = ws.kalman_sigma.astype(np.float64) * ws.scale
    preds = {"kalman": ws.kalman_abs}
    for p in ("lstm", "mamba", "deform"):
        w = Path(weights_dir) / f"{p}.pt"
        if not w.is_file():
            print(f"# {w} missing, {p} skipped")
            continue
        net, _ = load_weights(w, predictor=p)
        for fusion in ("none", "average", "gate"):
            m = LearnedMotion(net, fusion, backend="eager", threads=1)
            out = [m.predict(hist_abs[i : i + 8192], None, ws.kalman_abs[i : i + 8192], sig_abs[i : i + 8192])[0]
                   for i in range(0, len(ws), 8192)]
            preds[f"{p}+{fusion}"] = np.concatenate(out)
    subsets = {"all": np.ones(len(ws), bool), "linear": ws.flags == 0, "non-linear": ws.flags != 0,
               "turn": (ws.flags & TURN) > 0, "speed change": (ws.flags & SPEED) > 0, "gap": (ws.flags & GAP) > 0}
    res = {"windows": len(ws), "tracks": len(tracks), "files": len(files),
           "subset_sizes": {k: int(v.sum()) for k, v in subsets.items()}, "models": {}}
    for name, pred in preds.items():
        err = np.linalg.norm(pred[:, :2] - ws.target_abs[:, :2], axis=1)
        iou = _pairwise_iou(pred, ws.target_abs)
        res["models"][name] = {k: {"centre_px": float(err[m].mean()), "iou": float(iou[m].mean())} for k, m in subsets.items() if m.any()}
    return res


def speed(weights_dir, n_tracks, reps=300, predictors=("lstm", "mamba", "deform")):
    import torch

    from dmtrack.motion.learned import LearnedMotion
    from dmtrack.motion.net import MotionNet, MotionNetConfig
    from dmtrack.motion.weights_file import load_weights

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    hist = rng.uniform(100, 600, size=(n_tracks, 8, 8))
    hist[:, :, 2] = rng.uniform(0.5, 2, size=(n_tracks, 8))
    hist[:, :, 3] = rng.uniform(20, 80, size=(n_tracks, 8))
    hist[:, :, 4:] = rng.normal(0, 2, size=(n_tracks, 8, 4))
    kal, sig, lengths = hist[:, -1].copy(), np.full((n_tracks, 8), 3.0), np.full(n_tracks, 8)
    since = np.where(rng.random(n_tracks) < 0.2, rng.integers(2, 30, n_tracks), 1)  # ~20 % lost tracks, k = 2..29
    res = {}
    for p in predictors:
        w = Path(weights_dir) / f"{p}.pt"
        net = load_weights(w, predictor=p)[0] if w.is_file() else MotionNet(MotionNetConfig(predictor=p)).eval()
        for backend in ("eager", "jit", "onnx"):
            for fusion in ("none", "gate"):
                try:
                    m = LearnedMotion(net, fusion, backend=backend, threads=1)
                except Exception as exc:  # noqa: BLE001
                    res[f"{p}+{fusion}/{backend}"] = {"error": str(exc)}
                    continue
                for _ in range(20):
                    m.predict(hist, lengths, kal, sig, since)
                times, cpu = [], []
                for _ in range(reps):
                    t0, c0 = time.perf_counter(), time.process_time()
                    m.predict(hist, lengths, kal, sig, since)
                    cpu.append(time.process_time() - c0)
                    times.append(time.perf_counter() - t0)
                times = np.array(times) * 1e3
                res[f"{p}+{fusion}/{backend}"] = {"median_ms": float(np.median(times)), "p10_ms": float(np.percentile(times, 10)),
                                                   "p90_ms": float(np.percentile(times, 90)), "startup_s": m.startup_s,
                                                   "cpu_median_ms": float(np.median(cpu) * 1e3)}
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--test", nargs="+", default=[str(ROOT / "bench/out/motion_data/test")],
                    help="sim trajectory folders (each a folder of recordings, or their parent)")
    ap.add_argument("--weights-dir", default=str(ROOT / "dmtrack/weights"))
    ap.add_argument("--tracks", type=int, default=50)
    ap.add_argument("--predictors", default="lstm,mamba,deform", help="comma-separated (speed)")
    ap.add_argument("--max-windows", type=int, default=100000)
    ap.add_argument("--quality-only", action="store_true")
    ap.add_argument("--speed-only", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "bench/out/motion_bench.json"))
    args = ap.parse_args(argv)
    res = {}
    if not args.speed_only:
        dirs = []
        for d in map(Path, args.test):
            subs = sorted(p for p in d.iterdir() if p.is_dir() and not (p / "gt").is_dir()) if d.is_dir() else []
            dirs += subs or [d]
        res["quality"] = q = quality(dirs, args.weights_dir, args.max_windows)
        print(f"\n## Prediction quality ({q['windows']} windows, {q['tracks']} held-out tracks, {q['files']} sequences)\n")
        cols = [c for c in ("all", "linear", "non-linear", "turn", "speed change", "gap") if c in q["subset_sizes"]]
        print("| model | " + " | ".join(f"{c} (n={q['subset_sizes'][c]}) px / IoU" for c in cols) + " |")
        print("|---|" + "---|" * len(cols))
        for name, m in q["models"].items():
            print(f"| {name} | " + " | ".join(f"{m[c]['centre_px']:.2f} / {m[c]['iou']:.3f}" if c in m else "-" for c in cols) + " |")
    if not args.quality_only:
        res["speed"] = s = speed(args.weights_dir, args.tracks, predictors=args.predictors.split(","))
        print(f"\n## Speed: MotionModel.predict for {args.tracks} tracks, 1 thread (ms: median [p10, p90]; start-up s)\n")
        print("| model | path | ms/frame (wall) | CPU ms (process_time, median) | start-up s |\n|---|---|---|---|---|")
        for k, v in s.items():
            name, backend = k.split("/")
            if "error" in v:
                print(f"| {name} | {backend} | failed: {v['error'][:60]} | - | - |")
            else:
                print(f"| {name} | {backend} | {v['median_ms']:.3f} [{v['p10_ms']:.3f}, {v['p90_ms']:.3f}] | "
                      f"{v['cpu_median_ms']:.3f} | {v['startup_s']:.2f} |")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
