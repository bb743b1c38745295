"""The companion end to end: FPS, frame → status latency, memory over a long replay.

    python bench/bench_companion.py                    # everything (recordings made once under bench/out/companion/)
    python bench/bench_companion.py --skip-long        # FPS and latency only (~1 min)
    python bench/bench_companion.py --long-frames 3000   # a shorter long replay (default 18000 = 10 min)

Measurements (each run is a fresh `dmtrack-companion` process; figures from its summary.json):

fps            replay of a 300-frame 1280x720 recording as fast as it runs, detector `dets:` (the
               recording's det.txt) and `motion` (cmc auto = telemetry, and cmc image), with and
               without the annotated video.
latency        summary.json latency_ms: a frame's arrival (decoded, handed to the loop) → its
               reports sent (status 275 included when due). Replay (frames back to back) and live
               (`--mav udp:127.0.0.1:PORT` with no peer, the video paced at 30 fps like a camera).
rss            a long replay (default 18000 frames = 10 min at 30 fps, 1280x720, dets:): the
               300-frame recording looped 60 times (generating 10 min of 1280x720 with the
               simulator takes > 15 min here), its tlog and det.txt shifted per loop; run in a
               child process that samples its own RSS (/proc/self/statm) every 0.5 s with the
               frame count; growth = RSS at the end − RSS once the first minute (1800 frames) is done.

Targets (bench/RESULTS_companion.md): ≥ 30 FPS with dets:, ≥ 15 FPS with motion, p50 latency
≤ 50 ms, RSS growth < 20 MB.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "out" / "companion"
SHORT = OUT / "orbit720"


def generate(folder: Path, frames: int, size: str, seed: int, crf: int) -> None:
    if (folder / "video.mp4").exists() and (folder / "meta.json").exists():
        meta = json.loads((folder / "meta.json").read_text())
        if meta["frames"] == frames and f"{meta['width']}x{meta['height']}" == size:
            return
    w, h = size.split("x")
    cmd = [sys.executable, "-m", "companion.sim.cli", "--preset", "orbit", "--seed", str(seed), "--frames", str(frames),
           "--width", w, "--height", h, "--crf", str(crf), "--command", "30:track_point:10", "--out", str(folder)]
    print("generating:", " ".join(cmd[2:]), file=sys.stderr)
    subprocess.run(cmd, check=True, cwd=ROOT)


def companion(rec: Path, out: Path, *extra: str, timeout: float = 1800) -> dict:
    latency = json.loads((rec / "meta.json").read_text())["capture_delay_s"]
    cmd = [sys.executable, "-m", "companion.app_cli", "--recording", str(rec), "--latency", str(latency),
           "--out", str(out), *extra]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                       env=dict(os.environ, MAVLINK20="1"))
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{r.stderr[-2000:]}")
    return json.loads((out / "summary.json").read_text())


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def row(name: str, s: dict) -> str:
    lat = s["latency_ms"]
    return (f"| {name} | {s['frames']} | {s['dropped_frames']} | {s['fps']:.1f} | {lat['p50']:.1f} | {lat['p90']:.1f} "
            f"| {lat['max']:.1f} | {s['detections'] / max(s['frames'], 1):.1f} | {s['tracks_created']} |")


def short_runs() -> list[str]:
    dets = f"dets:{SHORT / 'det.txt'}"
    runs = [
        ("replay, dets:, no video", ["--detector", dets, "--no-annotate"]),
        ("replay, dets:, annotated.mp4", ["--detector", dets]),
        ("replay, motion (cmc auto → telemetry), no video", ["--detector", "motion", "--no-annotate"]),
        ("replay, motion (cmc image), no video", ["--detector", "motion", "--cmc", "image", "--no-annotate"]),
        ("live 30 fps, dets:, no video", ["--detector", dets, "--no-annotate", "--mav", "LIVE"]),
        ("live 30 fps, motion (cmc auto), no video", ["--detector", "motion", "--no-annotate", "--mav", "LIVE"]),
    ]
    lines = ["| run (1280x720, 300 frames) | frames | dropped | FPS | latency p50 ms | p90 | max | dets/frame | tracks |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for i, (name, extra) in enumerate(runs):
        extra = [f"udp:127.0.0.1:{free_port()}" if a == "LIVE" else a for a in extra]
        s = companion(SHORT, OUT / f"run{i}", *extra)
        lines.append(row(name, s))
        print(lines[-1], file=sys.stderr)
    return lines


# -- the long run: a child process that samples its own RSS ------------------------------------
def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def make_looped(rec: Path, loops: int, dst: Path) -> None:
    """A recording that is `loops` back-to-back copies of `rec`: det.txt frames and the tlog's
    records (time stamps and the messages' own time_boot_ms / time_unix_usec) shifted by k·T,
    T = the video's duration. The video itself is looped by :class:`LoopedSource`."""
    import numpy as np

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as mavlink

    meta = json.loads((rec / "meta.json").read_text())
    n, times = meta["frames"], np.loadtxt(rec / "frames.csv", delimiter=",", skiprows=1)[:, 1]
    period = n / meta["fps"]
    dst.mkdir(parents=True, exist_ok=True)
    dets = np.loadtxt(rec / "det.txt", delimiter=",")
    looped = np.concatenate([dets + np.r_[k * n, np.zeros(dets.shape[1] - 1)] for k in range(loops)])
    np.savetxt(dst / "det.txt", looped, delimiter=",", fmt="%g")
    records = []
    conn = mavutil.mavlink_connection(str(rec / "flight.tlog"))
    while (m := conn.recv_match()) is not None:
        if times[0] - 0.5 <= m._timestamp < times[0] - 0.5 + period:
            records.append(m)
    conn.close()
    encoders: dict = {}
    with open(dst / "flight.tlog", "wb") as f:
        for k in range(loops):
            for m in records:
                if k:
                    if hasattr(m, "time_boot_ms"):
                        m.time_boot_ms = int(m.time_boot_ms + round(period * 1000))
                    if hasattr(m, "time_unix_usec"):
                        m.time_unix_usec = int(m.time_unix_usec + round(period * 1e6))
                ids = (m.get_srcSystem(), m.get_srcComponent())
                enc = encoders.setdefault(ids, mavlink.MAVLink(None, srcSystem=ids[0], srcComponent=ids[1]))
                f.write(int(round((m._timestamp + k * period) * 1e6)).to_bytes(8, "big") + m.pack(enc))
    (dst / "camera.yaml").write_text((rec / "camera.yaml").read_text())
    (dst / "meta.json").write_text(json.dumps(dict(meta, frames=n * loops, looped_from=str(rec), loops=loops)))


class LoopedSource:
    """The recording's video played `loops` times: frame k·N + i at time t_i + k·T."""

    def __init__(self, rec: Path, loops: int) -> None:
        from companion.sources import make_source

        self._open = lambda: make_source(str(rec / "video.mp4"), frame_times=str(rec / "frames.csv"))
        meta = json.loads((rec / "meta.json").read_text())
        self.n, self.period, self.loops = meta["frames"], meta["frames"] / meta["fps"], loops
        self.src, self.k = self._open(), 0
        self.fps = self.src.fps
        self.stats = self.src.stats

    def read(self):
        from companion.sources import Frame

        frame = self.src.read()
        if frame is None:
            self.src.close()
            self.k += 1
            if self.k >= self.loops:
                return None
            self.src = self._open()
            frame = self.src.read()
        return Frame(frame.index + self.k * self.n, frame.time + self.k * self.period, frame.image)

    def close(self) -> None:
        self.src.close()


def rss_child(rec: Path, looped: Path, loops: int, out: Path, result: Path) -> None:
    os.environ.setdefault("MAVLINK20", "1")
    sys.path.insert(0, str(ROOT))
    from companion.app import AppConfig, Companion
    from companion.detectors.base import make_detector
    from dmtrack.geometry.camera import load_camera_yaml
    from mav.connection import MavLink

    latency = json.loads((rec / "meta.json").read_text())["capture_delay_s"]
    cfg = AppConfig(video=str(rec / "video.mp4"), mav=str(looped / "flight.tlog"), camera=str(looped / "camera.yaml"),
                    detector=f"dets:{looped / 'det.txt'}", out=str(out), annotate=False, latency=latency)
    camera = load_camera_yaml(cfg.camera)
    source = LoopedSource(rec, loops)
    detector = make_detector(cfg.detector, camera=camera, safe=True)
    link = MavLink(cfg.mav, cfg.sysid, cfg.compid)
    app = Companion(cfg, camera, source, detector, link)
    samples: list[tuple[float, int, float]] = []
    done = threading.Event()
    summary: dict = {}

    def work() -> None:
        try:
            summary.update(app.run())
        finally:
            done.set()

    t0 = time.perf_counter()
    threading.Thread(target=work, daemon=True).start()
    while not done.wait(0.5):
        samples.append((time.perf_counter() - t0, app.stats.frames, rss_mb()))
    samples.append((time.perf_counter() - t0, app.stats.frames, rss_mb()))
    link.close()
    source.close()
    result.write_text(json.dumps({"samples": samples, "summary": summary}, default=str))


def long_run(frames: int) -> list[str]:
    meta = json.loads((SHORT / "meta.json").read_text())
    loops = max(1, round(frames / meta["frames"]))
    looped = OUT / f"looped{loops}"
    if not (looped / "meta.json").exists():
        make_looped(SHORT, loops, looped)
    result = OUT / "long_rss.json"
    subprocess.run([sys.executable, __file__, "--rss-child", str(SHORT), str(looped), str(loops),
                    str(OUT / "long_out"), str(result)],
                   check=True, cwd=ROOT, timeout=7200, env=dict(os.environ, MAVLINK20="1"))
    data = json.loads(result.read_text())
    samples, s = data["samples"], data["summary"]
    fps = meta["fps"]
    after_minute = next((r for _, n, r in samples if n >= 60 * fps), samples[-1][2])
    first, end, peak = samples[0][2], samples[-1][2], max(r for _, _, r in samples)
    mid = next(r for _, n, r in samples if n >= s["frames"] / 2)
    lines = [
        f"long replay: {s['frames']} frames 1280x720 ({s['frames'] / fps / 60:.1f} min of video: the 300-frame "
        f"recording looped {loops}x, tlog and det.txt shifted per loop), dets:, no video, "
        f"{s['fps']:.1f} FPS, latency p50 {s['latency_ms']['p50']:.1f} ms, "
        f"telemetry cmc {s['cmc_sources'].get('telemetry', 0)} frames, commands {s['commands']['accepted']} accepted",
        f"RSS MB: first sample {first:.1f}, after the first minute {after_minute:.1f}, half way {mid:.1f}, "
        f"end {end:.1f}, peak {peak:.1f}; growth after the first minute {end - after_minute:+.1f} MB",
    ]
    for line in lines:
        print(line, file=sys.stderr)
    return lines


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()} {platform.release()}"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--skip-long", action="store_true", help="skip the long RSS replay")
    p.add_argument("--long-frames", type=int, default=18000, help="frames of the long replay (default 10 min at 30 fps)")
    p.add_argument("--rss-child", nargs=5, metavar=("REC", "LOOPED", "LOOPS", "OUT", "RESULT"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.rss_child:
        rec, looped, loops, out, result = args.rss_child
        rss_child(Path(rec), Path(looped), int(loops), Path(out), Path(result))
        return 0
    OUT.mkdir(parents=True, exist_ok=True)
    generate(SHORT, 300, "1280x720", seed=11, crf=28)
    print(f"machine: {machine()}\n")
    print("\n".join(short_runs()))
    if not args.skip_long:
        print()
        print("\n".join(long_run(args.long_frames)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
