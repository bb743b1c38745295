"""Detector (and decode) cost per frame on this machine.

    python bench/bench_detectors.py                      # motion detector at 1280x720 (+ 640x360)
    python bench/bench_detectors.py --onnx yolox_s.onnx  # also a YOLOX-style ONNX model
    python bench/bench_detectors.py --video companion/data/demo/video.mp4   # + FileSource decode

Target: the app at ≥ 15 FPS end to end at 1280x720, so the detector should cost ≲ 25 ms/frame.
Frames come from companion.detectors.synthetic (moving camera, textured ground, moving squares,
true homographies); the first frames (no history) are excluded from the statistics.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from companion.detectors import (DetectorConfig, MotionConfig, MotionDetector, load_detector_config,  # noqa: E402
                                 make_detector)
from companion.detectors.synthetic import SyntheticScene  # noqa: E402
from companion.sources import FileSource, Frame  # noqa: E402
from dmtrack.boxes import iou_matrix  # noqa: E402

log = logging.getLogger("bench_detectors")


def time_detector(det, frames, use_h=True, warmup=3) -> dict:
    """Per-frame wall time (ms) of det.detect over frames [(image, H, boxes)], plus recall@0.5."""
    ts, hits, total = [], 0, 0
    for i, (img, H, boxes) in enumerate(frames):
        frame = Frame(i + 1, i / 30.0, img)                     # fresh Frame: gray is computed inside
        t0 = time.perf_counter()
        out = det.detect(frame, H if use_h else None)
        dt = time.perf_counter() - t0
        if i >= warmup:
            ts.append(dt * 1e3)
            w, h = img.shape[1], img.shape[0]
            inside = (boxes[:, 0] > 8) & (boxes[:, 1] > 8) & (boxes[:, 2] < w - 8) & (boxes[:, 3] < h - 8)
            gt = boxes[inside]
            total += len(gt)
            if len(gt) and len(out):
                hits += int((iou_matrix(gt, out.xyxy).max(axis=1) > 0.5).sum())
    ts = np.array(ts)
    return {"median_ms": float(np.median(ts)), "p90_ms": float(np.percentile(ts, 90)),
            "mean_ms": float(ts.mean()), "recall@0.5": hits / max(total, 1), "frames": len(ts)}


def write_mp4(path: str, images: list[np.ndarray], fps: int = 30) -> None:
    """H.264 mp4 (libx264 ultrafast, yuv420p) of BGR images."""
    import av

    with av.open(path, "w") as c:
        s = c.add_stream("libx264", rate=fps)
        s.height, s.width = images[0].shape[:2]
        s.pix_fmt = "yuv420p"
        s.options = {"preset": "ultrafast", "crf": "28"}
        for img in images:
            for pk in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                c.mux(pk)
        for pk in s.encode():
            c.mux(pk)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--onnx", help="a YOLOX-style .onnx model to time as well")
    ap.add_argument("--config", default=None, help="detector.yaml (default: built-in defaults)")
    ap.add_argument("--video", help="time FileSource decoding of this video (default: the 1280x720 "
                                    "synthetic frames encoded to a temporary H.264 mp4)")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    cfg = DetectorConfig() if args.config is None else load_detector_config(args.config)
    results = {"cpu_count": os.cpu_count(), "cv2_threads": cv2.getNumThreads(), "cases": {}}

    for (w, h) in ((1280, 720), (640, 360)):
        k = w / 640
        scene = SyntheticScene(w, h, squares=8, square_size=int(24 * k), speed=4 * k, pan=(6 * k, 2.5 * k), seed=0)
        frames = list(scene.frames(args.frames))
        cases = {
            f"motion {w}x{h} (3-frame, with H)": (MotionDetector(cfg.motion), True),
            f"motion {w}x{h} (3-frame, H=None)": (MotionDetector(cfg.motion), False),
            f"motion {w}x{h} (2-frame, with H)": (MotionDetector(MotionConfig(**{**cfg.motion.__dict__, "frames": 2})), True),
        }
        if w == 1280:
            cases[f"motion {w}x{h} (scale 0.25, with H)"] = (
                MotionDetector(MotionConfig(**{**cfg.motion.__dict__, "scale": 0.25})), True)
        if args.onnx:
            cases[f"onnx {Path(args.onnx).name} {w}x{h}"] = (make_detector(f"onnx:{args.onnx}", cfg), True)
        for name, (det, use_h) in cases.items():
            r = time_detector(det, frames, use_h)
            results["cases"][name] = r
            log.info("%-44s median %6.2f ms  p90 %6.2f ms  recall@0.5 %.2f", name, r["median_ms"], r["p90_ms"],
                     r["recall@0.5"])

    video = args.video
    if video is None:
        import tempfile
        video = str(Path(tempfile.mkdtemp()) / "synthetic_1280x720.mp4")
        write_mp4(video, [img for img, _, _ in SyntheticScene(1280, 720, squares=8, seed=0).frames(args.frames)])
    if video:
        src = FileSource(video, frame_times=None, video_start=0.0)
        ts = []
        t0 = time.perf_counter()
        while True:
            f = src.read()
            t1 = time.perf_counter()
            if f is None:
                break
            ts.append((t1 - t0) * 1e3)
            t0 = t1
        r = {"median_ms": float(np.median(ts)), "frames": len(ts), "size": [src.width, src.height]}
        results["cases"][f"decode {Path(video).name}"] = r
        log.info("%-44s median %6.2f ms  (%dx%d, %d frames)", f"FileSource decode {Path(video).name}",
                 r["median_ms"], src.width, src.height, len(ts))

    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
