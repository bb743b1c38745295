# Training config of the shipped DeformMamba weights (dmtrack/weights/deform.pt, issue 16); see MODEL_CARD.md.
# mamba.pt and lstm.pt are from the previous recipe (their train_config is in each file's meta).
# Data: bench/make_coast_data.py (the suite recipe on train seeds, both detector models), observations
# from each recording's det.txt; windows at every lost age (dmtrack.train.windows).
# Departures from the paper's defaults (DESIGN.md §1.6), for the CPU budget (2 shared cores):
#   batch 256 (not 64), lr 1e-3 (not 1e-4) with cosine decay after a 1-epoch warm-up, at most 30 epochs,
#   early stop after 3 epochs without a better validation loss, 20 min time cap. Loss weights as the paper
#   (summed L1 : NLL = 1 : 0.2).
epochs: 30
batch_size: 256
lr: 1.0e-3
warmup_epochs: 1.0
schedule: cosine
val_fraction: 0.1
seed: 0
threads: 1
offset_lr_mult: 10.0
patience: 3
max_minutes: 20.0
observed: true
model:
  predictor: deform
  conditioned: true
