"""Quality and cost of the weight-free motion detector on generated recordings (issue 14's figures).

    python -m companion.sim.cli --preset orbit --seed 2002 --frames 300 --out /tmp/test/orbit_2002  # one per preset
    python bench/bench_motion_detector.py /tmp/test/* --split test --e2e             # the issue's figures
    python bench/bench_motion_detector.py /tmp/tune/* --split tune --calibrate       # fit score_weights
    python bench/bench_motion_detector.py                          # the shipped recordings
    python bench/bench_motion_detector.py --cmc image --json out.json --set motion.frames=2

Per recording (video.mp4 + frames.csv + flight.tlog + camera.yaml + gt/gt.txt + gt_world.csv):

* camera motion per frame from the telemetry (``--cmc telemetry``, default: flight.tlog →
  TelemetryStore → homography at frames.csv stamps − meta.json ``capture_delay_s``) or from the
  image (``--cmc image``, sparse flow); its cost is not in the detector's ms/frame; the pose at
  the exposure goes to the detector (size limits);
* ground truth split by ground speed (gt_world.csv, central difference over ±3 frames): a gt row
  is *moving* when its target moves ≥ ``--min-speed`` m/s at that frame, else *static* (parked
  cars, stopped pedestrians — a frame-difference detector cannot see them);
* the issue's detector figures: recall of the moving rows of size sqrt(w h) ≥ ``--min-size``
  (16 px) and precision at IoU 0.5 (and 0.3): one-to-one Hungarian matching per frame against all
  gt rows; a detection matched to a row that is static or smaller than min-size counts neither as
  a true nor as a false positive, an unmatched one is false; the first ``--skip`` frames (no
  history) and gt boxes cut by the image border are left out of recall; also the recall of all
  moving rows (any size) at IoU 0.5, and the simulated det.txt's recall for reference;
* the reliability of the score: measured precision per bin of the reported score;
* ms/frame of ``detect`` (median and p90; ``cv2`` threads as the machine has);
* ``--e2e``: ``dmtrack-companion`` end to end (video, frames.csv, flight.tlog, camera.yaml,
  ``--detector motion --cmc auto --latency auto``, the same detector settings) per recording, scored
  with TrackEval (dmtrack.eval) against **all** gt rows (moving and static): MOTA / HOTA / IDF1 per
  recording and combined over all; fps = frames / wall time of the app loop, and frames per CPU
  second (the machine is shared: wall time depends on the others' load).

No tuning happens here: ``--calibrate`` fits the score on whatever it is given (give it tune seeds,
1000–1999, ``--split tune`` checks), and the defaults in configs/detector.yaml were chosen on tune
recordings; tables report test seeds (``--split test``).
"""
from __future__ import annotations

import argparse
import csv
import json
import logging
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.detectors import MotionConfig, MotionDetector, load_detector_config  # noqa: E402
from companion.sources import FileSource  # noqa: E402
from dmtrack.boxes import iou_matrix  # noqa: E402
from dmtrack.geometry.camera import load_camera_yaml  # noqa: E402
from dmtrack.geometry.cmc import make_cmc_source  # noqa: E402
from dmtrack.types import Detections  # noqa: E402

log = logging.getLogger("bench_motion_detector")

DEFAULT_RECORDINGS = ["companion/data/demo", "sitl_tests/recordings/orbit_track",
                      "sitl_tests/recordings/aggressive_gimbal", "sitl_tests/recordings/nadir_noiseoff"]


@dataclass
class Recording:
    """One companion.sim folder, loaded. gt arrays are aligned: frame (N,), id (N,), xyxy (N, 4),
    speed (N,) m/s on the ground (nan when unknown)."""

    folder: Path
    meta: dict
    width: int
    height: int
    stamps: np.ndarray
    gt_frame: np.ndarray
    gt_id: np.ndarray
    gt_xyxy: np.ndarray
    gt_speed: np.ndarray
    det_frame: np.ndarray
    det_rows: np.ndarray     # (M, 5) x1, y1, x2, y2, score of the generator's det.txt

    @property
    def frames(self) -> int:
        return len(self.stamps)


