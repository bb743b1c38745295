"""Detector settings: frozen dataclasses, validated on load (`configs/detector.yaml`).

The YAML has one section per detector (``motion:``, ``onnx:``, ``dets:``); every field is optional
(defaults below). Unknown keys, wrong types and out-of-range values raise
:class:`dmtrack.config.ConfigError` naming the file and the field (e.g. ``onnx.input_size``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping


from dmtrack.config import ConfigError, read_yaml

__all__ = ["MotionConfig", "OnnxConfig", "DetsConfig", "DetectorConfig", "load_detector_config",
           "DEFAULT_CONFIG_PATH", "detector_config_from_dict", "ONNX_LAYOUTS"]

#: features of the motion detector's calibrated score (MotionConfig.score_weights has one more: the bias)
N_SCORE_FEATURES = 5
#: the repository's configs/detector.yaml (may be absent in an installed package)
DEFAULT_CONFIG_PATH = Path(__file__).resolve().parents[2] / "configs" / "detector.yaml"


def _f(default, lo=None, hi=None, choices=None, odd=False):
    """A dataclass field with validation metadata: [lo, hi] range, allowed choices, odd ints."""
    kw = {"default_factory": (lambda d=default: type(d)(d))} if isinstance(default, (list, dict, tuple)) \
        else {"default": default}
    return field(metadata={"lo": lo, "hi": hi, "choices": choices, "odd": odd}, **kw)


@dataclass(frozen=True)
class MotionConfig:
    """Weight-free motion detector (companion.detectors.motion). Pixels are full-resolution.

    The defaults are the precision-first profile of issue 14, chosen on tune recordings (seeds
    1000-1005, one per moving-camera preset; bench/RESULTS_motion_detector.md): the warped running
    background gated by a 4-frame-gap difference, size limits from the geometry (0.35-14 m),
    temporal persistence (3 of 5 frames, >= 0.5 px/frame of travel), the short track's median
    size, blobs below 0.3 calibrated score dropped (MOTA >= 0 on the tune recordings end to end),
    and the calibrated score (logistic weights fitted with bench/bench_motion_detector.py
    --calibrate on the tune recordings). ``MOVING_CAMERA_PROFILE`` (issue 17's defaults: gap 12,
    every blob reported) and ``PLAIN_FRAME_DIFFERENCE`` are in companion.detectors.motion.

    scale           work at this fraction of the image size (0.5 = half; lower is faster and
                    misses smaller objects)
    frames          2 = |I_t - W I_t-k|; 3 = three-frame difference (the minimum of the
                    differences to t-k and t-2k), which removes the "ghost" left at the old
                    position and puts the box on the object's current position
    gap             k: frames between the compared images (the homographies are chained over
                    them). A flat-coloured object shows in a difference only where it moved, so
                    k should be about its length / its speed (px / px per frame); longer gaps
                    cost nothing per frame but see less of the view under fast camera motion
                    and more parallax of tall static objects
    refine_iters    Gauss-Newton steps of a residual translation fitted between the current
                    frame and each warped reference (at half the work scale, robust to the moving
                    objects): telemetry homographies are off by 1-7 px at 1280x720, more than
                    frame differencing tolerates along high-contrast edges; 0 = trust H as given
    refine_max_px   corrections larger than this (full-res px) are not applied
    background_rate α of a running background B warped into every frame (0 = off: report the
                    frame-difference blobs). With α > 0 the blobs are those of |I_t - B| (whole
                    silhouettes, also of flat-coloured objects that moved less than their length)
                    that hold >= gate_px pixels (work scale) of the frame difference's motion; B is
                    updated as B += α (I_t - B) except on the kept blobs (dilated by protect_px),
                    so moving objects stay out of it and "ghosts" (B still showing an object that
                    has left, or was there at the start) fade in about 1/α frames
    gate_px         see background_rate
    protect_px      see background_rate
    protect_frames  a pixel kept out of B this many frames in a row is learnt anyway (bounds
                    ghosts attached to a moving object; objects slower than their length in
                    this many frames are partly absorbed)
    tolerance       compare each pixel with the min..max of the reference's
                    (2 tolerance + 1)² neighbourhood (work-scale px; 0 = plain |difference|):
                    absorbs residual misregistration (telemetry noise, parallax, encoding)
                    along strong edges
    blur_ksize      Gaussian blur kernel (odd, 1 = none) against sensor noise and warp aliasing
    k_mad           threshold = max(min_threshold, k_mad * 1.4826 * median|d|): adaptive to the
                    noise (robust sigma of the difference image); higher = fewer false blobs
    min_threshold   grey-level floor of the threshold
    morph_open      opening kernel (px at work scale, 0 = none): removes speckle
    morph_close     closing kernel (px at work scale, 0 = none): joins fragments of one object
    min_area        smallest blob area (full-res px²)
    max_area_frac   largest blob area as a fraction of the image (larger = a bad warp, dropped)
    border_margin   px ignored along the image border and the warped-in edges
    score_contrast  score = (1 - exp(-c / score_contrast)) * (1 - exp(-area / score_area)),
    score_area      c = mean difference in the blob / threshold, area in full-res px²
    min_score       blobs scoring below are dropped
    max_detections  keep the best this many per frame
    class_id        class reported for every detection
    confirm_hits    temporal persistence (companion.detectors.persistence): a blob is reported only
                    when its short internal track was seen in >= confirm_hits of its last
                    confirm_window frames (1 = off: every blob is reported)
    confirm_window  see confirm_hits
    min_travel_px   ... and its centre, carried by the camera motion, moved >= this many px per
                    frame on average since it was first seen (full resolution): residual motion
                    the camera motion explains (parallax, misregistration) stays in place
    match_iou       IoU of a blob with a short track's predicted box to continue it
    velocity_gain   β of the short track's velocity update v ← (1 - β) v + β step
    max_misses      a short track is dropped after this many frames in a row without a blob
    size_frames     a confirmed blob is reported centred where it is, with the median width and
                    height of its short track's last size_frames blobs (1 = the blob's own box)
    min_width_m     size limits from the camera geometry (with a pose and a camera model): the
    max_width_m     bottom edge of a blob's box, back-projected to the flat ground height_agl below
                    the camera, must be this wide (metres; a pedestrian ~0.5, a bus ~12 seen
                    side-on, ~3 end-on); blobs outside are not objects (speckle, bad warps)
    score_weights   the reported score is the probability that a confirmed blob is a true
                    detection (a moving object, IoU >= 0.5): σ(w₀ + Σ wᵢ φᵢ) over the features φ =
                    (raw score, hits / confirm_window, log(1 + travel px/frame), size deviation
                    |log(w / w_median)| + |log(h / h_median)|, log10(area px²)), a logistic fit on
                    tune recordings (bench/bench_motion_detector.py --calibrate); () = the raw score
    min_confirmed_score  confirmed blobs scoring (calibrated) below this are not reported
    """

    scale: float = _f(0.5, 0.05, 1.0)
    frames: int = _f(3, choices=(2, 3))
    gap: int = _f(4, 1, 30)
    refine_iters: int = _f(2, 0, 10)
    refine_max_px: float = _f(12.0, 0.0, None)
    tolerance: int = _f(0, 0, 5)
    background_rate: float = _f(0.25, 0.0, 1.0)
    gate_px: int = _f(4, 0, None)
    protect_px: int = _f(2, 0, 31)
    protect_frames: int = _f(20, 1, 254)
    blur_ksize: int = _f(5, 1, 31, odd=True)
    k_mad: float = _f(5.0, 0.0, 100.0)
    min_threshold: float = _f(12.0, 0.0, 255.0)
    morph_open: int = _f(3, 0, 31)
    morph_close: int = _f(7, 0, 63)
    min_area: float = _f(24.0, 0.0, None)
    max_area_frac: float = _f(0.05, 0.0, 1.0)
    border_margin: int = _f(8, 0, 500)
    score_contrast: float = _f(1.5, 1e-6, None)
    score_area: float = _f(64.0, 1e-6, None)
    min_score: float = _f(0.05, 0.0, 1.0)
    max_detections: int = _f(200, 1, None)
    class_id: int = _f(0, 0, None)
    confirm_hits: int = _f(3, 1, 30)
    confirm_window: int = _f(5, 1, 30)
    min_travel_px: float = _f(0.5, 0.0, None)
    match_iou: float = _f(0.2, 0.0, 1.0)
    velocity_gain: float = _f(0.5, 0.0, 1.0)
    max_misses: int = _f(2, 0, 30)
    size_frames: int = _f(5, 1, 30)
    min_width_m: float = _f(0.35, 0.0, None)
    max_width_m: float = _f(14.0, 0.0, None)
    score_weights: tuple = _f((-8.2998, 5.1751, 3.2954, 1.5003, -3.0797, -0.3645))
    min_confirmed_score: float = _f(0.3, 0.0, 1.0)

    def __post_init__(self) -> None:
        _validate_instance(self, "MotionConfig", "motion")
        object.__setattr__(self, "score_weights", tuple(self.score_weights))   # YAML list → tuple (comparable)
        if self.confirm_hits > self.confirm_window:
            raise ConfigError(f"motion.confirm_hits ({self.confirm_hits}) must be <= motion.confirm_window "
                              f"({self.confirm_window}): no blob could ever be confirmed")
        if self.min_width_m > self.max_width_m:
            raise ConfigError(f"motion.min_width_m ({self.min_width_m}) must be <= motion.max_width_m ({self.max_width_m})")
        if self.score_weights and (len(self.score_weights) != N_SCORE_FEATURES + 1 or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in self.score_weights)):
            raise ConfigError(f"motion.score_weights must be empty or {N_SCORE_FEATURES + 1} finite numbers "
                              f"(bias first), got {self.score_weights!r}")


#: ONNX output layouts (companion.detectors.onnx documents each)
ONNX_LAYOUTS = ("yolox", "yolov5", "yolov8", "nms6", "nms7")


@dataclass(frozen=True)
class OnnxConfig:
    """ONNX detector (companion.detectors.onnx): YOLOX, YOLOv5, YOLOv8/YOLO11 and NMS-included exports.

    layout          output layout: auto (the model's metadata where it says, else yolox) | yolox
                    (1, N, 5+C) | yolov5 (1, N, 5+C) | yolov8 (1, 4+C, N; also YOLO11) | nms6
                    (1, N, 6) x1 y1 x2 y2 score cls (Ultralytics nms=True, end-to-end YOLOv10/YOLO26)
                    | nms7 (N, 7) batch x1 y1 x2 y2 cls score (YOLOv7 --end2end for onnxruntime)
    input_size      [height, width] of the network input (letterbox target); null: the model's
                    own input shape, else its metadata's imgsz
    decoded         yolox only. True: rows are [cx, cy, w, h, obj, cls...] in input pixels (exported
                    with decode_in_inference); False: raw [dx, dy, log w, log h, obj, cls...] per
                    grid cell, decoded here over `strides` (obj and cls are already sigmoids)
    strides         grid strides of the raw YOLOX output, in row order (YOLOX: 8, 16, 32)
    score_thresh    keep boxes scoring >= this (obj * max(cls) with an objectness column, max(cls)
                    without one, the model's score after built-in NMS)
    nms_thresh      IoU above which the lower-scoring box of one class is suppressed (not applied
                    again to nms6 / nms7 outputs)
    class_agnostic  NMS across classes instead of class-wise
    class_map       {model class index: name}; classes not in the map are dropped (empty: keep all,
                    named by the model's metadata when it has names)
    channel_order   bgr | rgb; null: the layout's (yolox bgr, the others rgb)
    pixel_scale     input = (pixels * pixel_scale - mean) / std; null: the layout's (yolox 1.0,
                    i.e. 0..255; the others 1/255)
    mean, std       per input channel (in channel_order), applied after pixel_scale
    pad_value       letterbox fill grey level (YOLOX and Ultralytics: 114)
    pad_center      centre the letterboxed image; null: the layout's (yolox top-left, the others
                    centred as Ultralytics' LetterBox)
    max_detections  keep the best this many per frame after NMS
    threads         onnxruntime intra-op threads (0 = its default)
    """

    layout: str = _f("auto", choices=("auto",) + ONNX_LAYOUTS)
    input_size: tuple | None = _f(None)
    decoded: bool = _f(False)
    strides: tuple = _f((8, 16, 32))
    score_thresh: float = _f(0.3, 0.0, 1.0)
    nms_thresh: float = _f(0.45, 0.0, 1.0)
    class_agnostic: bool = _f(False)
    class_map: dict = _f({})
    channel_order: str | None = _f(None, choices=("bgr", "rgb"))
    pixel_scale: float | None = _f(None, 0.0, None)
    mean: tuple = _f((0.0, 0.0, 0.0))
    std: tuple = _f((1.0, 1.0, 1.0))
    pad_value: int = _f(114, 0, 255)
    pad_center: bool | None = _f(None)
    max_detections: int = _f(300, 1, None)
    threads: int = _f(2, 0, 256)

    def __post_init__(self) -> None:
        _validate_instance(self, "OnnxConfig", "onnx")


@dataclass(frozen=True)
class DetsConfig:
    """Replay of saved MOT detections (companion.detectors.replay).

    min_score   drop saved detections scoring below this
    """

    min_score: float = _f(0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        _validate_instance(self, "DetsConfig", "dets")


@dataclass(frozen=True)
class DetectorConfig:
    """All detector sections of configs/detector.yaml."""

    motion: MotionConfig = field(default_factory=MotionConfig)
    onnx: OnnxConfig = field(default_factory=OnnxConfig)
    dets: DetsConfig = field(default_factory=DetsConfig)

    def replace(self, **changes: Any) -> "DetectorConfig":
        return dataclasses.replace(self, **changes)


_SECTIONS = {"motion": MotionConfig, "onnx": OnnxConfig, "dets": DetsConfig}
_TYPES = {"float": (int, float), "int": (int,), "bool": (bool,), "str": (str,), "list": (list, tuple), "tuple": (list, tuple),
          "dict": (dict,)}


def _check(source: str, name: str, value: Any, f) -> Any:
    """Validate one field value against its type and metadata; returns the normalised value."""
    where = f"{source}: field '{name}'"
    kind, _, nullable = (part.strip() for part in f.type.partition("|"))  # "float | None": may be null
    if value is None and nullable == "None":
        return None
    expected = _TYPES[kind]
    if (isinstance(value, bool) and kind != "bool") or not isinstance(value, expected):
        raise ConfigError(f"{where} must be {kind}{' or null' if nullable else ''}, got {value!r}")
    meta = f.metadata
    if kind == "float":
        value = float(value)
    if meta.get("choices") is not None and value not in meta["choices"]:
        raise ConfigError(f"{where} must be one of {', '.join(map(str, meta['choices']))}; got {value!r}")
    if kind in ("int", "float"):
        if meta.get("lo") is not None and value < meta["lo"]:
            raise ConfigError(f"{where} must be >= {meta['lo']}, got {value!r}")
        if meta.get("hi") is not None and value > meta["hi"]:
            raise ConfigError(f"{where} must be <= {meta['hi']}, got {value!r}")
        if meta.get("odd") and value % 2 == 0:
            raise ConfigError(f"{where} must be odd, got {value!r}")
    return value


def _validate_onnx(source: str, cfg: dict, prefix: str = "") -> dict:
    """The onnx section's checks across fields; errors name ``{prefix}onnx.<field>``."""
    p = prefix + "onnx"
    size = cfg["input_size"]
    if size is not None and (len(size) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0
                                                       for v in size)):
        raise ConfigError(f"{source}: field '{p}.input_size' must be [height, width] positive integers or null, "
                          f"got {size!r}")
    strides = cfg["strides"]
    if not strides or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in strides):
        raise ConfigError(f"{source}: field '{p}.strides' must be a list of positive integers, got {strides!r}")
    for name in ("mean", "std"):
        v = cfg[name]
        if len(v) != 3 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v) \
                or (name == "std" and not all(x > 0 for x in v)):
            raise ConfigError(f"{source}: field '{p}.{name}' must be 3 numbers (one per input channel)"
                              f"{', each > 0' if name == 'std' else ''}, got {v!r}")
        cfg[name] = tuple(float(x) for x in v)
    if size is not None and not cfg["decoded"] and cfg["layout"] in ("auto", "yolox"):
        bad = [s for s in strides if size[0] % s or size[1] % s]
        if bad:
            raise ConfigError(f"{source}: field '{p}.input_size' {size} must be divisible by every stride "
                              f"(not by {bad}) when decoded is false")
    cmap = {}
    for k, v in cfg["class_map"].items():
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ConfigError(f"{source}: field '{p}.class_map' keys must be class indices >= 0, got {k!r}")
        if not isinstance(v, str):
            raise ConfigError(f"{source}: field '{p}.class_map.{k}' must be a name (str), got {v!r}")
        cmap[k] = v
    cfg["input_size"] = None if size is None else tuple(int(v) for v in size)
    cfg["strides"] = tuple(int(v) for v in strides)
    cfg["class_map"] = cmap
    return cfg


