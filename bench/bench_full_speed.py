"""Speed of the full DMTrack tracker (DeformMamba + MotionGate + uncertainty-aware matching) at ~50
tracks, beside the Kalman-only configuration and Roboflow's ByteTrack, in one run (target >= 300 FPS).

    python bench/bench_full_speed.py                 # 5 interleaved repeats over dense50 (~2 min)
    python bench/bench_full_speed.py --repeats 9 --frames 500
    python bench/bench_full_speed.py --backend eager # the learned model without torch.jit

Workload: bench/out/dense/dense50/det.txt (bench/make_dense_dets.py, seed 0; written when missing):
1000 frames at 1280x720 / 30 fps, ~51 detections per frame, ~50 objects alive.

Trackers (same detections, same process, repeats interleaved so that load changes hit all alike):
  dmtrack-full    TrackerConfig(motion="deform", fusion="gate", assoc="uam"), shipped weights
  dmtrack-kalman  TrackerConfig(motion="kalman", fusion="none", assoc="uam") (configs/tracker.yaml today)
  rf-bytetrack    Roboflow trackers 2.6.1 ByteTrackTracker (bench/peers.py adapter)

What is timed: only the tracker's update call (inputs converted to each tracker's type beforehand),
with time.perf_counter (wall) and time.process_time (CPU; does not count time spent waiting for a
CPU, the figure to read on a shared machine). ms/frame = total over the run / frames; the table
gives the median over repeats, FPS = 1000 / that. Every repeat uses a fresh tracker; the learned
motion model (weights + jit trace) is built once and reused (it holds no per-run state); its
construction is the start-up cost, measured separately in a fresh subprocess:
  import torch, Tracker(config) (weights load + torch.jit.trace + freeze), first update, next updates.
Motion model forward: MotionModel.predict (normalise + forward + back to pixels) timed inside the
full tracker's runs (ms per frame, and tracks per call), and standalone on a recorded 50-track call.
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(BENCH))

import bench_trackers as bt  # noqa: E402
import peers  # noqa: E402

DENSE = BENCH / "out" / "dense" / "dense50"
OUT = BENCH / "out" / "full_speed"
_EMPTY = np.zeros((0, 6))
CONFIGS = {
    "dmtrack-full": dict(motion="deform", fusion="gate", assoc="uam"),
    "dmtrack-kalman": dict(motion="kalman", fusion="none", assoc="uam"),
}


class TimedMotion:
    """Wraps a MotionModel; accumulates predict() CPU and wall time and remembers a ~50-track call."""

    def __init__(self, inner, want_n: int = 50) -> None:
        self.inner = inner
        self.history_length = inner.history_length
        self.want_n = want_n
        self.reset()

    def reset(self) -> None:
        self.cpu = self.wall = 0.0
        self.calls = 0
        self.tracks = 0
        self.sample = None

    def predict(self, histories, lengths, kalman_state, kalman_sigma):
        c0, t0 = time.process_time(), time.perf_counter()
        out = self.inner.predict(histories, lengths, kalman_state, kalman_sigma)
        self.wall += time.perf_counter() - t0
        self.cpu += time.process_time() - c0
        self.calls += 1
        n = len(histories)
        self.tracks += n
        if self.sample is None or abs(n - self.want_n) < abs(len(self.sample[0]) - self.want_n):
            self.sample = tuple(np.array(a, copy=True) for a in (histories, lengths, kalman_state, kalman_sigma))
        return out


def make(name: str, fps: float, size: tuple[int, int], motion_cache: dict, backend: str):
    """-> (prepare, step, postprocess, tracker or None)."""
    if name in CONFIGS:
        from dmtrack import Detections, Tracker, TrackerConfig
        from dmtrack.motion import make_motion_model

        cfg = TrackerConfig(frame_rate=fps, **CONFIGS[name])
        if name not in motion_cache:
            m = make_motion_model(cfg.motion, cfg.fusion, cfg.weights, cfg.history_length, backend=backend)
            motion_cache[name] = TimedMotion(m) if cfg.motion != "kalman" else m
        tracker = Tracker(cfg, motion_model=motion_cache[name])

        def post(tracks):
            return np.array([(*t.xyxy, t.track_id) for t in tracks]).reshape(-1, 5)

        return Detections.from_array, (lambda d, _f: tracker.update(d)), post, tracker
    ad = peers.make_tracker(name, fps, size)
    return ad.prepare, (lambda d, _f: ad.step(d, ad.frame)), ad.postprocess, None


def run_once(name, dets, frames, fps, size, motion_cache, backend):
    prepare, step, post, tracker = make(name, fps, size, motion_cache, backend)
    m = motion_cache.get(name)
    if isinstance(m, TimedMotion):
        m.reset()
    inputs = [prepare(dets.get(f, _EMPTY)) for f in range(1, frames + 1)]
    outs, live = [], 0
    gc.collect()
    gc.disable()
    wall = cpu = 0.0
    perf, proc = time.perf_counter, time.process_time
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for x in inputs:
            c0, t0 = proc(), perf()
            o = step(x, None)
            t1, c1 = perf(), proc()
            wall += t1 - t0
            cpu += c1 - c0
            outs.append(o)
            if tracker is not None:
                live += tracker.num_live
    gc.enable()
    rows = []
    for f, o in enumerate(outs, start=1):
        r = post(o)
        if len(r):
            rows.append(np.column_stack([np.full(len(r), f), r[:, 4], r[:, :4]]))
    extra = {"live_tracks_per_frame": live / frames if tracker is not None else None,
             "reported_per_frame": sum(len(r) for r in rows) / frames}
    if isinstance(m, TimedMotion):
        extra.update(predict_cpu_ms=1000 * m.cpu / frames, predict_wall_ms=1000 * m.wall / frames,
                     tracks_per_call=m.tracks / max(m.calls, 1))
    return 1000 * wall / frames, 1000 * cpu / frames, (np.vstack(rows) if rows else np.zeros((0, 6))), extra


STARTUP = r"""
import json, sys, time
t0 = time.perf_counter(); import numpy as np; import dmtrack; t_dm = time.perf_counter() - t0
sys.path.insert(0, sys.argv[1]); import bench_trackers as bt
from dmtrack import Detections, Tracker, TrackerConfig
t0 = time.perf_counter(); import torch; t_torch = time.perf_counter() - t0
dets = bt.read_mot_dets(__import__('pathlib').Path(sys.argv[2]), 30)
cfg = TrackerConfig(motion="deform", fusion="gate", assoc="uam", frame_rate=30.0)
from dmtrack.motion import make_motion_model
t0 = time.perf_counter(); m = make_motion_model("deform", "gate", backend=sys.argv[3]); t_build = time.perf_counter() - t0
tr = Tracker(cfg, motion_model=m)
ts = []
for f in range(1, 31):
    d = Detections.from_array(dets.get(f, np.zeros((0, 6))))
    t0 = time.perf_counter(); tr.update(d); ts.append(time.perf_counter() - t0)
