#!/bin/sh
# Train the shipped motion weights (dmtrack/weights/{deform,mamba,lstm}.pt) on the recording
# generator's UAV presets (data from bench/make_motion_data.sh). One predictor per call:
#   sh bench/train_motion.sh deform
set -e
M=${1:-deform}
D=${2:-bench/out/motion_data/train}
dmtrack train --motion $M --config dmtrack/weights/train.yaml --out dmtrack/weights/$M.pt \
  --workdir bench/out/train_$M --no-progress \
  --data sim:$D/hover --data sim:$D/nadir --data sim:$D/oblique --data sim:$D/orbit \
  --data sim:$D/aggressive --data sim:$D/orbit_gimbal --data sim:$D/aggressive_gimbal
