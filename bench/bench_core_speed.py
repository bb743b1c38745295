"""Speed of the default tracker against Roboflow's ByteTrack (target: >= 2x its frames per second),
on Tracker.update alone and on the whole `dmtrack track` run, in one process, repeats interleaved.

    python bench/bench_core_speed.py                    # 3 repeats over dense50_3000 (~3 min on 2 shared cores)
    python bench/bench_core_speed.py --repeats 5 --config configs/profiles/paper.yaml

Workload: bench/out/dense/dense50_3000 (bench/make_dense_dets.py --frames 3000, seed 0; written
when missing): 3000 frames at 1280x720 / 30 fps, ~51 detections and ~50 objects per frame.

1. update only: bench_trackers.run_once (inputs converted to each tracker's type beforehand; only
   the update call is timed) for dmtrack (TrackerConfig from --config, default: the built-in
   defaults = configs/tracker.yaml) and rf-bytetrack (ByteTrackTracker() defaults).
2. whole run, reading and writing included, in this process after a warm-up run (imports done):
   dmtrack: companion.cli.main.main(["track", det.txt, "--out", res]) — the real command;
   rf-bytetrack: the same job written plainly: read det.txt (numpy), sv.Detections per frame,
   update, write the MOTChallenge result file.
3. start-up, reported apart: a fresh `python -c "import companion.cli.main, dmtrack; Tracker(config)"`
   (what `dmtrack track` pays before its first frame; torch is imported only for learned motion)
   and `python -c "import trackers"`, median of 3.
Figures: ms/frame = total / frames, median over repeats, both wall (perf_counter) and CPU
(process_time: robust when other jobs share the CPUs); FPS = 1000 / ms.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(BENCH))

import bench_trackers as bt  # noqa: E402

DENSE = bt.OUT / "dense" / "dense50_3000"
OUT = bt.OUT / "core_speed"


def rf_whole_run(det_path: Path, res_path: Path, fps: float) -> None:
    """Roboflow's ByteTrack over a det file, reading and writing included (the job `dmtrack track` does)."""
    import supervision as sv
    from trackers import ByteTrackTracker

    dets = bt.read_mot_dets(det_path)
    last = max(dets)
    tracker = ByteTrackTracker(frame_rate=fps)
    with open(res_path, "w") as fh:
        for f in range(1, last + 1):
            d = dets.get(f)
            if d is None:
                d = np.zeros((0, 6))
            out = tracker.update(sv.Detections(xyxy=d[:, :4], confidence=d[:, 4],
                                               class_id=np.maximum(d[:, 5], 0).astype(int)))
            keep = out.tracker_id >= 0 if out.tracker_id is not None else np.zeros(0, bool)
            for (x1, y1, x2, y2), i in zip(out.xyxy[keep], out.tracker_id[keep]):
                fh.write(f"{f},{i + 1},{x1:.2f},{y1:.2f},{x2 - x1:.2f},{y2 - y1:.2f},1,-1,-1,-1\n")


def dm_whole_run(det_path: Path, res_path: Path, fps: float, config: str | None) -> None:
    import contextlib
    import io

    from companion.cli.main import main as dmtrack_main

    argv = ["track", str(det_path), "--out", str(res_path), "--frame-rate", str(fps)]
    if config:
        argv += ["--config", config]
    with contextlib.redirect_stderr(io.StringIO()):
        if dmtrack_main(argv) != 0:
            raise SystemExit(f"dmtrack {' '.join(argv)} failed")


def timed(fn, *args) -> tuple[float, float]:
    c, t = time.process_time(), time.perf_counter()
    fn(*args)
    return time.perf_counter() - t, time.process_time() - c


def startup(code: str, runs: int = 3) -> float:
    out = []
    for _ in range(runs):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": ""})
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--config", default=None, help="tracker YAML for dmtrack (default: built-in defaults)")
    a = p.parse_args(argv)
    if not (DENSE / "det.txt").exists():
        import make_dense_dets

        make_dense_dets.main(["--out", str(DENSE), "--frames", "3000"])
    from dmtrack import load_tracker_config

    cfg = load_tracker_config(a.config)
    frames = 3000
    seq = bt.Sequence("dense50_3000", DENSE / "det.txt", DENSE / "gt" / "gt.txt", 30.0, 1280, 720, frames)
    seq.dets = bt.read_mot_dets(seq.det_path, frames)
    print(f"# Core speed: dmtrack ({cfg.motion}+{cfg.fusion}, assoc {cfg.assoc}; config {a.config or 'defaults'}) "
          f"vs Roboflow ByteTrackTracker()\n")
    print(f"machine: {bt.machine()}\npeers: {bt.versions()}")
    print(f"workload: {seq.det_path}, {frames} frames, {seq.dets_per_frame:.1f} detections/frame, repeats {a.repeats}\n")
    OUT.mkdir(parents=True, exist_ok=True)
    opts = {"dmtrack": {"config": cfg}, "rf-bytetrack": {}}
    upd = {n: ([], []) for n in opts}
    whole = {n: ([], []) for n in opts}
    jobs = {"dmtrack": lambda: dm_whole_run(seq.det_path, OUT / "dmtrack.txt", 30.0, a.config),
            "rf-bytetrack": lambda: rf_whole_run(seq.det_path, OUT / "rf.txt", 30.0)}
    warm = OUT / "warm_det.txt"   # warm-up on the first 50 frames: imports, caches
    warm.write_text("".join(ln for ln in seq.det_path.read_text().splitlines(keepends=True)
                            if int(ln.split(",", 1)[0]) <= 50))
    dm_whole_run(warm, OUT / "warm_dm.txt", 30.0, a.config)
    rf_whole_run(warm, OUT / "warm_rf.txt", 30.0)
    for n in opts:
        bt.warm_up(n, seq)
    for r in range(a.repeats):
        for n in opts:
            w, c, _ = bt.run_once(n, seq, **opts[n])
            upd[n][0].append(w)
            upd[n][1].append(c)
            w, c = timed(jobs[n])
            whole[n][0].append(1000 * w / frames)
            whole[n][1].append(1000 * c / frames)
            print(f"  repeat {r + 1} {n:13s} update {upd[n][0][-1]:.3f} ms (cpu {upd[n][1][-1]:.3f}), "
                  f"whole {whole[n][0][-1]:.3f} ms (cpu {whole[n][1][-1]:.3f})", file=sys.stderr)
    med = lambda xs: statistics.median(xs)
    print("| measured | dmtrack ms/frame (FPS) | rf-bytetrack ms/frame (FPS) | FPS ratio dmtrack / rf |")
    print("| --- | ---: | ---: | ---: |")
    for what, d in (("Tracker.update, wall", {n: upd[n][0] for n in opts}), ("Tracker.update, CPU", {n: upd[n][1] for n in opts}),
                    ("whole run, wall", {n: whole[n][0] for n in opts}), ("whole run, CPU", {n: whole[n][1] for n in opts})):
        dm, rf = med(d["dmtrack"]), med(d["rf-bytetrack"])
        print(f"| {what} | {dm:.3f} ({1000 / dm:.0f}) | {rf:.3f} ({1000 / rf:.0f}) | {rf / dm:.2f} |")
    cfg_arg = f"load_tracker_config({a.config!r})"
    dm_start = startup(f"from companion.cli.main import main; from dmtrack import Tracker, load_tracker_config; Tracker({cfg_arg})")
    rf_start = startup("from trackers import ByteTrackTracker; import supervision; ByteTrackTracker()")
    print(f"\nstart-up (fresh process, median of 3, wall): dmtrack {dm_start:.2f} s, rf-bytetrack {rf_start:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
