"""Detectors: motion (synthetic moving camera), YOLOX ONNX decoding against hand-computed boxes
(models exported here with torch.onnx), MOT replay, SafeDetector, registry, config, undistortion."""
from __future__ import annotations

import logging
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from companion.detectors import (DetectorConfig, DetsReplay, MotionConfig, MotionDetector, OnnxConfig,
                                 SafeDetector, distort_boxes, load_detector_config, make_detector,
                                 undistort_boxes, undistort_detections)
from companion.detectors.base import Detector
from companion.detectors.motion import PLAIN_FRAME_DIFFERENCE
from companion.detectors.onnx import letterbox, nms, yolox_grid_decode
from companion.detectors.synthetic import SyntheticScene
from companion.sources import Frame
from dmtrack.boxes import iou_matrix
from dmtrack.config import ConfigError
from dmtrack.geometry.camera import CameraModel
from dmtrack.types import Detections

ROOT = Path(__file__).resolve().parents[1]


# -- motion detector ---------------------------------------------------------------------------------

def run_scene(detector, seed, use_h=True, n=14):
    """(hit rate IoU>0.5, false positives per frame) over frames 3..n of a 320x240 scene."""
    hits = fp = frames = 0
    scene = SyntheticScene(320, 240, squares=1, seed=seed, square_size=20, pan=(5, 2))
    for i, (img, H, boxes) in enumerate(scene.frames(n)):
        det = detector.detect(Frame(i + 1, i / 30, img), H if use_h else None)
        if i < 2:
            assert len(det) == 0                     # three-frame difference: needs two earlier frames
            continue
        frames += 1
        if len(det):
            iou = iou_matrix(boxes, det.xyxy)[0]
            hits += bool(iou.max() > 0.5)
            fp += int((iou < 0.1).sum())
    return hits / frames, fp / frames


@pytest.mark.parametrize("seed", [1, 2, 5])
def test_motion_finds_square_on_moving_background_with_true_homography(seed):
    plain = MotionConfig(**PLAIN_FRAME_DIFFERENCE)   # the plain difference (the default aligns frames itself)
    hit, fp = run_scene(MotionDetector(plain), seed)
    assert hit >= 0.8 and fp <= 0.5
    # without compensation the panning texture swamps it: the adaptive threshold rises above the
    # object's contrast (nothing right is found) ...
    hit0, _ = run_scene(MotionDetector(plain), seed, use_h=False)
    assert hit0 == 0.0
    # ... and with a fixed threshold the whole background shows up as spurious motion
    fixed = MotionConfig(k_mad=0.0, min_threshold=25.0, **PLAIN_FRAME_DIFFERENCE)
    hit_f, fp_f = run_scene(MotionDetector(fixed), seed, use_h=False)
    assert hit_f == 0.0 and fp_f > 10


def test_motion_first_frame_bad_frames_resolution_change_and_bad_homography():
    det = MotionDetector(MotionConfig(frames=2, **PLAIN_FRAME_DIFFERENCE))
    scene = list(SyntheticScene(160, 120, squares=1, seed=2, square_size=16).frames(6))
    assert len(det.detect(Frame(1, 0.0, scene[0][0]))) == 0
    det.detect(Frame(2, 0.1, scene[1][0]), scene[1][1])
    for bad in (np.zeros((0, 0, 3), np.uint8), np.zeros((120, 160, 3), np.float32), None):
        assert len(det.detect(bad)) == 0
    assert det.stats.bad_frames == 3 and det.stats.resets >= 1
    det.detect(Frame(3, 0.2, scene[2][0]), scene[2][1])
    assert len(det.detect(Frame(4, 0.3, cv2.resize(scene[3][0], (200, 150))))) == 0   # new size: reset
    assert len(det.detect(Frame(5, 0.4, scene[4][0]), np.full((3, 3), np.nan))) == 0
    assert det.stats.bad_motion == 1
    assert isinstance(det.detect(Frame(6, 0.5, scene[5][0]), scene[5][1]), Detections)


