# Training config of the shipped motion weights (dmtrack/weights/*.pt); see MODEL_CARD.md.
# Departures from the paper's defaults (DESIGN.md §1.6), all for the < 30 min CPU budget:
#   batch 256 (not 64: ~9x more windows/s on this CPU), lr 1e-3 (not 1e-4) with cosine decay
#   after the warm-up, 6 epochs (not 50) over 1500 random training tracks; loss weights as the paper.
epochs: 6
batch_size: 256
lr: 1.0e-3
warmup_epochs: 1.0
schedule: cosine
max_tracks: 1500
val_fraction: 0.1
seed: 0
threads: 1
