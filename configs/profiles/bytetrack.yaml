# ByteTrack's published settings (ifzhang/ByteTrack, yolox/tracker/byte_tracker.py BYTETracker.update
# with the MOT17 demo arguments): track_thresh 0.5 (high_score), det_thresh = track_thresh + 0.1
# (new_track_score), low detections from 0.1; IoU-distance thresholds match_thresh 0.8 (first stage:
# IoU >= 0.2), 0.5 (second stage: IoU >= 0.5), 0.7 (unconfirmed: IoU >= 0.3); track_buffer 30;
# Kalman filter on [cx, cy, a, h] with height-relative noise, its posterior reported; one class.
# (ByteTrack's fuse_score multiplies IoU by the detection score in the first stage only; TrackerConfig's
# fuse_score does it in every stage, so it stays off here.)   dmtrack track DETS --out RES --config configs/profiles/bytetrack.yaml
high_score: 0.5
low_score: 0.1
new_track_score: 0.6
match_iou: 0.2
match_iou_low: 0.5
match_iou_new: 0.3
assoc: iou
track_buffer: 30
lost_recovery: none   # no recovery stage (as published)
class_aware: false
duplicate_iou: 0.85
motion: kalman
fusion: none
kalman_noise: height
unconfirmed_stage: after
second_stage: tracked
confirm_first_frame: true
report: posterior
gate_pixel_error: 0.0  # one gate for every box size and speed (as published)
gate_speed_gain: 0.0
