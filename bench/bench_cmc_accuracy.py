"""CMC accuracy (issue 5's acceptance): DMTrack (default Kalman config) with --cmc none / telemetry
(latency known) / telemetry + --latency auto / image, HOTA and IDF1 per moving-camera preset.

    python bench/bench_cmc_accuracy.py [--suite bench/out/suite] [--frames 300] [--video-dir bench/out/latency]
                                       [--jobs 2]

Sequences: the moving-camera entries of bench/make_suite.py's SUITE, generated on demand with
--no-video into ``--suite`` (git-ignored) when missing; plus, for ``--cmc image``, the recordings
with video that bench/bench_latency.py leaves under ``--video-dir`` (``*_video_*``; run it first).
Each run goes through :func:`companion.offline.track_offline` (the code behind ``dmtrack track
--tlog``) and is scored with :func:`dmtrack.eval.evaluate_mot`. Cost: CMC ms per frame in the
tracking pass, and the latency estimation's ms per frame (a separate pre-pass).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

MOVING = ("nadir", "oblique", "orbit", "aggressive", "orbit_gimbal", "aggressive_gimbal")


def run_one(rec: Path, mode: str) -> dict:
    """mode: none | telemetry | telemetry_auto | image | auto (video)."""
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

    meta = json.loads((rec / "meta.json").read_text())
    table = read_mot_detections(rec / "det.txt")
    times = read_frames_csv(rec / "frames.csv")
    camera = load_camera_yaml(rec / "camera.yaml")
    provider = StorePoseProvider(load_tlog_store(rec / "flight.tlog"))
    tracker = Tracker(load_tracker_config(None, frame_rate=frame_rate_of(times)))
    cmc = {"none": "none", "telemetry": "telemetry", "telemetry_auto": "telemetry", "image": "image", "auto": "auto"}[mode]
    latency = meta["capture_delay_s"] if mode == "telemetry" else "auto"
    video = rec / "video.mp4" if mode in ("image", "auto") else None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "res.txt"
        with MotResultWriter(out) as w:
            s = track_offline(table, len(times), tracker, w, cmc_name=cmc, camera=camera, provider=provider,
                              frame_times=times, video=video, latency=latency)
        m = evaluate_mot(rec / "gt" / "gt.txt", out).combined
    lat = s.latency
    return {
        "seq": rec.name, "preset": meta["preset"], "mode": mode, "HOTA": m["HOTA"], "IDF1": m["IDF1"], "MOTA": m["MOTA"],
        "cmc_ms": s.cmc_ms_per_frame, "counts": s.cmc_counts, "true_latency_s": meta["capture_delay_s"],
        "latency_s": None if lat is None else lat.value_s, "latency_source": None if lat is None else lat.source,
        "latency_ms_per_frame": 0.0 if lat is None or not lat.frames else 1000 * lat.seconds / lat.frames,
    }


def _job(args):
    return run_one(Path(args[0]), args[1])


def ensure_suite(suite: Path, frames: int) -> list[Path]:
    from make_suite import SUITE

    from companion.sim import generate, get_preset

    out = []
    for preset, seed, over in SUITE:
        if preset not in MOVING or "attitude_from" in over:
            continue
        name = f"{preset}_{seed:02d}"
        root = suite / name
        if not (root / "meta.json").is_file():
            cfg = get_preset(preset, seed=seed, frames=frames, video=False,
                             command_line=f"bench/make_suite.py ({preset}, seed {seed}, {over}) --no-video", **over)
            generate(cfg, root)
        out.append(root)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--suite", default=str(ROOT / "bench" / "out" / "suite_novideo"))
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--video-dir", default=str(ROOT / "bench" / "out" / "latency"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "cmc_accuracy.json"))
    a = ap.parse_args()
    seqs = ensure_suite(Path(a.suite), a.frames)
    jobs = [(str(r), m) for r in seqs for m in ("none", "telemetry", "telemetry_auto")]
    vids = sorted(p for p in Path(a.video_dir).glob("*_video_*") if (p / "video.mp4").is_file()
                  and json.loads((p / "meta.json").read_text())["preset"] in MOVING)
    jobs += [(str(r), m) for r in vids for m in ("none", "telemetry", "telemetry_auto", "image")]
    with ProcessPoolExecutor(max_workers=a.jobs) as pool:
        res = list(pool.map(_job, jobs))
    Path(a.out).write_text(json.dumps(res, indent=2))
    by = {}
    for r in res:
        by.setdefault(r["seq"], {})[r["mode"]] = r
    cols = ("none", "telemetry", "telemetry_auto", "image")
    print(f"{'sequence':34s} " + " ".join(f"{c:>17s}" for c in cols) + "   latency true/auto ms   CMC ms/frame tel  lat-est ms/frame")
    print(f"{'':34s} " + " ".join(f"{'HOTA  IDF1':>17s}" for _ in cols))
    for seq, d in by.items():
        cells = []
        for c in cols:
            cells.append(f"{d[c]['HOTA']:7.1f} {d[c]['IDF1']:6.1f}   " if c in d else f"{'-':>17s}")
        ta = d.get("telemetry_auto", {})
        la = ta.get("latency_s")
        print(f"{seq:34s} " + " ".join(f"{x:>17s}" for x in cells)
              + f"   {1000 * d['none']['true_latency_s']:5.0f} / " + ("  -  " if la is None else f"{1000 * la:5.1f}")
              + f" ({ta.get('latency_source', '')[:24]})   {d['telemetry']['cmc_ms']:5.2f}   {ta.get('latency_ms_per_frame', 0):6.2f}")


if __name__ == "__main__":
    main()
