"""Write a dense synthetic MOT sequence: the tracker speed workload (and a sanity check of accuracy).

    python bench/make_dense_dets.py --out bench/out/dense/dense50 [--seed 0]

Writes, in ``--out``:
  det.txt     ``frame,-1,x,y,w,h,score,-1,-1,-1`` (MOTChallenge det format, frames from 1)
  gt/gt.txt   ``frame,id,x,y,w,h,1,1,1`` (every box counts: conf 1, class 1, visibility 1)
  meta.json   frame rate, image size, the generator's parameters and seed

The scene (defaults): ``--objects`` 50 boxes alive in every frame of a 1280x720 image for
``--frames`` 1000 frames at 30 fps. Each object moves with a constant velocity plus a small random
acceleration (a random walk of the velocity), bounces off the image borders and lives for a random
number of frames; when it dies a new one (new id) is born elsewhere, so ids churn at a steady rate.
Box sizes span 16..120 px, aspect ratios 0.35..2.5 (people to vehicles, seen from a drone).

Detections are built from the truth by:
  misses   each box is dropped with ``--miss`` probability, plus occlusion bursts: with
           ``--occlusion`` probability per object per frame a burst of 3..15 missed frames starts;
  jitter   each corner-free box (cx, cy, w, h) gets Gaussian noise, σ = ``--jitter`` × size;
  scores   a true detection is "high" (U[0.6, 1.0]) with probability 1 − ``--low-frac`` and "low"
           (U[0.1, 0.6]) otherwise, so ByteTrack-style second-stage matching has work to do;
  clutter  Poisson(``--clutter``) false positives per frame, uniform in the image, scores mostly low
           (80 % U[0.1, 0.5], 20 % U[0.5, 0.8]).
With the defaults a frame holds ≈ 50 detections (≈ 46 true + 5 clutter). Deterministic by seed.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def simulate(
    *,
    seed: int = 0,
    frames: int = 1000,
    objects: int = 50,
    width: int = 1280,
    height: int = 720,
    miss: float = 0.05,
    occlusion: float = 0.004,
    jitter: float = 0.04,
    low_frac: float = 0.2,
    clutter: float = 5.0,
    mean_life: float = 300.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Return (gt (G, 6) [frame, id, x, y, w, h], det (D, 5) [frame, x, y, w, h, score]), frames from 1."""
    rng = np.random.default_rng(seed)
    n = objects

    def spawn(k: int) -> dict[str, np.ndarray]:
        h = rng.uniform(16.0, 120.0, k)
        a = np.exp(rng.uniform(np.log(0.35), np.log(2.5), k))    # aspect w/h
        w = np.clip(a * h, 12.0, 200.0)
        speed = rng.uniform(0.5, 8.0, k)                         # px / frame
        ang = rng.uniform(0.0, 2 * np.pi, k)
        return {
            "cx": rng.uniform(w / 2, width - w / 2),
            "cy": rng.uniform(h / 2, height - h / 2),
            "w": w,
            "h": h,
            "vx": speed * np.cos(ang),
            "vy": speed * np.sin(ang),
            "life": rng.geometric(1.0 / mean_life, k),
            "occl": np.zeros(k, dtype=np.int64),
        }

    s = spawn(n)
    ids = np.arange(1, n + 1)
    next_id = n + 1
    gt_rows: list[np.ndarray] = []
    det_rows: list[np.ndarray] = []
    for f in range(1, frames + 1):
        # 1. motion: random-walk velocity, bounce at the borders, slow size drift
        s["vx"] += rng.normal(0.0, 0.15, n)
        s["vy"] += rng.normal(0.0, 0.15, n)
        s["cx"] += s["vx"]
        s["cy"] += s["vy"]
        s["h"] *= np.exp(rng.normal(0.0, 0.005, n))
        s["w"] *= np.exp(rng.normal(0.0, 0.005, n))
        for c, v, size, lim in (("cx", "vx", "w", width), ("cy", "vy", "h", height)):
            lo, hi = s[size] / 2, lim - s[size] / 2
            out_lo, out_hi = s[c] < lo, s[c] > hi
            s[c] = np.where(out_lo, 2 * lo - s[c], np.where(out_hi, 2 * hi - s[c], s[c]))
            s[v] = np.where(out_lo | out_hi, -s[v], s[v])
        # 2. deaths and births keep the count at n
        s["life"] -= 1
        dead = np.flatnonzero(s["life"] <= 0)
        if len(dead):
            fresh = spawn(len(dead))
            for key in s:
                s[key][dead] = fresh[key]
            ids[dead] = np.arange(next_id, next_id + len(dead))
            next_id += len(dead)
        x, y = s["cx"] - s["w"] / 2, s["cy"] - s["h"] / 2
        gt_rows.append(np.column_stack([np.full(n, f), ids, x, y, s["w"], s["h"]]))
        # 3. detections: misses and occlusion bursts
        start = (s["occl"] == 0) & (rng.random(n) < occlusion)
        s["occl"][start] = rng.integers(3, 16, int(start.sum()))
        visible = (s["occl"] == 0) & (rng.random(n) >= miss)
        s["occl"] = np.maximum(s["occl"] - 1, 0)
        k = int(visible.sum())
        w, h = s["w"][visible], s["h"][visible]
        cx = s["cx"][visible] + rng.normal(0.0, jitter, k) * w
        cy = s["cy"][visible] + rng.normal(0.0, jitter, k) * h
        dw = np.maximum(w * (1 + rng.normal(0.0, jitter, k)), 4.0)
        dh = np.maximum(h * (1 + rng.normal(0.0, jitter, k)), 4.0)
        low = rng.random(k) < low_frac
        score = np.where(low, rng.uniform(0.1, 0.6, k), rng.uniform(0.6, 1.0, k))
        true_det = np.column_stack([np.full(k, f), cx - dw / 2, cy - dh / 2, dw, dh, score])
        # 4. clutter
        m = int(rng.poisson(clutter))
        ch = rng.uniform(16.0, 100.0, m)
        cw = ch * np.exp(rng.uniform(np.log(0.35), np.log(2.5), m))
        cscore = np.where(rng.random(m) < 0.8, rng.uniform(0.1, 0.5, m), rng.uniform(0.5, 0.8, m))
        fp = np.column_stack([np.full(m, f), rng.uniform(0, width - cw), rng.uniform(0, height - ch), cw, ch, cscore])
        frame_det = np.vstack([true_det, fp])
        det_rows.append(frame_det[rng.permutation(len(frame_det))])
    return np.vstack(gt_rows), np.vstack(det_rows)