def test_motion_with_distortion_works_in_undistorted_pixels():
    cam = CameraModel.from_fov(320, 240, 90.0, dist=(-0.2, 0.05, 0.0, 0.0, 0.0))
    det = make_detector("motion", None, camera=cam)
    assert det.pixels == "undistorted"
    for i, (img, H, _) in enumerate(SyntheticScene(320, 240, seed=1, square_size=20).frames(4)):
        out = det.detect(Frame(i + 1, 0.0, img), H)
        assert out.xyxy.shape[1] == 4
    assert make_detector("motion").pixels == "image"


# -- ONNX (YOLOX-style) ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def onnx_models(tmp_path_factory):
    torch = pytest.importorskip("torch")
    pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    out = tmp_path_factory.mktemp("onnx")

    class Decoded(torch.nn.Module):
        """(1, 3, 64, 96) -> (1, 8, 7) decoded rows (4 empty: N >= 5 + C as in every export); row 0's
        obj = mean(input) / 255."""

        def forward(self, x):
            base = torch.tensor([[48.0, 24, 20, 10, 0.0, 0.2, 0.8],    # obj from the input, class 1
                                 [50.0, 24, 20, 10, 0.8, 0.1, 0.7],    # class 1, overlaps row 0: suppressed
                                 [50.0, 24, 20, 10, 0.9, 0.9, 0.1],    # class 0 at the same place: kept
                                 [10.0, 10, 4, 4, 0.1, 0.5, 0.5],      # score 0.05: dropped
                                 *[[0.0] * 7] * 4])                    # empty rows (score 0)
            mask = torch.zeros(8, 7)
            mask[0, 4] = 1.0
            return (base + mask * (x.mean() / 255.0)).unsqueeze(0)

    class Raw(torch.nn.Module):
        """(1, 3, 64, 64) -> (1, 84, 6) raw grid rows (strides 8, 16, 32: 64 + 16 + 4 cells)."""

        def forward(self, x):
            rows = torch.zeros(84, 6)
            rows[19] = torch.tensor([0.5, 0.25, float(np.log(2.0)), 0.0, 0.9, 1.0])   # s8 cell (3, 2)
            rows[77] = torch.tensor([0.0, 0.0, 0.0, 0.0, 0.8, 0.5])                     # s16 cell (1, 3)
            return (rows + 0.0 * x.mean()).unsqueeze(0)

    paths = {}
    for name, model, shape in (("decoded", Decoded(), (1, 3, 64, 96)), ("raw", Raw(), (1, 3, 64, 64))):
        paths[name] = out / f"{name}.onnx"
        with warnings.catch_warnings():   # the legacy exporter's deprecation / tracer chatter
            warnings.simplefilter("ignore")
            torch.onnx.export(model, (torch.zeros(shape),), str(paths[name]), dynamo=False,
                              input_names=["images"], output_names=["output"], opset_version=13)
    return paths


def test_onnx_decoded_output_letterbox_scores_and_classwise_nms(onnx_models):
    cfg = DetectorConfig(onnx=OnnxConfig(input_size=(64, 96), decoded=True))
    det = make_detector(f"onnx:{onnx_models['decoded']}", cfg)
    image = np.full((50, 100, 3), 255, np.uint8)
    out = det.detect(Frame(1, 0.0, image))
    # letterbox: r = min(64/50, 96/100) = 0.96 -> 96x48 image, rows 48..63 padded with 114
    mean = (255 * 96 * 48 + 114 * 96 * 16) / (64 * 96)
    r = 0.96
    order = np.argsort(-out.scores)
    np.testing.assert_allclose(out.scores[order], [0.81, mean / 255 * 0.8], atol=1e-5)
    np.testing.assert_array_equal(out.classes[order], [0, 1])
    np.testing.assert_allclose(out.xyxy[order], np.array([[40, 19, 60, 29], [38, 19, 58, 29]]) / r, atol=1e-4)
    # class-agnostic NMS keeps only the best of the three overlapping boxes
    agn = make_detector(f"onnx:{onnx_models['decoded']}",
                        DetectorConfig(onnx=OnnxConfig(input_size=(64, 96), decoded=True, class_agnostic=True)))
    assert len(agn.detect(image)) == 1
    # a class map keeps only its classes
    only1 = make_detector(f"onnx:{onnx_models['decoded']}",
                          DetectorConfig(onnx=OnnxConfig(input_size=(64, 96), decoded=True, class_map={1: "car"})))
    res = only1.detect(image)
    assert res.classes.tolist() == [1] and only1.class_names == {1: "car"}