def _read_mot(path: Path) -> np.ndarray:
    rows = [line.split(",") for line in path.read_text().splitlines() if line.strip()]
    return np.array(rows, dtype=np.float64).reshape(-1, len(rows[0]) if rows else 10)


def ground_speed(gt_world: Path, fps: float, half_window: int = 3) -> dict[tuple[int, int], float]:
    """{(frame, id): ground speed m/s}: central difference of north/east over ±half_window frames
    (one-sided at a track's ends)."""
    by_id: dict[int, dict[int, np.ndarray]] = {}
    with open(gt_world) as f:
        for r in csv.DictReader(f):
            by_id.setdefault(int(r["id"]), {})[int(r["frame"])] = np.array([float(r["north"]), float(r["east"])])
    out = {}
    for tid, pos in by_id.items():
        frames = sorted(pos)
        for fr in frames:
            a = max((g for g in range(fr - half_window, fr) if g in pos), default=fr)
            b = max((g for g in range(fr, fr + half_window + 1) if g in pos), default=fr)
            if a == b:
                out[(fr, tid)] = float("nan")
                continue
            out[(fr, tid)] = float(np.linalg.norm(pos[b] - pos[a]) / ((b - a) / fps))
    return out


def load_recording(folder: str | Path) -> Recording:
    folder = Path(folder)
    meta = json.loads((folder / "meta.json").read_text())
    with open(folder / "frames.csv") as f:
        stamps = np.array([float(r["unix_time"]) for r in csv.DictReader(f)])
    gt = _read_mot(folder / "gt" / "gt.txt")
    speeds = ground_speed(folder / "gt_world.csv", float(meta.get("fps", 30.0)))
    xyxy = np.column_stack([gt[:, 2], gt[:, 3], gt[:, 2] + gt[:, 4], gt[:, 3] + gt[:, 5]])
    speed = np.array([speeds.get((int(fr), int(i)), np.nan) for fr, i in gt[:, :2]])
    det = _read_mot(folder / "det.txt")
    det_xyxy = np.column_stack([det[:, 2], det[:, 3], det[:, 2] + det[:, 4], det[:, 3] + det[:, 5], det[:, 6]])
    return Recording(folder, meta, int(meta["width"]), int(meta["height"]), stamps, gt[:, 0].astype(int),
                     gt[:, 1].astype(int), xyxy, speed, det[:, 0].astype(int), det_xyxy)


def telemetry_store(rec: Recording):
    from mav.logs import load_tlog_store
    from mav.telemetry import TelemetryConfig

    g = rec.meta.get("gimbal") and rec.meta["ids"]["gimbal"]
    return load_tlog_store(rec.folder / "flight.tlog", TelemetryConfig(gimbal=tuple(g)) if g else TelemetryConfig())


def camera_motions(rec: Recording, kind: str) -> tuple[list[np.ndarray | None], list, list]:
    """(H per frame (frame 1 first), gray frames (H, W) uint8, pose per frame at the true exposure
    time (for the size limits)). The detector is timed on the gray frame (a Frame's gray is
    computed once per frame and shared with the image CMC)."""
    src = FileSource(rec.folder / "video.mp4", frame_times=rec.folder / "frames.csv")
    cam = load_camera_yaml(rec.folder / "camera.yaml")
    store = telemetry_store(rec)
    delay = rec.meta["capture_delay_s"]
    cmc = (make_cmc_source("image", camera=cam) if kind == "image" else
           make_cmc_source("telemetry", pose_provider=store.pose_at, camera=cam, latency_s=delay))
    Hs, frames, poses = [], [], []
    while True:
        fr = src.read()
        if fr is None:
            break
        H, _ = cmc.motion_for_frame(fr.index, fr.time, fr.gray)
        Hs.append(H)
        frames.append(fr.gray)
        poses.append(store.pose_at(fr.time - delay))
    return Hs, frames, poses


