"""ONNX output layouts (YOLOX, YOLOv5, YOLOv8/YOLO11, NMS-included nms6 / nms7): decoding,
letterbox un-scaling, input normalisation, NMS and class filtering against hand-computed boxes,
layout from the model's metadata, and one clear error naming the file for a wrong model file,
wrong input size or wrong / unknown layout.

The models are built here with onnx.helper: output = constant rows + mask × mean(input channel 0),
so that the rows are known exactly and one score shows what the network was fed. The metadata
keys are those Ultralytics writes (ultralytics/engine/exporter.py, ``Exporter.__call__``:
``self.metadata = {..., "stride", "task", "batch", "imgsz", "names", "args"}``, each stored as
``str(v)`` in ``export_onnx``) and YOLOv5's ``export.py`` (``{"stride": ..., "names": ...}``).
Ultralytics' NMS export (``NMSModel.forward``) gives ``(1, max_det, 6)`` rows ``box, score, cls``
zero-padded, boxes xyxy (``m.xyxy = self.args.nms``); YOLOv7's ``--end2end`` for onnxruntime
(models/experimental.py, ``ONNX_ORT.forward``) gives ``cat([X, selected_boxes,
selected_categories, selected_scores], 1)`` = (N, 7) ``batch, x1, y1, x2, y2, cls, score``.
"""
from __future__ import annotations

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from companion.detectors import DetectorConfig, OnnxConfig, load_detector_config, make_detector  # noqa: E402
from dmtrack.config import ConfigError  # noqa: E402

# image 200 x 100 (w x h) into a 64 x 64 input: r = min(64/100, 64/200) = 0.32 -> 64 x 32 resized;
# centred (Ultralytics) pad_y = (64 - 32) // 2 = 16, pad_x = 0; top-left (YOLOX) pad = 0.
R = 0.32
IMAGE = np.zeros((100, 200, 3), np.uint8)
IMAGE[:] = (10, 20, 200)          # BGR: red is 200


