"""Benchmark suite of generated sequences (>= 8, across presets) under bench/out/suite/ (git-ignored).

    python bench/make_suite.py [--frames 300] [--no-video] [--out bench/out/suite]

Prints, per sequence, the realism figures: objects per frame, box-size distribution (sqrt(w h)
px percentiles), share of missed gt boxes and of low-score (< 0.5) true detections, false-positive
share; and writes them to <out>/summary.json.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from tqdm import tqdm

from companion.sim import generate, get_preset

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"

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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--no-video", action="store_true")
    ap.add_argument("--out", default="bench/out/suite")
    a = ap.parse_args()
    out = Path(a.out)
    summary = {}
    print(f"{'sequence':28s} obj/frame  size p10/p50/p90 px   missed  low-score  FP share")
    for preset, seed, over in tqdm(SUITE, desc="suite", leave=False):
        if "attitude_from" in over and not Path(over["attitude_from"]).is_file():
            continue
        name = f"{preset}_{seed:02d}" + ("_real" if "attitude_from" in over else "")
        cfg = get_preset(preset, seed=seed, frames=a.frames, video=not a.no_video,
                         command_line=f"bench/make_suite.py ({preset}, seed {seed}, {over})", **over)
        rec = generate(cfg, out / name)
        s = rec.stats
        summary[name] = s
        bs = s["box_size_px"]
        print(f"{name:28s} {s['objects_per_frame']['mean']:8.1f}  {bs['p10']:5.1f}/{bs['p50']:5.1f}/{bs['p90']:6.1f}"
              f"   {s['missed_share']:6.1%}  {s['low_score_share_of_true']:8.1%}  {s['false_pos_share']:7.1%}"
              + (f"  render+encode {s['render_encode_fps']:.0f} fps" if "render_encode_fps" in s else ""))
    (out / "summary.json").write_text(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
