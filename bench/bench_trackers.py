"""Our tracker against motion-only peers: same detections, same evaluator, one table.

    python bench/bench_trackers.py            # full run (the numbers in bench/RESULTS.md)
    python bench/bench_trackers.py --quick    # 1 repeat, dense file cut to 300 frames
    python bench/bench_trackers.py --trackers dmtrack,rf-bytetrack --sequences dense50

Inputs (each skipped, with a note, when absent):
  * the real MOT15 TUD-Campus and TUD-Stadtmitte det.txt + gt.txt in ../shared/data/mot15/ (read in
    place), and their shipped reference_result.txt, scored as the row ``reference_result``;
  * the dense synthetic speed workload bench/out/dense/dense50/ (written by make_dense_dets.py
    when missing: ≈ 50 detections/frame, 1000 frames, 1280x720);
  * synthetic UAV recordings bench/out/suite/*/ (folders with det.txt, gt/gt.txt, meta.json).

For every tracker and sequence the detections are read into memory first, converted to the
tracker's input type (not timed), and only the tracker's update call is timed with
time.perf_counter (tracker-only ms/frame = sum of update times / frames) and, beside it, with
time.process_time (CPU ms/frame: robust when other jobs share the CPUs), after an untimed
warm-up of 20 frames on a throwaway instance. The dense file is run
``--repeats`` times (default 3) with a fresh tracker each time and the median is reported; the
other sequences once. No tracker gets camera motion (all are run motion-only, without CMC). Results go to bench/out/<tracker>/<seq>.txt in MOTChallenge format and are
scored with ``dmtrack.eval.evaluate_mot`` (HOTA, MOTA, IDF1 in %; IDSW a count); when that module
is unavailable (or with ``--local-eval``) a local TrackEval 1.3.0 wrapper with the same MOT15
conventions is used instead; the output says which scored the run.
"""
from __future__ import annotations

import argparse
import contextlib
import gc
import io
import json
import os
import platform
import statistics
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

import peers  # noqa: E402

OUT = BENCH / "out"
MOT15 = ROOT.parent / "shared" / "data" / "mot15"
TUD = {  # MOTChallenge seqinfo: frames, fps, width, height
    "TUD-Campus": (71, 25.0, 640, 480),
    "TUD-Stadtmitte": (179, 25.0, 640, 480),
}
DENSE = OUT / "dense" / "dense50"
_EMPTY = np.zeros((0, 6))
SUITE = OUT / "suite"


@dataclass
class Sequence:
    name: str
    det_path: Path
    gt_path: Path
    frame_rate: float
    width: int
    height: int
    frames: int
    repeats: int = 1
    group: str | None = None              # sequences of one group are also scored combined
    reference: Path | None = None
    dets: dict[int, np.ndarray] = field(default_factory=dict)   # frame -> (M, 6)

    @property
    def dets_per_frame(self) -> float:
        return sum(len(d) for d in self.dets.values()) / self.frames


# --- input ----------------------------------------------------------------------------------------

def read_mot_dets(path: Path, max_frame: int | None = None) -> dict[int, np.ndarray]:
    """MOT det file ``frame,-1,x,y,w,h,score,cls_or_-1,...`` -> {frame: (M, 6) [x1,y1,x2,y2,score,cls]}."""
    rows = np.loadtxt(path, delimiter=",", ndmin=2)
    if rows.size == 0:
        return {}
    if max_frame is not None:
        rows = rows[rows[:, 0] <= max_frame]
    frames = rows[:, 0].astype(int)
    arr = np.empty((len(rows), 6))
    arr[:, 0] = rows[:, 2]
    arr[:, 1] = rows[:, 3]
    arr[:, 2] = rows[:, 2] + rows[:, 4]
    arr[:, 3] = rows[:, 3] + rows[:, 5]
    arr[:, 4] = rows[:, 6]
    arr[:, 5] = rows[:, 7] if rows.shape[1] > 7 else -1
    order = np.argsort(frames, kind="stable")
    frames, arr = frames[order], arr[order]
    uniq, start = np.unique(frames, return_index=True)
    return {int(f): a for f, a in zip(uniq, np.split(arr, start[1:]))}


