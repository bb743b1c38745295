"""The paper's ablation tables (motion model, fusion, matching, cumulative) re-measured on the UAV
benchmark suite and the real TUD pair, plus full DMTrack against every peer of bench_trackers.py.

    python bench/make_suite.py --legacy --no-video   # once, if bench/out/suite/ is missing
    python bench/bench_ablations.py            # everything (~5 min on 2 shared cores)
    python bench/bench_ablations.py --no-peers --inputs tud
    python bench/bench_ablations.py --json bench/out/ablations/results.json
    python bench/bench_ablations.py --make-heldout --suite bench/out/suite_heldout --json \
        bench/out/ablations/results_heldout.json   # the suite's presets with seeds + 2000 (see below)

Inputs
  suite   bench/out/suite/*/ (det.txt, gt/gt.txt, meta.json, frames.csv, flight.tlog, camera.yaml):
          synthetic UAV recordings, run twice per configuration:
            "suite+CMC"  camera motion from telemetry: mav.logs.load_tlog_store(flight.tlog) ->
                         make_cmc_source("telemetry", pose_provider=store.pose_at, camera=camera.yaml,
                         latency_s=meta["capture_delay_s"]) (the latency is *known* here: the
                         generator's capture delay), H per frame at frames.csv's stamp;
            "suite"      no camera motion (reference; what the peers get).
          The shipped weights were trained on `dmtrack-sim --trajectories 40 --seed 0` per preset, i.e.
          seeds 0..39 of the same presets: bench/make_suite.py's seeds 1..10 are among them (same gt
          trajectories; the 1500 training tracks are a random subset). --make-heldout writes the same
          10 suite entries with seed + 2000 (never trained on, distinct from bench_motion's 1000..1009)
          into --suite (default bench/out/suite_heldout when --make-heldout is given), no video.
  TUD     ../shared/data/mot15/TUD-Campus and TUD-Stadtmitte (real det.txt + gt.txt, 25 fps, static
          camera, no CMC). Evaluation data only: nothing here is tuned on it.

Configurations (TrackerConfig defaults otherwise: ByteTrack lifecycle, IoU gate 0.3, shipped weights
dmtrack/weights/<motion>.pt, frame rate from the sequence, frame_time from frames.csv / frame/fps):
  (a) motion    KF / LSTM / Mamba / DeformMamba       fusion none, assoc iou
  (b) fusion    DeformMamba with none / average / gate   assoc iou
  (c) matching  DeformMamba + gate with iou / sigma / uam
  (d) cumulative KF+IoU -> +DeformMamba -> +MotionGate -> +uam matching (rows of a, b, c)
  plus KF + uam (the current configs/tracker.yaml default) for reference.

Scores: dmtrack.eval.evaluate_mot (TrackEval HOTA / CLEAR / Identity); each input group is scored
combined over its sequences. Beside HOTA, MOTA, IDF1, IDSW the table gives FP, FN, Frag and a
coasting diagnostic computed from the output alone: a "recovery" is a track id that disappears from
the output for >= 1 frame (coasting, unmatched) and comes back; it is "right" when the gt object
matched to the id (IoU >= 0.5, per-frame Hungarian) before the gap is the one matched after it,
"wrong" when both are matched and differ. CPU ms/frame (time.process_time around update) is given
for orientation only; bench/bench_full_speed.py is the speed benchmark.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(BENCH))

import bench_trackers as bt  # noqa: E402
import peers  # noqa: E402

OUT = BENCH / "out" / "ablations"
SUITE = BENCH / "out" / "suite"
_EMPTY = np.zeros((0, 6))

# name -> (motion, fusion, assoc)
CONFIGS: dict[str, tuple[str, str, str]] = {
    "KF+IoU": ("kalman", "none", "iou"),
    "LSTM+IoU": ("lstm", "none", "iou"),
    "Mamba+IoU": ("mamba", "none", "iou"),
    "Deform+IoU": ("deform", "none", "iou"),
    "Deform+avg+IoU": ("deform", "average", "iou"),
    "Deform+gate+IoU": ("deform", "gate", "iou"),
    "Deform+gate+sigma": ("deform", "gate", "sigma"),
    "Deform+gate+uam (full)": ("deform", "gate", "uam"),
    "KF+uam (current default)": ("kalman", "none", "uam"),
}
TABLES = [
    ("(a) Motion model (fusion none, assoc IoU)", [
        ("KF", "KF+IoU"), ("LSTM", "LSTM+IoU"), ("Mamba", "Mamba+IoU"), ("DeformMamba", "Deform+IoU")]),
    ("(b) Fusion (DeformMamba, assoc IoU)", [
        ("Mamba only (none)", "Deform+IoU"), ("average", "Deform+avg+IoU"), ("MotionGate", "Deform+gate+IoU")]),
    ("(c) Matching (DeformMamba + MotionGate)", [
        ("IoU only", "Deform+gate+IoU"), ("sigma (Penalty) only", "Deform+gate+sigma"),
        ("uncertainty-aware (0.7 IoU + 0.2 Trend + 0.1 Penalty)", "Deform+gate+uam (full)")]),
    ("(d) Cumulative", [
        ("KF + IoU", "KF+IoU"), ("+ DeformMamba", "Deform+IoU"), ("+ MotionGate", "Deform+gate+IoU"),
        ("+ uam matching (full DMTrack)", "Deform+gate+uam (full)"),
        ("ref: KF + uam (current default)", "KF+uam (current default)")]),
]
PAPER = {  # VisDrone-MOT test, MOTA / IDF1 (DESIGN.md §1)
    "KF+IoU": (35.7, 48.3), "LSTM+IoU": (37.5, 49.8), "Mamba+IoU": (39.8, 51.6), "Deform+IoU": (41.8, 54.8),
    "Deform+avg+IoU": (42.1, 54.6), "Deform+gate+IoU": (44.6, 58.2), "Deform+gate+uam (full)": (47.8, 61.7),
}


@dataclass
class Seq:
    name: str
    group: str            # "suite" | "TUD"
    det_path: Path
    gt_path: Path
    fps: float
    width: int
    height: int
    frames: int
    dets: dict[int, np.ndarray] = field(default_factory=dict)
    times: np.ndarray | None = None          # frame stamps (s), index f-1
    H: list | None = None                    # camera motion per frame (index f-1), None entries allowed
    cmc_counts: dict | None = None


# --- inputs ---------------------------------------------------------------------------------------

def make_heldout(out: Path) -> None:
    """make_suite.SUITE with seed + 2000, no video, into out (skips existing recordings)."""
    import make_suite
    from companion.sim import generate, get_preset

    for preset, seed, over in make_suite.SUITE:
        if "attitude_from" in over and not Path(over["attitude_from"]).is_file():
            continue
        seed = seed + 2000
        name = f"{preset}_{seed:04d}" + ("_real" if "attitude_from" in over else "")
        if (out / name / "meta.json").exists():
            continue
        cfg = get_preset(preset, seed=seed, frames=300, video=False,
                         command_line=f"bench/bench_ablations.py --make-heldout ({preset}, seed {seed}, {over})", **over)
        generate(cfg, out / name)


def load_suite(notes: list[str], suite: Path = SUITE) -> list[Seq]:
    import mav.logs
    from dmtrack.geometry.camera import load_camera_yaml
    from dmtrack.geometry.cmc import make_cmc_source

    seqs = []
    if not suite.is_dir():
        notes.append(f"{suite} missing: run python bench/make_suite.py --legacy --no-video")
        return seqs
    for d in sorted(p for p in suite.iterdir() if p.is_dir()):
        need = [d / "det.txt", d / "gt" / "gt.txt", d / "meta.json", d / "frames.csv", d / "flight.tlog",
                d / "camera.yaml"]
        if not all(f.exists() for f in need):
            notes.append(f"skipped suite/{d.name}: missing {', '.join(f.name for f in need if not f.exists())}")
            continue
        meta = json.loads((d / "meta.json").read_text())
        ft = np.loadtxt(d / "frames.csv", delimiter=",", skiprows=1, ndmin=2)
        frames = int(meta["frames"])
        times = np.full(frames, np.nan)
        times[ft[:, 0].astype(int) - 1] = ft[:, 1]
        store = mav.logs.load_tlog_store(d / "flight.tlog")
        cmc = make_cmc_source("telemetry", pose_provider=store.pose_at, camera=load_camera_yaml(d / "camera.yaml"),
                              latency_s=float(meta["capture_delay_s"]))
        H = [cmc.motion_for_frame(f, float(times[f - 1]))[0] for f in range(1, frames + 1)]
        s = Seq(d.name, "suite", need[0], need[1], float(meta.get("fps", 30.0)), int(meta["width"]),
                int(meta["height"]), frames, times=times, H=H,
                cmc_counts={"frames_with_H": sum(h is not None for h in H), "latency_s": meta["capture_delay_s"],
                            "reasons": dict(cmc.reasons)})
        s.dets = bt.read_mot_dets(s.det_path, frames)
        seqs.append(s)
    return seqs


def load_tud(notes: list[str]) -> list[Seq]:
    seqs = []
    for name, (frames, fps, w, h) in bt.TUD.items():
        d = bt.MOT15 / name
        if not (d / "det.txt").exists() or not (d / "gt.txt").exists():
            notes.append(f"skipped {name}: {d} not found")
            continue
        s = Seq(name, "TUD", d / "det.txt", d / "gt.txt", fps, w, h, frames,
                times=np.arange(1, frames + 1) / fps)
        s.dets = bt.read_mot_dets(s.det_path, frames)
        seqs.append(s)
    return seqs


# --- running --------------------------------------------------------------------------------------

def run_dmtrack(cfg_name: str, seq: Seq, use_cmc: bool, warm: dict) -> tuple[np.ndarray, float]:
    """One fresh tracker over the sequence. Returns rows (R, 6) [frame, id, x1, y1, x2, y2] and CPU
    ms/frame of the update calls (process_time). The motion model is built once per config (warm)
    and shared: LearnedMotion is stateless between calls, so a fresh Tracker around it is a fresh run."""
    from dmtrack import Detections, Tracker, TrackerConfig

    motion, fusion, assoc = CONFIGS[cfg_name]
    cfg = TrackerConfig(motion=motion, fusion=fusion, assoc=assoc, frame_rate=float(seq.fps))
    key = (motion, fusion)
    if key not in warm:
        warm[key] = Tracker(cfg).motion
    tracker = Tracker(cfg, motion_model=warm[key])
    inputs = [Detections.from_array(seq.dets.get(f, _EMPTY)) for f in range(1, seq.frames + 1)]
    rows, cpu = [], 0.0
    for f, det in enumerate(inputs, start=1):
        H = seq.H[f - 1] if (use_cmc and seq.H is not None) else None
        c0 = time.process_time()
        tracks = tracker.update(det, frame_time=float(seq.times[f - 1]), camera_motion=H)
        cpu += time.process_time() - c0
        for t in tracks:
            rows.append((f, t.track_id, *t.xyxy))
    return (np.array(rows, dtype=np.float64).reshape(-1, 6), 1000.0 * cpu / seq.frames)


def run_peer(name: str, seq: Seq) -> tuple[np.ndarray, float]:
    adapter = peers.make_tracker(name, seq.fps, (seq.width, seq.height))
    rows, cpu = [], 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for f in range(1, seq.frames + 1):
            native = adapter.prepare(seq.dets.get(f, _EMPTY))
            c0 = time.process_time()
            out = adapter.step(native, adapter.frame)
            cpu += time.process_time() - c0
            res = adapter.postprocess(out)
            for r in res:
                rows.append((f, r[4], *r[:4]))
    return np.array(rows, dtype=np.float64).reshape(-1, 6), 1000.0 * cpu / seq.frames


# --- scoring --------------------------------------------------------------------------------------

KEYS = ("HOTA", "MOTA", "IDF1", "IDSW", "FP", "FN", "Frag", "DetA", "AssA")


def score_group(pairs: dict[str, tuple[Path, Path]]) -> dict:
    from dmtrack.eval import evaluate_mot

    with tempfile.TemporaryDirectory(prefix="bench_abl_") as tmp:
        tmp = Path(tmp)
        (tmp / "res").mkdir()
        for seq, (gt, res) in pairs.items():
            (tmp / "gt" / seq).mkdir(parents=True)
            os.symlink(Path(gt).resolve(), tmp / "gt" / seq / "gt.txt")
            os.symlink(Path(res).resolve(), tmp / "res" / f"{seq}.txt")
        r = evaluate_mot(tmp / "gt", tmp / "res")
    pick = lambda sc: {k: (int(sc[k]) if k in ("IDSW", "FP", "FN", "Frag") else float(sc[k])) for k in KEYS}
    out = {s: pick(sc) for s, sc in r.sequences.items()}
    out["COMBINED"] = pick(r.combined)
    return out


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    x1 = np.maximum(a[:, None, 0], b[None, :, 0]); y1 = np.maximum(a[:, None, 1], b[None, :, 1])
    x2 = np.minimum(a[:, None, 2], b[None, :, 2]); y2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    aa = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1]); ab = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / np.maximum(aa[:, None] + ab[None, :] - inter, 1e-9)


_GT_CACHE: dict[Path, dict[int, tuple[np.ndarray, np.ndarray]]] = {}


def _gt_by_frame(path: Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    if path not in _GT_CACHE:
        g = np.loadtxt(path, delimiter=",", ndmin=2)
        g = g[g[:, 6].astype(int) != 0]
        out = {}
        for f in np.unique(g[:, 0]).astype(int):
            r = g[g[:, 0] == f]
            out[f] = (r[:, 1].astype(int), np.column_stack([r[:, 2], r[:, 3], r[:, 2] + r[:, 4], r[:, 3] + r[:, 5]]))
        _GT_CACHE[path] = out
    return _GT_CACHE[path]


def recoveries(rows: np.ndarray, gt_path: Path) -> dict:
    """Coast-and-recover events of the output ids, checked against the gt (module docstring)."""
    from scipy.optimize import linear_sum_assignment

    gt = _gt_by_frame(gt_path)
    match: dict[tuple[int, int], int] = {}     # (frame, track id) -> gt id
    for f in np.unique(rows[:, 0]).astype(int):
        r = rows[rows[:, 0] == f]
        if f not in gt:
            continue
        gids, gb = gt[f]
        iou = _iou(r[:, 2:6], gb)
        ri, gi = linear_sum_assignment(-iou)
        for a, b in zip(ri, gi):
            if iou[a, b] >= 0.5:
                match[(f, int(r[a, 1]))] = int(gids[b])
    n = right = wrong = gap_sum = 0
    for tid in np.unique(rows[:, 1]).astype(int):
        fr = np.sort(rows[rows[:, 1] == tid, 0].astype(int))
        for f0, f1 in zip(fr[:-1], fr[1:]):
            if f1 - f0 > 1:
                n += 1
                gap_sum += f1 - f0 - 1
                g0, g1 = match.get((f0, tid)), match.get((f1, tid))
                if g0 is not None and g1 is not None:
                    right += g0 == g1
                    wrong += g0 != g1
    return {"recoveries": n, "right": right, "wrong": wrong, "mean_gap": gap_sum / n if n else 0.0}


def _matches(rows: np.ndarray, gt_path: Path) -> dict[tuple[int, int], int]:
    """(frame, track id) -> gt id, per-frame Hungarian on IoU, pairs at IoU >= 0.5."""
    from scipy.optimize import linear_sum_assignment

    gt = _gt_by_frame(gt_path)
    match = {}
    for f in np.unique(rows[:, 0]).astype(int):
        if f not in gt:
            continue
        r = rows[rows[:, 0] == f]
        gids, gb = gt[f]
        iou = _iou(r[:, 2:6], gb)
        ri, gi = linear_sum_assignment(-iou)
        for a, b in zip(ri, gi):
            if iou[a, b] >= 0.5:
                match[(f, int(r[a, 1]))] = int(gids[b])
    return match


class _DiagMotion:
    """Wraps a learned MotionModel inside the tracker and records, per call, the track ids and
    states with the Kalman prior box and the learned (returned) box: both predictions of the same
    track from the same history, so they can be compared with the true box."""

    def __init__(self, inner) -> None:
        self.inner, self.history_length, self.tracker, self.log = inner, inner.history_length, None, []

    def predict(self, histories, lengths, kalman_state, kalman_sigma):
        state, sigma = self.inner.predict(histories, lengths, kalman_state, kalman_sigma)
        t = self.tracker._tracks   # diagnostic only: the rows of the call are the tracker's rows
        self.log.append((self.tracker.frame_index, t.ids.copy(), t.state.copy(), t.confirmed.copy(),
                         np.array(kalman_state[:, :4]), np.array(state[:, :4]), np.array(histories[:, -1, :4]),
                         np.array(lengths)))
        return state, sigma


def diag_prediction(cfg_name: str, seqs: list[Seq], use_cmc: bool, warm: dict) -> dict:
    """In-tracker prediction quality: IoU and centre error (px) of the Kalman prior and of the learned
    prediction with the true box, for confirmed tracks that were matched in the previous frame
    ('tracked') and for coasting ones ('lost', by frames since the last match). A track's gt object
    is the one matched to its id (IoU >= 0.5) in its latest output frame."""
    from dmtrack import Tracker, TrackerConfig
    from dmtrack.boxes import state_to_xyxy
    from dmtrack.types import TrackState

    motion, fusion, assoc = CONFIGS[cfg_name]
    cfg = TrackerConfig(motion=motion, fusion=fusion, assoc=assoc)
    key = (motion, fusion)
    if key not in warm:
        warm[key] = Tracker(cfg.replace(frame_rate=30.0)).motion
    acc: dict[str, list] = {}
    for s in seqs:
        dm = _DiagMotion(warm[key])
        tracker = Tracker(cfg.replace(frame_rate=float(s.fps)), motion_model=dm)
        dm.tracker = tracker
        rows = []
        for f in range(1, s.frames + 1):
            H = s.H[f - 1] if (use_cmc and s.H is not None) else None
            for t in tracker.update(s.dets.get(f, _EMPTY), frame_time=float(s.times[f - 1]), camera_motion=H):
                rows.append((f, t.track_id, *t.xyxy))
        rows = np.array(rows).reshape(-1, 6)
        match = _matches(rows, s.gt_path)
        last_gt: dict[int, tuple[int, int]] = {}   # id -> (frame, gt id) of its latest match before f
        by_frame: dict[int, list] = {}
        for (f, tid), g in match.items():
            by_frame.setdefault(f, []).append((tid, g))
        gt = _gt_by_frame(s.gt_path)
        for f, ids, st, conf, kal, lrn, last, hlen in dm.log:   # predictions for frame f, matches up to f-1
            for fr in range(f - 1, f):
                for tid, g in by_frame.get(fr, []):
                    last_gt[tid] = (fr, g)
            if f not in gt:
                continue
            gids, gb = gt[f]
            kb, lb = state_to_xyxy(kal), state_to_xyxy(lrn)
            prev = gt.get(f - 1)
            for i, tid in enumerate(ids):
                if not conf[i] and st[i] == TrackState.NEW and prev is not None:
                    # unconfirmed (not in the output): its object is the gt best overlapping its last box
                    ov = _iou(state_to_xyxy(last[i:i + 1]), prev[1])[0]
                    j = np.flatnonzero(gids == prev[0][int(np.argmax(ov))]) if ov.max() >= 0.5 else []
                    if len(j):
                        box = gb[j[:1]]
                        c = 0.5 * (box[0, :2] + box[0, 2:])
                        ck, cl = 0.5 * (kb[i, :2] + kb[i, 2:]), 0.5 * (lb[i, :2] + lb[i, 2:])
                        acc.setdefault("new (unconfirmed)", []).append(
                            (_iou(kb[i:i + 1], box)[0, 0], _iou(lb[i:i + 1], box)[0, 0],
                             np.hypot(*(ck - c)), np.hypot(*(cl - c))))
                    continue
                if not conf[i] or int(tid) not in last_gt:
                    continue
                fr, g = last_gt[int(tid)]
                j = np.flatnonzero(gids == g)
                if not len(j):
                    continue
                box = gb[j[:1]]
                gap = f - 1 - fr
                if st[i] == TrackState.TRACKED and gap == 0:
                    cat = "tracked"
                elif st[i] == TrackState.LOST:
                    cat = "lost 1-3" if gap <= 3 else ("lost 4-10" if gap <= 10 else "lost >10")
                else:
                    continue
                c = 0.5 * (box[0, :2] + box[0, 2:])
                ck, cl = 0.5 * (kb[i, :2] + kb[i, 2:]), 0.5 * (lb[i, :2] + lb[i, 2:])
                acc.setdefault(cat, []).append((_iou(kb[i:i + 1], box)[0, 0], _iou(lb[i:i + 1], box)[0, 0],
                                                np.hypot(*(ck - c)), np.hypot(*(cl - c))))
    out = {}
    for cat in ("new (unconfirmed)", "tracked", "lost 1-3", "lost 4-10", "lost >10"):
        a = np.array(acc.get(cat, [])).reshape(-1, 4)
        out[cat] = {"n": len(a), **({"iou_kalman": float(a[:, 0].mean()), "iou_learned": float(a[:, 1].mean()),
                                     "err_kalman_px": float(np.median(a[:, 2])),
                                     "err_learned_px": float(np.median(a[:, 3])),
                                     "gate_miss_kalman": float((a[:, 0] < 0.3).mean()),
                                     "gate_miss_learned": float((a[:, 1] < 0.3).mean())} if len(a) else {})}
    return out


def write_rows(path: Path, rows: np.ndarray) -> Path:
    return bt.write_mot_result(path, rows)


# --- report ---------------------------------------------------------------------------------------

def fmt_row(label: str, s: dict, rec: dict | None, cpu: float | None, paper=None) -> str:
    p = f" | {paper[0]:.1f} / {paper[1]:.1f}" if paper else " | –"
    r = f" | {rec['recoveries']} ({rec['right']}/{rec['wrong']})" if rec else " | –"
    c = f" | {cpu:.2f}" if cpu is not None else " | –"
    return (f"| {label} | {s['HOTA']:.1f} | {s['MOTA']:.1f} | {s['IDF1']:.1f} | {s['IDSW']} | {s['FP']} | "
            f"{s['FN']} | {s['Frag']} | {s['AssA']:.1f}{r}{c}{p} |")


HEADER = ("| config | HOTA | MOTA | IDF1 | IDSW | FP | FN | Frag | AssA | recoveries (right/wrong) | CPU ms/frame "
          "| paper MOTA / IDF1 |\n| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--inputs", default="suite,tud", help="comma-separated: suite, tud")
    p.add_argument("--configs", default=",".join(CONFIGS), help="comma-separated config names")
    p.add_argument("--no-peers", action="store_true", help="skip the peer comparison on the suite")
    p.add_argument("--peers", default=",".join(n for n in peers.TRACKERS if n != "dmtrack"))
    p.add_argument("--suite", default=None, help="folder of UAV recordings (default bench/out/suite)")
    p.add_argument("--make-heldout", action="store_true", help="first write the held-out suite (seeds + 2000)")
    p.add_argument("--diag", default=None,
                   help="comma-separated learned configs: only the in-tracker prediction diagnostic")
    p.add_argument("--json", default=str(OUT / "results.json"), help="all numbers as JSON")
    a = p.parse_args(argv)
    suite = Path(a.suite) if a.suite else (BENCH / "out" / "suite_heldout" if a.make_heldout else SUITE)
    out_root = OUT if suite == SUITE else OUT / suite.name
    if a.make_heldout:
        make_heldout(suite)
    inputs = set(a.inputs.split(","))
    cfg_names = [c for c in a.configs.split(",") if c]
    for c in cfg_names:
        if c not in CONFIGS:
            p.error(f"unknown config {c!r}; valid: {', '.join(CONFIGS)}")
    notes: list[str] = []
    t_start = time.time()
    seqs = (load_suite(notes, suite) if "suite" in inputs else []) + (load_tud(notes) if "tud" in inputs else [])
    settings = []   # (setting name, group, use_cmc)
    if any(s.group == "suite" for s in seqs):
        settings += [("suite+CMC", "suite", True), ("suite", "suite", False)]
    if any(s.group == "TUD" for s in seqs):
        settings += [("TUD", "TUD", False)]

    print("# Ablations\n")
    print(f"suite: {suite}")
    print(f"machine: {bt.machine()}; load average at start {os.getloadavg()[0]:.2f}")
    import torch
    print(f"torch {torch.__version__}, torch threads {torch.get_num_threads()} (learned models run 1 thread)")
    for s in seqs:
        extra = ""
        if s.cmc_counts:
            extra = (f", CMC telemetry H on {s.cmc_counts['frames_with_H']}/{s.frames} frames, "
                     f"latency {s.cmc_counts['latency_s']} s (meta.json capture_delay_s)")
        print(f"sequence {s.group}/{s.name}: {s.frames} frames @ {s.fps:g} fps, "
              f"{sum(len(d) for d in s.dets.values()) / s.frames:.1f} det/frame{extra}")
    for n in notes:
        print(f"note: {n}")

    results: dict = {"settings": {}, "peers": {}, "machine": bt.machine()}
    warm: dict = {}
    if a.diag:
        print("\n### In-tracker prediction: Kalman prior vs learned prediction against the true box\n")
        print("mean IoU / median centre error px / share of IoU < 0.3 (outside the match gate); 'lost k' = "
              "coasting k frames since the last match\n")
        print("| config | input | new (unconfirmed) | tracked | lost 1-3 | lost 4-10 | lost >10 |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for c in a.diag.split(","):
            for setting, group, use_cmc in settings:
                d = diag_prediction(c, [s for s in seqs if s.group == group], use_cmc, warm)
                results.setdefault("diag", {}).setdefault(c, {})[setting] = d
                cells = [f"KF {v['iou_kalman']:.3f} / {v['err_kalman_px']:.1f} / {100 * v['gate_miss_kalman']:.1f}% · "
                         f"learned {v['iou_learned']:.3f} / {v['err_learned_px']:.1f} / {100 * v['gate_miss_learned']:.1f}% "
                         f"(n {v['n']})" if v["n"] else "–" for v in d.values()]
                print(f"| {c} | {setting} | {' | '.join(cells)} |", flush=True)
        if a.json:
            Path(a.json).parent.mkdir(parents=True, exist_ok=True)
            Path(a.json).write_text(json.dumps(results, indent=1))
        return 0
    for setting, group, use_cmc in settings:
        members = [s for s in seqs if s.group == group]
        res_set = {}
        for c in cfg_names:
            cpu_tot, frames_tot, rec_tot = 0.0, 0, {"recoveries": 0, "right": 0, "wrong": 0, "gap": 0.0}
            pairs = {}
            for s in members:
                rows, cpu = run_dmtrack(c, s, use_cmc, warm)
                path = write_rows(out_root / setting.replace("+", "_") / c.split(" ")[0] / f"{s.name}.txt", rows)
                pairs[s.name] = (s.gt_path, path)
                rc = recoveries(rows, s.gt_path)
                for k in ("recoveries", "right", "wrong"):
                    rec_tot[k] += rc[k]
                rec_tot["gap"] += rc["mean_gap"] * rc["recoveries"]
                cpu_tot += cpu * s.frames
                frames_tot += s.frames
            sc = score_group(pairs)
            rec_tot["mean_gap"] = rec_tot.pop("gap") / max(rec_tot["recoveries"], 1)
            res_set[c] = {"scores": sc, "recoveries": rec_tot, "cpu_ms": cpu_tot / frames_tot}
            print(f"  {setting:10s} {c:26s} HOTA {sc['COMBINED']['HOTA']:5.1f} MOTA {sc['COMBINED']['MOTA']:5.1f} "
                  f"IDF1 {sc['COMBINED']['IDF1']:5.1f} IDSW {sc['COMBINED']['IDSW']:4d} "
                  f"cpu {cpu_tot / frames_tot:.2f} ms/frame", file=sys.stderr, flush=True)
        results["settings"][setting] = res_set

    if not a.no_peers and any(s.group == "suite" for s in seqs):
        members = [s for s in seqs if s.group == "suite"]
        for name in [n for n in a.peers.split(",") if n]:
            why = peers.available(name)
            if why:
                notes.append(f"skipped peer {name}: {why}")
                continue
            pairs, cpu_tot, frames_tot = {}, 0.0, 0
            for s in members:
                rows, cpu = run_peer(name, s)
                path = write_rows(out_root / "suite_peers" / name / f"{s.name}.txt", rows)
                pairs[s.name] = (s.gt_path, path)
                cpu_tot += cpu * s.frames
                frames_tot += s.frames
            sc = score_group(pairs)
            results["peers"][name] = {"scores": sc, "cpu_ms": cpu_tot / frames_tot}
            print(f"  peer {name:18s} HOTA {sc['COMBINED']['HOTA']:5.1f} IDF1 {sc['COMBINED']['IDF1']:5.1f}",
                  file=sys.stderr, flush=True)

    # --- tables
    for title, rows in TABLES:
        print(f"\n### {title}\n")
        for setting, _, _ in settings:
            rs = results["settings"][setting]
            if not all(c in rs for _, c in rows):
                continue
            print(f"**{setting}** (combined over its sequences)\n")
            print(HEADER)
            for label, c in rows:
                print(fmt_row(label, rs[c]["scores"]["COMBINED"], rs[c]["recoveries"], rs[c]["cpu_ms"],
                              PAPER.get(c)))
            print()
    if results["peers"]:
        full = "Deform+gate+uam (full)"
        print("\n### Full DMTrack vs peers, suite (same detections; peers have no CMC)\n")
        print("| tracker | HOTA | MOTA | IDF1 | IDSW | FP | FN | CPU ms/frame |")
        print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
        cand = []
        for setting, tag in (("suite+CMC", "DMTrack full, telemetry CMC"), ("suite", "DMTrack full, no CMC")):
            if full in results["settings"].get(setting, {}):
                r = results["settings"][setting][full]
                cand.append((tag, r["scores"]["COMBINED"], r["cpu_ms"]))
        for setting, tag in (("suite+CMC", "DMTrack KF+uam (current default), CMC"),
                             ("suite", "DMTrack KF+uam (current default), no CMC")):
            c = "KF+uam (current default)"
            if c in results["settings"].get(setting, {}):
                r = results["settings"][setting][c]
                cand.append((tag, r["scores"]["COMBINED"], r["cpu_ms"]))
        for name, r in results["peers"].items():
            cand.append((name, r["scores"]["COMBINED"], r["cpu_ms"]))
        for tag, s, cpu in cand:
            print(f"| {tag} | {s['HOTA']:.1f} | {s['MOTA']:.1f} | {s['IDF1']:.1f} | {s['IDSW']} | {s['FP']} | "
                  f"{s['FN']} | {cpu:.2f} |")
        bh = max(results["peers"].items(), key=lambda kv: kv[1]["scores"]["COMBINED"]["HOTA"])
        bi = max(results["peers"].items(), key=lambda kv: kv[1]["scores"]["COMBINED"]["IDF1"])
        print(f"\nbest peer HOTA: {bh[0]} {bh[1]['scores']['COMBINED']['HOTA']:.1f}; "
              f"best peer IDF1: {bi[0]} {bi[1]['scores']['COMBINED']['IDF1']:.1f}")
        for tag, s, _ in cand[:2]:
            print(f"{tag}: HOTA {s['HOTA'] - bh[1]['scores']['COMBINED']['HOTA']:+.1f}, "
                  f"IDF1 {s['IDF1'] - bi[1]['scores']['COMBINED']['IDF1']:+.1f} vs best peer")
        # per recording: full DMTrack (CMC / no CMC) vs the best peer on that recording
        print("\n| recording | DMTrack CMC HOTA / IDF1 | DMTrack no-CMC HOTA / IDF1 | best peer HOTA | best peer IDF1 |")
        print("| --- | ---: | ---: | ---: | ---: |")
        for s in [x for x in seqs if x.group == "suite"]:
            d1 = results["settings"]["suite+CMC"].get(full, {}).get("scores", {}).get(s.name)
            d0 = results["settings"]["suite"].get(full, {}).get("scores", {}).get(s.name)
            ph = max(results["peers"].items(), key=lambda kv: kv[1]["scores"][s.name]["HOTA"])
            pi = max(results["peers"].items(), key=lambda kv: kv[1]["scores"][s.name]["IDF1"])
            if d1 and d0:
                print(f"| {s.name} | {d1['HOTA']:.1f} / {d1['IDF1']:.1f} | {d0['HOTA']:.1f} / {d0['IDF1']:.1f} | "
                      f"{ph[1]['scores'][s.name]['HOTA']:.1f} ({ph[0]}) | {pi[1]['scores'][s.name]['IDF1']:.1f} ({pi[0]}) |")
    for n in notes:
        print(f"note: {n}")
    print(f"\nwall time {time.time() - t_start:.0f} s; load average at end {os.getloadavg()[0]:.2f}")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        results["cmc"] = {s.name: s.cmc_counts for s in seqs if s.cmc_counts}
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