def run_detector(det, frames, Hs, poses=None, features: list | None = None) -> tuple[list[Detections], np.ndarray]:
    """Detections per frame and ms per frame; ``features`` receives det.features per frame."""
    out, ms = [], []
    for k, (fr, H) in enumerate(zip(frames, Hs)):
        t0 = time.perf_counter()
        d = det.detect(fr, camera_motion=H, pose=None if poses is None else poses[k])
        ms.append((time.perf_counter() - t0) * 1e3)
        out.append(d)
        if features is not None:
            features.append(det.features.copy())
    return out, np.array(ms)


def match_counts(rec: Recording, dets: list[tuple[np.ndarray, np.ndarray]], thr: float, min_speed: float,
                 skip: int, border: float = 2.0, min_size: float = 0.0, outcomes: list | None = None) -> dict:
    """Recall (moving / static gt rows) and precision at IoU >= thr; dets[k] = (xyxy, scores) of frame k+1.
    With min_size, a gt row counts as moving only when it also has sqrt(w h) >= min_size px; a
    detection matched to any other gt row (static, or moving but smaller) is neither a true nor a
    false positive. ``outcomes``, when given, receives 1 (true) | 0 (false) | -1 (neither) per
    detection of the scored frames, in order (for the score calibration)."""
    W, H = rec.width, rec.height
    inside = ((rec.gt_xyxy[:, 0] >= border) & (rec.gt_xyxy[:, 1] >= border)
              & (rec.gt_xyxy[:, 2] <= W - border) & (rec.gt_xyxy[:, 3] <= H - border))
    moving = (rec.gt_speed >= min_speed) & (gt_size(rec) >= min_size)
    n = dict(mov=0, mov_hit=0, sta=0, sta_hit=0, tp=0, fp=0)
    for k, (xyxy, scores) in enumerate(dets):
        fr = k + 1
        if fr <= skip:
            continue
        label = np.zeros(len(xyxy), int)
        g = np.flatnonzero(rec.gt_frame == fr)
        gi = inside[g]
        n["mov"] += int((moving[g] & gi).sum())
        n["sta"] += int((~moving[g] & gi).sum())
        if len(xyxy) and len(g):
            iou = iou_matrix(rec.gt_xyxy[g], xyxy)
            r, c = linear_sum_assignment(-np.where(iou >= thr, iou, 0.0))
            ok = iou[r, c] >= thr
            r, c = r[ok], c[ok]
        else:
            r = c = np.zeros(0, int)
        mv = moving[g][r]
        label[c] = np.where(mv, 1, -1)
        if outcomes is not None:
            outcomes.extend(label.tolist())
        n["mov_hit"] += int((mv & gi[r]).sum())
        n["sta_hit"] += int((~mv & gi[r]).sum())
        n["tp"] += int(mv.sum())
        n["fp"] += len(xyxy) - len(c)
    return {"recall_moving": n["mov_hit"] / max(n["mov"], 1), "recall_static": n["sta_hit"] / max(n["sta"], 1),
            "precision": n["tp"] / max(n["tp"] + n["fp"], 1), "_scored": n["tp"] + n["fp"], "gt_moving": n["mov"], "gt_static": n["sta"],
            "dets_per_frame": (n["tp"] + n["fp"]) / max(len(dets) - skip, 1)}


def gt_size(rec: Recording) -> np.ndarray:
    """(N,) sqrt(w h) of the gt boxes, px."""
    wh = np.clip(rec.gt_xyxy[:, 2:] - rec.gt_xyxy[:, :2], 0, None)
    return np.sqrt(wh[:, 0] * wh[:, 1])


