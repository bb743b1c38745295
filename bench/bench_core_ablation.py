"""Why Roboflow's ByteTrackTracker beats the ByteTrack lifecycle here: an ablation on the tune split.

    python bench/bench_core_ablation.py --make            # write the tune sequences when missing
    python bench/bench_core_ablation.py                   # every configuration (~6 min on 2 shared cores)
    python bench/bench_core_ablation.py --only "rf-bytetrack;base*;rf-like*"
    python bench/bench_core_ablation.py --suite DIR --split test   # the final measurement (test seeds)

Inputs: every folder of ``--suite`` (default bench/out/tune) with det.txt, gt/gt.txt and meta.json.
Each folder's meta.json ``seed`` must lie in the ``--split``'s seed range (tune 1000–1999, test
2000–2999, dmtrack.splits; train 0–999 is refused), so that nothing is chosen on test by accident.
``--make`` writes RECIPE (every preset, both detector models, 15/30/60 fps) with seeds 1000, 1001,
..., 300 frames, no video; ``--make --split test`` the same recipe with seeds 2000, 2001, ... (the
final measurement only).

Every configuration runs motion-only (no camera motion, no frame times: what the peers get) with
the sequence's frame rate, is scored with dmtrack.eval.evaluate_mot (TrackEval HOTA / CLEAR /
Identity) over all sequences combined, and printed as one markdown table: HOTA, DetA, AssA, MOTA,
IDF1, IDSW, and the worst per-sequence HOTA difference to Roboflow's ByteTrack (rf-bytetrack).
The dmtrack rows are TrackerConfig overrides (dmtrack.config documents each field); rows
``rf-*`` / ``boxmot-*`` are the peers of bench/peers.py, ``rf-bytetrack xcycsr`` is Roboflow's
tracker with its centre/scale/ratio Kalman state instead of its default xyxy one (the state-layout
ablation, done in the tracker that has both).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(BENCH))

import bench_trackers as bt  # noqa: E402

SUITE_DIRS = {"tune": bt.OUT / "tune", "test": bt.OUT / "core_test"}
from dmtrack.splits import SPLITS  # noqa: E402

# (preset, detector model, fps): every preset of companion.sim, both detector models, 15 / 30 / 60 fps
RECIPE = [
    ("hover", "clean", 30), ("nadir", "clean", 30), ("orbit_gimbal", "clean", 30), ("aggressive", "clean", 30),
    ("city_drift", "clean", 30), ("dense", "clean", 30), ("highway_fast", "clean", 30), ("jerky", "clean", 15),
    ("oblique", "visdrone", 30), ("orbit", "visdrone", 30), ("aggressive_gimbal", "visdrone", 30),
    ("city_drift", "visdrone", 60), ("dense", "visdrone", 30), ("highway_fast", "visdrone", 30),
    ("jerky", "visdrone", 30),
]

# The paper's profile (configs/profiles/paper.yaml: the default before issue 12), every field spelt
# out so that the rows do not move when TrackerConfig's defaults do.
PAPER = {"motion": "deform", "fusion": "gate", "assoc": "uam", "w_iou": 0.7, "w_trend": 0.2, "w_penalty": 0.1,
         "uam_sigma": "prediction", "high_score": 0.5, "low_score": 0.1, "new_track_score": 0.6, "match_iou": 0.3,
         "match_iou_low": 0.5, "match_iou_new": 0.3, "track_buffer": 30, "class_aware": True, "duplicate_iou": 0.85,
         "kalman_noise": "height", "unconfirmed_stage": "after", "second_stage": "tracked",
         "confirm_first_frame": True, "report": "posterior", "gate_pixel_error": 0.0, "gate_speed_gain": 0.0}
# ByteTrack lifecycle with the paper's gate, Kalman motion and IoU scoring: the base of the ablation.
BASE = {**PAPER, "motion": "kalman", "fusion": "none", "assoc": "iou"}
# Roboflow trackers 2.6.1 ByteTrackTracker() defaults, expressed in TrackerConfig fields.
RF_LIKE = {**BASE, "match_iou": 0.1, "match_iou_low": 0.1, "match_iou_new": 0.1, "report": "detection",
           "high_score": 0.6, "new_track_score": 0.7, "low_score": 0.0, "second_stage": "all",
           "unconfirmed_stage": "first", "confirm_first_frame": False, "kalman_noise": "pixel",
           "class_aware": False, "duplicate_iou": 1.0}

# RF_LIKE with what its one-at-a-time reversals showed to win on tune: height-relative Kalman noise,
# first-frame confirmation, class-aware matching and duplicate removal (neutral on one-class data).
CAND = {**RF_LIKE, "kalman_noise": "height", "confirm_first_frame": True, "class_aware": True, "duplicate_iou": 0.85}

# The default of issue 12's first pass (configs/tracker.yaml before births from 0.6 and no duplicate
# removal were kept): the base of the "d0 + ..." rows, spelt out so that they do not move.
D0 = {"new_track_score": 0.7, "duplicate_iou": 0.85, "match_iou": 0.1, "match_iou_low": 0.1, "match_iou_new": 0.1,
      "report": "detection", "gate_pixel_error": 0.0, "gate_speed_gain": 0.0}
# The default of the second pass (d0 + births from 0.6, no duplicate removal): the base of the third
# pass's "d1 + ..." rows (size / speed-aware gates, consistent reporting), spelt out the same way.
D1 = {**D0, "new_track_score": 0.6, "duplicate_iou": 1.0}
G3 = {"match_iou": 0.3, "match_iou_low": 0.3, "match_iou_new": 0.3}
G2 = {"match_iou": 0.2, "match_iou_low": 0.2, "match_iou_new": 0.2}
CONS = {"report": "consistent"}

# (label, tracker, options): tracker "dmtrack" takes TrackerConfig overrides (on its defaults),
# the peers constructor keywords. Order = table order.
CONFIGS: list[tuple[str, str, dict]] = [
    ("rf-bytetrack", "rf-bytetrack", {}),
    ("rf-bytetrack xcycsr", "rf-bytetrack", {"state_estimator_class": "XCYCSR"}),
    ("boxmot-bytetrack", "boxmot-bytetrack", {}),
    ("boxmot-botsort", "boxmot-botsort", {}),
    ("paper profile (previous default: deform+gate+uam)", "dmtrack", PAPER),
    ("default (configs/tracker.yaml)", "dmtrack", {}),
    ("base: kalman+iou, ByteTrack lifecycle", "dmtrack", BASE),
    # one Roboflow difference at a time, on the base
    ("base + gates 0.1", "dmtrack", {**BASE, "match_iou": 0.1, "match_iou_low": 0.1, "match_iou_new": 0.1}),
    ("base + report detection", "dmtrack", {**BASE, "report": "detection"}),
    ("base + scores 0.6/0.7/0.0", "dmtrack", {**BASE, "high_score": 0.6, "new_track_score": 0.7, "low_score": 0.0}),
    ("base + second stage all", "dmtrack", {**BASE, "second_stage": "all"}),
    ("base + unconfirmed first", "dmtrack", {**BASE, "unconfirmed_stage": "first"}),
    ("base + no first-frame confirm", "dmtrack", {**BASE, "confirm_first_frame": False}),
    ("base + pixel Kalman noise", "dmtrack", {**BASE, "kalman_noise": "pixel"}),
    ("base + class-agnostic, no dedup", "dmtrack", {**BASE, "class_aware": False, "duplicate_iou": 1.0}),
    ("base + track_buffer 60", "dmtrack", {**BASE, "track_buffer": 60}),
    # all of them (Roboflow's ByteTrack in our code), then each one taken back
    ("rf-like (all of the above)", "dmtrack", RF_LIKE),
    ("rf-like, gates 0.3/0.5/0.3", "dmtrack", {**RF_LIKE, "match_iou": 0.3, "match_iou_low": 0.5, "match_iou_new": 0.3}),
    ("rf-like, report posterior", "dmtrack", {**RF_LIKE, "report": "posterior"}),
    ("rf-like, scores 0.5/0.6/0.1", "dmtrack", {**RF_LIKE, "high_score": 0.5, "new_track_score": 0.6, "low_score": 0.1}),
    ("rf-like, second stage tracked", "dmtrack", {**RF_LIKE, "second_stage": "tracked"}),
    ("rf-like, unconfirmed after", "dmtrack", {**RF_LIKE, "unconfirmed_stage": "after"}),
    ("rf-like, first-frame confirm", "dmtrack", {**RF_LIKE, "confirm_first_frame": True}),
    ("rf-like, height Kalman noise", "dmtrack", {**RF_LIKE, "kalman_noise": "height"}),
    ("rf-like, class-aware + dedup", "dmtrack", {**RF_LIKE, "class_aware": True, "duplicate_iou": 0.85}),
    ("rf-like, track_buffer 60", "dmtrack", {**RF_LIKE, "track_buffer": 60}),
    ("default, report posterior", "dmtrack", {"report": "posterior"}),
    # what won above, kept; then the scoring and the learned motion on top of it
    ("cand", "dmtrack", CAND),
    ("cand, report posterior", "dmtrack", {**CAND, "report": "posterior"}),
    ("cand, high 0.5", "dmtrack", {**CAND, "high_score": 0.5}),
    ("cand, new_track 0.6", "dmtrack", {**CAND, "new_track_score": 0.6}),
    ("cand + uam 0.7/0.2/0.1", "dmtrack", {**CAND, "assoc": "uam"}),
    ("cand + uam innovation κ 0.25", "dmtrack", {**CAND, "assoc": "uam", "uam_sigma": "innovation", "uam_speed_gain": 0.25}),
    ("cand + uam innovation κ 0.5", "dmtrack", {**CAND, "assoc": "uam", "uam_sigma": "innovation", "uam_speed_gain": 0.5}),
    ("cand + uam innovation κ 1", "dmtrack", {**CAND, "assoc": "uam", "uam_sigma": "innovation", "uam_speed_gain": 1.0}),
    ("cand + uam innovation κ 0.5, 0.8/0.1/0.1", "dmtrack", {**CAND, "assoc": "uam", "uam_sigma": "innovation",
                                                             "w_iou": 0.8, "w_trend": 0.1, "w_penalty": 0.1}),
    # issue 12, what is left: on top of D0 (the default before births 0.6 / no duplicate removal), one change at a time
    ("d0", "dmtrack", D0),
    ("d0 + lost box buffer 0.1", "dmtrack", {**D0, "lost_box_buffer": 0.1}),
    ("d0 + lost box buffer 0.2", "dmtrack", {**D0, "lost_box_buffer": 0.2}),
    ("d0 + lost box buffer 0.4", "dmtrack", {**D0, "lost_box_buffer": 0.4}),
    ("d0 + lost velocity decay 0.9", "dmtrack", {**D0, "lost_velocity_decay": 0.9}),
    ("d0 + lost velocity decay 0.7", "dmtrack", {**D0, "lost_velocity_decay": 0.7}),
    ("d0 + track_buffer 60", "dmtrack", {**D0, "track_buffer": 60}),
    ("d0 + track_buffer 15", "dmtrack", {**D0, "track_buffer": 15}),
    ("d0 + new_track 0.6", "dmtrack", {**D0, "new_track_score": 0.6}),
    ("d0 + new_track 0.8", "dmtrack", {**D0, "new_track_score": 0.8}),
    ("d0 + high 0.5", "dmtrack", {**D0, "high_score": 0.5}),
    ("d0 + high 0.7", "dmtrack", {**D0, "high_score": 0.7}),
    ("d0 + low 0.1", "dmtrack", {**D0, "low_score": 0.1}),
    ("d0 + velocity noise x2", "dmtrack", {**D0, "std_weight_velocity": 2 / 160}),
    ("d0 + velocity noise x0.5", "dmtrack", {**D0, "std_weight_velocity": 0.5 / 160}),
    ("d0 + position noise x2", "dmtrack", {**D0, "std_weight_position": 2 / 20}),
    ("d0 + gates 0.05", "dmtrack", {**D0, "match_iou": 0.05, "match_iou_low": 0.05, "match_iou_new": 0.05}),
    ("d0 + no duplicate removal", "dmtrack", {**D0, "duplicate_iou": 1.0}),
    ("d0 + duplicate_iou 0.95", "dmtrack", {**D0, "duplicate_iou": 0.95}),
    ("d0 + new_track 0.6, no duplicate removal", "dmtrack", {**D0, "new_track_score": 0.6, "duplicate_iou": 1.0}),
    ("d0 + new_track 0.65, no duplicate removal", "dmtrack", {**D0, "new_track_score": 0.65, "duplicate_iou": 1.0}),
    # issue 12, third pass: on top of D1 (the second pass's default), gates that depend on the box size and
    # speed (gate_pixel_error p, gate_speed_gain κ), padded-box gates, consistent reporting, fuse score
    ("d1", "dmtrack", D1),
    ("d1 + report posterior", "dmtrack", {**D1, "report": "posterior"}),
    ("d1 + report consistent", "dmtrack", {**D1, **CONS}),
    ("d1 + fuse score", "dmtrack", {**D1, "fuse_score": True}),
    ("d1 + noise fps exponent 1", "dmtrack", {**D1, "noise_fps_exponent": 1.0}),
    ("d1 + noise fps exponent 2", "dmtrack", {**D1, "noise_fps_exponent": 2.0}),
    ("d1 + first gate 0.3", "dmtrack", {**D1, "match_iou": 0.3}),
    ("d1 + gates 0.2", "dmtrack", {**D1, **G2}),
    *[(f"d1 + gates 0.3, p {p}", "dmtrack", {**D1, **G3, "gate_pixel_error": float(p)}) for p in (4, 8, 12)],
    ("d1 + gates 0.2, p 4", "dmtrack", {**D1, **G2, "gate_pixel_error": 4.0}),
    ("d1 + gates 0.4, p 8", "dmtrack", {**D1, "match_iou": 0.4, "match_iou_low": 0.4, "match_iou_new": 0.4,
                                         "gate_pixel_error": 8.0}),
    *[(f"d1 + gates 0.3, p {p}, κ {k}", "dmtrack", {**D1, **G3, "gate_pixel_error": float(p), "gate_speed_gain": float(k)})
      for p, k in ((4, 0.5), (4, 1), (4, 2), (8, 1))],
    *[(f"d1 + gates {g}, pad {q} px", "dmtrack", {**D1, "match_iou": g, "match_iou_low": g, "match_iou_new": g,
                                                  "gate_pad_px": float(q)}) for g, q in ((0.1, 2), (0.1, 4), (0.1, 8),
                                                                                         (0.2, 4), (0.2, 6), (0.2, 8),
                                                                                         (0.3, 2), (0.3, 4), (0.3, 8), (0.3, 12))],
    ("d1 + consistent, gates 0.2, pad 4 px", "dmtrack", {**D1, **CONS, **G2, "gate_pad_px": 4.0}),
    *[(f"d1 + consistent, gates {g}, p {p}, κ {k}", "dmtrack",
       {**D1, **CONS, "match_iou": g, "match_iou_low": g, "match_iou_new": g, "gate_pixel_error": float(p),
        "gate_speed_gain": float(k)})
      for g, p, k in ((0.3, 4, 0), (0.3, 6, 0), (0.3, 8, 0), (0.3, 4, 1), (0.3, 4, 2), (0.3, 6, 1), (0.3, 6, 2),
                      (0.3, 8, 1), (0.3, 8, 2), (0.35, 4, 2), (0.4, 8, 2), (0.3, 2, 2), (0.3, 0, 3), (0.25, 6, 2))],
    ("default, report chi2 4", "dmtrack", {"report_chi2": 4.0}),
    ("default, report chi2 16", "dmtrack", {"report_chi2": 16.0}),
    ("default + fuse score", "dmtrack", {"fuse_score": True}),
    ("default, second-stage gate 0.2", "dmtrack", {"match_iou_low": 0.2}),
    ("default, new_track 0.7", "dmtrack", {"new_track_score": 0.7}),
    ("cand + deform+gate", "dmtrack", {**CAND, "motion": "deform", "fusion": "gate"}),
    ("cand + deform+gate+uam innovation", "dmtrack", {**CAND, "motion": "deform", "fusion": "gate", "assoc": "uam",
                                                      "uam_sigma": "innovation"}),
]


def make_tune(out: Path, frames: int = 300, split: str = "tune") -> None:
    """Write RECIPE into out with seeds split_start, split_start + 1, ... (existing ones are kept)."""
    from companion.sim import generate, get_preset

    seed = SPLITS[split][0]
    for preset, detector, fps in RECIPE:
        d = out / f"{preset}_{detector}_{fps}fps_{seed}"
        if not (d / "meta.json").exists():
            cfg = get_preset(preset, seed=seed, frames=frames, video=False, detector=detector, fps=float(fps),
                             command_line=f"bench/bench_core_ablation.py --make ({preset}, {detector}, {fps} fps, "
                                          f"seed {seed})")
            generate(cfg, d)
        seed += 1


def load(suite: Path, split: str) -> list[bt.Sequence]:
    """The sequences of suite whose meta.json seed lies in split's range; any other seed is an error."""
    lo, hi = SPLITS[split]
    seqs = []
    for d in sorted(p for p in suite.iterdir() if (p / "meta.json").exists()):
        meta = json.loads((d / "meta.json").read_text())
        seed = int(meta["seed"])
        if not lo <= seed <= hi:
            raise SystemExit(f"{d}: seed {seed} is not in the {split} split ({lo}-{hi}); refusing to score it")
        s = bt.Sequence(d.name, d / "det.txt", d / "gt" / "gt.txt", float(meta.get("fps", 30.0)),
                        int(meta["width"]), int(meta["height"]), int(meta["frames"]), 1, "suite")
        s.dets = bt.read_mot_dets(s.det_path, s.frames)
        seqs.append(s)
    if not seqs:
        raise SystemExit(f"{suite}: no sequences (run with --make for the tune split)")
    return seqs