def truncate_gt(src: Path, dst: Path, max_frame: int) -> Path:
    rows = [ln for ln in src.read_text().splitlines() if ln and int(ln.split(",", 1)[0]) <= max_frame]
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text("\n".join(rows) + "\n")
    return dst


def discover(quick: bool, repeats: int, notes: list[str]) -> list[Sequence]:
    seqs: list[Sequence] = []
    for name, (frames, fps, w, h) in TUD.items():
        d = MOT15 / name
        if not (d / "det.txt").exists() or not (d / "gt.txt").exists():
            notes.append(f"skipped {name}: {d} not found (../shared/data is absent)")
            continue
        ref = d / "reference_result.txt"
        seqs.append(Sequence(name, d / "det.txt", d / "gt.txt", fps, w, h, frames, 1, "TUD",
                             ref if ref.exists() else None))
    if not (DENSE / "det.txt").exists():
        import make_dense_dets
        make_dense_dets.main(["--out", str(DENSE)])
    meta = json.loads((DENSE / "meta.json").read_text())
    frames = int(meta["frames"])
    gt = DENSE / "gt" / "gt.txt"
    if quick:
        frames = min(frames, 300)
        gt = truncate_gt(gt, OUT / "dense" / "quick_gt" / "gt.txt", frames)
    seqs.append(Sequence("dense50", DENSE / "det.txt", gt, float(meta["frame_rate"]), int(meta["width"]),
                         int(meta["height"]), frames, repeats))
    if SUITE.is_dir():
        for d in sorted(p for p in SUITE.iterdir() if p.is_dir()):
            files = [d / "det.txt", d / "gt" / "gt.txt", d / "meta.json"]
            if not all(f.exists() for f in files):
                notes.append(f"skipped suite/{d.name}: missing {', '.join(f.name for f in files if not f.exists())}")
                continue
            m = json.loads((d / "meta.json").read_text())
            fps = float(m.get("frame_rate", m.get("fps", 30.0)))
            w = int(m.get("width", m.get("image_width", 1280)))
            h = int(m.get("height", m.get("image_height", 720)))
            nf = m.get("frames", m.get("num_frames"))
            seqs.append(Sequence(f"suite-{d.name}", files[0], files[1], fps, w, h,
                                 int(nf) if nf else 0, 1, "suite"))
    else:
        notes.append("no synthetic UAV recordings in bench/out/suite/ (skipped)")
    for s in seqs:
        s.dets = read_mot_dets(s.det_path, s.frames if s.frames else None)
        if not s.frames:
            gt_last = int(np.loadtxt(s.gt_path, delimiter=",", ndmin=2)[:, 0].max())
            s.frames = max([gt_last, *s.dets.keys()])
    return seqs


# --- running --------------------------------------------------------------------------------------

def warm_up(name: str, seq: Sequence, frames: int = 20) -> None:
    """Untimed run over the first frames on a throwaway instance (lazy imports, caches)."""
    adapter = peers.make_tracker(name, seq.frame_rate, (seq.width, seq.height))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for f in range(1, min(seq.frames, frames) + 1):
            adapter.update(seq.dets.get(f, _EMPTY))


def run_once(name: str, seq: Sequence, **options) -> tuple[float, float, np.ndarray]:
    """One run of a fresh tracker over the sequence: tracker-only wall ms/frame (perf_counter),
    CPU ms/frame (process_time: all threads of this process, blind to time spent descheduled)
    and the result rows (R, 6) [frame, id, x1, y1, x2, y2]. options go to peers.make_tracker."""
    adapter = peers.make_tracker(name, seq.frame_rate, (seq.width, seq.height), **options)
    inputs = [adapter.prepare(seq.dets.get(f, _EMPTY)) for f in range(1, seq.frames + 1)]
    frame, step = adapter.frame, adapter.step
    outputs = []
    gc.collect()
    wall = cpu = 0.0
    perf, proc = time.perf_counter, time.process_time
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for native in inputs:
            c0, t0 = proc(), perf()
            out = step(native, frame)
            t1, c1 = perf(), proc()
            wall += t1 - t0
            cpu += c1 - c0
            outputs.append(out)
    rows = []
    for f, out in enumerate(outputs, start=1):
        res = adapter.postprocess(out)
        if len(res):
            rows.append(np.column_stack([np.full(len(res), f), res[:, 4], res[:, :4]]))
    result = np.vstack(rows) if rows else np.zeros((0, 6))
    return 1000.0 * wall / seq.frames, 1000.0 * cpu / seq.frames, result


