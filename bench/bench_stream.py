"""What --stream costs a live companion, and how late its pictures are (issue 17's targets).

For each repeat, two live runs of dmtrack-companion on the same recording played like a camera at
its own rate (30 fps), alternated so that the machine's load hits both alike:

  base     no stream
  stream   --stream udp:127.0.0.1:PORT, decoded by a receiver that is no part of the project
           (tests/rtp_receiver.py: PyAV / FFmpeg opening an SDP of its own) in this process

Figures (per run, then the median over repeats):

  dropped %        summary.json dropped_frames / (frames + dropped_frames)   target: stream − base ≤ 1 point
  report p90 ms    summary.json latency_ms.p90 (frame arrival → its reports sent)  target: stream − base ≤ 10 ms
  decoded %        pictures decoded / frames processed (stream runs)           target ≥ 95 %
  picture p50/p95  frame arrival (the sender's OUT/stream_frames.csv t_frame) → the receiver decoded
                   that picture (its wall time), matched by the frame index in the RTP timestamp
                   (pts / ticks); both ends on this machine's clock          target p95 ≤ 150 ms
  sent p50/p95     frame arrival → its packets handed to the socket (the sender's part of it)

    nice -n 10 python bench/bench_stream.py --repeats 3
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from net_helpers import free_port  # noqa: E402
from rtp_receiver import RtpReceiver  # noqa: E402

REC = ROOT / "sitl_tests" / "recordings" / "orbit_track"


def run(out: Path, rec: Path, extra: list[str]) -> dict:
    cmd = [sys.executable, "-m", "companion.app_cli", "--video", str(rec / "video.mp4"),
           "--frame-times", str(rec / "frames.csv"), "--camera", str(rec / "camera.yaml"),
           "--detector", f"dets:{rec / 'det.txt'}", "--latency", "0.03", "--no-annotate", "--out", str(out), *extra]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    if r.returncode != 0:
        raise SystemExit(f"companion failed ({r.returncode}):\n{r.stderr[-2000:]}")
    return json.loads((out / "summary.json").read_text())


def frame_figures(s: dict) -> dict:
    total = s["frames"] + s["dropped_frames"]
    return {"frames": s["frames"], "dropped_pct": 100.0 * s["dropped_frames"] / max(total, 1),
            "report_p90_ms": s["latency_ms"]["p90"]}


def picture_latency(out: Path, rx: RtpReceiver, ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """(frame arrival → decoded picture, frame arrival → its packets sent) in ms, per decoded picture."""
    with open(out / "stream_frames.csv") as f:
        sent = {int(r["frame"]): (float(r["t_frame"]), float(r["t_sent"])) for r in csv.DictReader(f)}
    pairs = [(t - sent[i][0], sent[i][1] - sent[i][0]) for i, t in rx.indices(ticks) if i in sent]
    lat = np.array(pairs).reshape(-1, 2) * 1000
    return lat[:, 0], lat[:, 1]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--recording", default=str(REC), help="recording folder (video.mp4, frames.csv, camera.yaml, det.txt)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--cmc", default="none", help="--cmc of both runs (default none: no telemetry in a video-only run)")
    p.add_argument("--stream-width", type=int, default=640)
    p.add_argument("--json", help="write the per-run figures here")
    args = p.parse_args(argv)
    rec = Path(args.recording)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            base = run(Path(tmp) / f"base{k}", rec, ["--cmc", args.cmc])
            rows.append({"run": "base", **frame_figures(base)})
            port = free_port()
            rx = RtpReceiver(port, tmp).start()
            out = Path(tmp) / f"stream{k}"
            s = run(out, rec, ["--cmc", args.cmc, "--stream", f"udp:127.0.0.1:{port}",
                               "--stream-width", str(args.stream_width)])
            pics = rx.stop()
            ticks = round(90000 / s["stream"]["fps"])
            lat, send_lat = picture_latency(out, rx, ticks)
            rows.append({"run": "stream", **frame_figures(s), "decoded_pct": 100.0 * len(pics) / max(s["frames"], 1),
                         "stream_dropped": s["stream"]["dropped"], "size": s["stream"]["size"],
                         "picture_p50_ms": float(np.percentile(lat, 50)) if lat.size else float("nan"),
                         "picture_p95_ms": float(np.percentile(lat, 95)) if lat.size else float("nan"),
                         "sent_p50_ms": float(np.percentile(send_lat, 50)) if lat.size else float("nan"),
                         "sent_p95_ms": float(np.percentile(send_lat, 95)) if lat.size else float("nan")})
            print(json.dumps(rows[-2]), json.dumps(rows[-1]), sep="\n", flush=True)
    med = {}
    for kind in ("base", "stream"):
        rs = [r for r in rows if r["run"] == kind]
        med[kind] = {key: float(np.median([r[key] for r in rs])) for key in rs[0] if isinstance(rs[0][key], (int, float))}
    b, s = med["base"], med["stream"]
    print(f"\nmedian of {args.repeats} (base | stream): dropped {b['dropped_pct']:.2f} % | {s['dropped_pct']:.2f} % "
          f"(+{s['dropped_pct'] - b['dropped_pct']:.2f} points, target ≤ 1); report p90 {b['report_p90_ms']:.1f} | "
          f"{s['report_p90_ms']:.1f} ms (+{s['report_p90_ms'] - b['report_p90_ms']:.1f}, target ≤ 10); decoded "
          f"{s['decoded_pct']:.1f} % (target ≥ 95); frame → decoded picture p50 {s['picture_p50_ms']:.1f} ms, "
          f"p95 {s['picture_p95_ms']:.1f} ms (target ≤ 150), of which arrival → sent p50 {s['sent_p50_ms']:.1f} ms, "
          f"p95 {s['sent_p95_ms']:.1f} ms")
    if args.json:
        Path(args.json).write_text(json.dumps({"runs": rows, "median": med}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
