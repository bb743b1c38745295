"""Capture-latency estimation (dmtrack.geometry.latency): known delays recovered, hover unobservable,
batched homographies equal TelemetryHomography, config validation, cost smoothing/fit helpers."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from companion.sim import generate, get_preset
from companion.sources.frames_csv import read_frames_csv
from dmtrack.formats.mot import read_mot_detections
from dmtrack.geometry.camera import load_camera_yaml
from dmtrack.geometry.homography import TelemetryHomography, apply_homography
from dmtrack.geometry.latency import LatencyConfig, LatencyEstimate, LatencyEstimator, _boxcar, _parabola_min, _smooth
from mav.logs import load_tlog_store

RECORDINGS = Path(__file__).resolve().parents[1] / "sitl_tests" / "recordings"


def _estimate_from_dets(root: Path, frames: int | None = None) -> LatencyEstimate:
    store = load_tlog_store(root / "flight.tlog")
    est = LatencyEstimator(store, load_camera_yaml(root / "camera.yaml"))
    times = read_frames_csv(root / "frames.csv")
    for f, d in read_mot_detections(root / "det.txt").by_frame(frames or len(times)):
        est.add_detections(times[f - 1], d.xyxy, d.scores)
    return est.estimate


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """Small --no-video recordings: aggressive with a 50 ms delay, hover with 50 ms."""
    out = {}
    for preset in ("aggressive", "hover"):
        root = tmp_path_factory.mktemp(preset)
        generate(get_preset(preset, seed=5, frames=300, width=640, height=360, capture_delay_s=0.05, video=False), root)
        out[preset] = root
    return out


def test_detections_path_recovers_a_known_delay(generated):
    e = _estimate_from_dets(generated["aggressive"])
    assert e.observable, e.describe()
    assert abs(e.value_s - 0.05) <= 0.005, e.describe()
    assert e.kind == "detections" and e.confidence > 0.5 and e.n >= 15


def test_hover_is_withheld_or_right_and_never_confident(generated):
    """Hover: the airframe vibration makes the delay weakly observable. A value, if any, must be the
    truth (not a guess), and the confidence must say the signal is weak."""
    e = _estimate_from_dets(generated["hover"])
    assert (not e.observable and e.value_s is None) or abs(e.value_s - 0.05) <= 0.005, e.describe()
    assert e.confidence < 0.7, e.describe()
    assert e.sensitivity_mrad < 1.0, e.describe()     # a hovering camera barely rotates


def test_video_path_recovers_the_recordings_80ms_delay():
    from companion.sources import FileSource

    root = RECORDINGS / "aggressive_gimbal"
    est = LatencyEstimator(load_tlog_store(root / "flight.tlog"), load_camera_yaml(root / "camera.yaml"))
    with FileSource(root / "video.mp4", frame_times=root / "frames.csv") as src:
        for fr in src:
            est.add_frame(fr.time, fr.gray)
    e = est.estimate
    assert e.kind == "image" and e.observable, e.describe()
    assert abs(e.value_s - 0.080) <= 0.005, e.describe()
    s = est.summary()
    assert s["pairs"] == e.n and s["observable"] is True
    # overlapping pairs: every frame from the 5th ends one that spans 4 frames
    spans = np.array([p.t_cur - p.t_prev for p in est._pairs])
    assert e.n + sum(est.skipped.values()) == len(read_frames_csv(root / "frames.csv")) - 4
    assert np.allclose(spans, 4 / 30.0, atol=0.006)


def test_detection_pairs_overlap_then_thin_out_once_settled(generated):
    root = generated["aggressive"]
    cfg = LatencyConfig(settle_min_pairs=40, settle_stderr_s=0.003, settled_every=8)
    est = LatencyEstimator(load_tlog_store(root / "flight.tlog"), load_camera_yaml(root / "camera.yaml"), cfg)
    times = read_frames_csv(root / "frames.csv")
    index = {t: i for i, t in enumerate(times)}
    for f, d in read_mot_detections(root / "det.txt").by_frame(len(times)):
        est.add_detections(times[f - 1], d.xyxy, d.scores)
    ends = np.array([index[p.t_cur] for p in est._pairs])
    starts = np.array([index[p.t_prev] for p in est._pairs])
    assert np.all(ends - starts == cfg.det_gap)
    settled = est._settled
    assert settled is not None, est.estimate.describe()
    assert settled.n >= 40 or (settled.n >= 13 and settled.stderr_s <= 0.001), settled.describe()   # or a third of both
    steps = np.diff(ends)
    assert np.any(steps == 1)                   # dense while estimating (frames with < 3 boxes leave gaps)
    late = ends > index[est._pairs[-1].t_cur] - 60
    assert np.all(ends[late] % 8 == 0)          # one pair every 8 frames once settled
    assert abs(est.estimate.value_s - 0.05) <= 0.005, est.estimate.describe()
    # settled pairs compute only the candidates within ± jackknife_window_s of the settled value
    row = est._pairs[-1].row
    inside = np.abs(est.grid - settled.value_s) <= cfg.jackknife_window_s + 1e-9
    assert np.all(np.isfinite(row[inside])) and np.all(np.isnan(row[~inside]))
    g, C = est.cost_curve()
    assert np.all(np.isfinite(C[inside])) and np.all(np.isnan(C[~inside]))


def test_two_valleys_are_reported_ambiguous_not_averaged():
    cam = load_camera_yaml(RECORDINGS / "orbit_track" / "camera.yaml")
    est = LatencyEstimator(lambda t: None, cam, LatencyConfig(min_pairs=4))
    g = est.grid
    from dmtrack.geometry.latency import _Pair

    for k in range(64):   # the first half of the pairs has its minimum at 30 ms, the second at 110 ms
        centre = 0.030 if k < 32 else 0.110
        row = np.minimum(1e6 * (g - centre) ** 2, 50.0)          # truncated, as the image/detection costs are
        est._pairs.append(_Pair(float(k), k + 0.1, "image", np.zeros((1, 2)), np.zeros((1, 2)), row))
    est._kind = "image"
    e = est.estimate
    assert not e.observable and e.value_s is None and e.reason.startswith("ambiguous"), e.describe()


def test_batched_homographies_equal_telemetry_homography():
    for name in ("aggressive_gimbal", "orbit_track"):
        root = RECORDINGS / name
        store = load_tlog_store(root / "flight.tlog")
        cam = load_camera_yaml(root / "camera.yaml")
        times = read_frames_csv(root / "frames.csv")
        est = LatencyEstimator(store, cam)
        th = TelemetryHomography(cam)
        Hs = est.homographies(times[40], times[44])
        grid = np.array([[10.0, 10.0], [cam.width - 10.0, cam.height / 2], [cam.width / 2, cam.height - 10.0]])
        for j in range(0, len(est.grid), 7):
            ref = th(store(times[40] - est.grid[j]), store(times[44] - est.grid[j]))
            err = np.abs(apply_homography(Hs[j], grid) - apply_homography(ref, grid)).max()
            assert err < 0.05, (name, j, err)


def test_no_pose_skips_the_pair_and_no_pairs_is_unobservable():
    cam = load_camera_yaml(RECORDINGS / "orbit_track" / "camera.yaml")
    est = LatencyEstimator(lambda t: None, cam)
    assert est.add_pair(1.0, 1.1, np.eye(3)) is False
    assert est.skipped == {"no telemetry pose": 1}
    e = est.estimate
    assert not e.observable and e.value_s is None and e.confidence == 0.0
    assert "unobservable" in e.describe()
    with pytest.raises(ValueError, match="already fed image"):
        est.add_detection_pair(1.0, np.zeros((5, 2)), 1.1, np.zeros((5, 2)))
    with pytest.raises(ValueError, match="pose provider"):
        LatencyEstimator(None, cam)


@pytest.mark.parametrize("kw, match", [
    ({"min_s": 0.2, "max_s": 0.1}, "min_s < max_s"),
    ({"step_s": 0.0}, "step_s"),
    ({"image_gap": 0}, "image_gap"),
    ({"settled_every": 0}, "settled_every"),
    ({"grid": (1, 4)}, "grid"),
    ({"smooth_s": -1.0}, "smooth_s"),
])
def test_config_errors_name_the_field(kw, match):
    with pytest.raises(ValueError, match=match):
        LatencyConfig(**kw)


def test_smoothing_removes_a_sample_interval_ripple_and_keeps_the_minimum():
    step = 0.002
    d = np.arange(0, 0.150 + 1e-9, step)
    C = 4000.0 * (d - 0.061) ** 2 + 0.5 + 0.3 * np.cos(2 * math.pi * d / 0.010 + 1.0)   # 10 ms ripple
    raw = _parabola_min(d, C, 0.006)[0]
    smooth = _parabola_min(d, _smooth(C, _boxcar(0.020, step)), 0.006)[0]
    assert abs(smooth - 0.061) < 0.0005 < abs(raw - 0.061)
    v, a, cmin, interior = _parabola_min(d, 4000.0 * (d - 0.0333) ** 2 + 1.0, 0.006)
    assert abs(v - 0.0333) < 1e-9 and abs(a - 4000.0) < 1e-6 and abs(cmin - 1.0) < 1e-9 and interior


@pytest.mark.parametrize("spread_s, provisional", [(0.060, True), (0.150, False)])
def test_a_noisy_but_single_minimum_is_provisional_not_observable(spread_s, provisional):
    """Pairs whose minima scatter around 60 ms: the mean cost has one valley, but its jackknife
    standard error is over max_stderr_s. Up to max_provisional_stderr_s the minimum is offered for
    compensation (provisional_s), never as the estimate (value_s)."""
    cam = load_camera_yaml(RECORDINGS / "orbit_track" / "camera.yaml")
    est = LatencyEstimator(lambda t: None, cam)
    g = est.grid
    from dmtrack.geometry.latency import _Pair

    rng = np.random.default_rng(3)
    for k in range(64):
        centre = 0.060 + spread_s * rng.standard_normal()
        est._pairs.append(_Pair(float(k), k + 0.1, "image", np.zeros((1, 2)), np.zeros((1, 2)), 1e4 * (g - centre) ** 2))
    est._kind = "image"
    e = est.estimate
    assert not e.observable and e.value_s is None, e.describe()
    if provisional:
        assert e.reason.startswith("standard error") and 0.004 < e.stderr_s <= 0.015, e.describe()
        assert e.provisional_s == e.candidate_s and abs(e.provisional_s - 0.060) < 0.015
    else:
        assert e.reason.startswith("standard error") and e.stderr_s > 0.015, e.describe()
        assert e.provisional_s is None


def test_a_still_camera_is_unobservable_and_sampled_sparsely(tmp_path):
    """No vibration, no drift: nothing turns the camera, so no delay can be seen. The estimate is
    withheld with the reason, and after settle_min_pairs the estimator idles (a pair every 16 frames)."""
    from dataclasses import replace

    cfg = get_preset("hover", seed=5, frames=300, width=640, height=360, capture_delay_s=0.05, video=False)
    cfg = replace(cfg, flight=replace(cfg.flight, vibration_deg=0.0, hover_drift_m=0.0))
    generate(cfg, tmp_path)
    est = LatencyEstimator(load_tlog_store(tmp_path / "flight.tlog"), load_camera_yaml(tmp_path / "camera.yaml"),
                           LatencyConfig(settle_min_pairs=96))
    times = read_frames_csv(tmp_path / "frames.csv")
    for f, d in read_mot_detections(tmp_path / "det.txt").by_frame(len(times)):
        est.add_detections(times[f - 1], d.xyxy, d.scores)
    e = est.estimate
    assert not e.observable and e.value_s is None and e.provisional_s is None, e.describe()
    assert "barely rotates" in e.reason and e.sensitivity_mrad < 0.2
    assert est._settled is not None and 100 <= e.n <= 130      # 96 dense pairs, then one every 16 frames


def test_a_settled_estimate_that_drifts_to_its_window_edge_goes_back_to_the_whole_range():
    cam = load_camera_yaml(RECORDINGS / "orbit_track" / "camera.yaml")
    est = LatencyEstimator(lambda t: None, cam, LatencyConfig(min_pairs=4))
    from dmtrack.geometry.latency import _Pair

    g = est.grid
    full = lambda centre: 1e5 * (g - centre) ** 2            # noqa: E731
    for k in range(32):                                      # dense pairs: minimum at 40 ms
        est._pairs.append(_Pair(float(k), k + 0.1, "image", np.zeros((1, 2)), np.zeros((1, 2)), full(0.040)))
    est._kind = "image"
    est._settled, est._window = est.estimate, np.flatnonzero(np.abs(g - 0.040) <= 0.025 + 1e-9)
    for k in range(32, 96):                                  # the delay moved to 90 ms: settled pairs see 65 ms, the edge
        row = np.full(len(g), np.nan)
        row[est._window] = full(0.090)[est._window]
        est._pairs.append(_Pair(float(k), k + 0.1, "image", np.zeros((1, 2)), np.zeros((1, 2)), row))
    est._cached, est.pairs_added = None, 96
    e = est.estimate
    assert not e.observable and "edge of the searched range [16, 64] ms" in e.reason, e.describe()
    assert est._stride(1) == 1                               # unsettled: dense pairs, whole range again
    assert est._window is None and est._settled is None
    assert est.n_pairs == 32 and np.all(np.isfinite(est.cost_curve()[1]))   # the partial pairs were dropped
