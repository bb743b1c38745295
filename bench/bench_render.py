"""Rendering speed of the recording generator (frames/s of video), per preset.

    python bench/bench_render.py [--presets hover oblique ...] [--frames 150] [--width 1280 --height 720]

Reports render-only (ground warp + cuboids + noise/blur) and render + libx264 encode frames/s.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from companion.sim import get_preset, preset_names
from companion.sim.generate import build_scenario, camera_poses
from companion.sim.renderer import Renderer
from companion.sim.targets import box_corners
from companion.sim.video import VideoWriter


def bench(preset: str, frames: int, width: int, height: int) -> tuple[float, float]:
    cfg = get_preset(preset, seed=1, frames=frames, width=width, height=height)
    sc, tex = build_scenario(cfg)
    r = Renderer(tex, sc.camera.K, width, height, np.random.default_rng(0), cfg.render.sensor_noise)
    T = sc.targets
    imgs = []
    t = time.perf_counter()
    for f in range(frames):
        idx = np.flatnonzero(T.alive[f])
        corners = box_corners(T.pos[f, idx], T.heading[f, idx], T.size[idx])
        motion = None
        if cfg.render.motion_blur:
            p, R = camera_poses(cfg, sc.camera, sc.traj, sc.exposure[f] + np.array([-0.004, 0.004]))
            c = sc.camera.intersect_ground([[width / 2, height / 2]], sc.cam_pos[f], sc.cam_R[f])
            motion = sc.camera.project(c, p[1], R[1])[0] - sc.camera.project(c, p[0], R[0])[0]
        imgs.append(r.render(sc.cam_pos[f], sc.cam_R[f], corners, T.color[idx], f, motion))
    render_fps = frames / (time.perf_counter() - t)
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        with VideoWriter(Path(d) / "v.mp4", width, height, cfg.fps, cfg.render.crf, cfg.render.x264_preset) as vw:
            for f, img in enumerate(imgs):
                vw.write(img, sc.stamps[f])
        enc = time.perf_counter() - t
    total_fps = frames / (frames / render_fps + enc)
    return render_fps, total_fps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--presets", nargs="*", default=preset_names())
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=720)
    a = ap.parse_args()
    print(f"{'preset':20s} render fps   render+encode fps   ({a.width}x{a.height}, {a.frames} frames)")
    for p in a.presets:
        rf, tf = bench(p, a.frames, a.width, a.height)
        print(f"{p:20s} {rf:10.1f}   {tf:17.1f}")


if __name__ == "__main__":
    main()
