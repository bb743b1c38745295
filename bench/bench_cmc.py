"""Camera-motion compensation speed (targets: telemetry ≤ 0.3 ms/frame, image ≤ 5 ms/frame at 1280×720).

    python bench/bench_cmc.py [--frames 300] [--tlog ../shared/data/tlogs/quadplane_sitl.tlog]
    python bench/bench_cmc.py --image-only [--video bench/out/video_tune/jerky_1014/video.mp4]

telemetry: a TelemetryStore holding 60 s of 50 Hz ATTITUDE + LOCAL_POSITION_NED (real MAVLink
packets), then per frame ``TelemetryMotionSource.motion_for_frame`` = two store queries (slerp,
position interpolation) + the plane-induced homography. With --tlog (default: the shared SITL log
when present) the same on the real log's store.
image: ``ImageMotionEstimator.update`` on 1280×720 BGR frames (grey conversion and resize are in
the timing, decoding is not) of a textured scene warped by known small homographies, and of the
decoded frames of each --video; median ms/frame of the calling thread's CPU time
(time.thread_time: OpenCV runs on that one thread, and a machine shared with other jobs inflates
wall time but not this; the wall median is printed beside it) and the corner transfer error against the true H,
for the default settings and, beside them, the previous ones (PREVIOUS).
One thread for OpenCV (``cv2.setNumThreads(1)``) unless --threads is given.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dmtrack.geometry.camera import CameraModel  # noqa: E402
from dmtrack.geometry.cmc import make_cmc_source  # noqa: E402
from dmtrack.geometry.homography import apply_homography  # noqa: E402
from dmtrack.geometry.image_cmc import ImageMotionConfig, ImageMotionEstimator  # noqa: E402
from mav._pymavlink import mavlink  # noqa: E402
from mav.telemetry import TelemetryConfig, TelemetryStore  # noqa: E402

CAM = CameraModel(fx=1000.0, fy=1000.0, cx=640.0, cy=360.0, width=1280, height=720, mount_pitch=-90.0, latency_s=0.03)
OFFSET = 1.7e9


def synthetic_store(seconds=60.0, rate=50) -> TelemetryStore:
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    dec = mavlink.MAVLink(None)
    store = TelemetryStore(TelemetryConfig(capacity=int(seconds * rate) + 16))
    for k in range(int(seconds * rate)):
        b = 1000 + int(1000 * k / rate)
        t = b * 1e-3
        msgs = [
            mavlink.MAVLink_attitude_message(b, 0.05 * math.sin(2 * t), 0.03 * math.cos(t), 0.2 * t, 0, 0, 0),
            mavlink.MAVLink_local_position_ned_message(b, 2 * t, 0.5 * t, -60.0, 0, 0, 0),
        ]
        if k % rate == 0:
            msgs.append(mavlink.MAVLink_system_time_message(int((t + OFFSET) * 1e6), b))
        for m in msgs:
            d = dec.decode(bytearray(m.pack(enc)))
            d._timestamp = t + OFFSET + 0.02
            store.handle(d)
    return store


def bench_telemetry(store: TelemetryStore, t0: float, t1: float, frames: int, label: str) -> float:
    src = make_cmc_source("telemetry", pose_provider=store, camera=CAM)
    times = np.linspace(t0, t1, frames)
    src.motion_for_frame(0, times[0])
    t = time.perf_counter()
    for k, ft in enumerate(times[1:], 1):
        src.motion_for_frame(k, ft)
    ms = (time.perf_counter() - t) * 1e3 / (frames - 1)
    print(f"telemetry CMC ({label}): {ms:.3f} ms/frame over {frames - 1} frames; sources {dict(src.counts)}")
    return ms


#: the image-CMC settings before issue 12 (0.5 scale, corners detected every frame), timed beside the default
PREVIOUS = ImageMotionConfig(scale=0.5, max_corners=300, min_distance=8.0, lk_win=21, lk_levels=3, redetect_ratio=0.0)


def synthetic_frames(frames: int):
    """BGR 1280x720 frames of a textured scene, each the previous one warped by a small random H."""
    import cv2

    rng = np.random.default_rng(0)
    W, H = 1280, 720

    def texture():
        big = cv2.resize(rng.uniform(0, 255, (H // 8, W // 8)).astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC)
        fine = cv2.GaussianBlur(rng.uniform(0, 255, (H, W)).astype(np.float32), (0, 0), 1.5)
        return np.clip(0.6 * big + 0.4 * fine, 0, 255).astype(np.uint8)

    base = np.dstack([texture(), texture(), texture()])
    T = np.array([[1, 0, -W / 2], [0, 1, -H / 2], [0, 0, 1.0]])
    seq, Hs = [base], []
    cur = np.eye(3)
    for _ in range(frames):
        a = np.radians(rng.normal(0, 0.5))
        M = np.array([[math.cos(a), -math.sin(a), rng.normal(0, 6)], [math.sin(a), math.cos(a), rng.normal(0, 6)], [0, 0, 1.0]])
        Hk = np.linalg.inv(T) @ M @ T
        cur = Hk @ cur
        seq.append(cv2.warpPerspective(base, cur, (W, H), borderMode=cv2.BORDER_REFLECT))
        Hs.append(Hk)
    return seq, Hs


def video_frames(path: str, frames: int):
    """The first frames of a video as decoded BGR arrays (decoding is done here, before any timing)."""
    import av

    out = []
    with av.open(path) as c:
        for fr in c.decode(video=0):
            out.append(fr.to_ndarray(format="bgr24"))
            if len(out) > frames:
                break
    return out


def bench_image(seq, Hs, config: ImageMotionConfig, label: str) -> float:
    """Median ms/frame of ``update(bgr)`` (grey conversion, resize, corners, LK, RANSAC; decoding is
    not in it), and, when the true H is known (Hs), the corner transfer error."""
    W, H = seq[0].shape[1], seq[0].shape[0]
    est = ImageMotionEstimator(config)
    est.update(seq[0])
    corners = np.array([[0, 0], [W - 1, 0], [W - 1, H - 1], [0, H - 1]], float)
    errs, dts, cpu, ok = [], [], [], 0
    for k in range(1, len(seq)):
        c, t = time.thread_time(), time.perf_counter()
        Hest = est.update(seq[k])
        dts.append(time.perf_counter() - t)
        cpu.append(time.thread_time() - c)
        ok += Hest is not None
        if Hest is not None and Hs is not None:
            errs.append(np.linalg.norm(apply_homography(Hest, corners) - apply_homography(Hs[k - 1], corners), axis=1).max())
    med = 1e3 * float(np.median(cpu))
    err = f", corner error median {np.median(errs):.2f} px, max {np.max(errs):.2f} px" if errs else ""
    print(f"image CMC {W}x{H} BGR [{label}]: median {med:.2f} ms/frame thread CPU time (wall median "
          f"{1e3 * np.median(dts):.2f}, p95 {1e3 * np.percentile(dts, 95):.2f}) over {len(dts)} frames; "
          f"estimates {ok}/{len(dts)}{err}")
    return med


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--tlog", default=str(ROOT.parent / "shared" / "data" / "tlogs" / "quadplane_sitl.tlog"))
    ap.add_argument("--image-only", action="store_true", help="only the image CMC timing")
    ap.add_argument("--video", action="append", default=[], help="also time image CMC on this video's frames")
    args = ap.parse_args(argv)
    import cv2

    cv2.setNumThreads(args.threads)
    if args.image_only:
        return 0 if image_benchmarks(args) <= 5.0 else 1
    store = synthetic_store()
    r = store.time_range()
    tel = bench_telemetry(store, r[0] + 1, r[1] - 1, max(args.frames, 1000), "synthetic 50 Hz")
    if Path(args.tlog).is_file():
        from mav.logs import load_tlog_store

        real = load_tlog_store(args.tlog)
        rr = real.time_range()
        bench_telemetry(real, rr[0] + 20, rr[0] + 90, max(args.frames, 1000), "SITL tlog")
    try:  # a gimbal camera (vehicle-frame gimbal samples) from the recording generator, when present
        import csv
        import logging
        import tempfile

        from companion.sim import generate, get_preset
        from dmtrack.geometry.camera import load_camera_yaml
        from mav.logs import load_tlog_store

        logging.disable(logging.WARNING)
        with tempfile.TemporaryDirectory() as tmp:
            cfg = get_preset("aggressive_gimbal", seed=1, frames=600, width=1280, height=720, video=False).noise_off()
            rec = generate(cfg, Path(tmp) / "rec")
            gs = load_tlog_store(rec.tlog, TelemetryConfig(gimbal=(1, 154)))
            cam = load_camera_yaml(rec.camera_yaml)
            with open(rec.frames_csv) as f:
                stamps = [float(r["unix_time"]) for r in csv.DictReader(f)]
        logging.disable(logging.NOTSET)
        src = make_cmc_source("telemetry", pose_provider=gs, camera=cam, latency_s=cfg.capture_delay_s)
        t = time.perf_counter()
        for k, ft in enumerate(stamps):
            src.motion_for_frame(k, ft)
        gms = (time.perf_counter() - t) * 1e3 / len(stamps)
        print(f"telemetry CMC (sim aggressive_gimbal, flag 32): {gms:.3f} ms/frame over {len(stamps)} frames; sources {dict(src.counts)}")
        tel = max(tel, gms)
    except ImportError:
        print("telemetry CMC (gimbal): skipped, companion.sim not available")
    img = image_benchmarks(args)
    ok = tel <= 0.3 and img <= 5.0
    print(f"targets: telemetry <= 0.3 ms ({'ok' if tel <= 0.3 else 'MISSED'})")
    return 0 if ok else 1


def image_benchmarks(args) -> float:
    """The previous and the default image-CMC settings on the synthetic scene (and --video files);
    returns the default's worst median."""
    seq, Hs = synthetic_frames(args.frames)
    runs = [("synthetic", seq, Hs)] + [(v, video_frames(v, args.frames), None) for v in args.video]
    worst = 0.0
    for name, frames, truth in runs:
        bench_image(frames, truth, PREVIOUS, f"{name}, previous settings")
        worst = max(worst, bench_image(frames, truth, ImageMotionConfig(), f"{name}, default"))
    print(f"target: image CMC <= 5 ms/frame median at 1280x720, one thread: {'ok' if worst <= 5.0 else 'MISSED'} "
          f"(worst default median {worst:.2f} ms)")
    return worst


if __name__ == "__main__":
    raise SystemExit(main())
