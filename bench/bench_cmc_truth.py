"""Telemetry CMC against the generator's true camera motion: where does compensating help a tracker?

    python bench/make_suite.py --split tune --frames 150 --out bench/out/suite_tune_fused
    python bench/bench_cmc_truth.py --suite bench/out/suite_tune_fused --split tune [--latency true|0]

Per recording of ``make_suite.py``'s RECIPE (the scenario is rebuilt from its recipe entry: same
preset, seed and overrides, so the same true poses), per frame pair f−1 → f:

- ``H_true = G_f G_{f−1}⁻¹`` with ``G = K R_ned_camᵀ M`` the ground-plane homography of the true camera
  at each exposure (companion.sim.renderer.ground_homography): where the ground really moves;
- ``H_tel``: TelemetryMotionSource over the recording's flight.tlog and frames.csv (the tracker's
  telemetry CMC) with the true capture latency (``--latency true``, default) or 0 s;
- ``tel err``: RMS over a 3×3 grid of the frame of |H_tel x − H_true x| (image_cmc.grid_distance), px —
  the error telemetry CMC adds to every track's predicted position;
- ``cv err``: the same distance between H_true of this pair and of the previous pair: how much the
  ground's image motion changes from one frame to the next, i.e. the prediction error a
  constant-velocity tracker *without* CMC makes from the camera alone (its velocity state absorbs a
  steady image motion, not a changing one).

Telemetry CMC can only help where ``cv err`` exceeds ``tel err``; the ratio column is
``median(cv err) / median(tel err)``. Prints one row per recording (median / p90 of each).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))


def errors(rec: Path, cfg, latency: str) -> tuple[np.ndarray, np.ndarray]:
    """(tel err, cv err) per frame pair (px) of recording ``rec`` generated from ``cfg``."""
    from companion.sim.generate import build_scenario
    from companion.sim.renderer import ground_homography
    from companion.sources.frames_csv import read_frames_csv
    from dmtrack.geometry.camera import load_camera_yaml
    from dmtrack.geometry.cmc import make_cmc_source
    from dmtrack.geometry.image_cmc import grid_distance
    from mav.logs import load_tlog_store
    from mav.poses import StorePoseProvider

    sc, _ = build_scenario(cfg, with_texture=False)
    K = sc.camera.K
    G = [ground_homography(K, sc.cam_pos[f], sc.cam_R[f]) for f in range(cfg.frames)]
    H_true = [None] + [G[f] @ np.linalg.inv(G[f - 1]) for f in range(1, cfg.frames)]
    H_true = [None if H is None else H / H[2, 2] for H in H_true]
    times = read_frames_csv(rec / "frames.csv")
    camera = load_camera_yaml(rec / "camera.yaml")
    provider = StorePoseProvider(load_tlog_store(rec / "flight.tlog"))
    src = make_cmc_source("telemetry", pose_provider=provider, camera=camera,
                          latency_s=cfg.capture_delay_s if latency == "true" else 0.0)
    shape = (cfg.height, cfg.width)
    tel, cv = [], []
    for f in range(cfg.frames):
        H, _ = src.motion_for_frame(f + 1, float(times[f]), None)
        if f >= 2 and H is not None:
            tel.append(grid_distance(H, H_true[f], shape))
            cv.append(grid_distance(H_true[f], H_true[f - 1], shape))
    return np.asarray(tel), np.asarray(cv)


def main(argv: list[str] | None = None) -> int:
    import make_suite

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--suite", type=Path, default=ROOT / "bench" / "out" / "suite_tune_fused")
    p.add_argument("--split", choices=("tune", "test"), default="tune")
    p.add_argument("--frames", type=int, default=150, help="the --frames the suite was made with")
    p.add_argument("--latency", choices=("true", "0"), default="true")
    p.add_argument("--only", nargs="*", default=[], help="substrings of the folder names to keep")
    a = p.parse_args(argv)
    print(f"telemetry CMC error vs camera-only constant-velocity error, px RMS over a 3×3 grid "
          f"({a.split}, latency {a.latency})")
    print("| recording | tel err p50 / p90 | cv err p50 / p90 | cv / tel (p50) |")
    print("| --- | ---: | ---: | ---: |")
    for name, cfg in make_suite.recipe_configs(a.split, a.frames, video=False):
        rec = a.suite / name
        if not (rec / "flight.tlog").is_file():
            rec = a.suite / (name + "_video")
        if not (rec / "flight.tlog").is_file() or (a.only and not any(s in name for s in a.only)):
            continue
        tel, cv = errors(rec, cfg.with_(video=False), a.latency)
        print(f"| {rec.name} | {np.median(tel):.2f} / {np.percentile(tel, 90):.2f} | "
              f"{np.median(cv):.2f} / {np.percentile(cv, 90):.2f} | {np.median(cv) / max(np.median(tel), 1e-9):.2f} |",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