def app_end_to_end(folder: Path, config: MotionConfig, out: Path) -> dict:
    """``dmtrack-companion --video --frame-times --mav flight.tlog --camera --detector motion --cmc auto
    --latency auto`` replaying the recording (sitl_tests/app_helpers.run_recording, no annotated video)
    into ``out``; the run summary (its ``fps`` is frames / wall time of the whole app loop:
    decoding, CMC, detector, tracker, outputs)."""
    sys.path.insert(0, str(ROOT / "sitl_tests"))
    from app_helpers import run_recording

    from companion.detectors import DetectorConfig

    return run_recording(folder, out, detector="motion", detector_config=DetectorConfig(motion=config),
                         cmc="auto", latency="auto")


def sim_dets(rec: Recording) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for fr in range(1, rec.frames + 1):
        m = rec.det_frame == fr
        out.append((rec.det_rows[m, :4], rec.det_rows[m, 4]))
    return out


def evaluate(folder, config: MotionConfig, cmc: str = "telemetry", min_speed: float = 0.5, skip: int = 10,
             min_size: float = 16.0, samples: list | None = None) -> dict:
    """Detector-level figures of one recording (module docstring); ``samples`` receives
    (features (K, 5), scores (K,), labels (K,)) of the scored frames' detections, labelled at IoU
    0.5 against the moving rows >= min_size px (1 true, 0 false, -1 neither)."""
    rec = load_recording(folder)
    Hs, frames, poses = camera_motions(rec, cmc)
    det = MotionDetector(config, camera=load_camera_yaml(rec.folder / "camera.yaml"))
    feats: list = []
    out, ms = run_detector(det, frames, Hs, poses, feats)
    dets = [(d.xyxy, d.scores) for d in out]
    labels: list = []
    r = {"recording": str(folder), "size": f"{rec.width}x{rec.height}", "frames": rec.frames, "cmc": cmc,
         "ms_median": float(np.median(ms[skip:])), "ms_p90": float(np.percentile(ms[skip:], 90)),
         "blobs_per_frame": det.stats.candidates / max(det.stats.frames, 1)}
    for thr in (0.3, 0.5):
        r[f"iou{thr}"] = match_counts(rec, dets, thr, min_speed, skip)
        r[f"iou{thr}_min{min_size:g}"] = match_counts(rec, dets, thr, min_speed, skip, min_size=min_size,
                                                      outcomes=labels if thr == 0.5 else None)
    if samples is not None:
        samples.append((np.concatenate(feats[skip:]), np.concatenate([d.scores for d in out[skip:]]),
                        np.array(labels, int)))
    r["sim_det_iou0.5"] = match_counts(rec, sim_dets(rec), 0.5, min_speed, skip, min_size=min_size)
    return r


def fit_score(samples: list, ridge: float = 1e-3, iters: int = 25) -> list[float]:
    """Logistic weights (bias first) of P(true | features) over the samples' true / false
    detections (Newton / IRLS with a small ridge), for MotionConfig.score_weights."""
    X = np.concatenate([f for f, _, _ in samples])
    y = np.concatenate([lab for _, _, lab in samples])
    if len(X) != len(y):
        raise SystemExit("--calibrate needs the persistence stage (confirm_hits > 1): it provides the features")
    X, y = X[y >= 0], y[y >= 0].astype(float)
    A = np.column_stack([np.ones(len(X)), X])                # (N, 6)
    w = np.zeros(A.shape[1])
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-A @ w))
        g = A.T @ (p - y) + ridge * w
        Hm = (A * (p * (1 - p))[:, None]).T @ A + ridge * np.eye(len(w))
        step = np.linalg.solve(Hm, g)
        w -= step
        if np.abs(step).max() < 1e-6:
            break
    return [round(float(v), 4) for v in w]


def reliability(samples: list, edges=(0.0, 0.2, 0.4, 0.6, 0.8, 1.01)) -> list[tuple[str, int, float]]:
    """(score bin, detections, precision = true / (true + false)) of the reported scores."""
    s = np.concatenate([sc for _, sc, _ in samples])
    y = np.concatenate([lab for _, _, lab in samples])
    s, y = s[y >= 0], y[y >= 0]
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (s >= lo) & (s < hi)
        rows.append((f"{lo:.1f}-{min(hi, 1.0):.1f}", int(m.sum()), float(y[m].mean()) if m.any() else float("nan")))
    return rows


