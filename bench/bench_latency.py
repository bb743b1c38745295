"""Capture-latency estimation accuracy (issue 6): known delays, per preset, video and detections paths.

    python bench/bench_latency.py [--presets hover nadir ...] [--delays 0.01 0.03 0.05 0.08]
                                  [--video-seconds 10] [--det-seconds 20] [--width 640 --height 360]
                                  [--out bench/out/latency] [--jobs 2] [--no-video]

For every preset × delay it generates (git-ignored, under --out) one recording with the video
(``--video-seconds``) and one without (``--det-seconds``), feeds the first N seconds to
:class:`dmtrack.geometry.latency.LatencyEstimator` — frames (image path) or the det.txt boxes
(detections path) — and prints the estimate against meta.json ``capture_delay_s``, its confidence,
and the median ground-point error of the telemetry homography between consecutive frames at
δ = 0, the true and the estimated delay (ground points: a pixel grid of frame k−1 intersected with
the ground at the generator's true camera pose, projected into frame k with the true pose).
``ms/fr``: the estimator's own time per frame (decoding and reading excluded), averaged over the
clip: dense pairs until the estimate settles (≥ 300 pairs, i.e. after ~10 s), then one every 8 frames.
Targets: |error| ≤ 5 ms after 10 s (video) / 20 s (detections) on moving presets; hover unobservable.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PRESETS = ["hover", "nadir", "oblique", "orbit", "aggressive", "orbit_gimbal", "aggressive_gimbal"]


def truth_pairs(sc, grid=(8, 5)):
    """[(k, x_{k−1} (P, 2), x_k (P, 2))]: ground points seen in consecutive frames (true poses)."""
    cam = sc.camera
    xs = np.linspace(0.05, 0.95, grid[0]) * cam.width
    ys = np.linspace(0.05, 0.95, grid[1]) * cam.height
    px = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    out = []
    for k in range(1, len(sc.stamps)):
        G = cam.intersect_ground(px, sc.cam_pos[k - 1], sc.cam_R[k - 1])
        ok = np.all(np.isfinite(G), axis=1)
        out.append((k, px[ok], cam.project(G[ok], sc.cam_pos[k], sc.cam_R[k])))
    return out


def ground_error(store, camera, stamps, pairs, delta: float) -> float:
    """Median over pairs of the median transfer error (px) of H_tel(δ) on the true ground points."""
    from dmtrack.geometry.homography import TelemetryHomography, apply_homography

    th = TelemetryHomography(camera)
    errs = []
    for k, x0, x1 in pairs:
        p0, p1 = store(stamps[k - 1] - delta), store(stamps[k] - delta)
        if p0 is None or p1 is None or len(x0) == 0:
            continue
        e = np.linalg.norm(apply_homography(th(p0, p1), x0) - x1, axis=1)
        errs.append(np.median(e[np.isfinite(e)]))
    return float(np.median(errs)) if errs else float("nan")


def one(job: dict) -> dict:
    import logging

    logging.basicConfig(level=logging.ERROR)
    from companion.sim import generate, get_preset
    from companion.sim.generate import build_scenario
    from companion.sources import FileSource
    from companion.sources.frames_csv import read_frames_csv
    from dmtrack.formats.mot import read_mot_detections
    from dmtrack.geometry.camera import load_camera_yaml
    from dmtrack.geometry.latency import LatencyEstimator
    from mav.logs import load_tlog_store

    preset, delay, video, seconds = job["preset"], job["delay"], job["video"], job["seconds"]
    fps = 30.0
    frames = int(round(seconds * fps))
    root = Path(job["out"]) / f"{preset}_d{int(round(1000 * delay)):03d}_{'video' if video else 'dets'}_{job['width']}"
    cfg = get_preset(preset, seed=job["seed"], frames=frames, width=job["width"], height=job["height"],
                     capture_delay_s=delay, video=video, command_line="bench/bench_latency.py")
    if not (root / "meta.json").is_file() or (video and not (root / "video.mp4").is_file()):
        generate(cfg, root)
    store = load_tlog_store(root / "flight.tlog")
    cam = load_camera_yaml(root / "camera.yaml")
    stamps = read_frames_csv(root / "frames.csv")
    est = LatencyEstimator(store, cam)
    cost = 0.0                                   # the estimator's own time (not decoding or reading)
    if video:
        with FileSource(root / "video.mp4", frame_times=root / "frames.csv") as src:
            for fr in src:
                gray = fr.gray
                t0 = time.perf_counter()
                est.add_frame(fr.time, gray)
                cost += time.perf_counter() - t0
    else:
        table = read_mot_detections(root / "det.txt")
        for f, d in table.by_frame(frames):
            t0 = time.perf_counter()
            est.add_detections(stamps[f - 1], d.xyxy, d.scores)
            cost += time.perf_counter() - t0
    t0 = time.perf_counter()
    e = est.estimate
    cost += time.perf_counter() - t0
    # the truth from the recording's own seed: an existing folder may come from a run whose --presets
    # order gave this preset another seed (the seed follows the preset's place in the list)
    seed = json.loads((root / "meta.json").read_text())["seed"]
    sc, _ = build_scenario(cfg if seed == cfg.seed else replace(cfg, seed=seed), with_texture=False)
    pairs = truth_pairs(sc)
    res = {
        "preset": preset, "delay_s": delay, "path": "video" if video else "detections", "seconds": seconds,
        "width": job["width"], "height": job["height"], "estimate": est.summary(),
        "error_ms": None if e.value_s is None else 1000 * (e.value_s - delay),
        "cost_ms_per_frame": 1000 * cost / frames,
        "ground_px": {"zero": ground_error(store, cam, stamps, pairs, 0.0),
                      "true": ground_error(store, cam, stamps, pairs, delay),
                      "estimated": None if e.value_s is None else ground_error(store, cam, stamps, pairs, e.value_s)},
    }
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--presets", nargs="+", default=PRESETS)
    ap.add_argument("--delays", nargs="+", type=float, default=[0.01, 0.03, 0.05, 0.08])
    ap.add_argument("--video-seconds", type=float, default=10.0)
    ap.add_argument("--det-seconds", type=float, default=20.0)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=360)
    ap.add_argument("--no-video", action="store_true", help="detections path only")
    ap.add_argument("--no-dets", action="store_true", help="video path only")
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "latency"))
    a = ap.parse_args()
    jobs = []
    for i, preset in enumerate(a.presets):
        for j, delay in enumerate(a.delays):
            base = {"preset": preset, "delay": delay, "out": a.out, "width": a.width, "height": a.height,
                    "seed": a.seed + 10 * i + j}
            if not a.no_video:
                jobs.append(dict(base, video=True, seconds=a.video_seconds))
            if not a.no_dets:
                jobs.append(dict(base, video=False, seconds=a.det_seconds))
    with ProcessPoolExecutor(max_workers=a.jobs) as pool:
        results = list(pool.map(one, jobs))
    print(f"{'preset':18s} {'path':10s} {'s':>3s} {'true':>5s} {'est':>6s} {'err':>6s} {'±':>5s} {'conf':>5s} "
          f"{'mrad':>5s}  {'gnd px 0/true/est':>18s} {'ms/fr':>6s}  note")
    for r in results:
        e = r["estimate"]
        est = "   -  " if e["value_s"] is None else f"{1000 * e['value_s']:6.1f}"
        err = "   -  " if r["error_ms"] is None else f"{r['error_ms']:+6.1f}"
        g = r["ground_px"]
        gs = f"{g['zero']:5.2f}/{g['true']:5.2f}/" + ("  -  " if g["estimated"] is None else f"{g['estimated']:5.2f}")
        note = "" if e["observable"] else f"[min at {1000 * e['candidate_s']:.1f}] " + e["reason"][:50]
        print(f"{r['preset']:18s} {r['path']:10s} {r['seconds']:3.0f} {1000 * r['delay_s']:5.0f} {est} {err} "
              f"{1000 * min(e['stderr_s'], 99):5.1f} {e['confidence']:5.2f} {e['sensitivity_mrad']:5.2f}  {gs:>18s} "
              f"{r['cost_ms_per_frame']:6.2f}  {note}")
    moving = [r for r in results if r["preset"] != "hover"]
    ok = [r for r in moving if r["error_ms"] is not None and abs(r["error_ms"]) <= 5.0]
    print(f"moving presets: {len(ok)}/{len(moving)} within ±5 ms; hover observable in "
          f"{sum(r['estimate']['observable'] for r in results if r['preset'] == 'hover')} run(s)")
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / "results.json").write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
