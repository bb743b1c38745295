# DMTrack tracker settings (dmtrack.config.TrackerConfig documents every field).
# Defaults: the paper's association weights and IoU gate, ByteTrack's lifecycle.
high_score: 0.5        # first-stage detections (and births) from this score
low_score: 0.1         # second-stage detections in [low_score, high_score)
new_track_score: 0.6   # an unmatched detection starts a track from this score
match_iou: 0.3         # first stage: pairs with IoU below are never matched (paper)
match_iou_low: 0.5     # second stage (ByteTrack)
match_iou_new: 0.3     # unconfirmed tracks (ByteTrack)
assoc: uam             # uam = 0.7 IoU + 0.2 TrendSim + 0.1 Penalty | iou | sigma
w_iou: 0.7
w_trend: 0.2
w_penalty: 0.1
track_buffer: 30       # frames a lost track is kept at 30 fps (scaled by frame_rate)
frame_rate: 30.0
class_aware: true      # match only detections of the track's class
duplicate_iou: 0.85
max_detections: 2000   # per frame, highest scores first; the rest are dropped and counted
motion: deform         # kalman | lstm | mamba | deform (DeformMamba)
fusion: gate           # none | average | gate (MotionGate)
weights: null          # learned weights; null = the shipped ones
history_length: 8
std_weight_position: 0.05
std_weight_velocity: 0.00625