def end_to_end(folders: list[Path], config: MotionConfig, tmp: Path) -> dict:
    """The app end to end on every recording: per-recording MOTA / HOTA / IDF1 (TrackEval,
    dmtrack.eval, against all gt rows) and fps, and the combined scores over all recordings."""
    from dmtrack.eval import evaluate_mot

    gt_root, res_root = tmp / "gt", tmp / "res"
    gt_root.mkdir(parents=True, exist_ok=True)
    res_root.mkdir(parents=True, exist_ok=True)
    per = {}
    for folder in folders:
        name = Path(folder).name
        run = tmp / "runs" / name
        import resource

        r0 = resource.getrusage(resource.RUSAGE_SELF)
        s = app_end_to_end(Path(folder), config, run)
        r1 = resource.getrusage(resource.RUSAGE_SELF)
        cpu_s = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
        (gt_root / name).symlink_to(Path(folder).resolve())
        (res_root / f"{name}.txt").write_bytes((run / "tracks.txt").read_bytes())
        # cpu_fps: frames / CPU seconds of the whole run (all threads): what the app sustains
        # with one core to itself; fps (wall) depends on what else this shared machine runs
        per[name] = {"fps": s["fps"], "cpu_fps": s["frames"] / max(cpu_s, 1e-9), "frames": s["frames"], "tracks_created": s["tracks_created"],
                     "detections": s["detections"], "cmc_sources": s["cmc_sources"]}
        print(f"  {name}: app {s['frames']} frames at {s['fps']:.1f} fps (wall), {per[name]['cpu_fps']:.1f} "
              f"frames per CPU second, {s['tracks_created']} tracks",
              file=sys.stderr, flush=True)
    ev = evaluate_mot(gt_root, res_root)
    for name, sc in ev.sequences.items():
        per[name].update({k: float(sc[k]) for k in ("HOTA", "MOTA", "IDF1")})
    return {"per_recording": per, "combined": {k: float(ev.combined[k]) for k in ("HOTA", "MOTA", "IDF1")}}


def _override(cfg: MotionConfig, sets: list[str]) -> MotionConfig:
    import dataclasses

    import yaml

    ch = {}
    for s in sets:
        k, v = s.split("=", 1)
        v = yaml.safe_load(v)
        ch[k.removeprefix("motion.")] = tuple(v) if isinstance(v, list) else v
    return dataclasses.replace(cfg, **ch)