def test_onnx_raw_grid_decoding(onnx_models):
    det = make_detector(f"onnx:{onnx_models['raw']}", DetectorConfig(onnx=OnnxConfig(input_size=(64, 64))))
    out = det.detect(Frame(1, 0.0, np.zeros((128, 128, 3), np.uint8)))          # r = 0.5, no padding
    order = np.argsort(-out.scores)
    # s8 cell (3, 2): cx = 3.5*8 = 28, cy = 2.25*8 = 18, w = 2*8, h = 8 -> [20, 14, 36, 22] / 0.5
    # s16 cell (1, 3): cx = 16, cy = 48, w = h = 16 -> [8, 40, 24, 56] / 0.5
    np.testing.assert_allclose(out.xyxy[order], [[40, 28, 72, 44], [16, 80, 48, 112]], atol=1e-4)
    np.testing.assert_allclose(out.scores[order], [0.9, 0.4], atol=1e-6)
    with pytest.raises(ValueError, match="onnx.input_size"):            # the model is 64x64
        make_detector(f"onnx:{onnx_models['raw']}", DetectorConfig(onnx=OnnxConfig(input_size=(32, 32))))


def test_letterbox_nms_and_grid_helpers():
    canvas, r, pad = letterbox(np.zeros((100, 50, 3), np.uint8), (64, 64), center=True)
    assert r == 0.64 and pad == (16.0, 0.0) and canvas[0, 0, 0] == 114 and canvas[0, 16, 0] == 0
    boxes = np.array([[0, 0, 10, 10], [1, 1, 10, 10], [20, 20, 30, 30.0]])
    assert nms(boxes, np.array([0.5, 0.9, 0.3]), 0.5).tolist() == [1, 2]
    with pytest.raises(ValueError, match="grid cells"):
        yolox_grid_decode(np.zeros((10, 6)), (64, 64))


# -- dets replay, SafeDetector, registry, config -----------------------------------------------------------

def test_dets_replay_matches_frames(tmp_path):
    p = tmp_path / "det.txt"
    p.write_text("1,-1,10,20,30,40,0.9,-1,-1,-1\n3,-1,1,2,3,4,0.5,2,-1,-1\n3,-1,5,5,5,5,0.1,2,-1,-1\n")
    det = make_detector(f"dets:{p}")
    a = det.detect(Frame(1, 0.0, np.zeros((4, 4, 3), np.uint8)))
    np.testing.assert_allclose(a.xyxy, [[10, 20, 40, 60]])
    assert len(det.detect(Frame(2, 0.0, np.zeros((4, 4, 3), np.uint8)))) == 0
    assert det.detect(Frame(3, 0.0, None)).classes.tolist() == [2, 2]
    strict = DetsReplay(p, DetectorConfig().dets.__class__(min_score=0.3))
    assert len(strict.detect(Frame(3, 0.0, None))) == 1
    with pytest.raises(TypeError, match="frame number"):
        det.detect(np.zeros((4, 4, 3), np.uint8))


