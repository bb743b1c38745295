#!/bin/sh
# Train the shipped DeformMamba weights (dmtrack/weights/deform.pt) on the recordings of
# bench/make_coast_data.py (train seeds, both detector models, det.txt observations):
#   python bench/make_coast_data.py --repeats 2 && sh bench/train_motion.sh
# (mamba.pt / lstm.pt: the previous recipe, bench/make_motion_data.sh, see MODEL_CARD.md.)
set -e
M=${1:-deform}
D=${2:-bench/out/coast_train}
python -m companion.cli.main train --motion $M --config dmtrack/weights/train.yaml --out dmtrack/weights/$M.pt \
  --workdir bench/out/train_$M --no-progress --data sim:$D
