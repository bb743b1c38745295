"""The benchmark suite of generated UAV sequences, one split at a time (issue 12's measuring stick).

    python bench/make_suite.py                      # test split -> bench/out/suite_test/  (tables report this)
    python bench/make_suite.py --split tune         # same recipe, tune seeds -> bench/out/suite_tune/
    python bench/make_suite.py --no-video           # skip the 4 video renders (det-only everywhere)
    python bench/make_suite.py --legacy --no-video  # the old 10-recording suite (train seeds 1..10) -> bench/out/suite

RECIPE is 18 sequences of 300 frames: the presets of companion/sim/presets.py (city drift with
10°/s yaw oscillation, dense 90–120 objects mostly under 20 px, fast oblique traffic at 32 m/s,
jerky flight with attitude steps and vibration, and the older nadir/oblique/orbit/aggressive/
hover/gimbal ones), frame rates 10/15/30/60 fps, both detector models (9 "clean", 9 "visdrone"),
4 of them with video (rendered, 1280×720 like the rest; the others det-only). Entry k of the recipe
gets seed ``SPLITS[split][0] + k`` (dmtrack/splits.py), so the tune and test suites are the
same scenarios with disjoint seeds; folder names are ``<k>_<preset>_<detector>_<fps>fps[_video]``.

Prints, per sequence, the realism figures (objects per frame, box size sqrt(w h) px percentiles,
missed share of gt boxes, false positives per frame, low-score (< 0.5) share of true detections)
and writes them with the recipe to <out>/summary.json.

    python bench/make_suite.py --hard --split tune --frames 120   # HARD_RECIPE -> bench/out/hard_tune/

``--hard``: HARD_RECIPE instead, the hard-registration recordings of issue 14 (all with video,
1280×720, 30 fps, "clean" detector so the camera-motion source is what differs): entry k gets seed
``SPLITS[split][0] + HARD_SEED_OFFSET + k`` (disjoint from RECIPE's seeds; RECIPE is unchanged, so
older figures stay comparable). Score with bench/bench_cmc_fused.py --suite bench/out/hard_<split>. Existing complete sequences are kept
(delete the folder to regenerate). Score with bench/bench_suite.py.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.sim import generate, get_preset  # noqa: E402
from companion.sim.generate import _json_default  # noqa: E402
from dmtrack.splits import SPLITS, seeds_of  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
VIDEO_SIZE = (1280, 720)

#: (preset, detector model, fps, video) per entry; entry k gets the k-th seed of the split
RECIPE: list[tuple[str, str, float, bool]] = [
    ("city_drift", "clean", 30, True),
    ("jerky", "visdrone", 30, True),
    ("highway_fast", "clean", 30, True),
    ("orbit", "visdrone", 15, True),
    ("city_drift", "visdrone", 15, False),
    ("city_drift", "clean", 60, False),
    ("dense", "clean", 30, False),
    ("dense", "visdrone", 30, False),
    ("highway_fast", "clean", 10, False),
    ("highway_fast", "visdrone", 30, False),
    ("jerky", "clean", 30, False),
    ("jerky", "visdrone", 60, False),
    ("oblique", "visdrone", 30, False),
    ("nadir", "clean", 15, False),
    ("orbit", "clean", 30, False),
    ("aggressive", "visdrone", 30, False),
    ("hover", "visdrone", 10, False),
    ("orbit_gimbal", "clean", 60, False),
]

#: issue 14's hard-registration recordings (companion/sim/presets.py): image-hard ones (low texture,
#: blur, fast rotation, compression, large movers) and a telemetry-hard one (unreported mount wobble)
HARD_RECIPE: list[tuple[str, str, float, bool]] = [
    ("jerky_water", "clean", 30, True),
    ("jerky_featureless", "clean", 30, True),
    ("jerky_blur", "clean", 30, True),
    ("jerky_spin", "clean", 30, True),
    ("jerky_lowbitrate", "clean", 30, True),
    ("large_movers", "clean", 30, True),
    ("jerky_wobble", "clean", 30, True),
    ("jerky_sea", "clean", 30, True),
]
HARD_SEED_OFFSET = 500

#: the previous 10-recording suite (seeds 1..10: inside the train split, so not a test set); kept
#: for the commands of bench/RESULTS_ablations.md and bench/RESULTS_cmc.md (bench_ablations.py,
#: bench_cmc_accuracy.py import it)
SUITE = [
    ("hover", 1, {}),
    ("nadir", 2, {}),
    ("oblique", 3, {}),
    ("orbit", 4, {}),
    ("aggressive", 5, {}),
    ("orbit_gimbal", 6, {}),
    ("aggressive_gimbal", 7, {}),
    ("oblique", 8, {"capture_delay_s": 0.0}),
    ("nadir", 9, {"attitude_from": str(SHARED / "tlogs" / "quadplane_sitl.tlog"), "attitude_offset_s": 60.0}),
    ("hover", 10, {"attitude_from": str(SHARED / "ulog" / "px4_auav_x21_real.ulg"), "attitude_offset_s": 5.0}),
]


def entry_name(k: int, preset: str, detector: str, fps: float, video: bool) -> str:
    return f"{k:02d}_{preset}_{detector}_{fps:g}fps" + ("_video" if video else "")


def recipe_configs(split: str, frames: int = 300, video: bool = True, hard: bool = False) -> list[tuple[str, object]]:
    """(folder name, ScenarioConfig) of every RECIPE (hard: HARD_RECIPE) entry for ``split``."""
    out = []
    recipe, offset = (HARD_RECIPE, HARD_SEED_OFFSET) if hard else (RECIPE, 0)
    flag = " --hard" if hard else ""
    for k, ((preset, detector, fps, with_video), seed) in enumerate(zip(recipe, seeds_of(split, len(recipe), offset))):
        with_video = with_video and video
        size = dict(zip(("width", "height"), VIDEO_SIZE)) if with_video else {}
        cfg = get_preset(preset, seed=seed, frames=frames, fps=float(fps), detector=detector, video=with_video,
                         command_line=f"bench/make_suite.py{flag} --split {split} (entry {k}: {preset}, {detector}, "
                                      f"{fps:g} fps, seed {seed}{', video' if with_video else ''})", **size)
        out.append((entry_name(k, preset, detector, fps, with_video), cfg))
    return out


def legacy_configs(frames: int, video: bool) -> list[tuple[str, object]]:
    out = []
    for preset, seed, over in SUITE:
        if "attitude_from" in over and not Path(over["attitude_from"]).is_file():
            continue
        name = f"{preset}_{seed:02d}" + ("_real" if "attitude_from" in over else "")
        out.append((name, get_preset(preset, seed=seed, frames=frames, video=video,
                                     command_line=f"bench/make_suite.py --legacy ({preset}, seed {seed}, {over})", **over)))
    return out


def realism(s: dict, frames: int) -> str:
    bs = s["box_size_px"]
    return (f"{s['objects_per_frame']['mean']:7.1f}  {bs['p10']:5.1f}/{bs['p50']:5.1f}/{bs['p90']:6.1f}"
            f"   {s['missed_share']:6.1%}  {s['detector']['false_pos'] / frames:6.1f}  {s['low_score_share_of_true']:8.1%}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", choices=("test", "tune"), default="test", help="which seeds (dmtrack/splits.py)")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--no-video", action="store_true", help="det-only for every entry")
    ap.add_argument("--legacy", action="store_true", help="the old 10-recording suite (train seeds) instead")
    ap.add_argument("--hard", action="store_true", help="HARD_RECIPE (issue 14's hard-registration presets) instead")
    ap.add_argument("--out", help="default bench/out/suite_<split> (hard_<split> with --hard, suite with --legacy)")
    a = ap.parse_args(argv)
    if a.legacy:
        out, configs = Path(a.out or ROOT / "bench" / "out" / "suite"), legacy_configs(a.frames, not a.no_video)
    else:
        if a.split not in SPLITS:
            ap.error(f"unknown split {a.split}")
        stem = "hard" if a.hard else "suite"
        out = Path(a.out or ROOT / "bench" / "out" / f"{stem}_{a.split}")
        configs = recipe_configs(a.split, a.frames, not a.no_video, hard=a.hard)
    summary = {}
    print(f"{'sequence':40s} obj/frame  size p10/p50/p90 px   missed  FP/frame  low-score")
    for name, cfg in configs:
        root = out / name
        meta_path = root / "meta.json"
        done = meta_path.is_file() and (not cfg.video or (root / "video.mp4").is_file())
        if done:   # same scenario as the recipe now gives (a changed preset regenerates)
            meta = json.loads(meta_path.read_text())
            done = meta.get("config") == json.loads(json.dumps(dataclasses.asdict(cfg), default=_json_default))
        if done:
            s = meta["counts"]
        else:
            s = generate(cfg, root).stats
        summary[name] = {"preset": cfg.preset, "seed": cfg.seed, "detector_model": cfg.detector.model, "fps": cfg.fps,
                         "frames": cfg.frames, "video": cfg.video, "width": cfg.width, "height": cfg.height, **s}
        print(f"{name:40s} {realism(s, cfg.frames)}"
              + (f"  render+encode {s['render_encode_fps']:.0f} fps" if "render_encode_fps" in s else ""), flush=True)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
