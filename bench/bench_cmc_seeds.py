"""Telemetry CMC against none over fresh seeds per moving preset: does it win on average?

    python bench/bench_cmc_seeds.py [--presets oblique ...] [--seeds 101 102 103] [--jobs 2]
                                    [--out bench/out/cmc_seeds]

One sequence is a tie-breaker of tracker chaos (±1 HOTA on smooth flight, bench/RESULTS_cmc.md), so
this scores DMTrack (default config, latency known from meta.json) on several generated seeds per
preset (1280×720, 300 frames, --no-video; git-ignored under --out) with three CMC settings:

``none``        no compensation
``raw``         telemetry CMC with the store's smoothing off (the samples as logged)
``smoothed``    telemetry CMC with the default TelemetryConfig (smoothed, gyro-aided samples)

and prints the mean HOTA / IDF1 per preset and mode, and the per-seed wins of ``smoothed`` over ``none``.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PRESETS = ("nadir", "oblique", "orbit", "aggressive", "orbit_gimbal", "aggressive_gimbal")
MODES = ("none", "raw", "smoothed")


def run(job: tuple[str, str]) -> dict:
    import logging

    logging.basicConfig(level=logging.ERROR)
    from companion.offline import frame_rate_of, track_offline
    from companion.sources.frames_csv import read_frames_csv
    from dmtrack import Tracker, load_tracker_config
    from dmtrack.eval import evaluate_mot
    from dmtrack.formats.mot import MotResultWriter, read_mot_detections
    from dmtrack.geometry.camera import load_camera_yaml
    from mav.logs import load_tlog_store
    from mav.poses import StorePoseProvider
    from mav.telemetry import TelemetryConfig

    rec, mode = Path(job[0]), job[1]
    meta = json.loads((rec / "meta.json").read_text())
    times = read_frames_csv(rec / "frames.csv")
    tel = TelemetryConfig() if mode != "raw" else TelemetryConfig(smooth_attitude=False, smooth_position=False,
                                                                  smooth_gimbal=False)
    provider = StorePoseProvider(load_tlog_store(rec / "flight.tlog", config=tel))
    tracker = Tracker(load_tracker_config(None, frame_rate=frame_rate_of(times)))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "res.txt"
        with MotResultWriter(out) as w:
            track_offline(read_mot_detections(rec / "det.txt"), len(times), tracker, w,
                          cmc_name="none" if mode == "none" else "telemetry", camera=load_camera_yaml(rec / "camera.yaml"),
                          provider=provider, frame_times=times, latency=meta["capture_delay_s"])
        m = evaluate_mot(rec / "gt" / "gt.txt", out).combined
    return {"seq": rec.name, "preset": meta["preset"], "mode": mode, "HOTA": m["HOTA"], "IDF1": m["IDF1"]}


def ensure(out: Path, preset: str, seed: int) -> Path:
    from companion.sim import generate, get_preset

    root = out / f"{preset}_{seed}"
    if not (root / "meta.json").is_file():
        generate(get_preset(preset, seed=seed, frames=300, video=False,
                            command_line=f"bench/bench_cmc_seeds.py ({preset}, seed {seed})"), root)
    return root


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--presets", nargs="+", default=list(PRESETS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[101, 102, 103])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "cmc_seeds"))
    a = ap.parse_args()
    out = Path(a.out)
    recs = [ensure(out, p, s) for p in a.presets for s in a.seeds]
    with ProcessPoolExecutor(max_workers=a.jobs) as pool:
        res = list(pool.map(run, [(str(r), m) for r in recs for m in MODES]))
    (out / "results.json").write_text(json.dumps(res, indent=2))
    by = {(r["seq"], r["mode"]): r for r in res}
    print(f"{'preset':18s} {'seeds':>5s} " + " ".join(f"{m + ' HOTA  IDF1':>22s}" for m in MODES) + "   smoothed > none (HOTA, IDF1)")
    for p in a.presets:
        seqs = [f"{p}_{s}" for s in a.seeds]
        cells = []
        for m in MODES:
            h = np.mean([by[(q, m)]["HOTA"] for q in seqs])
            i = np.mean([by[(q, m)]["IDF1"] for q in seqs])
            cells.append(f"{h:16.2f} {i:5.2f}")
        wins_h = sum(by[(q, "smoothed")]["HOTA"] > by[(q, "none")]["HOTA"] for q in seqs)
        wins_i = sum(by[(q, "smoothed")]["IDF1"] > by[(q, "none")]["IDF1"] for q in seqs)
        print(f"{p:18s} {len(seqs):5d} " + " ".join(cells) + f"   {wins_h}/{len(seqs)}, {wins_i}/{len(seqs)}")


if __name__ == "__main__":
    main()
