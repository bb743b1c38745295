# DMTrack tracker settings (dmtrack.config.TrackerConfig documents every field and its trade-off).
# Defaults: what won on the tune split (bench/RESULTS_core.md, bench/bench_core_ablation.py).
# The paper's method and ByteTrack's settings: configs/profiles/paper.yaml, configs/profiles/bytetrack.yaml.
high_score: 0.6        # first-stage detections (and births) from this score (Roboflow trackers)
low_score: 0.0         # second-stage detections: every score below high_score
new_track_score: 0.6   # an unmatched detection starts a track from this score (ByteTrack; Roboflow 0.7)
match_iou: 0.3         # first stage: pairs with IoU below are never matched (paper: 0.3), for large slow boxes
match_iou_low: 0.3     # second stage (ByteTrack: 0.5)
match_iou_new: 0.3     # unconfirmed tracks (ByteTrack: 0.3)
gate_pixel_error: 6.0  # px: the gates are lowered for boxes of a few p px (detector jitter that does not shrink)
gate_speed_gain: 2.0   # and for fast tracks (slack κ·|v| px per axis); both 0 = one gate for every box
gate_floor: 0.05       # no lowered gate below this
gate_pad_px: 0.0       # alternative: gates on boxes grown by q px a side (off)
assoc: iou             # iou | uam = 0.7 IoU + 0.2 TrendSim + 0.1 Penalty | sigma
w_iou: 0.7
w_trend: 0.2
w_penalty: 0.1
uam_sigma: prediction  # prediction (paper) | innovation (σ_pred² + σ_R² + (κ v)²)
uam_speed_gain: 0.5    # κ of uam_sigma: innovation
track_buffer: 30       # frames a lost track is kept at 30 fps (scaled by frame_rate)
lost_recovery: sigma   # lost tracks take the detections left over within their prediction's σ | none
recovery_chi2: 9.21    # d² bound of that gate (99 % of a 2-D Gaussian)
recovery_size_ratio: 1.5  # largest height ratio of a recovered detection
recovery_tracks: confirmed  # also tracked tracks that missed this frame's IoU gate | lost
recovery_newborn: true # a lost identity may take a one-frame-old newborn's detection
recovery_low: false    # low-score detections too (tune: -0.3 HOTA)
recovery_unique: false # skip detections inside two candidates' gates (tune: -2.4 points re-acquired)
frame_rate: 30.0
class_aware: true      # match only detections of the track's class
duplicate_iou: 1.0     # off (Roboflow trackers); ByteTrack removes the younger of a tracked/lost pair above 0.85
max_detections: 2000   # per frame, highest scores first; the rest are dropped and counted
motion: kalman         # kalman | lstm | mamba | deform (DeformMamba)
fusion: none           # none | average | gate (MotionGate)
weights: null          # learned weights; null = the shipped ones
history_length: 8
std_weight_position: 0.05
std_weight_velocity: 0.00625
kalman_noise: height   # height (ByteTrack) | pixel (Roboflow trackers)
unconfirmed_stage: first  # newborn tracks compete in the first stage (Roboflow) | after (ByteTrack)
second_stage: all      # low detections may continue any track left (Roboflow) | tracked (ByteTrack)
confirm_first_frame: true  # tracks born in frame 1 are confirmed at once (ByteTrack)
report: consistent     # posterior where the detection agrees with the prior (d² <= report_chi2), else the detection | detection (Roboflow) | posterior (ByteTrack)
report_chi2: 9.49      # 95 % of chi-square, 4 degrees of freedom
fuse_score: false      # score × detection confidence (ByteTrack / BoT-SORT); neutral on tune
noise_fps_exponent: 0.0  # Q × (30 / fps)^e; 1 and 2 lost 0.1–0.2 HOTA on tune
lost_box_buffer: 0.0   # coasting box widened by b·k for the gates (C-BIoU); off: lost 0.7–3.5 HOTA on tune
lost_velocity_decay: 1.0  # coasting speed ×γ per frame; 1 = constant velocity (0.9 lost 0.6 HOTA on tune)
