"""Image camera-motion compensation with video and no telemetry: does `--cmc auto` / `--cmc image` gain?

    python bench/bench_core_cmc.py --make                  # tune recordings with video (moving presets)
    python bench/bench_core_cmc.py                         # bench/out/video_tune
    python bench/bench_core_cmc.py --split test            # bench/out/video_test (final measurement only)

For every recording folder (video.mp4, det.txt, gt/gt.txt, meta.json; its meta.json seed must be
in the --split's range, dmtrack.splits) it runs, in this process, the real command
``dmtrack track det.txt --out RES --video video.mp4 --frame-times frames.csv --cmc MODE``
(companion.cli.main; no --tlog, so no telemetry; frames.csv only stamps the frames) with MODE none, image and auto, the last also with the previous image-CMC
settings (bench_cmc.PREVIOUS, patched in for that row), and Roboflow's ByteTrackTracker() on the
same det.txt (bench/peers.py). Everything is scored with dmtrack.eval (TrackEval), combined over
the recordings and per recording. The CMC cost (ms/frame, wall, as `dmtrack track` reports it)
is in bench/bench_cmc.py --image-only, not here.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(BENCH))

import bench_trackers as bt  # noqa: E402
from dmtrack.splits import SPLITS  # noqa: E402

DIRS = {"tune": bt.OUT / "video_tune", "test": bt.OUT / "video_test"}
# moving-camera presets, rendered with video: (preset, detector model)
RECIPE = [("jerky", "clean"), ("city_drift", "clean"), ("aggressive", "clean"), ("orbit", "clean")]


def make(out: Path, split: str, frames: int = 300) -> None:
    from companion.sim import generate, get_preset

    seed = SPLITS[split][0] + 100
    for preset, detector in RECIPE:
        d = out / f"{preset}_{seed}"
        if not (d / "meta.json").exists():
            generate(get_preset(preset, seed=seed, frames=frames, video=True, detector=detector,
                                command_line=f"bench/bench_core_cmc.py --make ({preset}, {detector}, seed {seed})"), d)
        seed += 1


def run_cli(d: Path, mode: str, res: Path, previous: bool = False) -> None:
    from companion.cli.main import main as dmtrack_main
    import dmtrack.geometry.cmc as cmc_mod

    argv = ["track", str(d / "det.txt"), "--out", str(res), "--frame-rate", str(_fps(d)),
            "--frame-times", str(d / "frames.csv"), "--cmc", mode]
    if mode != "none":
        argv += ["--video", str(d / "video.mp4")]
    saved = cmc_mod.ImageMotionConfig
    if previous:
        import bench_cmc

        cmc_mod.ImageMotionConfig = lambda: bench_cmc.PREVIOUS
    try:
        with contextlib.redirect_stderr(io.StringIO()) as err:
            rc = dmtrack_main(argv)
    finally:
        cmc_mod.ImageMotionConfig = saved
    if rc != 0:
        raise SystemExit(f"dmtrack {' '.join(argv)} failed ({rc}): {err.getvalue()[-2000:]}")


def _fps(d: Path) -> float:
    return float(json.loads((d / "meta.json").read_text()).get("fps", 30.0))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--split", choices=("tune", "test"), default="tune")
    p.add_argument("--suite", type=Path, default=None)
    p.add_argument("--make", action="store_true")
    a = p.parse_args(argv)
    suite = a.suite or DIRS[a.split]
    if a.make:
        make(suite, a.split)
    lo, hi = SPLITS[a.split]
    folders = []
    for d in sorted(x for x in suite.iterdir() if (x / "video.mp4").exists() and (x / "meta.json").exists()):
        seed = int(json.loads((d / "meta.json").read_text())["seed"])
        if not lo <= seed <= hi:
            raise SystemExit(f"{d}: seed {seed} is not in the {a.split} split ({lo}-{hi})")
        folders.append(d)
    if not folders:
        raise SystemExit(f"{suite}: no recordings with video (use --make)")
    out = bt.OUT / "core_cmc" / a.split
    rows = {"rf-bytetrack": {}, "dmtrack --cmc none": {}, "dmtrack --cmc image": {}, "dmtrack --cmc auto": {},
            "dmtrack --cmc auto, previous image settings": {}}
    for d in folders:
        meta = json.loads((d / "meta.json").read_text())
        s = bt.Sequence(d.name, d / "det.txt", d / "gt" / "gt.txt", _fps(d), int(meta["width"]), int(meta["height"]),
                        int(meta["frames"]))
        s.dets = bt.read_mot_dets(s.det_path, s.frames)
        _, _, res = bt.run_once("rf-bytetrack", s)
        rows["rf-bytetrack"][d.name] = (s.gt_path, bt.write_mot_result(out / "rf" / f"{d.name}.txt", res), s.frames)
        for label, mode, prev in (("dmtrack --cmc none", "none", False), ("dmtrack --cmc image", "image", False),
                                  ("dmtrack --cmc auto", "auto", False),
                                  ("dmtrack --cmc auto, previous image settings", "auto", True)):
            r = out / label.replace(" ", "_").replace(",", "").replace("-", "") / f"{d.name}.txt"
            r.parent.mkdir(parents=True, exist_ok=True)
            run_cli(d, mode, r, prev)
            rows[label][d.name] = (s.gt_path, r, s.frames)
        print(f"  {d.name} done", file=sys.stderr)
    _, evaluate_mot = bt.scorer()
    scores = {k: bt.score(v, evaluate_mot) for k, v in rows.items()}
    print(f"# Image CMC without telemetry ({a.split} split, {suite}): {len(folders)} recordings\n")
    print("| tracker | HOTA | IDF1 | MOTA | IDSW | " + " | ".join(f"HOTA {d.name}" for d in folders) + " |")
    print("| --- | ---: | ---: | ---: | ---: | " + " | ".join("---:" for _ in folders) + " |")
    for k, sc in scores.items():
        c = sc["COMBINED"]
        print(f"| {k} | {c['HOTA']:.1f} | {c['IDF1']:.1f} | {c['MOTA']:.1f} | {c['IDSW']} | "
              + " | ".join(f"{sc[d.name]['HOTA']:.1f}" for d in folders) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
