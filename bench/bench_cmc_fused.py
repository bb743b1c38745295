"""Fused ego-motion (issue 14): ``--cmc none / telemetry / image / auto`` on recordings with video and
telemetry, and the companion's replay of the same inputs.

    python bench/make_suite.py --split test --frames 150 --out bench/out/suite_test_fused   # the 4 video entries
    python bench/bench_cmc_fused.py --suite bench/out/suite_test_fused [--split test] [--extra sitl_tests/recordings]

Per recording folder with video.mp4, flight.tlog, frames.csv, camera.yaml, det.txt and gt/ (seed in
the --split's range, dmtrack.splits; ``--extra`` folders are taken whatever their seed and reported
apart): bench_cmc_accuracy.run_one (companion.offline.track_offline, the code behind ``dmtrack track
det.txt --tlog --camera --frame-times [--video] --cmc MODE --latency auto``) for MODE none,
telemetry (latency estimated), image (no telemetry) and auto (fused), and ``dmtrack-companion``
replaying the recording with ``dets:det.txt --cmc auto --latency auto`` (sitl_tests/app_helpers,
as ``--recording``). Scored with TrackEval (dmtrack.eval) per recording; the last row is the mean
over the split's recordings.
CMC ms/frame is track_offline's wall time of the CMC step (decoding excluded), one OpenCV thread.

    python bench/bench_cmc_fused.py --timing bench/out/suite_test_fused/00_city_drift_clean_30fps_video

``--fusion support_ratio=inf guide_unknown_latency=0``: the same with other FusionConfig defaults (here
the rule before the unguided refit), to compare rules on the same recordings and machine.

``--timing REC``: the CPU time of this thread (``time.thread_time``: what a frame costs, not what
the 2 shared cores of this machine let it take in wall time) of ``motion_for_frame`` per frame for
the telemetry, image and auto (fused) sources over REC's video, decoded to gray beforehand
(decoding excluded), one OpenCV thread, the recording's true capture latency.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "sitl_tests"))

MODES = ("none", "telemetry_auto", "image", "auto")
LABEL = {"none": "--cmc none", "telemetry_auto": "--cmc telemetry", "image": "--cmc image", "auto": "--cmc auto (fused)",
         "companion": "dmtrack-companion replay, --cmc auto"}


def companion_run(rec: Path, res_dir: Path) -> dict:
    """The app's replay of ``rec`` into ``res_dir`` (tracks.txt); its summary."""
    import logging

    from app_helpers import run_recording

    logging.basicConfig(level=logging.ERROR)
    return run_recording(rec, res_dir, cmc="auto", latency="auto")