def load_tud() -> list[bt.Sequence]:
    """The MOT15 TUD pair (real det.txt and gt.txt, read in place)."""
    seqs = []
    for name, (frames, fps, w, h) in bt.TUD.items():
        d = bt.MOT15 / name
        s = bt.Sequence(name, d / "det.txt", d / "gt.txt", fps, w, h, frames)
        s.dets = bt.read_mot_dets(s.det_path, frames)
        seqs.append(s)
    return seqs


def _options(tracker: str, options: dict, cache: dict) -> dict:
    """Constructor options for bt.run_once: a TrackerConfig (and a shared motion model) for dmtrack."""
    if tracker == "dmtrack":
        from dmtrack import Tracker, TrackerConfig

        cfg = TrackerConfig(**options)
        key = (cfg.motion, cfg.fusion, cfg.weights, cfg.history_length)
        if key not in cache:
            cache[key] = Tracker(cfg).motion
        return {"config": cfg, "motion_model": cache[key]}
    if "state_estimator_class" in options:
        from trackers.utils import state_representations as sr

        return {**options, "state_estimator_class": getattr(sr, f"{options['state_estimator_class']}StateEstimator")}
    return options


def run_config(label: str, tracker: str, options: dict, seqs: list[bt.Sequence], evaluate_mot, cache: dict,
               out: Path) -> dict:
    ms = 0.0
    frames = 0
    pairs = {}
    opts = _options(tracker, options, cache)
    for s in seqs:
        wall, _cpu, rows = bt.run_once(tracker, s, **opts)
        ms += wall * s.frames
        frames += s.frames
        res = bt.write_mot_result(out / _slug(label) / f"{s.name}.txt", rows)
        pairs[s.name] = (s.gt_path, res, s.frames)
    scores = bt.score(pairs, evaluate_mot)
    return {"label": label, "tracker": tracker, "options": options, "ms_per_frame": ms / frames, "scores": scores}


