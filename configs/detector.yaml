# Detector settings (companion/detectors/config.py documents every field).
# Pick the detector with a spec: motion (default) | onnx:PATH.onnx | dets:PATH/det.txt
# dmtrack-companion loads this file by default; --detector-config FILE replaces it, and a
# `detector:` section of --config (the same sections: motion, onnx, dets) is used when given.
# Every field is optional: a file with only `onnx: {layout: yolov8}` keeps the other defaults.

# The motion defaults are issue 14's precision-first profile, chosen on tune seeds (bench/RESULTS_motion_detector.md):
# gap 4, size limits, persistence (3 of 5 frames, travel >= 0.5 px/frame), calibrated score. Issue 17's
# moving-camera profile (every blob reported): gap: 12 and confirm_hits: 1, size_frames: 1, min_width_m: 0,
# max_width_m: 1000, score_weights: [] (MOVING_CAMERA_PROFILE); the plain difference: PLAIN_FRAME_DIFFERENCE.
motion:                # weight-free, camera-motion-compensated frame difference
  scale: 0.5           # work at half resolution
  frames: 3            # 3 = three-frame difference min(|I_t - I_t-k|, |I_t - I_t-2k|) (no ghost); 2 = |I_t - I_t-k|
  gap: 4               # k frames (homographies chained); ~ object length / speed: flat objects show only where they moved
  refine_iters: 2      # residual-translation fit per frame on top of H (telemetry H is off by 1-7 px at 1280x720); 0 = off
  refine_max_px: 12.0  # larger corrections (full-res px) are not applied
  tolerance: 0         # compare with the min..max of the reference's (2t+1)^2 neighbourhood (0 = plain difference)
  background_rate: 0.25  # running background (warped by H) for whole silhouettes, gated by the frame difference; 0 = off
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
  confirm_hits: 3      # report a blob only when its short track was seen in >= confirm_hits of confirm_window frames (1 = off)
  confirm_window: 5
  min_travel_px: 0.5   # ... and moved >= this many px/frame on average (camera motion removed): parallax stays in place
  match_iou: 0.2       # IoU to continue a short track
  velocity_gain: 0.5   # short-track velocity update gain
  max_misses: 2        # short track dropped after this many missed frames in a row
  size_frames: 5       # reported box: the median size of the short track's last blobs (1 = the blob's own)
  min_width_m: 0.35    # size limits (with a pose): the box's bottom edge on the ground must be
  max_width_m: 14.0    # between these widths in metres
  score_weights: [-8.2998, 5.1751, 3.2954, 1.5003, -3.0797, -0.3645]  # score = P(true | features): logistic weights (bias first) fitted on tune seeds with
                       # bench/bench_motion_detector.py --calibrate; [] = the raw blob score
  min_confirmed_score: 0.3  # confirmed blobs scoring below this (calibrated) are not reported

onnx:                  # ONNX export run with onnxruntime: YOLOX, YOLOv5, YOLOv8/YOLO11, or with built-in NMS
  layout: auto         # auto (the model's metadata: Ultralytics -> yolov8 / nms6, YOLOv5 -> yolov5; else yolox) |
                       # yolox (1,N,5+C) | yolov5 (1,N,5+C) | yolov8 (1,4+C,N), also YOLO11 |
                       # nms6 (1,N,6) x1 y1 x2 y2 score cls (Ultralytics nms=True, YOLOv10/YOLO26) |
                       # nms7 (N,7) batch x1 y1 x2 y2 cls score (YOLOv7 --end2end, onnxruntime NMS)
  input_size: null     # [height, width]; null = the model's own input (or its metadata's imgsz, else 640x640)
  decoded: false       # yolox only. false: raw grid output, decoded here at `strides`; true: exported with decode_in_inference
  strides: [8, 16, 32] # yolox raw grid strides, in output row order
  score_thresh: 0.3    # obj * cls (yolox, yolov5), cls (yolov8), the model's score (nms6, nms7)
  nms_thresh: 0.45     # IoU of class-wise NMS (not run again on nms6 / nms7 outputs)
  class_agnostic: false  # true: one NMS pass over all classes
  class_map: {}        # {model class index: name}; classes not listed are dropped (empty = keep all, named by the metadata)
  # VisDrone-trained example: {0: pedestrian, 1: people, 2: bicycle, 3: car, 4: van, 5: truck, ...}
  channel_order: null  # bgr | rgb; null = the layout's (yolox bgr, the others rgb)
  pixel_scale: null    # input = (pixels * pixel_scale - mean) / std; null = the layout's (yolox 1.0, the others 1/255)
  mean: [0.0, 0.0, 0.0]  # per input channel, after pixel_scale
  std: [1.0, 1.0, 1.0]
  pad_value: 114       # letterbox fill grey level
  pad_center: null     # centred letterbox; null = the layout's (yolox top-left, the others centred)
  max_detections: 300  # best boxes kept per frame after NMS
  threads: 2           # onnxruntime intra-op threads (0 = its default)

dets:                  # replay of a MOT det file, matched by frame number
  min_score: 0.0