def test_dets_replay_of_demo_recording():
    demo = ROOT / "companion" / "data" / "demo"
    if not (demo / "det.txt").is_file():
        pytest.skip("companion/data/demo not generated yet")
    det = make_detector(f"dets:{demo / 'det.txt'}")
    rows = np.loadtxt(demo / "det.txt", delimiter=",", ndmin=2)
    for f in (1, int(rows[len(rows) // 2, 0])):
        mine = rows[rows[:, 0] == f]
        out = det.detect(Frame(f, 0.0, None))
        np.testing.assert_allclose(out.xyxy, np.c_[mine[:, 2:4], mine[:, 2:4] + mine[:, 4:6]], atol=1e-9)
        np.testing.assert_allclose(out.scores, mine[:, 6])
    assert len(det.detect(Frame(det.num_frames + 1, 0.0, None))) == 0


class Flaky(Detector):
    name = "flaky"

    def __init__(self):
        self.resets = 0

    def detect(self, frame, camera_motion=None):
        if frame.index == 2:
            raise RuntimeError("boom")
        if frame.index == 3:
            return "not detections"
        return Detections.from_array(np.array([[0, 0, 1, 1, 0.5]]))

    def reset(self):
        self.resets += 1


def test_safe_detector_counts_and_survives(caplog):
    safe = SafeDetector(Flaky())
    with caplog.at_level(logging.ERROR):
        outs = [safe.detect(Frame(i, 0.0, None)) for i in (1, 2, 3, 4)]
    assert [len(o) for o in outs] == [1, 0, 0, 1]
    assert safe.errors == 2 and safe.frames == 4 and safe.detector.resets == 2
    assert "boom" in caplog.text and isinstance(safe.last_error, TypeError)


def test_registry_and_config_errors(tmp_path):
    with pytest.raises(ValueError, match=r"valid names: dets:PATH/det.txt, motion, onnx:PATH.onnx"):
        make_detector("yolo")
    with pytest.raises(ValueError, match="needs a path"):
        make_detector("dets")
    with pytest.raises(ValueError, match="takes no argument"):
        make_detector("motion:x")
    assert isinstance(make_detector("motion", safe=True), SafeDetector)
    assert load_detector_config(ROOT / "configs" / "detector.yaml") == DetectorConfig()
    bad = tmp_path / "det.yaml"
    for text, words in [("motion: {scale: 2}", "motion.scale"), ("motion: {blur_ksize: 4}", "motion.blur_ksize"),
                        ("onnx: {input_size: [100, 100]}", "onnx.input_size"), ("onnx: {typo: 1}", "onnx.typo"),
                        ("onnx: {class_map: {x: car}}", "onnx.class_map"), ("tracker: {}", "tracker"),
                        ("motion: {frames: 4}", "motion.frames"), ("onnx: {decoded: 1}", "onnx.decoded")]:
        bad.write_text(text)
        with pytest.raises(ConfigError, match=words) as e:
            load_detector_config(bad)
        assert str(bad) in str(e.value)
    with pytest.raises(ConfigError, match="motion.k_mad"):
        MotionConfig(k_mad=-1.0)


def test_onnx_missing_model_file_is_clear(tmp_path):
    pytest.importorskip("onnxruntime")
    with pytest.raises(FileNotFoundError, match="nope.onnx"):
        make_detector(f"onnx:{tmp_path / 'nope.onnx'}")


# -- distortion ---------------------------------------------------------------------------------------

def test_undistort_boxes_matches_cv2_and_roundtrips():
    cam = CameraModel(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480,
                      dist=(-0.25, 0.08, 0.001, -0.0005, 0.0))
    boxes = np.array([[10.0, 20.0, 110.0, 90.0], [300.0, 200.0, 340.0, 280.0]])
    und = undistort_boxes(boxes, cam)
    b = boxes
    pts = np.array([[[x, y] for x in (b0[0], (b0[0] + b0[2]) / 2, b0[2]) for y in (b0[1], (b0[1] + b0[3]) / 2, b0[3])
                     if not (x == (b0[0] + b0[2]) / 2 and y == (b0[1] + b0[3]) / 2)] for b0 in b])   # (2, 8, 2)
    ref = cv2.undistortPoints(pts.reshape(-1, 1, 2), cam.K, np.array(cam.dist), R=np.eye(3), P=cam.K,
                              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))
    ref = ref.reshape(2, 8, 2)
    np.testing.assert_allclose(und, np.concatenate([ref.min(1), ref.max(1)], 1), atol=1e-3)
    assert und[0, 0] < boxes[0, 0] and und[0, 1] < boxes[0, 1]          # barrel: the corner moves outwards
    back = distort_boxes(und, cam)
    # near the centre the round trip is exact; near the corner the axis-aligned box of a curved
    # outline can only grow, so the round trip contains the original box
    np.testing.assert_allclose(back[1], boxes[1], atol=0.1)
    assert np.all(back[:, :2] <= boxes[:, :2] + 1e-6) and np.all(back[:, 2:] >= boxes[:, 2:] - 1e-6)
    det = Detections.from_array(np.c_[boxes, [0.9, 0.8]])
    assert undistort_detections(det, cam).scores.tolist() == [0.9, 0.8]
    plain = CameraModel(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480)
    np.testing.assert_array_equal(undistort_boxes(boxes, plain), boxes)