def _validate_instance(obj, source: str, section: str) -> None:
    """Validate (and normalise) a section dataclass built directly in code."""
    values = {f.name: _check(source, f"{section}.{f.name}", getattr(obj, f.name), f) for f in fields(obj)}
    if section == "onnx":
        values = _validate_onnx(source, values)
    for name, value in values.items():
        object.__setattr__(obj, name, value)


def _build_section(source: str, section: str, data: Mapping[str, Any] | None, prefix: str = ""):
    cls = _SECTIONS[section]
    where = prefix + section                                  # the field's name in the file
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: field '{where}' must be a mapping, got {data!r}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{source}: unknown field(s) {', '.join(f'{where}.{k}' for k in unknown)}; "
                          f"valid: {', '.join(sorted(known))}")
    values = {}
    for name, f in known.items():
        value = data[name] if name in data else (f.default_factory() if f.default is dataclasses.MISSING else f.default)
        values[name] = _check(source, f"{where}.{name}", value, f)
    if section == "onnx":
        values = _validate_onnx(source, values, prefix)
    return cls(**values)


def detector_config_from_dict(data: Mapping[str, Any] | None, source: str = "DetectorConfig",
                              prefix: str = "") -> DetectorConfig:
    """Validate a mapping {motion: {...}, onnx: {...}, dets: {...}} (a `detector:` key may wrap it).

    source  the file named in errors
    prefix  how the mapping is reached in that file, e.g. ``"detector."`` for the ``detector:``
            section of a dmtrack-companion --config file: errors then name ``detector.onnx.layout``
    """
    data = {} if data is None else data
    if isinstance(data, Mapping) and "detector" in data and len(data) == 1:
        data, prefix = data["detector"] or {}, prefix + "detector."
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: {f'field {prefix[:-1]!r} ' if prefix else ''}expected a mapping with sections "
                          f"{', '.join(_SECTIONS)}, got {data!r}")
    unknown = sorted(set(data) - set(_SECTIONS))
    if unknown:
        raise ConfigError(f"{source}: unknown field(s) {', '.join(prefix + str(k) for k in unknown)}; "
                          f"valid: {', '.join(_SECTIONS)}")
    return DetectorConfig(**{name: _build_section(source, name, data.get(name), prefix) for name in _SECTIONS})


def load_detector_config(path: str | Path | None = None) -> DetectorConfig:
    """Read a detector YAML; None: configs/detector.yaml (DEFAULT_CONFIG_PATH) when it is there, else
    the built-in defaults (an installed package has no configs/). Raises ConfigError naming file and field."""
    if path is None:
        if not DEFAULT_CONFIG_PATH.is_file():
            return DetectorConfig()
        path = DEFAULT_CONFIG_PATH
    data = read_yaml(path)
    return detector_config_from_dict(data, source=str(path))
