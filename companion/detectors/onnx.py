"""YOLOX-style ONNX detector run with onnxruntime (``onnx:PATH.onnx``).

Pipeline (OnnxConfig documents every field):

1. letterbox: ``r = min(H_in / h, W_in / w)``, resize to (floor(w r), floor(h r)), paste at the
   top-left (YOLOX; or centred with ``pad_center``) of an (H_in, W_in) canvas of ``pad_value``;
   input = (1, 3, H_in, W_in) float32, channels ``channel_order``, times ``pixel_scale``;
2. output (1, N, 5 + C) rows ``[cx, cy, w, h, obj, cls_1..cls_C]``; with ``decoded: false`` the
   box part is raw per grid cell and decoded here (YOLOX ``decode_outputs``): for each stride s
   (in order) the cells of the (H_in/s) × (W_in/s) grid row by row, ``cx = (dx + gx) s``,
   ``cy = (dy + gy) s``, ``w = exp(tw) s``, ``h = exp(th) s``; obj and cls are sigmoids already;
3. score = obj × max_c cls_c, class = argmax; rows below ``score_thresh`` dropped;
4. boxes to corners, un-letterboxed ``x = (x_in - pad_x) / r``, clipped to the image;
5. class-wise NMS (``class_agnostic`` for one pass over all), best ``max_detections`` kept;
   classes missing from a non-empty ``class_map`` are dropped.

onnxruntime is an optional extra (``pip install dmtrack-companion[onnx]``), imported when the
detector is built.
"""
from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np

from companion.detectors.base import Detector, FrameLike, frame_image, register_detector
from companion.detectors.config import DetectorConfig, OnnxConfig
from dmtrack.geometry.camera import CameraModel
from dmtrack.types import Detections

log = logging.getLogger(__name__)

__all__ = ["OnnxDetector", "letterbox", "yolox_grid_decode", "nms", "postprocess"]