def write(out: Path, gt: np.ndarray, det: np.ndarray, meta: dict) -> None:
    (out / "gt").mkdir(parents=True, exist_ok=True)
    with open(out / "det.txt", "w") as fh:
        for f, x, y, w, h, sc in det:
            fh.write(f"{int(f)},-1,{x:.2f},{y:.2f},{w:.2f},{h:.2f},{sc:.4f},-1,-1,-1\n")
    with open(out / "gt" / "gt.txt", "w") as fh:
        for f, i, x, y, w, h in gt:
            fh.write(f"{int(f)},{int(i)},{x:.2f},{y:.2f},{w:.2f},{h:.2f},1,1,1\n")
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "out" / "dense" / "dense50")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=1000)
    p.add_argument("--objects", type=int, default=50)
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=720)
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--miss", type=float, default=0.05)
    p.add_argument("--occlusion", type=float, default=0.004)
    p.add_argument("--jitter", type=float, default=0.04)
    p.add_argument("--low-frac", type=float, default=0.2)
    p.add_argument("--clutter", type=float, default=5.0)
    a = p.parse_args(argv)
    params = dict(
        seed=a.seed, frames=a.frames, objects=a.objects, width=a.width, height=a.height, miss=a.miss,
        occlusion=a.occlusion, jitter=a.jitter, low_frac=a.low_frac, clutter=a.clutter,
    )
    gt, det = simulate(**params)
    meta = {
        "generator": "bench/make_dense_dets.py",
        "frame_rate": a.fps,
        "width": a.width,
        "height": a.height,
        "frames": a.frames,
        "params": params,
        "detections_per_frame": round(len(det) / a.frames, 2),
        "gt_ids": int(len(np.unique(gt[:, 1]))),
    }
    write(a.out, gt, det, meta)
    print(f"{a.out}: {len(det)} detections ({meta['detections_per_frame']}/frame), "
          f"{len(gt)} gt boxes, {meta['gt_ids']} ids, {a.frames} frames")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
