"""DMTrack with the learned model through coasting vs the Kalman filter, same association and
lifecycle, on one split of the suite (issue 16): HOTA / IDF1 / IDSW and the re-acquisition share.

    python bench/bench_coast_suite.py --split tune --variants kalman,kalman-sigma,deform,deform-lost
    python bench/bench_coast_suite.py --split test --sequences 00_city_drift_clean_30fps,...
    python bench/bench_coast_suite.py --split test --cmc --variants kalman,deform-recovery   # telemetry CMC

Variants are TrackerConfig overrides on the default configuration (VARIANTS below). Every run gets
the recording's det.txt, its frame rate from meta.json and no camera motion (as bench/bench_suite.py,
whose loader and scoring are reused: TrackEval through dmtrack.eval, sequences combined by
combine_sequences). Re-acquisition: bench/reacquisition.py (gaps 0.33–2 s, id within 0.5 s).
CPU ms/frame is time.process_time of the Tracker.update calls alone (bench_trackers.run_once).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(BENCH))

import bench_suite as bs  # noqa: E402
import bench_trackers as bt  # noqa: E402
from reacquisition import reacquisition, read_files  # noqa: E402

#: name -> TrackerConfig overrides (on the defaults of dmtrack.config.TrackerConfig)
VARIANTS: dict[str, dict] = {
    "kalman": {"motion": "kalman"},
    "kalman-sigma": {"motion": "kalman", "lost_gate": "sigma"},
    "deform": {"motion": "deform", "fusion": "gate"},
    "deform-lost": {"motion": "deform", "fusion": "gate", "model_max_since": 30},
    "deform-lost-sigma": {"motion": "deform", "fusion": "gate", "model_max_since": 30, "lost_gate": "sigma"},
    "kalman-rec": {"motion": "kalman", "lost_recovery": "sigma"},
    "deform-rec": {"motion": "deform", "fusion": "gate", "model_max_since": 30, "lost_recovery": "sigma"},
}
#: the recovery stage as chosen on tune (bench/RESULTS_coast.md §2), with each motion model
_RECOVERY = {"lost_recovery": "sigma", "recovery_newborn": True, "recovery_tracks": "confirmed", "track_buffer": 60}
VARIANTS |= {
    "kalman-recovery": {"motion": "kalman", **_RECOVERY},
    "lstm-recovery": {"motion": "lstm", "fusion": "gate", **_RECOVERY},
    "mamba-recovery": {"motion": "mamba", "fusion": "gate", **_RECOVERY},
    "deform-recovery": {"motion": "deform", "fusion": "gate", "model_max_since": 30, **_RECOVERY},
}


def parse_variant(spec: str) -> tuple[str, dict]:
    """'name' from VARIANTS, or 'name:key=value;key=value' (VARIANTS[name], if any, plus these
    overrides); the label (and results folder) is the whole spec."""
    import yaml

    name, _, extra = spec.partition(":")
    over = dict(VARIANTS.get(name, {}))
    if not over and not extra:
        raise SystemExit(f"unknown variant {name!r}; valid: {', '.join(VARIANTS)} (or name:key=value;...)")
    for kv in filter(None, extra.split(";")):
        k, _, v = kv.partition("=")
        over[k] = yaml.safe_load(v)
    return spec.replace(":", "+").replace(";", "+"), over


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--split", choices=("test", "tune"), default="tune")
    p.add_argument("--suite")
    p.add_argument("--variants", default="kalman,deform,deform-lost-sigma")
    p.add_argument("--sequences")
    p.add_argument("--json")
    p.add_argument("--cmc", action="store_true",
                   help="run `dmtrack track` with the recording's tlog, camera.yaml and frame times "
                        "(--cmc auto --latency auto, bench_suite's dmtrack-tel) instead of det.txt alone")
    a = p.parse_args(argv)
    from dmtrack import load_tracker_config
    from dmtrack.motion.registry import make_motion_model

    folder = Path(a.suite) if a.suite else BENCH / "out" / f"suite_{a.split}"
    suite = bs.load_suite(folder, a.split, set(a.sequences.split(",")) if a.sequences else None)
    res_dir = BENCH / "out" / "coast_results" / (a.split + ("_cmc" if a.cmc else ""))
    variants = [parse_variant(v) for v in a.variants.split(",")]
    cpu, reacq = {}, {}
    for name, over in variants:
        cfg = load_tracker_config(None, **over)
        model = make_motion_model(cfg.motion, cfg.fusion, cfg.weights, cfg.history_length)  # shared by all sequences
        if a.cmc:  # the overrides as a tracker YAML for the command line
            import yaml

            cfg_file = res_dir / f"{name}.yaml"
            cfg_file.parent.mkdir(parents=True, exist_ok=True)
            cfg_file.write_text(yaml.safe_dump(over))
        for s in suite:
            if a.cmc:
                cpu_ms = bs.run_cli(s, ["--cmc", "auto", "--latency", "auto", "--config", str(cfg_file)],
                                    res_dir / name / f"{s.seq.name}.txt")
            else:
                _, cpu_ms, rows = bt.run_once("dmtrack", s.seq, config=cfg, motion_model=model)
                bt.write_mot_result(res_dir / name / f"{s.seq.name}.txt", rows)
            cpu[(name, s.seq.name)] = cpu_ms
            gt, det, res = read_files(s.seq.gt_path, s.seq.det_path, res_dir / name / f"{s.seq.name}.txt")
            reacq[(name, s.seq.name)] = reacquisition(gt, det, res, s.seq.frame_rate)
            print(f"  {name:20s} {s.seq.name:40s} cpu {cpu_ms:7.2f} ms/frame  reacq {reacq[(name, s.seq.name)]['share']:.2f}",
                  file=sys.stderr, flush=True)
    names = [n for n, _ in variants]
    scores = bs.group_scores(names, suite, res_dir)
    models = sorted({s.detector for s in suite})
    inputs = "tlog + camera + frame times, --cmc auto --latency auto" if a.cmc else "det.txt only, no CMC"
    print(f"# Coasting with the learned model, split {a.split}: {len(suite)} sequences in {folder}, {inputs}\n")
    print(f"machine: {bt.machine()}\n")
    print("| variant | overrides | HOTA | IDF1 | IDSW | " + " | ".join(f"{m} HOTA / IDF1" for m in models)
          + " | re-acquired (events) | CPU ms/frame |")
    print("| --- | --- | ---: | ---: | ---: | " + " | ".join("---:" for _ in models) + " | ---: | ---: |")
    out = {}
    for name, over in variants:
        sc = scores[name]["all"]
        ev = sum(reacq[(name, s.seq.name)]["events"] for s in suite)
        ok = sum(reacq[(name, s.seq.name)]["reacquired"] for s in suite)
        ms = sum(cpu[(name, s.seq.name)] * s.seq.frames for s in suite) / sum(s.seq.frames for s in suite)
        per = " | ".join(f"{scores[name]['det:' + m]['HOTA']:.1f} / {scores[name]['det:' + m]['IDF1']:.1f}" for m in models)
        print(f"| {name} | `{json.dumps(over)}` | {sc['HOTA']:.1f} | {sc['IDF1']:.1f} | {sc['IDSW']} | {per} | "
              f"{ok / max(ev, 1):.1%} ({ev}) | {ms:.2f} |")
        out[name] = {"overrides": over, "scores": scores[name], "reacquired": ok, "events": ev, "cpu_ms": ms}
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(out, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
