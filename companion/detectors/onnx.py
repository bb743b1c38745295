"""ONNX detector run with onnxruntime (``onnx:PATH.onnx``): YOLOX, YOLOv5, YOLOv8/YOLO11 and
exports with built-in NMS.

Pipeline (OnnxConfig documents every field; H_in x W_in = the network input, C classes):

1. letterbox: ``r = min(H_in / h, W_in / w)``, resize to (floor(w r), floor(h r)), paste at the
   top-left (YOLOX) or centred (Ultralytics ``LetterBox``: ``pad = (W_in - floor(w r)) // 2``) of an
   (H_in, W_in) canvas of ``pad_value``; input = (1, 3, H_in, W_in) float32 in ``channel_order``,
   ``(pixels * pixel_scale - mean) / std``;
2. the output, by ``layout``:

   =========  ====================  ==========================================  ==================
   layout     shape                 rows                                        score, NMS
   =========  ====================  ==========================================  ==================
   yolox      (1, N, 5 + C)         cx cy w h obj cls_1..C (raw grid cells      obj x max cls, here
                                    decoded here unless ``decoded``)
   yolov5     (1, N, 5 + C)         cx cy w h obj cls_1..C, input pixels        obj x max cls, here
   yolov8     (1, 4 + C, N)         columns cx cy w h cls_1..C (no obj;         max cls, here
                                    YOLOv8, YOLO11, Ultralytics ``export``)
   nms6       (1, N, 6)             x1 y1 x2 y2 score cls, zero-padded          the model's, done
                                    (Ultralytics ``nms=True``, YOLOv10/YOLO26)
   nms7       (N, 7) or (1, N, 7)   batch x1 y1 x2 y2 cls score (YOLOv7         the model's, done
                                    ``--end2end`` ORT_NMS)
   =========  ====================  ==========================================  ==================

   Raw YOLOX decoding (``decode_outputs``): for each stride s (in order) the cells of the
   (H_in/s) x (W_in/s) grid row by row, ``cx = (dx + gx) s``, ``cy = (dy + gy) s``,
   ``w = exp(tw) s``, ``h = exp(th) s``; obj and cls are sigmoids already.
3. class = argmax; boxes scoring below ``score_thresh`` and classes missing from a non-empty
   ``class_map`` are dropped;
4. boxes un-letterboxed ``x = (x_in - pad_x) / r``, clipped to the image;
5. class-wise NMS (``class_agnostic`` for one pass over all; skipped for nms6 / nms7, which did
   it), best ``max_detections`` kept.

``layout: auto`` reads the model's metadata (``onnx`` metadata_props), where it says:

* Ultralytics >= 8 (``ultralytics/engine/exporter.py``, ``Exporter.__call__``: ``stride``,
  ``task``, ``batch``, ``imgsz``, ``names``, ``args`` written with ``str(v)``): ``task`` must be
  ``detect``; ``args`` with ``nms: True`` (``NMSModel``: ``(N, max_det, 6)`` of ``box[keep],
  score, cls`` with ``m.xyxy = args.nms``) or an output whose last axis is 6 while the second is
  not 4 + len(names) (end-to-end YOLOv10/YOLO26) → nms6, else yolov8;
* YOLOv5's ``export.py`` writes only ``stride`` and ``names`` → yolov5;
* anything else → yolox (shapes alone are ambiguous: (1, N, 5 + C) is YOLOX and YOLOv5).

``names`` name the classes when ``class_map`` is empty, ``imgsz`` gives the input size of a model
with dynamic input dims. One dry run at start-up checks the output against the layout, so that a
wrong model file, input size or layout is one clear ValueError naming the file, not an error on
every frame.

onnxruntime is an optional extra (``pip install dmtrack-companion[onnx]``), imported when the
detector is built.
"""
from __future__ import annotations

import ast
import logging
from pathlib import Path

import cv2
import numpy as np

from companion.detectors.base import Detector, FrameLike, frame_image, register_detector
from companion.detectors.config import DetectorConfig, OnnxConfig
from dmtrack.geometry.camera import CameraModel
from dmtrack.types import Detections

log = logging.getLogger(__name__)

__all__ = ["OnnxDetector", "letterbox", "yolox_grid_decode", "nms", "decode_output", "postprocess",
           "layout_from_metadata", "PREPROCESSING"]