print(json.dumps({"import_dmtrack_s": t_dm, "import_torch_s": t_torch, "build_motion_s": t_build,
                  "trace_s": getattr(m, "startup_s", None), "backend": getattr(m, "backend", None),
                  "first_update_ms": 1000 * ts[0], "second_update_ms": 1000 * ts[1],
                  "median_updates_10_30_ms": 1000 * sorted(ts[9:])[len(ts[9:]) // 2]}))
"""


def startup(backend: str, runs: int) -> list[dict]:
    out = []
    for _ in range(runs):
        p = subprocess.run([sys.executable, "-c", STARTUP, str(BENCH), str(DENSE / "det.txt"), backend],
                           capture_output=True, text=True, cwd=ROOT)
        if p.returncode:
            raise RuntimeError(p.stderr)
        out.append(json.loads(p.stdout.strip().splitlines()[-1]))
    return out


def standalone_predict(m: TimedMotion, n_calls: int = 300) -> dict:
    h, ln, ks, sg = m.sample
    for _ in range(20):
        m.inner.predict(h, ln, ks, sg)
    cpu, wall = [], []
    for _ in range(n_calls):
        c0, t0 = time.process_time(), time.perf_counter()
        m.inner.predict(h, ln, ks, sg)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    q = lambda xs, p: 1000 * float(np.percentile(xs, p))  # noqa: E731
    return {"tracks": len(h), "wall_ms_median": q(wall, 50), "wall_ms_p10": q(wall, 10), "wall_ms_p90": q(wall, 90),
            "cpu_ms_median": q(cpu, 50)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--frames", type=int, default=None, help="first N frames of dense50 (default all)")
    p.add_argument("--trackers", default="dmtrack-full,dmtrack-kalman,rf-bytetrack")
    p.add_argument("--backend", default="auto", help="learned-model path: auto (jit) | jit | eager | onnx")
    p.add_argument("--startup-runs", type=int, default=3)
    p.add_argument("--json", default=str(OUT / "results.json"))
    a = p.parse_args(argv)
    if not (DENSE / "det.txt").exists():
        import make_dense_dets
        make_dense_dets.main(["--out", str(DENSE)])
    meta = json.loads((DENSE / "meta.json").read_text())
    frames = min(int(meta["frames"]), a.frames or 10**9)
    fps, size = float(meta["frame_rate"]), (int(meta["width"]), int(meta["height"]))
    dets = bt.read_mot_dets(DENSE / "det.txt", frames)
    names = [n for n in a.trackers.split(",") if n]
    import torch
    print("# Full tracker speed\n")
    print(f"machine: {bt.machine()}; torch {torch.__version__}; load average at start {os.getloadavg()[0]:.2f}")
    print(f"workload: {DENSE}/det.txt, {frames} frames, "
          f"{sum(len(d) for d in dets.values()) / frames:.1f} detections/frame; repeats {a.repeats} (interleaved)")
    cache: dict = {}
    for n in names:   # untimed warm-up: imports, jit trace, first calls
        run_once(n, dets, min(frames, 50), fps, size, cache, a.backend)
    res = {n: {"wall": [], "cpu": [], "extra": []} for n in names}
    rows_of = {}
    for r in range(a.repeats):
        for n in names:
            w, c, rows, extra = run_once(n, dets, frames, fps, size, cache, a.backend)
            res[n]["wall"].append(w)
            res[n]["cpu"].append(c)
            res[n]["extra"].append(extra)
            rows_of.setdefault(n, rows)
            print(f"  repeat {r} {n:15s} wall {w:.3f} cpu {c:.3f} ms/frame", file=sys.stderr, flush=True)
    # accuracy of each on dense50 (a sanity check, synthetic)
    acc = {}
    if frames == int(meta["frames"]):
        for n in names:
            path = bt.write_mot_result(OUT / n / "dense50.txt", rows_of[n])
            acc[n] = bt.score({"dense50": (DENSE / "gt" / "gt.txt", path, frames)}, bt.scorer()[1])["dense50"]
    print("\n| tracker | ms/frame wall (median) | FPS wall | CPU ms/frame (median) | FPS CPU | repeats wall | "
          "repeats CPU | live tracks/frame | HOTA | IDF1 | IDSW |")
    print("| --- | ---: | ---: | ---: | ---: | --- | --- | ---: | ---: | ---: | ---: |")
    summary = {}
    for n in names:
        w, c = statistics.median(res[n]["wall"]), statistics.median(res[n]["cpu"])
        live = res[n]["extra"][0]["live_tracks_per_frame"]
        s = acc.get(n, {})
        summary[n] = {"wall_ms": w, "cpu_ms": c, "fps_wall": 1000 / w, "fps_cpu": 1000 / c, **res[n], "accuracy": s}
        print(f"| {n} | {w:.3f} | {1000 / w:.0f} | {c:.3f} | {1000 / c:.0f} | "
              f"{', '.join(f'{x:.2f}' for x in res[n]['wall'])} | {', '.join(f'{x:.2f}' for x in res[n]['cpu'])} | "
              f"{'–' if live is None else f'{live:.1f}'} | "
              f"{s.get('HOTA', float('nan')):.1f} | {s.get('IDF1', float('nan')):.1f} | {s.get('IDSW', '–')} |")
    if "dmtrack-full" in names:
        ex = res["dmtrack-full"]["extra"]
        pc = statistics.median(e["predict_cpu_ms"] for e in ex)
        pw = statistics.median(e["predict_wall_ms"] for e in ex)
        tpc = ex[0]["tracks_per_call"]
        print(f"\nmotion model inside dmtrack-full: predict {pw:.3f} ms/frame wall, {pc:.3f} CPU "
              f"(median over repeats), {tpc:.1f} tracks per call (all live tracks: new, tracked, lost)")
        sp = standalone_predict(cache["dmtrack-full"])
        print(f"standalone predict on a recorded {sp['tracks']}-track call: median {sp['wall_ms_median']:.3f} ms "
              f"[p10 {sp['wall_ms_p10']:.3f}, p90 {sp['wall_ms_p90']:.3f}], CPU {sp['cpu_ms_median']:.3f} ms "
              f"(backend {cache['dmtrack-full'].inner.backend})")
        summary["predict"] = {"in_run_wall_ms": pw, "in_run_cpu_ms": pc, "tracks_per_call": tpc, "standalone": sp}
        if "dmtrack-kalman" in names:
            k = summary["dmtrack-kalman"]
            f = summary["dmtrack-full"]
            print(f"full - kalman: {f['wall_ms'] - k['wall_ms']:.3f} ms/frame wall, {f['cpu_ms'] - k['cpu_ms']:.3f} CPU")
        if "rf-bytetrack" in names:
            print(f"full / rf-bytetrack time ratio: wall {summary['dmtrack-full']['wall_ms'] / summary['rf-bytetrack']['wall_ms']:.2f}, "
                  f"CPU {summary['dmtrack-full']['cpu_ms'] / summary['rf-bytetrack']['cpu_ms']:.2f}")
    if a.startup_runs:
        st = startup(a.backend, a.startup_runs)
        med = {k: statistics.median(x[k] for x in st) for k in st[0] if isinstance(st[0][k], (int, float))}
        print(f"\nstart-up (fresh process, median of {len(st)}; backend {st[0]['backend']}): import dmtrack "
              f"{med['import_dmtrack_s']:.2f} s, import torch {med['import_torch_s']:.2f} s, build motion model "
              f"(weights + trace) {med['build_motion_s']:.2f} s (trace+freeze {med['trace_s']:.2f} s), first update "
              f"{med['first_update_ms']:.1f} ms, second {med['second_update_ms']:.1f} ms, steady (updates 10-30) "
              f"{med['median_updates_10_30_ms']:.2f} ms")
        summary["startup"] = st
    print(f"\nload average at end {os.getloadavg()[0]:.2f}")
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