def _slug(label: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in label).strip("_")


def table(results: list[dict], seqs: list[bt.Sequence]) -> str:
    ref = next((r for r in results if r["label"] == "rf-bytetrack"), None)
    lines = ["| configuration | HOTA | DetA | AssA | MOTA | IDF1 | IDSW | worst ΔHOTA vs rf (seq) | ms/frame |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in results:
        c = r["scores"]["COMBINED"]
        worst = ""
        if ref is not None and r is not ref:
            d = {s.name: r["scores"][s.name]["HOTA"] - ref["scores"][s.name]["HOTA"] for s in seqs}
            k = min(d, key=d.get)
            worst = f"{d[k]:+.1f} ({k})"
        lines.append(f"| {r['label']} | {c['HOTA']:.1f} | {c['DetA']:.1f} | {c['AssA']:.1f} | {c['MOTA']:.1f} | "
                     f"{c['IDF1']:.1f} | {c['IDSW']} | {worst} | {r['ms_per_frame']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--suite", type=Path, default=None,
                   help="folder of sequences (default bench/out/tune, or bench/out/core_test with --split test)")
    p.add_argument("--split", choices=("tune", "test"), default="tune", help="the seed range the suite must be in")
    p.add_argument("--make", action="store_true", help="write the tune sequences into --suite when missing")
    p.add_argument("--tud", action="store_true",
                   help="run on the real MOT15 TUD pair instead (evaluation only: a diagnostic, never for choosing)")
    p.add_argument("--only", default=None, help="labels to run, separated by ; (a trailing * matches a prefix)")
    p.add_argument("--json", type=Path, default=None, help="write every score (per sequence too) here")
    a = p.parse_args(argv)
    a.suite = a.suite or SUITE_DIRS[a.split]
    if a.make:
        make_tune(a.suite, split=a.split)
    seqs = load_tud() if a.tud else load(a.suite, a.split)
    configs = CONFIGS
    if a.only:
        wanted = [w.strip() for w in a.only.split(";")]
        configs = [c for c in CONFIGS if any(c[0] == w or w.endswith("*") and c[0].startswith(w[:-1]) for w in wanted)]
    _, evaluate_mot = bt.scorer()
    print(f"# Core ablation on {a.suite} ({a.split} split): {len(seqs)} sequences, "
          f"{sum(s.frames for s in seqs)} frames, {sum(len(d) for s in seqs for d in s.dets.values())} detections\n")
    print(f"machine: {bt.machine()}\npeers: {bt.versions()}\n")
    results, cache = [], {}
    out = bt.OUT / "core_ablation" / a.split
    for label, tracker, options in configs:
        t0 = time.perf_counter()
        results.append(run_config(label, tracker, options, seqs, evaluate_mot, cache, out))
        c = results[-1]["scores"]["COMBINED"]
        print(f"  {label:45s} HOTA {c['HOTA']:5.1f} IDF1 {c['IDF1']:5.1f}  ({time.perf_counter() - t0:.0f} s)",
              file=sys.stderr)
        if a.json:   # after every configuration, so that an interrupted run keeps what it measured
            a.json.parent.mkdir(parents=True, exist_ok=True)
            a.json.write_text(json.dumps(results, indent=1, default=str))
    print(table(results, seqs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
