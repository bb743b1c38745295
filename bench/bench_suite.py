"""Score every tracker and peer on one split of the generated suite (bench/make_suite.py), det.txt only.

    python bench/make_suite.py --split test && python bench/bench_suite.py --split test
    python bench/bench_suite.py --split tune --trackers dmtrack,rf-bytetrack     # while choosing defaults
    python bench/bench_suite.py --suite DIR --json out.json --sequences 00_city_drift_clean_30fps_video
    python bench/bench_suite.py --split test --trackers dmtrack,dmtrack-tel,dmtrack-tel-lookahead,rf-bytetrack

Every tracker gets the same detections (the recording's det.txt, all rows, the tracker's own score
thresholds), its frame rate from meta.json and no camera motion (the peers have none), except the
telemetry rows: ``dmtrack-tel`` is the real command
``dmtrack track det.txt --out RES --frame-rate FPS --tlog flight.tlog --camera camera.yaml
--frame-times frames.csv --latency auto`` (companion.cli.main in this process; latency estimated
online from the detections as the app does, 0 s until adopted; camera.yaml has no latency_s) and
``dmtrack-tel-lookahead`` the same with ``--latency lookahead`` (estimated over the whole recording
first: a best case beside it, never the generator's true delay). Their CPU ms/frame is the whole
command (reading, latency estimate, CMC, tracking, writing). Default trackers: dmtrack default, the two
telemetry rows, and the peers of bench/peers.py: Roboflow trackers ByteTrackTracker() defaults,
boxmot ByteTrack and BoT-SORT (no ReID, no CMC); ``dmtrack-kf-iou`` (``--motion kalman --assoc
iou``, the default since issue 12) on request. Results go to bench/out/suite_results/<split>/<tracker>/
<seq>.txt and are scored with TrackEval through ``dmtrack.eval`` (HOTA, MOTA, IDF1 in %, IDSW a count;
the sequence scoring of ``evaluate_mot``), per sequence and combined over: all sequences, each
detector model, each preset. CPU ms/frame is time.process_time of the update calls alone.

Sequences must all carry the requested split in their meta.json seed (dmtrack/splits.py): a table
never mixes splits, and train seeds are refused.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(BENCH))

import bench_trackers as bt  # noqa: E402
import peers  # noqa: E402
from dmtrack.splits import recording_split  # noqa: E402

DEFAULT_TRACKERS = ("dmtrack", "dmtrack-tel", "dmtrack-tel-lookahead", "rf-bytetrack", "boxmot-bytetrack",
                    "boxmot-botsort")
#: telemetry rows: extra `dmtrack track` arguments after the tlog / camera / frame times of the recording
TELEMETRY = {
    "dmtrack-tel": ["--cmc", "auto", "--latency", "auto"],
    "dmtrack-tel-lookahead": ["--cmc", "auto", "--latency", "lookahead"],
}
LABEL = {
    "dmtrack-tel": "dmtrack `--tlog --camera --frame-times --latency auto` (online latency)",
    "dmtrack-tel-lookahead": "dmtrack `... --latency lookahead` (whole-recording latency, best case)",
    "dmtrack": "dmtrack default (det.txt only, `--cmc none`)",
    "dmtrack-kf-iou": "dmtrack `--motion kalman --assoc iou`",
    "rf-bytetrack": "Roboflow trackers `ByteTrackTracker()`",
    "boxmot-bytetrack": "boxmot ByteTrack",
    "boxmot-botsort": "boxmot BoT-SORT (no ReID, no CMC)",
}


@dataclass
class SuiteSeq:
    seq: bt.Sequence
    preset: str
    detector: str
    video: bool


def load_suite(folder: Path, split: str, names: set[str] | None = None) -> list[SuiteSeq]:
    """Every recording folder of ``folder`` (det.txt, gt/gt.txt, meta.json), checked to be in ``split``."""
    if not folder.is_dir():
        raise SystemExit(f"bench_suite: {folder} not found; run python bench/make_suite.py --split {split}")
    out = []
    for d in sorted(p for p in folder.iterdir() if p.is_dir()):
        if names and d.name not in names:
            continue
        files = [d / "det.txt", d / "gt" / "gt.txt", d / "meta.json"]
        if not all(f.is_file() for f in files):
            print(f"note: skipped {d.name}: missing {', '.join(f.name for f in files if not f.is_file())}", file=sys.stderr)
            continue
        got = recording_split(d)
        if got != split:
            raise SystemExit(f"bench_suite: {d} is in split {got!r}, not {split!r}; tables never mix splits")
        m = json.loads((d / "meta.json").read_text())
        s = bt.Sequence(d.name, files[0], files[1], float(m["fps"]), int(m["width"]), int(m["height"]), int(m["frames"]))
        s.dets = bt.read_mot_dets(s.det_path, s.frames)
        out.append(SuiteSeq(s, m["preset"], m.get("detector_model", "clean"), (d / "video.mp4").is_file()))
    if not out:
        raise SystemExit(f"bench_suite: no recordings in {folder}")
    return out


def run_all(trackers: list[str], suite: list[SuiteSeq], res_dir: Path) -> dict[tuple[str, str], float]:
    """Run every tracker on every sequence (results written under res_dir); -> CPU ms/frame."""
    cpu = {}
    for t in trackers:
        for s in suite:
            if t in TELEMETRY:
                cpu_ms = run_cli(s, TELEMETRY[t], res_dir / t / f"{s.seq.name}.txt")
            else:
                _, cpu_ms, rows = bt.run_once(t, s.seq)
                bt.write_mot_result(res_dir / t / f"{s.seq.name}.txt", rows)
            cpu[(t, s.seq.name)] = cpu_ms
            print(f"  {t:17s} {s.seq.name:40s} cpu {cpu_ms:7.2f} ms/frame", file=sys.stderr, flush=True)
    return cpu


def run_cli(s: SuiteSeq, extra: list[str], res: Path) -> float:
    """``dmtrack track`` on the recording with its tlog, camera.yaml and frames.csv plus ``extra``
    (companion.cli.main, in this process); -> CPU ms/frame of the whole command."""
    import contextlib
    import io
    import time

    from companion.cli.main import main as dmtrack_main

    d = s.seq.det_path.parent
    argv = ["track", str(d / "det.txt"), "--out", str(res), "--frame-rate", str(s.seq.frame_rate),
            "--tlog", str(d / "flight.tlog"), "--camera", str(d / "camera.yaml"), "--frame-times", str(d / "frames.csv"),
            *extra]
    res.parent.mkdir(parents=True, exist_ok=True)
    c0 = time.process_time()
    with contextlib.redirect_stderr(io.StringIO()) as err:
        rc = dmtrack_main(argv)
    cpu = time.process_time() - c0
    if rc != 0:
        raise SystemExit(f"dmtrack {' '.join(argv)} failed ({rc}): {err.getvalue()[-2000:]}")
    lat = [ln.strip() for ln in err.getvalue().splitlines() if "capture latency:" in ln]
    if lat:
        print(f"  {s.seq.name}: {lat[-1][:160]}", file=sys.stderr)
    return 1000.0 * cpu / s.seq.frames


def group_scores(trackers: list[str], suite: list[SuiteSeq], res_dir: Path) -> dict:
    """scores[tracker][group] = {HOTA, MOTA, IDF1, IDSW, ...}; groups: 'all', 'det:<model>',
    'preset:<p>', and every sequence name. Each sequence is evaluated once (TrackEval through
    dmtrack.eval, MOT17 conventions as evaluate_mot) and groups are combined from the raw
    per-sequence results as TrackEval's combine_sequences does."""
    from dmtrack.eval import metrics
    from dmtrack.eval.mot import mot_sequence_data
    from dmtrack.formats.mot import read_mot_results

    groups: dict[str, list[str]] = {"all": [s.seq.name for s in suite]}
    for s in suite:
        groups.setdefault(f"det:{s.detector}", []).append(s.seq.name)
        groups.setdefault(f"preset:{s.preset}", []).append(s.seq.name)
    gts = {s.seq.name: read_mot_results(s.seq.gt_path) for s in suite}
    out: dict[str, dict] = {}
    for t in trackers:
        raw = {s.seq.name: metrics.score(mot_sequence_data(gts[s.seq.name], read_mot_results(res_dir / t / f"{s.seq.name}.txt"),
                                                           s.seq.frames, s.seq.name)) for s in suite}
        out[t] = {n: metrics.summary(r) for n, r in raw.items()}
        for g, members in groups.items():
            out[t][g] = metrics.summary(metrics.combine({n: raw[n] for n in members}))
    return out


