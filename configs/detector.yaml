# Detector settings (companion/detectors/config.py documents every field).
# Pick the detector with a spec: motion (default) | onnx:PATH.onnx | dets:PATH/det.txt

# Moving-camera profile (measured better on generated UAV recordings, bench/bench_motion_detector.py;
# not the default because tests/test_detectors.py pins the plain frame difference's behaviour):
#   gap: 12, refine_iters: 2, background_rate: 0.25   (MOVING_CAMERA_PROFILE in companion/detectors/motion.py)
motion:                # weight-free, camera-motion-compensated frame difference
  scale: 0.5           # work at half resolution
  frames: 3            # 3 = three-frame difference min(|I_t - I_t-k|, |I_t - I_t-2k|) (no ghost); 2 = |I_t - I_t-k|
  gap: 2               # k frames (homographies chained); ~ object length / speed: flat objects show only where they moved
  refine_iters: 0      # residual-translation fit per frame on top of H (telemetry H is off by 1-7 px at 1280x720); 0 = off
  refine_max_px: 12.0  # larger corrections (full-res px) are not applied
  tolerance: 0         # compare with the min..max of the reference's (2t+1)^2 neighbourhood (0 = plain difference)
  background_rate: 0.0   # running background (warped by H) for whole silhouettes, gated by the frame difference; 0 = off
  gate_px: 4           # a background blob must hold this many moving pixels (work scale)
  protect_px: 2        # kept blobs (dilated by this) are not learnt into the background ...
  protect_frames: 20   # ... for at most this many frames in a row (bounds ghosts)
  blur_ksize: 5        # Gaussian blur (odd; 1 = none)
  k_mad: 5.0           # threshold = max(min_threshold, k_mad * 1.4826 * median|diff|)
  min_threshold: 12.0  # grey levels
  morph_open: 3        # speckle removal kernel (work-scale px; 0 = none)
  morph_close: 7       # joins fragments of one object (work-scale px; 0 = none)
  min_area: 24.0       # full-resolution px²
  max_area_frac: 0.05  # blobs larger than this fraction of the image are a bad warp, dropped
  border_margin: 8     # px ignored along the image border and the warped-in edges
  score_contrast: 1.5  # score = (1 - exp(-contrast / score_contrast)) * (1 - exp(-area / score_area))
  score_area: 64.0
  min_score: 0.05
  max_detections: 200
  class_id: 0

onnx:                  # YOLOX-style export, output 1 x N x (5 + classes)
  input_size: [640, 640]   # [height, width]
  decoded: false       # false: raw grid output, decoded here at `strides`; true: exported with decode_in_inference
  strides: [8, 16, 32]
  score_thresh: 0.3    # obj * cls
  nms_thresh: 0.45
  class_agnostic: false
  class_map: {}        # {model class index: name}; classes not listed are dropped (empty = keep all)
  # VisDrone-trained example: {0: pedestrian, 1: people, 2: bicycle, 3: car, 4: van, 5: truck, ...}
  channel_order: bgr   # YOLOX: BGR, 0..255, top-left letterbox padded with 114
  pixel_scale: 1.0
  pad_value: 114
  pad_center: false
  max_detections: 300
  threads: 2           # onnxruntime intra-op threads

dets:                  # replay of a MOT det file, matched by frame number
  min_score: 0.0