def timing(rec: Path, frames: int = 150) -> dict:
    """CPU ms per frame (mean, p90) of each CMC source over ``rec`` (module docstring)."""
    import time

    import cv2
    import numpy as np

    from companion.sources.frames_csv import read_frames_csv
    from dmtrack.geometry.camera import load_camera_yaml
    from dmtrack.geometry.cmc import make_cmc_source
    from mav.logs import load_tlog_store
    from mav.poses import StorePoseProvider

    cap = cv2.VideoCapture(str(rec / "video.mp4"))
    grays = []
    while len(grays) < frames:
        ok, img = cap.read()
        if not ok:
            break
        grays.append(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    cap.release()
    times = read_frames_csv(rec / "frames.csv")
    camera = load_camera_yaml(rec / "camera.yaml")
    provider = StorePoseProvider(load_tlog_store(rec / "flight.tlog"))
    delay = json.loads((rec / "meta.json").read_text())["capture_delay_s"]
    out = {"frames": len(grays), "size": f"{grays[0].shape[1]}x{grays[0].shape[0]}"}
    for name in ("telemetry", "image", "auto"):
        src = make_cmc_source(name, pose_provider=provider, camera=camera, latency_s=delay)
        ms = []
        for k, g in enumerate(grays):
            t0 = time.thread_time()
            src.motion_for_frame(k + 1, float(times[k]), g)
            ms.append(1000 * (time.thread_time() - t0))
        out[name] = {"ms_mean": float(np.mean(ms[1:])), "ms_p90": float(np.percentile(ms[1:], 90)),
                     "frames": dict(src.counts)}
    return out


def set_fusion_defaults(pairs: list[str]) -> None:
    """KEY=VALUE FusionConfig fields become the defaults of every auto source built in this process
    (AutoMotionSource builds ``FusionConfig()`` when given none); ValueError names a bad pair."""
    import dataclasses
    import functools

    from dmtrack.geometry import cmc

    fields = {f.name: f.type for f in dataclasses.fields(cmc.FusionConfig)}
    kw = {}
    for pair in pairs:
        key, _, value = pair.partition("=")
        if key not in fields or not value:
            raise SystemExit(f"--fusion {pair!r}: expected KEY=VALUE with KEY one of {', '.join(fields)}")
        kw[key] = bool(int(value)) if fields[key] in (bool, "bool") else float(value)
    cmc.FusionConfig(**kw)                         # validates
    cmc.FusionConfig = functools.partial(cmc.FusionConfig, **kw)
    print(f"fusion: {kw}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    import cv2

    from bench_cmc_accuracy import run_one
    from dmtrack.eval import evaluate_mot
    from dmtrack.splits import SPLITS

    cv2.setNumThreads(1)
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--suite", type=Path, default=ROOT / "bench" / "out" / "suite_test_fused")
    p.add_argument("--split", choices=("tune", "test"), default="test")
    p.add_argument("--extra", type=Path, nargs="*", default=[], help="more folders of recordings (any seed)")
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "cmc_fused.json")
    p.add_argument("--no-companion", action="store_true", help="skip the companion replay column (faster)")
    p.add_argument("--fusion", nargs="*", default=[], metavar="KEY=VALUE",
                   help="FusionConfig fields for every auto source of this run (bench only), e.g. the rule "
                        "before the unguided refit: support_ratio=inf guide_unknown_latency=0")
    p.add_argument("--timing", type=Path, default=None, help="only the CPU cost per frame on this recording")
    a = p.parse_args(argv)
    if a.fusion:
        set_fusion_defaults(a.fusion)
    if a.timing is not None:
        t = timing(a.timing)
        print(f"CMC CPU time per frame, {t['size']}, {t['frames']} frames, one thread ({a.timing.name}):")
        print("| source | ms/frame mean | p90 | frames |")
        print("| --- | ---: | ---: | --- |")
        for name in ("telemetry", "image", "auto"):
            print(f"| {name} | {t[name]['ms_mean']:.2f} | {t[name]['ms_p90']:.2f} | {t[name]['frames']} |")
        return 0
    need = ("video.mp4", "flight.tlog", "frames.csv", "camera.yaml", "det.txt", "meta.json")
    lo, hi = SPLITS[a.split]
    recs = []
    for root, split_only in [(a.suite, True)] + [(e, False) for e in a.extra]:
        for d in sorted(x for x in root.iterdir() if all((x / f).exists() for f in need)):
            seed = int(json.loads((d / "meta.json").read_text())["seed"])
            if split_only and not lo <= seed <= hi:
                raise SystemExit(f"{d}: seed {seed} is not in the {a.split} split ({lo}-{hi})")
            recs.append((d, split_only))
    if not recs:
        raise SystemExit(f"{a.suite}: no recordings with video and telemetry")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for d, in_split in recs:
            r = {"seq": d.name, "in_split": in_split}
            for m in MODES:
                r[m] = run_one(d, m)
            if not a.no_companion:
                out = Path(tmp) / d.name
                s = companion_run(d, out)
                c = evaluate_mot(d / "gt" / "gt.txt", out / "tracks.txt").combined
                r["companion"] = {"HOTA": c["HOTA"], "IDF1": c["IDF1"], "MOTA": c["MOTA"], "cmc_sources": s["cmc_sources"],
                                  "capture_latency_s": s["capture_latency_s"], "cmc": s["cmc"]}
            rows.append(r)
            print(f"{d.name:40s} " + "  ".join(f"{k} {r[k]['HOTA']:.1f}/{r[k]['IDF1']:.1f}" for k in MODES + (() if a.no_companion else ("companion",)))
                  + f"  fused ms {r['auto']['cmc_ms']:.2f} sources {r['auto']['counts']}", file=sys.stderr, flush=True)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(rows, indent=2, default=str))
    cols = MODES + (() if a.no_companion else ("companion",))
    print("| recording | " + " | ".join(f"{LABEL[c]} HOTA / IDF1" for c in cols) + " | fused CMC ms/frame | fused frames |")
    print("| --- | " + " | ".join("---:" for _ in cols) + " | ---: | --- |")
    for r in rows:
        print(f"| {r['seq']}{'' if r['in_split'] else ' (extra)'} | "
              + " | ".join(f"{r[c]['HOTA']:.1f} / {r[c]['IDF1']:.1f}" for c in cols)
              + f" | {r['auto']['cmc_ms']:.2f} | {r['auto']['counts']} |")
    split_rows = [r for r in rows if r["in_split"]]
    if split_rows:
        print(f"| mean of {len(split_rows)} {a.split} recordings | "
              + " | ".join(f"{sum(r[c]['HOTA'] for r in split_rows) / len(split_rows):.1f} / "
                           f"{sum(r[c]['IDF1'] for r in split_rows) / len(split_rows):.1f}" for c in cols)
              + f" | {sum(r['auto']['cmc_ms'] for r in split_rows) / len(split_rows):.2f} | |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