def tables(trackers: list[str], suite: list[SuiteSeq], scores: dict, cpu: dict) -> str:
    """Markdown: combined (all / per detector model), HOTA per preset, HOTA/IDF1 per sequence."""
    models = sorted({s.detector for s in suite})
    presets = sorted({s.preset for s in suite})
    lines = ["| tracker | HOTA | MOTA | IDF1 | IDSW | " + " | ".join(f"{m} HOTA / IDF1" for m in models) + " | CPU ms/frame |",
             "| --- | ---: | ---: | ---: | ---: | " + " | ".join("---:" for _ in models) + " | ---: |"]
    for t in trackers:
        a = scores[t]["all"]
        ms = sum(cpu[(t, s.seq.name)] * s.seq.frames for s in suite) / sum(s.seq.frames for s in suite)
        per = " | ".join(f"{scores[t]['det:' + m]['HOTA']:.1f} / {scores[t]['det:' + m]['IDF1']:.1f}" for m in models)
        lines.append(f"| {LABEL.get(t, t)} | {a['HOTA']:.1f} | {a['MOTA']:.1f} | {a['IDF1']:.1f} | {a['IDSW']} | {per} | {ms:.2f} |")
    lines += ["", "HOTA per preset (combined over its sequences):", "",
              "| tracker | " + " | ".join(presets) + " |", "| --- | " + " | ".join("---:" for _ in presets) + " |"]
    for t in trackers:
        lines.append(f"| {LABEL.get(t, t)} | " + " | ".join(f"{scores[t]['preset:' + p]['HOTA']:.1f}" for p in presets) + " |")
    lines += ["", "HOTA / IDF1 per sequence:", "",
              "| sequence | det/frame | " + " | ".join(trackers) + " |", "| --- | ---: | " + " | ".join("---:" for _ in trackers) + " |"]
    for s in suite:
        n = s.seq.name
        lines.append(f"| {n} | {s.seq.dets_per_frame:.0f} | " + " | ".join(
            f"{scores[t][n]['HOTA']:.1f} / {scores[t][n]['IDF1']:.1f}" for t in trackers) + " |")
    lines += deltas(trackers, suite, scores)
    return "\n".join(lines)


