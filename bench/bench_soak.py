"""Soak: the whole companion (replay) over a long synthetic recording, as fast as it runs.

    python bench/bench_soak.py --minutes 30 --fps 30 --out bench/out/soak      # the 30-minute soak
    python bench/bench_soak.py --burst                                          # 10,000 detections in one frame

What runs: ``companion.app.Companion`` in replay mode, every frame processed, no annotated video
(``annotate=False``). The frames come from a fake source (one shared synthetic image per frame:
the app's processing does not look at pixels with saved detections and telemetry CMC) stamped at
``fps`` on the recording clock; the autopilot is a synthetic tlog (hovering vehicle, HEARTBEAT
armed GUIDED, SYSTEM_TIME, ATTITUDE 20 Hz, positions 5 Hz; sitl_tests/test_fault_kit.py) with the
ground station's TRACK_POINT on the central target every ``--period`` seconds and STOP half a
period later. Detections: a persistent central target plus ``--crowd`` targets that cross the
image and are replaced every ``--life`` seconds (so tracks are born and die all run long).

Figures (JSON on stdout and in OUT/soak.json): frames in the summary vs frames fed, ACKs vs
commands, RSS (VmRSS) every minute and its growth after the first two minutes (warm-up), the
per-frame time (frame arrival → reports sent, the summary's latency) p50/p99 of the second
minute and of the last minute, tracks created, ids never duplicated within a frame.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "sitl_tests"))
sys.path.insert(0, str(ROOT))

from test_fault_kit import (H, STOP, T0, TRACK_POINT, W, FakeDetector, FakeSource, SynthTlog,  # noqa: E402
                            frame_times, read_sent, write_camera)


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


class Crowd:
    """Deterministic detections: the central target + ``n`` crossing targets renewed every ``life`` frames."""

    def __init__(self, n: int = 15, life: int = 300, seed: int = 0) -> None:
        self.n, self.life = n, life
        rng = np.random.default_rng(seed)
        self.table = rng.uniform(0, 1, (4096, n, 4))       # (cycle mod 4096, slot, start x/y, velocity x/y)

    def __call__(self, frame) -> np.ndarray:
        f = frame.index
        s = np.arange(self.n)
        phase = f + s * (self.life // max(self.n, 1))
        cycle, u = phase // self.life, (phase % self.life) / self.life
        p = self.table[cycle % 4096, s]
        x = 20 + p[:, 0] * (W - 60) + (p[:, 2] - 0.5) * 120 * u
        y = 20 + p[:, 1] * (H - 60) + (p[:, 3] - 0.5) * 80 * u
        far = np.hypot(x + 8 - W / 2, y + 8 - H / 2) > 30                # keep the centre for the selection
        crowd = np.column_stack([x, y, x + 16, y + 16, np.full(self.n, 0.8), np.zeros(self.n)])[far]
        cx = W / 2 + 3 * math.sin(f / 90.0)
        centre = np.array([[cx - 12, H / 2 - 12, cx + 12, H / 2 + 12, 0.9, 0]])
        return np.vstack([centre, crowd])


class Probe(FakeSource):
    """FakeSource that samples RSS every ``every`` frames."""

    def __init__(self, times, every: int, fps: float) -> None:
        super().__init__(times, fps=fps)
        self.every = every
        self.rss: list[tuple[int, float]] = []

    def read(self):
        if self._i % self.every == 0:
            self.rss.append((self._i, rss_mb()))
        return super().read()


def soak(out: Path, minutes: float = 30.0, fps: float = 30.0, period: float = 4.0, crowd: int = 15,
         life_s: float = 10.0) -> dict:
    from companion.app import AppConfig, Companion
    from dmtrack.formats.mot import read_mot_results
    from dmtrack.geometry.camera import load_camera_yaml
    from mav.connection import MavLink

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seconds = minutes * 60.0
    t_build = time.perf_counter()
    tl = SynthTlog(seconds)
    n_cmd = 0
    t = 1.0
    while t + period / 2 < seconds:
        tl.command(t, TRACK_POINT, 0.5, 0.5, 0.05, 0)
        tl.command(t + period / 2, STOP, 0)
        n_cmd += 2
        t += period
    tlog = tl.write(out / "flight.tlog")
    del tl
    cam = write_camera(out)
    times = frame_times(seconds, fps=fps)
    per_min = int(round(60 * fps))
    src = Probe(times, every=per_min, fps=fps)
    det = FakeDetector(Crowd(crowd, int(life_s * fps)))
    build_s = time.perf_counter() - t_build
    cfg = AppConfig(video="fake", mav=str(tlog), camera=str(cam), out=str(out / "run"), annotate=False, cmc="telemetry")
    link = MavLink(str(tlog), cfg.sysid, cfg.compid)
    app = Companion(cfg, load_camera_yaml(cam), src, det, link)
    t0 = time.perf_counter()
    try:
        summary = app.run()
    finally:
        link.close()
    wall = time.perf_counter() - t0
    lat = np.asarray(app.stats.latency_ms)
    src.rss.append((len(times), rss_mb()))
    rss = dict(src.rss)
    warm = rss.get(2 * per_min, rss.get(min(rss)))
    minutes_n = len(lat) // per_min

    def p(seg, q):
        return float(np.percentile(seg, q)) if len(seg) else float("nan")

    second = lat[per_min:2 * per_min]
    last = lat[-per_min:]
    sent = read_sent(out / "run" / "companion.tlog")
    acks = [m for m in sent if m.get_type() == "COMMAND_ACK"]
    tracks = read_mot_results(out / "run" / "tracks.txt")
    key = tracks.frame.astype(np.int64) * (1 << 32) + tracks.id.astype(np.int64)
    figures = {
        "minutes": minutes, "fps": fps, "frames_fed": len(times), "frames_in_summary": summary["frames"],
        "dropped_frames": summary["dropped_frames"], "commands": n_cmd, "acks": len(acks),
        "accepted": summary["commands"]["accepted"], "tracks_created": summary["tracks_created"],
        "ids_unique_per_frame": bool(len(np.unique(key)) == len(key)),
        "tracks_rows": int(len(tracks)), "wall_s": round(wall, 1), "build_s": round(build_s, 1),
        "pipeline_fps": round(len(times) / wall, 1),
        "rss_mb": {str(k): round(v, 1) for k, v in sorted(rss.items())},
        "rss_growth_after_warmup_mb": round(rss[max(rss)] - warm, 1),
        "frame_ms_second_minute": {"p50": p(second, 50), "p99": p(second, 99)},
        "frame_ms_last_minute": {"p50": p(last, 50), "p99": p(last, 99)},
        "p99_last_over_second": p(last, 99) / p(second, 99) if len(second) else float("nan"),
        "minute_p99_ms": [round(p(lat[k * per_min:(k + 1) * per_min], 99), 3) for k in range(minutes_n)],
    }
    (out / "soak.json").write_text(json.dumps(figures, indent=2))
    return figures


def burst(n: int = 10_000) -> dict:
    """Time and peak memory of the tracker on one frame of n detections (and the frame after it)."""
    from dmtrack import Detections, Tracker, TrackerConfig

    rng = np.random.default_rng(0)
    xy = rng.uniform(0, [1280, 720], (n, 2))
    big = np.column_stack([xy, xy + rng.uniform(5, 40, (n, 2)), rng.uniform(0.1, 1, n), np.zeros(n)])
    tr = Tracker(TrackerConfig(frame_rate=30))
    for _ in range(5):
        tr.update(Detections.from_array(big[:30]))
    tracemalloc.start()
    t0 = time.perf_counter()
    tr.update(Detections.from_array(big))
    t_burst = time.perf_counter() - t0
    peak_burst = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.reset_peak()
    t0 = time.perf_counter()
    tr.update(Detections.from_array(big[:30]))
    t_after = time.perf_counter() - t0
    peak_after = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.reset_peak()
    t0 = time.perf_counter()
    tr.update(Detections.from_array(big))
    t_second = time.perf_counter() - t0
    peak_second = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    return {"detections": n, "burst_frame_s": round(t_burst, 3), "burst_peak_mb": round(peak_burst, 1),
            "next_frame_s": round(t_after, 3), "next_peak_mb": round(peak_after, 1),
            "second_burst_frame_s": round(t_second, 2), "second_burst_peak_mb": round(peak_second, 1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--period", type=float, default=4.0, help="seconds between selections (STOP half-way)")
    ap.add_argument("--crowd", type=int, default=15)
    ap.add_argument("--out", default="bench/out/soak")
    ap.add_argument("--burst", action="store_true", help="only the 10,000-detection frame figures")
    a = ap.parse_args(argv)
    figures = burst() if a.burst else soak(Path(a.out), a.minutes, a.fps, a.period, a.crowd)
    print(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