@dataclass
class Timing:
    wall: list[float]   # ms/frame of every repeat (perf_counter)
    cpu: list[float]    # ms/frame of every repeat (process_time)

    @property
    def ms(self) -> float:
        return statistics.median(self.wall)

    @property
    def cpu_ms(self) -> float:
        return statistics.median(self.cpu)


def time_sequence(names: list[str], seq: Sequence) -> dict[str, tuple[Timing, np.ndarray]]:
    """Every tracker on one sequence, repeats interleaved (repeat r of every tracker before repeat
    r + 1) so that a change in machine load hits all trackers alike. Returns name -> (timings,
    first repeat's result rows); every repeat gives the same rows (the trackers are deterministic)."""
    for n in names:
        warm_up(n, seq)
    timing = {n: Timing([], []) for n in names}
    result: dict[str, np.ndarray] = {}
    for _ in range(seq.repeats):
        for n in names:
            ms, cpu_ms, rows = run_once(n, seq)
            timing[n].wall.append(ms)
            timing[n].cpu.append(cpu_ms)
            result.setdefault(n, rows)
    return {n: (timing[n], result[n]) for n in names}


def write_mot_result(path: Path, rows: np.ndarray) -> Path:
    """rows (R, 6) [frame, id, x1, y1, x2, y2] -> ``frame,id,x,y,w,h,1,-1,-1,-1``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        for f, i, x1, y1, x2, y2 in rows:
            fh.write(f"{int(f)},{int(i)},{x1:.2f},{y1:.2f},{x2 - x1:.2f},{y2 - y1:.2f},1,-1,-1,-1\n")
    return path


# --- scoring --------------------------------------------------------------------------------------

def _trackeval_local(pairs: dict[str, tuple[Path, Path, int]]) -> dict[str, dict[str, float]]:
    """Stand-in for dmtrack.eval: TrackEval 1.3.0 MOTChallenge 2D box, MOT15 conventions (no
    distractor preprocessing, every gt row with conf != 0 counts). pairs: seq -> (gt, res, frames).
    Returns {seq: {HOTA, MOTA, IDF1 (percent), IDSW}} plus 'COMBINED' when several seqs are given."""
    import trackeval

    with tempfile.TemporaryDirectory(prefix="bench_eval_") as tmp:
        tmp = Path(tmp)
        for seq, (gt, res, _) in pairs.items():
            (tmp / "gt" / seq / "gt").mkdir(parents=True)
            os.symlink(Path(gt).resolve(), tmp / "gt" / seq / "gt" / "gt.txt")
            (tmp / "trk" / "t" / "data").mkdir(parents=True, exist_ok=True)
            os.symlink(Path(res).resolve(), tmp / "trk" / "t" / "data" / f"{seq}.txt")
        eval_cfg = trackeval.Evaluator.get_default_eval_config()
        eval_cfg.update(USE_PARALLEL=False, PRINT_RESULTS=False, PRINT_CONFIG=False, TIME_PROGRESS=False,
                        OUTPUT_SUMMARY=False, OUTPUT_DETAILED=False, PLOT_CURVES=False,
                        DISPLAY_LESS_PROGRESS=True, OUTPUT_EMPTY_CLASSES=False)
        ds_cfg = trackeval.datasets.MotChallenge2DBox.get_default_dataset_config()
        ds_cfg.update(GT_FOLDER=str(tmp / "gt"), TRACKERS_FOLDER=str(tmp / "trk"), TRACKERS_TO_EVAL=["t"],
                      BENCHMARK="MOT15", SKIP_SPLIT_FOL=True, DO_PREPROC=False, PRINT_CONFIG=False,
                      SEQ_INFO={s: v[2] for s, v in pairs.items()})
        metrics = [trackeval.metrics.HOTA(), trackeval.metrics.CLEAR({"PRINT_CONFIG": False}),
                   trackeval.metrics.Identity({"PRINT_CONFIG": False})]
        with contextlib.redirect_stdout(io.StringIO()):
            res, _ = trackeval.Evaluator(eval_cfg).evaluate(
                [trackeval.datasets.MotChallenge2DBox(ds_cfg)], metrics)
    out = {}
    for seq, r in res["MotChallenge2DBox"]["t"].items():
        r = r["pedestrian"]
        key = "COMBINED" if seq == "COMBINED_SEQ" else seq
        out[key] = {"HOTA": 100 * float(np.mean(r["HOTA"]["HOTA"])), "MOTA": 100 * float(r["CLEAR"]["MOTA"]),
                    "IDF1": 100 * float(r["Identity"]["IDF1"]), "IDSW": int(r["CLEAR"]["IDSW"])}
    return out


def scorer(force_local: bool = False) -> tuple[str, object]:
    try:
        if force_local:
            raise ImportError
        from dmtrack.eval import evaluate_mot
    except ImportError:
        return "local TrackEval 1.3.0 wrapper (bench_trackers._trackeval_local)", None
    return "dmtrack.eval.evaluate_mot", evaluate_mot


def score(pairs: dict[str, tuple[Path, Path, int]], evaluate_mot) -> dict[str, dict[str, float]]:
    """pairs: seq -> (gt file, result file, frames). Returns {seq: {HOTA, MOTA, IDF1, IDSW}} and, for
    several sequences, 'COMBINED' (metrics over all of them, as the evaluator combines them)."""
    if evaluate_mot is None:
        return _trackeval_local(pairs)
    with tempfile.TemporaryDirectory(prefix="bench_eval_") as tmp:
        tmp = Path(tmp)
        (tmp / "res").mkdir()
        for seq, (gt, res, _) in pairs.items():     # GT/<seq>/gt.txt and RES/<seq>.txt, as links
            (tmp / "gt" / seq).mkdir(parents=True)
            os.symlink(Path(gt).resolve(), tmp / "gt" / seq / "gt.txt")
            os.symlink(Path(res).resolve(), tmp / "res" / f"{seq}.txt")
        result = evaluate_mot(tmp / "gt", tmp / "res")
    pick = lambda sc: {"HOTA": float(sc["HOTA"]), "MOTA": float(sc["MOTA"]), "IDF1": float(sc["IDF1"]),
                       "IDSW": int(sc["IDSW"]), "DetA": float(sc["DetA"]), "AssA": float(sc["AssA"])}
    out = {seq: pick(sc) for seq, sc in result.sequences.items()}
    out["COMBINED"] = pick(result.combined)
    return out


# --- report ---------------------------------------------------------------------------------------

def machine() -> str:
    model = "unknown CPU"
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                model = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (f"{n} CPUs (nproc), {model}; Python {platform.python_version()}, numpy {np.__version__}; "
            f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}")


def versions() -> str:
    from importlib import metadata
    parts = []
    for pkg in ("boxmot", "trackers", "supervision", "lapx", "trackeval"):
        try:
            parts.append(f"{pkg} {metadata.version(pkg)}")
        except metadata.PackageNotFoundError:
            parts.append(f"{pkg} (not installed)")
    return ", ".join(parts)


def fmt(x: float | None, digits: int = 1) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="1 repeat; dense file cut to its first 300 frames")
    p.add_argument("--repeats", type=int, default=3, help="timing repeats for the dense file (median)")
    p.add_argument("--trackers", default=",".join(peers.TRACKERS), help="comma-separated names")
    p.add_argument("--sequences", default=None, help="comma-separated sequence names (default: all found)")
    p.add_argument("--local-eval", action="store_true",
                   help="score with TrackEval directly instead of dmtrack.eval (a cross-check)")
    a = p.parse_args(argv)
    repeats = 1 if a.quick else a.repeats
    notes: list[str] = []
    runnable = peers.runnable(a.trackers, p.error, notes)
    seqs = discover(a.quick, repeats, notes)
    if a.sequences:
        wanted = set(a.sequences.split(","))
        seqs = [s for s in seqs if s.name in wanted]
    scorer_name, evaluate_mot = scorer(a.local_eval)

    print(f"# Tracker core vs peers{' (--quick)' if a.quick else ''}\n")
    print(f"machine: {machine()}")
    print(f"peers: {versions()}")
    print(f"scored with: {scorer_name}")
    for s in seqs:
        print(f"sequence {s.name}: {s.frames} frames @ {s.frame_rate:g} fps, {s.width}x{s.height}, "
              f"{s.dets_per_frame:.1f} detections/frame, timing repeats {s.repeats}")
    for n in notes:
        print(f"note: {n}")
    print()

    # rows[(tracker, seq)] = {metrics..., "ms": float | None}
    rows: dict[tuple[str, str], dict] = {}
    groups: dict[str, list[Sequence]] = {}
    for s in seqs:
        groups.setdefault(s.group or s.name, []).append(s)
    timed: dict[tuple[str, str], Timing] = {}
    for s in seqs:
        for tname, (tm, res) in time_sequence(runnable, s).items():
            write_mot_result(OUT / tname / f"{s.name}.txt", res)
            timed[(tname, s.name)] = tm
            print(f"  {tname:17s} {s.name:18s} wall {tm.ms:7.3f} ms/frame [{', '.join(f'{t:.3f}' for t in tm.wall)}]"
                  f"  cpu {tm.cpu_ms:7.3f} [{', '.join(f'{t:.3f}' for t in tm.cpu)}]", file=sys.stderr)
    for tname in runnable:
        for gname, members in groups.items():
            pairs = {s.name: (s.gt_path, OUT / tname / f"{s.name}.txt", s.frames) for s in members}
            scores = score(pairs, evaluate_mot)
            for s in members:
                tm = timed[(tname, s.name)]
                rows[(tname, s.name)] = {**scores[s.name], "ms": tm.ms, "cpu": tm.cpu_ms}
            if len(members) > 1:   # ms/frame over the group = total update time / total frames
                frames = sum(s.frames for s in members)
                rows[(tname, f"{gname} (combined)")] = {
                    **scores["COMBINED"],
                    "ms": sum(timed[(tname, s.name)].ms * s.frames for s in members) / frames,
                    "cpu": sum(timed[(tname, s.name)].cpu_ms * s.frames for s in members) / frames}
    # the shipped reference result, scored like a tracker
    for gname, members in groups.items():
        refs = {s.name: (s.gt_path, s.reference, s.frames) for s in members if s.reference}
        if refs:
            scores = score(refs, evaluate_mot)
            for s in refs:
                rows[("reference_result", s)] = {**scores[s], "ms": None, "cpu": None}
            if len(refs) > 1:
                rows[("reference_result", f"{gname} (combined)")] = {**scores["COMBINED"], "ms": None,
                                                                    "cpu": None}

    seq_order = []
    for gname, members in groups.items():
        seq_order += [s.name for s in members] + ([f"{gname} (combined)"] if len(members) > 1 else [])
    print("| tracker | sequence | HOTA | MOTA | IDF1 | IDSW | ms/frame | CPU ms/frame |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for seq in seq_order:
        for tname in [*runnable, "reference_result"]:
            r = rows.get((tname, seq))
            if r is None:
                continue
            print(f"| {tname} | {seq} | {fmt(r['HOTA'])} | {fmt(r['MOTA'])} | {fmt(r['IDF1'])} | "
                  f"{r['IDSW']} | {fmt(r['ms'], 3)} | {fmt(r['cpu'], 3)} |")
    for seq in seq_order:
        d, b = rows.get(("dmtrack", seq)), rows.get(("rf-bytetrack", seq))
        if d and b and d["ms"] and b["ms"]:
            print(f"| dmtrack / rf-bytetrack time ratio | {seq} | | | | | {d['ms'] / b['ms']:.2f} | "
                  f"{d['cpu'] / b['cpu']:.2f} |")
    print("\nms/frame: median over repeats of tracker-only wall time (perf_counter); CPU ms/frame: the same"
          " with process_time, which does not count time the process waits for a CPU.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
