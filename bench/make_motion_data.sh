#!/bin/sh
# Training and held-out data for the motion models (bench/out/ is git-ignored):
#   train: every UAV preset of the recording generator, seeds 0..39, trajectories-only mode
#   test:  the same presets, seeds 1000..1009 (never seen in training; the tune split of dmtrack/splits.py,
#          so figures on them choose settings, they are not test-split results)
set -e
OUT=${1:-bench/out/motion_data}
for p in hover nadir oblique orbit aggressive orbit_gimbal aggressive_gimbal; do
  python -m companion.sim.cli --preset $p --seed 0 --trajectories 40 --out $OUT/train/$p
  python -m companion.sim.cli --preset $p --seed 1000 --trajectories 10 --out $OUT/test/$p
done
