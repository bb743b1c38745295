"""Training recordings for the motion models with both detector models (issue 16): the suite's
recipe (bench/make_suite.py RECIPE: presets, frame rates, clean / visdrone detector models) on
TRAIN seeds, det.txt + gt, no video.

    python bench/make_coast_data.py --repeats 3          # -> bench/out/coast_train/r<rep>_<entry>/

Repeat r of entry k gets seed SPLITS["train"][0] + OFFSET + r·len(RECIPE) + k (dmtrack/splits.py),
disjoint from the seeds 0–39 of bench/make_motion_data.sh. Existing complete folders are kept.
`dmtrack train --data sim:bench/out/coast_train` reads them (det.txt gives the detector noise and
misses, dmtrack.train.windows).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from companion.sim import generate, get_preset  # noqa: E402
from dmtrack.splits import seeds_of  # noqa: E402
from make_suite import RECIPE, entry_name  # noqa: E402

OFFSET = 100


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "coast_train"))
    a = ap.parse_args(argv)
    for r in range(a.repeats):
        seeds = seeds_of("train", len(RECIPE), offset=OFFSET + r * len(RECIPE))
        for k, ((preset, detector, fps, _video), seed) in enumerate(zip(RECIPE, seeds)):
            root = Path(a.out) / f"r{r}_{entry_name(k, preset, detector, fps, False)}"
            if (root / "meta.json").is_file() and (root / "det.txt").is_file():
                continue
            cfg = get_preset(preset, seed=seed, frames=a.frames, fps=float(fps), detector=detector, video=False,
                             command_line=f"bench/make_coast_data.py (repeat {r}, entry {k}, seed {seed})")
            generate(cfg, root)
            print(root.name, seed, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
