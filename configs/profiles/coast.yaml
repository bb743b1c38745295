# DMTrack with the learned model through coasting (issue 16): the defaults (configs/tracker.yaml) plus
# DeformMamba + MotionGate predicting every track last matched up to 30 frames ago (one forward pass
# conditioned on the lost age) and the σ gate for lost-track recovery (chi2 4, IoU score; chosen on tune).
# Figures: bench/RESULTS_coast.md.   dmtrack track DETS --out RES --config configs/profiles/coast.yaml
motion: deform
fusion: gate
model_max_since: 30
lost_gate: sigma
