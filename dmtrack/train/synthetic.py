"""Minimal synthetic trajectories for tests and smoke runs (the real training data comes from the
recording generator, companion/sim / `dmtrack-sim`).

Image-plane unicycle tracks: piecewise constant turn rate and speed with smooth braking and
acceleration, slowly changing box size; written as sim-style recordings (<dir>/<seq>/gt/gt.txt,
MOT layout frame,id,x,y,w,h,1,-1,-1,-1, and a generator-style meta.json whose seed is in the
``train`` split of :mod:`dmtrack.splits`, or the split asked for).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dmtrack.splits import GENERATOR, seeds_of


def synthetic_tracks(n_tracks: int, length: int = 60, seed: int = 0) -> list[np.ndarray]:
    """n_tracks box-state tracks (length, 4) [cx, cy, a, h] in pixels."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_tracks):
        pos = rng.uniform([100, 100], [1180, 620])
        heading = rng.uniform(-np.pi, np.pi)
        speed = rng.uniform(0.5, 8.0)
        h = rng.uniform(12, 80)
        a = rng.uniform(0.4, 2.2)
        omega, v_des = 0.0, speed
        rows = []
        for t in range(length):
            if t % 15 == 0:  # new manoeuvre: turn, straight, brake or accelerate
                omega = rng.choice([0.0, 0.0, rng.uniform(-0.15, 0.15)])
                v_des = rng.choice([speed, rng.uniform(0.0, 10.0)])
            speed += np.clip(v_des - speed, -0.6, 0.4)
            heading += omega
            pos = pos + speed * np.array([np.cos(heading), np.sin(heading)])
            h *= 1 + rng.normal(0, 0.003)
            rows.append([pos[0], pos[1], a, h])
        out.append(np.array(rows))
    return out


def write_recordings(root: str | Path, n_seq: int = 2, n_tracks: int = 10, length: int = 60, seed: int = 0,
                     split: str = "train") -> Path:
    """Write n_seq sim-style recordings under root (meta.json seeds: the n_seq seeds of ``split``
    after offset seed·n_seq); returns root."""
    root = Path(root)
    split_seeds = seeds_of(split, n_seq, offset=seed * n_seq)
    for s in range(n_seq):
        tracks = synthetic_tracks(n_tracks, length, seed * 1000 + s)
        lines = []
        for tid, tr in enumerate(tracks, start=1):
            for f, (cx, cy, a, h) in enumerate(tr, start=1):
                w = a * h
                lines.append(f"{f},{tid},{cx - w / 2:.3f},{cy - h / 2:.3f},{w:.3f},{h:.3f},1,-1,-1,-1")
        gt = root / f"seq{s:03d}" / "gt" / "gt.txt"
        gt.parent.mkdir(parents=True, exist_ok=True)
        gt.write_text("\n".join(lines) + "\n")
        meta = {"generator": GENERATOR, "preset": "synthetic", "seed": split_seeds[s], "frames": length}
        (gt.parent.parent / "meta.json").write_text(json.dumps(meta))
    return root
