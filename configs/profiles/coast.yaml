# DMTrack with the learned model through coasting (issue 16): the defaults (configs/tracker.yaml) plus
# DeformMamba + MotionGate predicting every track last matched up to 30 frames ago (one forward pass
# conditioned on the lost age), and a recovery stage after the main matching that gives the
# confirmed tracks still unmatched the detections left over (and a one-frame-old newborn's) when
# they lie within chi2 9.21 of the predicted centre in the prediction's σ, height within 1.5x;
# lost tracks kept 2 s (track_buffer 60). All chosen on the tune split: bench/RESULTS_coast.md.
#   dmtrack track DETS --out RES --config configs/profiles/coast.yaml
motion: deform
fusion: gate
model_max_since: 30
lost_recovery: sigma
recovery_newborn: true
recovery_tracks: confirmed
track_buffer: 60