def _check_split(folders: list[str], split: str) -> None:
    from dmtrack.splits import SPLITS

    lo, hi = SPLITS[split]
    for f in folders:
        seed = int(json.loads((Path(f) / "meta.json").read_text())["seed"])
        if not lo <= seed <= hi:
            raise SystemExit(f"{f}: seed {seed} is not in the {split} split ({lo}-{hi})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recordings", nargs="*", default=DEFAULT_RECORDINGS)
    ap.add_argument("--split", choices=("tune", "test"), help="require every recording's seed in this split")
    ap.add_argument("--cmc", choices=("telemetry", "image"), default="telemetry")
    ap.add_argument("--config", default=str(ROOT / "configs" / "detector.yaml"),
                    help="detector.yaml ('' = built-in defaults)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a motion field")
    ap.add_argument("--min-speed", type=float, default=0.5, help="m/s on the ground for a gt row to count as moving")
    ap.add_argument("--min-size", type=float, default=16.0, help="sqrt(w h) px of the moving rows for P / R")
    ap.add_argument("--skip", type=int, default=10, help="leading frames left out of the statistics")
    ap.add_argument("--e2e", action="store_true", help="also run the app end to end (MOTA / HOTA / fps)")
    ap.add_argument("--calibrate", action="store_true",
                    help="print score_knots / score_precision fitted on these recordings (use tune seeds)")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    if args.split:
        _check_split(args.recordings, args.split)
    cfg = load_detector_config(args.config).motion if args.config else MotionConfig()
    cfg = _override(cfg, args.set)
    if args.calibrate:   # fit on every confirmed blob: the score and its threshold in force are switched off
        import dataclasses
        cfg = dataclasses.replace(cfg, score_weights=(), min_confirmed_score=0.0)
    results = {"config": cfg.__dict__, "cv2_threads": cv2.getNumThreads(), "recordings": []}
    ms = f"min{args.min_size:g}"
    print(f"{'recording':<26} {'R@.5 mov>=' + format(args.min_size, 'g'):>11} {'P@.5':>5} {'R@.3':>5} {'P@.3':>5} "
          f"{'R@.5 all-mov':>12} {'blobs/f':>7} {'det/f':>5} {'ms med':>6} {'simdet R@.5':>11}")
    samples: list = []
    tot = {"hit": 0.0, "n": 0, "tp": 0.0, "dt": 0.0}
    for folder in args.recordings:
        r = evaluate(folder, cfg, args.cmc, args.min_speed, args.skip, args.min_size, samples)
        results["recordings"].append(r)
        a, b, c = r[f"iou0.5_{ms}"], r[f"iou0.3_{ms}"], r["iou0.5"]
        tot["hit"] += a["recall_moving"] * a["gt_moving"]
        tot["n"] += a["gt_moving"]
        tot["tp"] += a["precision"] * a["_scored"]
        tot["dt"] += a["_scored"]
        print(f"{Path(folder).name:<26} {a['recall_moving']:11.3f} {a['precision']:5.2f} {b['recall_moving']:5.3f} "
              f"{b['precision']:5.2f} {c['recall_moving']:12.3f} {r['blobs_per_frame']:7.1f} {a['dets_per_frame']:5.1f} "
              f"{r['ms_median']:6.2f} {r['sim_det_iou0.5']['recall_moving']:11.3f}", flush=True)
    results["pooled"] = {"recall": tot["hit"] / max(tot["n"], 1), "precision": tot["tp"] / max(tot["dt"], 1)}
    print(f"{'pooled':<26} {results['pooled']['recall']:11.3f} {results['pooled']['precision']:5.2f}")
    results["reliability"] = reliability(samples)
    print("score bin   detections  precision (IoU 0.5, moving >= min-size)")
    for b, n, p in results["reliability"]:
        print(f"  {b}  {n:10d}  {p:9.3f}")
    # recall here counts every true detection, also of objects cut by the image border (left out
    # of the pooled recall above), so it reads slightly higher
    print("min score   precision  recall (IoU 0.5, moving >= min-size; what min_confirmed_score would give)")
    sc = np.concatenate([x for _, x, _ in samples])
    lab = np.concatenate([y for _, _, y in samples])
    for thr in (0.0, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8):
        m = sc >= thr
        t, f = int((lab[m] == 1).sum()), int((lab[m] == 0).sum())
        print(f"  {thr:.1f}       {t / max(t + f, 1):9.3f}  {t / max(tot['n'], 1):6.3f}")
    if args.calibrate:
        w = fit_score(samples)
        results["score_weights"] = w
        print(f"  score_weights: {w}")
    if args.e2e:
        with tempfile.TemporaryDirectory() as tmp:
            e = end_to_end([Path(f) for f in args.recordings], cfg, Path(tmp))
        results["end_to_end"] = e
        print(f"{'app end to end':<26} {'MOTA':>6} {'HOTA':>6} {'IDF1':>6} {'fps':>6} {'cpufps':>6} {'tracks':>6}")
        for name, v in e["per_recording"].items():
            print(f"{name:<26} {v['MOTA']:6.1f} {v['HOTA']:6.1f} {v['IDF1']:6.1f} {v['fps']:6.1f} {v['cpu_fps']:6.1f} "
                  f"{v['tracks_created']:6d}")
        c = e["combined"]
        print(f"{'combined':<26} {c['MOTA']:6.1f} {c['HOTA']:6.1f} {c['IDF1']:6.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
