# DMTrack as the paper states it (DESIGN.md): DeformMamba + MotionGate motion, uncertainty-aware
# association 0.7 IoU + 0.2 TrendSim + 0.1 Penalty with an IoU gate of 0.3, ByteTrack's lifecycle.
# The project's default before issue 12.   dmtrack track DETS --out RES --config configs/profiles/paper.yaml
high_score: 0.5
low_score: 0.1
new_track_score: 0.6
match_iou: 0.3
match_iou_low: 0.5
match_iou_new: 0.3
assoc: uam
w_iou: 0.7
w_trend: 0.2
w_penalty: 0.1
uam_sigma: prediction
track_buffer: 30
lost_recovery: none   # no recovery stage (as published)
class_aware: true
duplicate_iou: 0.85
motion: deform
fusion: gate
kalman_noise: height
unconfirmed_stage: after
second_stage: tracked
confirm_first_frame: true
report: posterior
gate_pixel_error: 0.0  # one gate for every box size and speed (as published)
gate_speed_gain: 0.0