def letterbox(image: np.ndarray, input_size: tuple[int, int], pad_value: int = 114,
              center: bool = False) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Resize keeping the aspect ratio and pad to input_size (H_in, W_in).

    image (h, w, 3) uint8 -> (canvas (H_in, W_in, 3) uint8, r, (pad_x, pad_y)) with
    ``x_in = x r + pad_x`` for image pixel x.
    """
    h_in, w_in = int(input_size[0]), int(input_size[1])
    h, w = image.shape[:2]
    r = min(h_in / h, w_in / w)
    nw, nh = max(1, int(w * r)), max(1, int(h * r))  # floor, as YOLOX preproc
    resized = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_LINEAR) if (nw, nh) != (w, h) else image
    canvas = np.full((h_in, w_in, 3), pad_value, dtype=np.uint8)
    px, py = ((w_in - nw) // 2, (h_in - nh) // 2) if center else (0, 0)
    canvas[py:py + nh, px:px + nw] = resized if resized.ndim == 3 else resized[:, :, None]
    return canvas, r, (float(px), float(py))


def yolox_grid_decode(raw: np.ndarray, input_size: tuple[int, int], strides=(8, 16, 32)) -> np.ndarray:
    """Decode raw YOLOX rows (N, 5 + C) over the stride grids (module docstring, step 2).

    N must be Σ_s (H_in / s)(W_in / s); returns a new (N, 5 + C) float32 array.
    """
    h_in, w_in = int(input_size[0]), int(input_size[1])
    grids, mults = [], []
    for s in strides:
        gh, gw = h_in // s, w_in // s
        yv, xv = np.meshgrid(np.arange(gh), np.arange(gw), indexing="ij")
        grids.append(np.stack([xv, yv], axis=-1).reshape(-1, 2))   # (gh*gw, 2), row by row
        mults.append(np.full((gh * gw, 1), s))
    grid = np.concatenate(grids).astype(np.float32)                  # (N, 2)
    stride = np.concatenate(mults).astype(np.float32)                # (N, 1)
    if len(grid) != len(raw):
        raise ValueError(f"raw YOLOX output has {len(raw)} rows, but input {h_in}x{w_in} at strides "
                         f"{tuple(strides)} gives {len(grid)} grid cells; check onnx.input_size, onnx.strides "
                         f"or set onnx.decoded: true")
    out = np.array(raw, dtype=np.float32, copy=True)
    out[:, :2] = (out[:, :2] + grid) * stride
    out[:, 2:4] = np.exp(out[:, 2:4]) * stride
    return out


def nms(xyxy: np.ndarray, scores: np.ndarray, iou_thresh: float) -> np.ndarray:
    """Greedy NMS; xyxy (M, 4), scores (M,) -> kept indices (K,) in descending score order."""
    order = np.argsort(-scores, kind="stable")
    x1, y1, x2, y2 = xyxy.T
    area = np.maximum(x2 - x1, 0) * np.maximum(y2 - y1, 0)
    keep = []
    while order.size:
        i = order[0]
        keep.append(i)
        rest = order[1:]
        w = np.maximum(0.0, np.minimum(x2[i], x2[rest]) - np.maximum(x1[i], x1[rest]))
        h = np.maximum(0.0, np.minimum(y2[i], y2[rest]) - np.maximum(y1[i], y1[rest]))
        inter = w * h
        iou = inter / np.maximum(area[i] + area[rest] - inter, 1e-12)
        order = rest[iou <= iou_thresh]
    return np.asarray(keep, dtype=np.int64)


def postprocess(out: np.ndarray, r: float, pad: tuple[float, float], image_shape: tuple[int, int],
                cfg: OnnxConfig) -> Detections:
    """Decoded rows (N, 5 + C) in input pixels -> Detections in image pixels (steps 3–5)."""
    if out.ndim != 2 or out.shape[1] < 6:
        raise ValueError(f"YOLOX output rows must be [cx, cy, w, h, obj, cls...] (5 + C >= 6 columns), got {out.shape}")
    cls_scores = out[:, 5:]
    cls = np.argmax(cls_scores, axis=1)                                           # (N,)
    score = out[:, 4] * cls_scores[np.arange(len(out)), cls]                      # (N,) obj × cls
    keep = score >= cfg.score_thresh
    if cfg.class_map:
        keep &= np.isin(cls, np.fromiter(cfg.class_map, dtype=np.int64))
    if not keep.any():
        return Detections.empty()
    rows, score, cls = out[keep].astype(np.float64), score[keep].astype(np.float64), cls[keep]
    cx, cy, w, h = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3]
    xyxy = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)    # (M, 4) input pixels
    xyxy -= np.array([pad[0], pad[1], pad[0], pad[1]])
    xyxy /= r                                                                      # image pixels
    ih, iw = image_shape[:2]
    xyxy[:, [0, 2]] = np.clip(xyxy[:, [0, 2]], 0, iw)
    xyxy[:, [1, 3]] = np.clip(xyxy[:, [1, 3]], 0, ih)
    ok = (xyxy[:, 2] > xyxy[:, 0]) & (xyxy[:, 3] > xyxy[:, 1])
    xyxy, score, cls = xyxy[ok], score[ok], cls[ok]
    if cfg.class_agnostic:
        idx = nms(xyxy, score, cfg.nms_thresh)
    else:  # class-wise: shift each class's boxes apart so that they never overlap, one pass
        offset = (cls.astype(np.float64) * (max(iw, ih) + 1.0))[:, None]
        idx = nms(xyxy + offset, score, cfg.nms_thresh)
    idx = idx[: cfg.max_detections]
    return Detections(xyxy[idx], score[idx], cls[idx].astype(np.int64))


class OnnxDetector(Detector):
    """A YOLOX-style ONNX model (module docstring).

    path    the .onnx file
    config  OnnxConfig (input size, decoding, thresholds, class map)
    """

    name = "onnx"

    def __init__(self, path: str | Path, config: OnnxConfig | None = None) -> None:
        self.path = Path(path)
        self.config = config or OnnxConfig()
        try:
            import onnxruntime as ort
        except ImportError as exc:
            raise ImportError("the onnx detector needs onnxruntime: pip install 'dmtrack-companion[onnx]' "
                              "(or pip install onnxruntime)") from exc
        if not self.path.is_file():
            raise FileNotFoundError(f"onnx detector: model file {self.path} not found")
        opts = ort.SessionOptions()
        if self.config.threads:
            opts.intra_op_num_threads = int(self.config.threads)
            opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(self.path), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # noqa: BLE001 - onnxruntime's InvalidProtobuf / InvalidGraph / Fail ... are not ValueErrors
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ValueError(f"{self.path}: not a loadable ONNX model ({first})") from None
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        shape = list(inp.shape)
        if len(shape) != 4:
            raise ValueError(f"{self.path}: input {inp.name!r} has shape {shape}; expected (1, 3, H, W)")
        hw = shape[2:]
        if all(isinstance(v, int) for v in hw) and tuple(hw) != tuple(self.config.input_size):
            raise ValueError(f"{self.path}: the model's input is {hw[0]}x{hw[1]} (H x W) but onnx.input_size "
                             f"is {list(self.config.input_size)}; set onnx.input_size: [{hw[0]}, {hw[1]}]")
        self.class_names = dict(self.config.class_map)

    def preprocess(self, image: np.ndarray) -> tuple[np.ndarray, float, tuple[float, float]]:
        """image (h, w, 3) uint8 BGR -> (blob (1, 3, H_in, W_in) float32, r, pad)."""
        c = self.config
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        canvas, r, pad = letterbox(image, c.input_size, c.pad_value, c.pad_center)
        if c.channel_order == "rgb":
            canvas = canvas[:, :, ::-1]
        blob = canvas.transpose(2, 0, 1)[None].astype(np.float32)                 # (1, 3, H_in, W_in)
        if c.pixel_scale != 1.0:
            blob *= np.float32(c.pixel_scale)
        return np.ascontiguousarray(blob), r, pad

    def detect(self, frame: FrameLike, camera_motion: np.ndarray | None = None) -> Detections:
        image = frame_image(frame)
        if image.dtype != np.uint8 or image.ndim not in (2, 3) or image.size == 0:
            raise ValueError(f"onnx detector: expected an (H, W, 3) uint8 image, got {image.shape} {image.dtype}")
        blob, r, pad = self.preprocess(image)
        (out,) = self.session.run(None, {self.input_name: blob})[:1]
        out = np.asarray(out)
        if out.ndim == 3:
            out = out[0]                                                              # (N, 5 + C)
        if not self.config.decoded:
            out = yolox_grid_decode(out, self.config.input_size, self.config.strides)
        return postprocess(out, r, pad, image.shape, self.config)


def _factory(arg: str | None, config: DetectorConfig, camera: CameraModel | None) -> OnnxDetector:
    return OnnxDetector(arg, config.onnx)


register_detector("onnx", _factory, needs_arg=True, usage="onnx:PATH.onnx")