def build(path, rows: np.ndarray, mask: np.ndarray | None = None, input_hw=(64, 64), metadata=None,
          dynamic: bool = False):
    """An ONNX model (1, 3, H, W) -> rows + mask * mean(input[:, 0]) (rows' shape); metadata_props."""
    rows = np.asarray(rows, np.float32)
    mask = np.zeros_like(rows) if mask is None else np.asarray(mask, np.float32)
    dims = ["batch", 3, "h", "w"] if dynamic else [1, 3, *input_hw]
    nodes = [
        helper.make_node("Gather", ["images", "zero"], ["ch0"], axis=1),
        helper.make_node("ReduceMean", ["ch0"], ["m"], axes=[0, 1, 2], keepdims=0),
        helper.make_node("Mul", ["mask", "m"], ["term"]),
        helper.make_node("Add", ["rows", "term"], ["output0"]),
    ]
    graph = helper.make_graph(
        nodes, "g", [helper.make_tensor_value_info("images", TensorProto.FLOAT, dims)],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(rows.shape))],
        initializer=[numpy_helper.from_array(np.array(0, np.int64), "zero"),
                     numpy_helper.from_array(rows, "rows"), numpy_helper.from_array(mask, "mask")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    for k, v in (metadata or {}).items():
        p = model.metadata_props.add()
        p.key, p.value = k, str(v)
    onnx.save(model, str(path))
    return path


def ultralytics_meta(names=("person", "car"), nms=False, task="detect", imgsz=(64, 64)):
    return {"author": "Ultralytics", "stride": 32, "task": task, "batch": 1, "imgsz": list(imgsz),
            "names": dict(enumerate(names)), "args": {"batch": 1, "half": False, "nms": nms}}


def unletterbox(xyxy_in, pad=(0.0, 16.0)):
    """Input pixels -> image pixels, written out: x = (x_in - pad_x) / r, clipped to 200 x 100."""
    b = np.asarray(xyxy_in, float) - np.array([pad[0], pad[1], pad[0], pad[1]])
    b /= R
    b[:, [0, 2]] = b[:, [0, 2]].clip(0, 200)
    b[:, [1, 3]] = b[:, [1, 3]].clip(0, 100)
    return b


def sorted_dets(d):
    order = np.argsort(-d.scores, kind="stable")
    return d.xyxy[order], d.scores[order], d.classes[order]


def test_yolov8_layout_from_ultralytics_metadata_decoding_letterbox_normalisation_and_nms(tmp_path):
    # (1, 4 + C, N) columns [cx, cy, w, h, cls0, cls1]; C = 2, N = 6
    cols = np.array([
        [32, 32, 16, 8, 0.0, 0.9],      # 0: car, score = mean(R channel) (mask below) + 0.0 ... see below
        [33, 32, 16, 8, 0.0, 0.8],      # 1: car, IoU with 0 = 120/136 = 0.88: suppressed by 0 (0.9 + ...)
        [33, 32, 16, 8, 0.7, 0.1],      # 2: person at the same place: kept (class-wise NMS)
        [10, 30, 8, 8, 0.2, 0.1],       # 3: below score_thresh 0.3: dropped
        [60, 40, 10, 4, 0.5, 0.0],      # 4: person, right edge at 65 -> clipped to the image (x 200)
        [5, 10, 4, 4, 0.0, 0.0],        # 5: in the top padding, score 0
    ], np.float32).T[None]              # (1, 6, 6)
    mask = np.zeros_like(cols)
    mask[0, 5, 0] = 0.1                  # box 0's car score += 0.1 * mean(input channel 0)
    path = build(tmp_path / "yolo11n.onnx", cols, mask, metadata=ultralytics_meta())
    det = make_detector(f"onnx:{path}", DetectorConfig())
    assert det.layout == "yolov8"
    assert det.input_size == (64, 64) and det.channel_order == "rgb" and det.pad_center
    assert det.class_names == {0: "person", 1: "car"}
    xyxy, scores, classes = sorted_dets(det.detect(IMAGE))
    # RGB /255, centred: channel 0 is red = 200 over the 64 x 32 image, 114 over the 2 x 64 x 16 padding
    mean_r = (200 * 64 * 32 + 114 * 64 * 32) / (64 * 64) / 255
    np.testing.assert_allclose(scores, [0.9 + 0.1 * mean_r, 0.7, 0.5], atol=1e-5)
    np.testing.assert_array_equal(classes, [1, 0, 0])
    expect = unletterbox([[24, 28, 40, 36], [25, 28, 41, 36], [55, 38, 65, 42]])
    np.testing.assert_allclose(xyxy, expect, atol=1e-3)
    np.testing.assert_allclose(expect[2], [171.875, 68.75, 200.0, 81.25])   # by hand: (55-0)/.32, (38-16)/.32 ...
    # class filtering: only cars
    only_car = make_detector(f"onnx:{path}", DetectorConfig(onnx=OnnxConfig(class_map={1: "car"})))
    assert only_car.detect(IMAGE).classes.tolist() == [1]
    # class-agnostic NMS: box 2 (person, IoU 0.88 with the car) goes too
    agn = make_detector(f"onnx:{path}", DetectorConfig(onnx=OnnxConfig(class_agnostic=True)))
    assert len(agn.detect(IMAGE)) == 2


def test_yolov5_layout_from_yolov5_metadata_obj_times_cls(tmp_path):
    # (1, N, 5 + C) rows [cx, cy, w, h, obj, cls0, cls1] in input pixels
    rows = np.array([[32, 32, 20, 10, 0.8, 0.25, 0.9],       # car 0.72
                     [40, 20, 8, 6, 0.5, 0.9, 0.1],          # person 0.45
                     [10, 40, 8, 8, 0.9, 0.3, 0.3],          # 0.27 < 0.3: dropped
                     *[[0] * 7] * 5], np.float32)[None]
    path = build(tmp_path / "yolov5s.onnx", rows, metadata={"stride": 32, "names": {0: "person", 1: "car"}})
    det = make_detector(f"onnx:{path}")
    assert det.layout == "yolov5" and det.pixel_scale == pytest.approx(1 / 255)
    xyxy, scores, classes = sorted_dets(det.detect(IMAGE))
    np.testing.assert_allclose(scores, [0.72, 0.45], atol=1e-6)
    np.testing.assert_array_equal(classes, [1, 0])
    np.testing.assert_allclose(xyxy, unletterbox([[22, 27, 42, 37], [36, 17, 44, 23]]), atol=1e-3)


def test_yolox_layout_default_bgr_top_left_and_mean_std(tmp_path):
    rows = np.array([[32, 16, 20, 10, 0.0, 1.0], *[[0] * 6] * 6], np.float32)[None]   # (1, 7, 6), C = 1
    mask = np.zeros_like(rows)
    mask[0, 0, 4] = 1.0                                                   # obj = mean(input channel 0)
    path = build(tmp_path / "yolox.onnx", rows, mask)
    cfg = DetectorConfig(onnx=OnnxConfig(decoded=True, mean=(30.0, 0.0, 0.0), std=(80.0, 1.0, 1.0)))
    det = make_detector(f"onnx:{path}", cfg)
    assert det.layout == "yolox" and det.channel_order == "bgr" and not det.pad_center
    out = det.detect(IMAGE)
    # BGR 0..255, top-left: channel 0 = blue = 10 on the image, 114 padding; (x - 30) / 80      # = 0.4
    mean_b = ((10 * 64 * 32 + 114 * 64 * 32) / (64 * 64) - 30) / 80      # = 0.4
    np.testing.assert_allclose(out.scores, [mean_b], atol=1e-5)
    np.testing.assert_allclose(out.xyxy, unletterbox([[22, 11, 42, 21]], pad=(0, 0)), atol=1e-3)


def test_nms6_from_metadata_keeps_the_models_nms_and_drops_padding(tmp_path):
    rows = np.zeros((1, 5, 6), np.float32)                     # (1, max_det, 6), zero-padded
    rows[0, 0] = [20, 20, 40, 30, 0.9, 1]
    rows[0, 1] = [22, 20, 42, 30, 0.6, 1]                      # overlaps row 0: the model kept it, so do we
    path = build(tmp_path / "yolo11n_nms.onnx", rows, metadata=ultralytics_meta(nms=True))
    det = make_detector(f"onnx:{path}")
    assert det.layout == "nms6"
    xyxy, scores, classes = sorted_dets(det.detect(IMAGE))
    np.testing.assert_allclose(scores, [0.9, 0.6], atol=1e-6)
    np.testing.assert_allclose(xyxy, unletterbox([[20, 20, 40, 30], [22, 20, 42, 30]]), atol=1e-3)
    assert classes.tolist() == [1, 1]
    # an end-to-end head (YOLOv10 / YOLO26: no nms arg, (1, 300, 6) while 4 + C = 6 would be 2 classes)
    e2e = build(tmp_path / "yolov10n.onnx", np.zeros((1, 300, 6), np.float32), metadata=ultralytics_meta(names=range(80)))
    assert make_detector(f"onnx:{e2e}").layout == "nms6"


def test_nms7_yolov7_end2end_rows(tmp_path):
    rows = np.array([[0, 20, 20, 40, 30, 2, 0.8],
                     [0, 0, 0, 10, 10, 0, 0.1],                 # below score_thresh
                     [1, 20, 20, 40, 30, 0, 0.9]], np.float32)   # another batch index: not ours
    path = build(tmp_path / "yolov7.onnx", rows)
    det = make_detector(f"onnx:{path}", DetectorConfig(onnx=OnnxConfig(layout="nms7")))
    out = det.detect(IMAGE)
    np.testing.assert_allclose(out.xyxy, unletterbox([[20, 20, 40, 30]]), atol=1e-3)
    assert out.classes.tolist() == [2] and out.scores.tolist() == pytest.approx([0.8])


def test_dynamic_input_takes_the_metadata_imgsz(tmp_path):
    cols = np.array([[48, 32, 16, 8, 0.9]], np.float32).T[None].repeat(1, 0)      # (1, 5, 1)
    cols = np.concatenate([cols, np.zeros((1, 5, 9), np.float32)], axis=2)        # N = 10
    path = build(tmp_path / "dyn.onnx", cols, dynamic=True, metadata=ultralytics_meta(names=["a"], imgsz=(64, 96)))
    det = make_detector(f"onnx:{path}")
    assert det.input_size == (64, 96)
    # r = min(64/100, 96/200) = 0.48 -> 96 x 48, pad_y = 8
    np.testing.assert_allclose(det.detect(IMAGE).xyxy, [[(40 - 0) / 0.48, (28 - 8) / 0.48, 56 / 0.48, (36 - 8) / 0.48]],
                               atol=1e-3)


def test_wrong_file_size_layout_and_task_are_one_clear_error_naming_the_file(tmp_path):
    junk = tmp_path / "notamodel.onnx"
    junk.write_bytes(b"this is not an onnx file")
    with pytest.raises(ValueError, match=r"notamodel\.onnx: not a model onnxruntime can load"):
        make_detector(f"onnx:{junk}")
    v8 = build(tmp_path / "v8.onnx", np.zeros((1, 6, 20), np.float32))
    with pytest.raises(ValueError, match=r"v8\.onnx: the model's input is 64x64 .* onnx.input_size"):
        make_detector(f"onnx:{v8}", DetectorConfig(onnx=OnnxConfig(input_size=(32, 32))))
    with pytest.raises(ValueError, match=r"v8\.onnx: layout yolox expects \(1, N, 5 \+ C\).*try layout yolov8"):
        make_detector(f"onnx:{v8}", DetectorConfig(onnx=OnnxConfig(decoded=True)))
    v5 = build(tmp_path / "v5.onnx", np.zeros((1, 20, 7), np.float32))
    with pytest.raises(ValueError, match=r"v5\.onnx: layout yolov8 .*looks like \(1, N, 5 \+ C\)"):
        make_detector(f"onnx:{v5}", DetectorConfig(onnx=OnnxConfig(layout="yolov8")))
    with pytest.raises(ValueError, match=r"v5\.onnx: raw YOLOX output has 20 rows"):
        make_detector(f"onnx:{v5}")                                         # raw yolox: 64+16+4 grid cells
    seg = build(tmp_path / "seg.onnx", np.zeros((1, 6, 20), np.float32), metadata=ultralytics_meta(task="segment"))
    with pytest.raises(ValueError, match=r"seg\.onnx: an Ultralytics 'segment' model"):
        make_detector(f"onnx:{seg}")
    bad = tmp_path / "det.yaml"
    bad.write_text("onnx: {layout: yolov9000}\n")
    with pytest.raises(ConfigError, match=r"det\.yaml: field 'onnx.layout' must be one of auto, yolox, yolov5, yolov8"):
        load_detector_config(bad)
