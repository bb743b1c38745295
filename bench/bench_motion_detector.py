"""Quality and cost of the weight-free motion detector on generated recordings.

    python bench/bench_motion_detector.py                          # the shipped recordings
    python bench/bench_motion_detector.py /tmp/rec_a /tmp/rec_b    # any companion.sim folders
    python bench/bench_motion_detector.py --cmc image --json out.json --set motion.frames=2

Per recording (video.mp4 + frames.csv + flight.tlog + camera.yaml + gt/gt.txt + gt_world.csv):

* camera motion per frame from the telemetry (``--cmc telemetry``, default: flight.tlog →
  TelemetryStore → homography at frames.csv stamps − meta.json ``capture_delay_s``) or from the
  image (``--cmc image``, sparse flow); its cost is not in the detector's ms/frame;
* ground truth split by ground speed (gt_world.csv, central difference over ±3 frames): a gt row
  is *moving* when its target moves ≥ ``--min-speed`` m/s at that frame, else *static* (parked
  cars, stopped pedestrians — a frame-difference detector cannot see them);
* recall of moving rows and of static rows, and precision, at IoU 0.3 and 0.5 (one-to-one
  Hungarian matching per frame against all gt rows; a detection matched to a static row counts
  neither as a true nor as a false positive); the first ``--skip`` frames (no history) and gt
  boxes cut by the image border are left out of recall;
* ms/frame of ``detect`` (median and p90; ``cv2`` threads as the machine has);
* HOTA of ``dmtrack.Tracker`` (configs/tracker.yaml, the same camera motion) on the motion
  detections and on the generator's simulated ``det.txt``: against all gt rows ("HOTA all") and
  against the moving rows only ("HOTA moving": static rows become distractors, class 7, so boxes
  on them are neither rewarded nor punished).

No tuning happens here; defaults are chosen on recordings generated with other seeds than those
reported (see configs/detector.yaml).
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
from dmtrack import Tracker  # noqa: E402
from dmtrack.boxes import iou_matrix  # noqa: E402
from dmtrack.config import load_tracker_config  # noqa: E402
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


def make_cmc(rec: Recording, kind: str):
    cam = load_camera_yaml(rec.folder / "camera.yaml")
    if kind == "image":
        return make_cmc_source("image", camera=cam)
    from mav.logs import load_tlog_store
    from mav.telemetry import TelemetryConfig

    g = rec.meta.get("gimbal") and rec.meta["ids"]["gimbal"]
    store = load_tlog_store(rec.folder / "flight.tlog", TelemetryConfig(gimbal=tuple(g)) if g else TelemetryConfig())
    return make_cmc_source("telemetry", pose_provider=store.pose_at, camera=cam,
                           latency_s=rec.meta["capture_delay_s"])


def camera_motions(rec: Recording, kind: str) -> tuple[list[np.ndarray | None], list]:
    """(H per frame (frame 1 first), gray frames (H, W) uint8). The detector is timed on the gray
    frame (a Frame's gray is computed once per frame and shared with the image CMC)."""
    src = FileSource(rec.folder / "video.mp4", frame_times=rec.folder / "frames.csv")
    cmc = make_cmc(rec, kind)
    Hs, frames = [], []
    while True:
        fr = src.read()
        if fr is None:
            break
        H, _ = cmc.motion_for_frame(fr.index, fr.time, fr.gray)
        Hs.append(H)
        frames.append(fr.gray)
    return Hs, frames


def run_detector(det, frames, Hs) -> tuple[list[Detections], np.ndarray]:
    out, ms = [], []
    for fr, H in zip(frames, Hs):
        t0 = time.perf_counter()
        d = det.detect(fr, camera_motion=H)
        ms.append((time.perf_counter() - t0) * 1e3)
        out.append(d)
    return out, np.array(ms)


def match_counts(rec: Recording, dets: list[tuple[np.ndarray, np.ndarray]], thr: float, min_speed: float,
                 skip: int, border: float = 2.0) -> dict:
    """Recall (moving / static gt rows) and precision at IoU >= thr; dets[k] = (xyxy, scores) of frame k+1."""
    W, H = rec.width, rec.height
    inside = ((rec.gt_xyxy[:, 0] >= border) & (rec.gt_xyxy[:, 1] >= border)
              & (rec.gt_xyxy[:, 2] <= W - border) & (rec.gt_xyxy[:, 3] <= H - border))
    moving = rec.gt_speed >= min_speed
    n = dict(mov=0, mov_hit=0, sta=0, sta_hit=0, tp=0, fp=0)
    for k, (xyxy, _) in enumerate(dets):
        fr = k + 1
        if fr <= skip:
            continue
        g = np.flatnonzero(rec.gt_frame == fr)
        gi = inside[g]
        n["mov"] += int((moving[g] & gi).sum())
        n["sta"] += int((~moving[g] & gi).sum())
        if len(xyxy) == 0:
            continue
        if len(g) == 0:
            n["fp"] += len(xyxy)
            continue
        iou = iou_matrix(rec.gt_xyxy[g], xyxy)
        r, c = linear_sum_assignment(-np.where(iou >= thr, iou, 0.0))
        ok = iou[r, c] >= thr
        r, c = r[ok], c[ok]
        mv = moving[g][r]
        n["mov_hit"] += int((mv & gi[r]).sum())
        n["sta_hit"] += int((~mv & gi[r]).sum())
        n["tp"] += int(mv.sum())
        n["fp"] += len(xyxy) - len(c)
    return {"recall_moving": n["mov_hit"] / max(n["mov"], 1), "recall_static": n["sta_hit"] / max(n["sta"], 1),
            "precision": n["tp"] / max(n["tp"] + n["fp"], 1), "gt_moving": n["mov"], "gt_static": n["sta"],
            "dets_per_frame": (n["tp"] + n["fp"]) / max(len(dets) - skip, 1)}


def track_hota(rec: Recording, dets: list[tuple[np.ndarray, np.ndarray]], Hs, min_speed: float, tmp: Path,
               tag: str) -> dict:
    """HOTA of dmtrack.Tracker on dets (per frame), against all gt rows and the moving ones only."""
    cfg_path = ROOT / "configs" / "tracker.yaml"
    tracker = Tracker(load_tracker_config(cfg_path) if cfg_path.is_file() else None)
    lines = []
    for k, ((xyxy, scores), H) in enumerate(zip(dets, Hs)):
        arr = np.column_stack([xyxy, scores, np.zeros(len(scores))]) if len(scores) else np.zeros((0, 6))
        for t in tracker.update(Detections.from_array(arr), frame_time=float(rec.stamps[k]), camera_motion=H):
            x1, y1, x2, y2 = t.xyxy
            lines.append(f"{k + 1},{t.track_id},{x1:.2f},{y1:.2f},{x2 - x1:.2f},{y2 - y1:.2f},{t.score:.4f},-1,-1,-1")
    res = tmp / f"{tag}.txt"
    res.write_text("\n".join(lines) + "\n")
    from dmtrack.eval import evaluate_mot

    gt_all = rec.folder / "gt" / "gt.txt"
    gt_rows = gt_all.read_text().splitlines()
    moving = rec.gt_speed >= min_speed
    mov_gt = tmp / f"{tag}_moving_gt" / "gt" / "gt.txt"
    mov_gt.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for line, mv in zip(gt_rows, moving):
        f = line.split(",")
        if not mv:
            f[7] = "7"          # static_person: a distractor, neither scored nor punished
        out.append(",".join(f))
    mov_gt.write_text("\n".join(out) + "\n")
    h_all = evaluate_mot(gt_all, res).combined
    h_mov = evaluate_mot(mov_gt, res).combined
    return {"hota_all": float(h_all["HOTA"]), "hota_moving": float(h_mov["HOTA"]),
            "idf1_moving": float(h_mov.get("IDF1", np.nan)), "mota_moving": float(h_mov.get("MOTA", np.nan))}


def sim_dets(rec: Recording) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for fr in range(1, rec.frames + 1):
        m = rec.det_frame == fr
        out.append((rec.det_rows[m, :4], rec.det_rows[m, 4]))
    return out


def evaluate(folder, config: MotionConfig, cmc: str = "telemetry", min_speed: float = 0.5, skip: int = 10,
             hota: bool = True, tmp: Path | None = None, cache: dict | None = None) -> dict:
    rec = load_recording(folder)
    key = (str(folder), cmc)
    if cache is not None and key in cache:
        Hs, frames = cache[key]
    else:
        Hs, frames = camera_motions(rec, cmc)
        if cache is not None:
            cache[key] = (Hs, frames)
    det = MotionDetector(config)
    out, ms = run_detector(det, frames, Hs)
    dets = [(d.xyxy, d.scores) for d in out]
    r = {"recording": str(folder), "size": f"{rec.width}x{rec.height}", "frames": rec.frames, "cmc": cmc,
         "ms_median": float(np.median(ms[skip:])), "ms_p90": float(np.percentile(ms[skip:], 90))}
    for thr in (0.3, 0.5):
        r[f"iou{thr}"] = match_counts(rec, dets, thr, min_speed, skip)
    r["sim_det_iou0.5"] = match_counts(rec, sim_dets(rec), 0.5, min_speed, skip)
    if hota:
        tmp = tmp or Path(tempfile.mkdtemp())
        tag = Path(folder).name
        r["tracker_motion"] = track_hota(rec, dets, Hs, min_speed, tmp, f"{tag}_motion")
        r["tracker_simdet"] = track_hota(rec, sim_dets(rec), Hs, min_speed, tmp, f"{tag}_simdet")
    return r


def _override(cfg: MotionConfig, sets: list[str]) -> MotionConfig:
    import dataclasses

    import yaml

    ch = {}
    for s in sets:
        k, v = s.split("=", 1)
        ch[k.removeprefix("motion.")] = yaml.safe_load(v)
    return dataclasses.replace(cfg, **ch)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recordings", nargs="*", default=DEFAULT_RECORDINGS)
    ap.add_argument("--cmc", choices=("telemetry", "image"), default="telemetry")
    ap.add_argument("--config", default=str(ROOT / "configs" / "detector.yaml"),
                    help="detector.yaml ('' = built-in defaults)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a motion field")
    ap.add_argument("--min-speed", type=float, default=0.5, help="m/s on the ground for a gt row to count as moving")
    ap.add_argument("--skip", type=int, default=10, help="leading frames left out of the statistics")
    ap.add_argument("--no-hota", action="store_true")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    cfg = load_detector_config(args.config).motion if args.config else MotionConfig()
    cfg = _override(cfg, args.set)
    results = {"config": cfg.__dict__, "cv2_threads": cv2.getNumThreads(), "recordings": []}
    hdr = (f"{'recording':<28} {'size':>9} {'R@.3 mov':>8} {'R@.3 sta':>8} {'P@.3':>5} {'R@.5 mov':>8} {'P@.5':>5} "
           f"{'det/f':>5} {'ms med':>6} {'ms p90':>6} {'HOTA mov':>8} {'(simdet)':>8} {'HOTA all':>8} {'(simdet)':>8}")
    print(hdr)
    for folder in args.recordings:
        r = evaluate(folder, cfg, args.cmc, args.min_speed, args.skip, hota=not args.no_hota)
        results["recordings"].append(r)
        a, b = r["iou0.3"], r["iou0.5"]
        tm, ts = r.get("tracker_motion", {}), r.get("tracker_simdet", {})
        print(f"{Path(folder).name:<28} {r['size']:>9} {a['recall_moving']:8.3f} {a['recall_static']:8.3f} "
              f"{a['precision']:5.2f} {b['recall_moving']:8.3f} {b['precision']:5.2f} {a['dets_per_frame']:5.1f} "
              f"{r['ms_median']:6.2f} {r['ms_p90']:6.2f} {tm.get('hota_moving', np.nan):8.3f} "
              f"{ts.get('hota_moving', np.nan):8.3f} {tm.get('hota_all', np.nan):8.3f} {ts.get('hota_all', np.nan):8.3f}",
              flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