#: layout -> (channel_order, pixel_scale, pad_center) used when the config leaves them null:
#: YOLOX's ``preproc`` (BGR, 0..255, top-left) and Ultralytics' / YOLOv5's / YOLOv7's
#: ``LetterBox(center=True)`` + ``im[..., ::-1] / 255`` (RGB, 0..1, centred)
PREPROCESSING = {
    "yolox": ("bgr", 1.0, False),
    "yolov5": ("rgb", 1 / 255, True),
    "yolov8": ("rgb", 1 / 255, True),
    "nms6": ("rgb", 1 / 255, True),
    "nms7": ("rgb", 1 / 255, True),
}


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


def _cxcywh_to_xyxy(b: np.ndarray) -> np.ndarray:
    return np.stack([b[:, 0] - b[:, 2] / 2, b[:, 1] - b[:, 3] / 2, b[:, 0] + b[:, 2] / 2, b[:, 1] + b[:, 3] / 2], axis=1)


def _class_scores(cls_scores: np.ndarray, obj: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(M, C) class scores, optional (M,) objectness -> (score (M,), class (M,))."""
    cls = np.argmax(cls_scores, axis=1)
    score = cls_scores[np.arange(len(cls_scores)), cls]
    return (score if obj is None else obj * score), cls


def decode_output(out: np.ndarray, layout: str, num_classes: int | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """One model output -> (xyxy (M, 4) input pixels, score (M,), class (M,) int, nms_done).

    ``out`` as the model gave it (module docstring, step 2; YOLOX raw rows already grid-decoded).
    ``num_classes`` (from the metadata's names) makes the yolov8 shape check exact. A shape that
    does not fit the layout raises ValueError saying what the shape looks like.
    """
    out = np.asarray(out, dtype=np.float32)
    shape = tuple(out.shape)
    if layout == "nms7":
        rows = out[0] if out.ndim == 3 and out.shape[0] == 1 else out
        if rows.ndim != 2 or rows.shape[1] != 7:
            raise ValueError(f"layout nms7 expects (N, 7) rows [batch, x1, y1, x2, y2, cls, score], got {shape}")
        rows = rows[rows[:, 0] == 0]                                           # batch 0 (we send one image)
        return rows[:, 1:5], rows[:, 6], rows[:, 5].astype(np.int64), True
    if out.ndim != 3 or out.shape[0] != 1:
        raise ValueError(f"layout {layout} expects a (1, ...) batch of one, got {shape}")
    a, b = out.shape[1:]
    if layout == "nms6":
        if b != 6:
            raise ValueError(f"layout nms6 expects (1, N, 6) rows [x1, y1, x2, y2, score, cls], got {shape}")
        rows = out[0]
        return rows[:, :4], rows[:, 4], np.rint(rows[:, 5]).astype(np.int64), True
    if layout == "yolov8":
        if (num_classes is not None and a != 4 + num_classes) or (num_classes is None and (a < 5 or a > b)):
            expect = f"4 + {num_classes} classes = {4 + num_classes}" if num_classes is not None else "4 + C < N"
            raise ValueError(f"layout yolov8 expects (1, 4 + C, N) columns [cx, cy, w, h, cls...] ({expect}), got "
                             f"{shape}" + (": it looks like (1, N, 5 + C); try layout yolov5 or yolox" if a > b else ""))
        rows = out[0].T                                                        # (N, 4 + C)
        score, cls = _class_scores(rows[:, 4:], None)
        return _cxcywh_to_xyxy(rows[:, :4]), score, cls, False
    if layout in ("yolox", "yolov5"):
        if b < 6 or a < b:
            raise ValueError(f"layout {layout} expects (1, N, 5 + C) rows [cx, cy, w, h, obj, cls...] with N >= 5 + C, "
                             f"got {shape}" + (": it looks like (1, 4 + C, N); try layout yolov8" if a < b and a >= 5 else ""))
        rows = out[0]
        score, cls = _class_scores(rows[:, 5:], rows[:, 4])
        return _cxcywh_to_xyxy(rows[:, :4]), score, cls, False
    raise ValueError(f"unknown ONNX output layout {layout!r}; valid: yolox, yolov5, yolov8, nms6, nms7")


def postprocess(xyxy_in: np.ndarray, score: np.ndarray, cls: np.ndarray, nms_done: bool, r: float,
                pad: tuple[float, float], image_shape: tuple[int, ...], cfg: OnnxConfig) -> Detections:
    """Decoded boxes in input pixels -> Detections in image pixels (module docstring, steps 3–5)."""
    keep = score >= cfg.score_thresh
    if cfg.class_map:
        keep &= np.isin(cls, np.fromiter(cfg.class_map, dtype=np.int64))
    if not keep.any():
        return Detections.empty()
    xyxy = xyxy_in[keep].astype(np.float64)
    score, cls = score[keep].astype(np.float64), cls[keep]
    xyxy -= np.array([pad[0], pad[1], pad[0], pad[1]])
    xyxy /= r                                                                      # image pixels
    ih, iw = image_shape[:2]
    xyxy[:, [0, 2]] = np.clip(xyxy[:, [0, 2]], 0, iw)
    xyxy[:, [1, 3]] = np.clip(xyxy[:, [1, 3]], 0, ih)
    ok = (xyxy[:, 2] > xyxy[:, 0]) & (xyxy[:, 3] > xyxy[:, 1])
    xyxy, score, cls = xyxy[ok], score[ok], cls[ok]
    if nms_done:
        idx = np.argsort(-score, kind="stable")
    elif cfg.class_agnostic:
        idx = nms(xyxy, score, cfg.nms_thresh)
    else:  # class-wise: shift each class's boxes apart so that they never overlap, one pass
        offset = (cls.astype(np.float64) * (max(iw, ih) + 1.0))[:, None]
        idx = nms(xyxy + offset, score, cfg.nms_thresh)
    idx = idx[: cfg.max_detections]
    return Detections(xyxy[idx], score[idx], cls[idx].astype(np.int64))


def _literal(text: str | None):
    """A metadata value written by str(v) (a dict, a list, a bool) -> the Python value, None if unreadable."""
    if text is None:
        return None
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return None


def layout_from_metadata(meta: dict[str, str], output_shape: tuple | None = None) -> str | None:
    """The output layout an export's metadata says (module docstring), None when it says nothing.

    Raises ValueError for an Ultralytics model whose task is not ``detect``.
    """
    names = _literal(meta.get("names"))
    if "task" in meta:                                                   # Ultralytics >= 8
        if meta["task"] != "detect":
            raise ValueError(f"an Ultralytics {meta['task']!r} model; only 'detect' models give boxes")
        args = _literal(meta.get("args")) or {}
        if (isinstance(args, dict) and args.get("nms")) or str(meta.get("end2end", "")).lower() == "true":
            return "nms6"
        if output_shape is not None and len(output_shape) == 3 and output_shape[2] == 6 and isinstance(names, dict) \
                and output_shape[1] != 4 + len(names):
            return "nms6"                                                # end-to-end head (YOLOv10, YOLO26)
        return "yolov8"
    if "stride" in meta and "names" in meta:                             # YOLOv5 export.py
        return "yolov5"
    return None


class OnnxDetector(Detector):
    """An ONNX detection model (module docstring).

    path    the .onnx file
    config  OnnxConfig (layout, input size, normalisation, thresholds, class map)

    layout, input_size, channel_order, pixel_scale, pad_center   as resolved (config, else
    metadata, else the layout's convention); class_names from class_map or the metadata
    """

    name = "onnx"

    def __init__(self, path: str | Path, config: OnnxConfig | None = None) -> None:
        self.path = Path(path)
        self.config = c = config or OnnxConfig()
        try:
            import onnxruntime as ort
        except ImportError as exc:
            raise ImportError("the onnx detector needs onnxruntime: pip install 'dmtrack-companion[onnx]' "
                              "(or pip install onnxruntime)") from exc
        if not self.path.is_file():
            raise FileNotFoundError(f"onnx detector: model file {self.path} not found")
        opts = ort.SessionOptions()
        if c.threads:
            opts.intra_op_num_threads = int(c.threads)
            opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(self.path), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own types (InvalidProtobuf, Fail, ...)
            raise ValueError(f"{self.path}: not a model onnxruntime can load ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        shape = list(inp.shape)
        if len(shape) != 4 or (isinstance(shape[1], int) and shape[1] != 3):
            raise ValueError(f"{self.path}: input {inp.name!r} has shape {shape}; expected (1, 3, H, W)")
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map or {})
        out_shape = tuple(self.session.get_outputs()[0].shape)
        try:
            meta_layout = layout_from_metadata(self.metadata, out_shape)
        except ValueError as exc:
            raise ValueError(f"{self.path}: {exc}") from None
        if c.layout != "auto" and meta_layout is not None and meta_layout != c.layout:
            log.warning("%s: onnx.layout is %s but the model's metadata says %s; using %s", self.path, c.layout,
                        meta_layout, c.layout)
        self.layout = c.layout if c.layout != "auto" else (meta_layout or "yolox")
        self.input_size = self._input_size(shape[2:])
        order, scale, center = PREPROCESSING[self.layout]
        self.channel_order = c.channel_order or order
        self.pixel_scale = float(c.pixel_scale if c.pixel_scale is not None else scale)
        self.pad_center = bool(c.pad_center if c.pad_center is not None else center)
        names = _literal(self.metadata.get("names"))
        self.class_names = dict(c.class_map) or (
            {int(k): str(v) for k, v in names.items()} if isinstance(names, dict) else {})
        self._num_classes = len(names) if isinstance(names, dict) and self.layout == "yolov8" else None
        self._mean = np.asarray(c.mean, np.float32).reshape(1, 3, 1, 1)
        self._std = np.asarray(c.std, np.float32).reshape(1, 3, 1, 1)
        try:  # one dry run: a wrong layout, size or model shows now, once, naming the file
            self._decode(self._run(np.zeros((1, 3, *self.input_size), np.float32)))
        except Exception as exc:  # noqa: BLE001 - onnxruntime and decoding errors alike
            raise ValueError(f"{self.path}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__} "
                             f"(layout {self.layout}, input {self.input_size[0]}x{self.input_size[1]})") from None
        log.info("onnx detector %s: layout %s%s, input %dx%d, %s x %.5g, %s letterbox", self.path, self.layout,
                 " (from its metadata)" if c.layout == "auto" and meta_layout else "", *self.input_size,
                 self.channel_order, self.pixel_scale, "centred" if self.pad_center else "top-left")

    def _input_size(self, hw: list) -> tuple[int, int]:
        """(H_in, W_in): the model's static input dims, which onnx.input_size must match when given; for
        dynamic dims onnx.input_size, else the metadata's imgsz, else 640 x 640."""
        c = self.config
        static = all(isinstance(v, int) and v > 0 for v in hw)
        if static:
            if c.input_size is not None and tuple(hw) != tuple(c.input_size):
                raise ValueError(f"{self.path}: the model's input is {hw[0]}x{hw[1]} (H x W) but onnx.input_size "
                                 f"is {list(c.input_size)}; set onnx.input_size: [{hw[0]}, {hw[1]}] (or null)")
            return int(hw[0]), int(hw[1])
        if c.input_size is not None:
            return tuple(c.input_size)
        imgsz = _literal(self.metadata.get("imgsz"))
        if isinstance(imgsz, (list, tuple)) and len(imgsz) == 2 and all(isinstance(v, int) and v > 0 for v in imgsz):
            return int(imgsz[0]), int(imgsz[1])
        return 640, 640

    def preprocess(self, image: np.ndarray) -> tuple[np.ndarray, float, tuple[float, float]]:
        """image (h, w, 3) uint8 BGR -> (blob (1, 3, H_in, W_in) float32, r, pad)."""
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        canvas, r, pad = letterbox(image, self.input_size, self.config.pad_value, self.pad_center)
        if self.channel_order == "rgb":
            canvas = canvas[:, :, ::-1]
        blob = canvas.transpose(2, 0, 1)[None].astype(np.float32)                 # (1, 3, H_in, W_in)
        if self.pixel_scale != 1.0:
            blob *= np.float32(self.pixel_scale)
        if self.config.mean != (0.0, 0.0, 0.0) or self.config.std != (1.0, 1.0, 1.0):
            blob = (blob - self._mean) / self._std                                  # per channel
        return np.ascontiguousarray(blob), r, pad

    def _run(self, blob: np.ndarray) -> np.ndarray:
        return np.asarray(self.session.run(None, {self.input_name: blob})[0])

    def _decode(self, out: np.ndarray):
        if self.layout == "yolox" and not self.config.decoded:
            if out.ndim != 3 or out.shape[0] != 1:
                raise ValueError(f"layout yolox expects (1, N, 5 + C) rows, got {tuple(out.shape)}")
            out = yolox_grid_decode(out[0], self.input_size, self.config.strides)[None]
        return decode_output(out, self.layout, self._num_classes)

    def detect(self, frame: FrameLike, camera_motion: np.ndarray | None = None) -> Detections:
        image = frame_image(frame)
        if image.dtype != np.uint8 or image.ndim not in (2, 3) or image.size == 0:
            raise ValueError(f"onnx detector: expected an (H, W, 3) uint8 image, got {image.shape} {image.dtype}")
        blob, r, pad = self.preprocess(image)
        xyxy, score, cls, nms_done = self._decode(self._run(blob))
        return postprocess(xyxy, score, cls, nms_done, r, pad, image.shape, self.config)


def _factory(arg: str | None, config: DetectorConfig, camera: CameraModel | None) -> OnnxDetector:
    return OnnxDetector(arg, config.onnx)


register_detector("onnx", _factory, needs_arg=True, usage="onnx:PATH.onnx")
