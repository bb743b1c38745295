"""Detectors: one frame in, `dmtrack.types.Detections` out.

    det = make_detector("motion", "configs/detector.yaml")      # or "onnx:yolox_s.onnx", "dets:det.txt"
    det = SafeDetector(det)                                      # exceptions -> logged, counted, empty
    detections = det.detect(frame, camera_motion=H_prev_to_cur)

See companion.detectors.base for the registry and the `pixels` convention (distortion).
"""
from companion.detectors.base import DETECTORS, Detector, SafeDetector, make_detector, parse_spec, register_detector
from companion.detectors.config import (DetectorConfig, DetsConfig, MotionConfig, OnnxConfig,
                                        detector_config_from_dict, load_detector_config)
from companion.detectors.motion import MotionDetector
from companion.detectors.replay import DetsReplay
from companion.detectors.undistort import distort_boxes, distort_detections, undistort_boxes, undistort_detections

__all__ = ["Detector", "DETECTORS", "register_detector", "make_detector", "parse_spec", "SafeDetector",
           "DetectorConfig", "MotionConfig", "OnnxConfig", "DetsConfig", "load_detector_config",
           "detector_config_from_dict", "MotionDetector", "DetsReplay", "OnnxDetector",
           "undistort_boxes", "distort_boxes", "undistort_detections", "distort_detections"]


def __getattr__(name: str):
    if name == "OnnxDetector":  # its module is light, onnxruntime is imported only when one is built
        from companion.detectors.onnx import OnnxDetector
        return OnnxDetector
    raise AttributeError(name)