def deltas(trackers: list[str], suite: list[SuiteSeq], scores: dict, base: str = "rf-bytetrack") -> list[str]:
    """The targets' differences: every dmtrack row against ``base`` (all, per detector model), and
    each telemetry row against its own ``--cmc none`` (the "dmtrack" row) per preset."""
    if base not in trackers:
        return []
    models = sorted({s.detector for s in suite})
    presets = sorted({s.preset for s in suite})
    out = ["", f"Against {LABEL[base]} (Δ HOTA / Δ IDF1):", "",
           "| tracker | all | " + " | ".join(models) + " |", "| --- | ---: | " + " | ".join("---:" for _ in models) + " |"]
    for t in trackers:
        if t.startswith("dmtrack"):
            d = [" {:+.1f} / {:+.1f}".format(scores[t][g]["HOTA"] - scores[base][g]["HOTA"],
                                              scores[t][g]["IDF1"] - scores[base][g]["IDF1"])
                 for g in ["all", *(f"det:{m}" for m in models)]]
            out.append(f"| {LABEL.get(t, t)} |" + " |".join(d) + " |")
    tel = [t for t in trackers if t in TELEMETRY]
    if tel and "dmtrack" in trackers:
        out += ["", "Telemetry rows against the same tracker with `--cmc none` (Δ HOTA per preset):", "",
                "| tracker | " + " | ".join(presets) + " | presets better |",
                "| --- | " + " | ".join("---:" for _ in presets) + " | ---: |"]
        for t in tel:
            d = [scores[t][f"preset:{p}"]["HOTA"] - scores["dmtrack"][f"preset:{p}"]["HOTA"] for p in presets]
            out.append(f"| {LABEL.get(t, t)} | " + " | ".join(f"{x:+.1f}" for x in d)
                       + f" | {sum(x > 0 for x in d)} / {len(d)} |")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--split", choices=("test", "tune"), default="test")
    p.add_argument("--suite", help="folder of recordings (default bench/out/suite_<split>)")
    p.add_argument("--trackers", default=",".join(DEFAULT_TRACKERS),
                   help=f"comma-separated; valid: {', '.join([*peers.TRACKERS, *TELEMETRY])}")
    p.add_argument("--sequences", help="comma-separated folder names (default: all)")
    p.add_argument("--json", help="write the scores and ms/frame here")
    p.add_argument("--online-min-pairs", type=int, metavar="N",
                   help="telemetry rows: adopt an observable online latency from N pairs (default: "
                        "dmtrack.geometry.latency.ONLINE_MIN_PAIRS_OBSERVABLE; the ablation that chose it)")
    a = p.parse_args(argv)
    if a.online_min_pairs is not None:
        import dmtrack.geometry.latency as latency

        latency.ONLINE_MIN_PAIRS_OBSERVABLE = a.online_min_pairs
    notes: list[str] = []
    names = [n.strip() for n in a.trackers.split(",") if n.strip()]
    peer_ok = set(peers.runnable(",".join(n for n in names if n not in TELEMETRY), p.error, notes))
    runnable = [n for n in names if n in TELEMETRY or n in peer_ok]
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    folder = Path(a.suite) if a.suite else BENCH / "out" / f"suite_{a.split}"
    suite = load_suite(folder, a.split, set(a.sequences.split(",")) if a.sequences else None)
    res_dir = BENCH / "out" / "suite_results" / a.split
    cpu = run_all(runnable, suite, res_dir)
    scores = group_scores(runnable, suite, res_dir)
    print(f"# Suite, split {a.split}: {len(suite)} sequences in {folder}, det.txt only, no CMC"
          + (" (telemetry rows: tlog + camera.yaml + frames.csv)" if any(t in TELEMETRY for t in runnable) else "") + "\n")
    print(f"machine: {bt.machine()}\npeers: {bt.versions()}\nscored with: TrackEval 1.3.0 metrics through "
          f"dmtrack.eval (MOT17 gt conventions, sequences combined by combine_sequences)\n")
    print(tables(runnable, suite, scores, cpu))
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps({"split": a.split, "scores": scores,
                                            "cpu_ms": {f"{t}/{n}": v for (t, n), v in cpu.items()}}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
