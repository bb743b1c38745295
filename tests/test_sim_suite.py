"""Issue 12's wider generator and the suite recipe: the VisDrone-like detector model, yaw
oscillation, the new presets, the suite recipe's split, and bench_suite on one short sequence."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.sim import PRESETS, get_preset
from companion.sim.config import DetectorNoise, VisDroneDetector
from companion.sim.detector import simulate_detections
from companion.sim.generate import build_scenario, ground_clutter
from dmtrack.splits import split_of

BENCH = Path(__file__).resolve().parents[1] / "bench"


@pytest.fixture(scope="module")
def city():
    """city_drift as in the suite (1280x720, about 60 objects/frame), 60 frames, no files."""
    cfg = get_preset("city_drift", seed=2000, frames=60, video=False, detector="visdrone")
    sc, _ = build_scenario(cfg, with_texture=False)
    return sc


def _match(truth, det_rows):
    """Per true detection row: (gt box size sqrt(w h), centre error / size) against the gt box of
    largest IoU in its frame (independent of the model's bookkeeping)."""
    out = []
    for f, tr in enumerate(truth):
        d = det_rows[(det_rows[:, 0] == f + 1) & (det_rows[:, 6] == 1)]
        if len(d) == 0 or len(tr.box) == 0:
            continue
        g = tr.box
        for r in d:
            x0, y0, x1, y1 = r[1], r[2], r[1] + r[3], r[2] + r[4]
            iw = np.clip(np.minimum(x1, g[:, 2]) - np.maximum(x0, g[:, 0]), 0, None)
            ih = np.clip(np.minimum(y1, g[:, 3]) - np.maximum(y0, g[:, 1]), 0, None)
            inter = iw * ih
            iou = inter / ((x1 - x0) * (y1 - y0) + (g[:, 2] - g[:, 0]) * (g[:, 3] - g[:, 1]) - inter)
            k = int(np.argmax(iou))
            s = math.sqrt((g[k, 2] - g[k, 0]) * (g[k, 3] - g[k, 1]))
            err = math.hypot((x0 + x1) / 2 - (g[k, 0] + g[k, 2]) / 2, (y0 + y1) / 2 - (g[k, 1] + g[k, 3]) / 2)
            out.append((s, err / s))
    return np.asarray(out)


def test_visdrone_detector_statistics(city):
    """25-35 % misses, 5-8 false positives per frame, overlapping scores, larger relative jitter
    on small objects, and a structure unlike the clean model (ground clutter that persists)."""
    cfg = city.cfg
    ids_of = [city.targets.ids[tr.index] for tr in city.truth]
    rng = np.random.default_rng(7)
    rows, st = simulate_detections(city.truth, ids_of, cfg.detector, cfg.width, cfg.height, rng,
                                   ground_clutter(city, rng))
    n_gt = sum(len(tr.index) for tr in city.truth)
    assert st["gt"] == n_gt
    assert 0.25 <= st["missed"] / n_gt <= 0.35
    fp = rows[rows[:, 6] == 0]
    assert 5.0 <= len(fp) / cfg.frames <= 8.0
    true_s, fp_s = rows[rows[:, 6] == 1, 5], fp[:, 5]
    # overlap: P(score_true > score_fp) well below 1 (no threshold separates them), above chance
    auc = float(np.mean(true_s[:, None] > fp_s[None, :]))
    assert 0.6 < auc < 0.9
    assert np.mean(fp_s > 0.5) > 0.1 and np.mean(true_s < 0.5) > 0.2
    m = _match(city.truth, rows)
    small, large = m[m[:, 0] < np.quantile(m[:, 0], 0.25), 1], m[m[:, 0] > np.quantile(m[:, 0], 0.75), 1]
    assert np.median(small) > 1.5 * np.median(large)
    # ground clutter persists: many false boxes have a false box within 3 px in the next frame
    nxt = 0
    for r in fp:
        d = fp[fp[:, 0] == r[0] + 1]
        nxt += np.any(np.hypot(d[:, 1] - r[1], d[:, 2] - r[2]) < 3 + 0.2 * r[3]) if len(d) else 0
    assert nxt / len(fp) > 0.25


def test_detector_option_and_split_in_meta(tmp_path):
    from companion.sim import generate
    from companion.sim.cli import main as sim_main

    assert isinstance(get_preset("dense").detector, DetectorNoise)
    assert isinstance(get_preset("dense", detector="visdrone").detector, VisDroneDetector)
    with pytest.raises(ValueError, match="valid: clean, visdrone"):
        get_preset("dense", detector="yolo")
    assert sim_main(["--preset", "hover", "--frames", "5", "--no-video", "--detector", "visdrone", "--fps", "15",
                     "--seed", "1000", "--width", "320", "--height", "180", "--out", str(tmp_path / "h")]) == 0
    meta = json.loads((tmp_path / "h" / "meta.json").read_text())
    assert meta["detector_model"] == "visdrone" and meta["split"] == "tune" and meta["fps"] == 15
    ini = (tmp_path / "h" / "seqinfo.ini").read_text()
    assert "frameRate=15\n" in ini and "seqLength=5\n" in ini and "imWidth=320\n" in ini
    rec = generate(get_preset("hover", seed=5000, frames=3, width=160, height=90, video=False), tmp_path / "x")
    assert json.loads(rec.meta.read_text())["split"] is None


def test_yaw_oscillation_reaches_10_deg_per_s():
    """city_drift: ψ += 8° sin(2π τ / 5 s + φ): peak rate 2π·8/5 = 10.05°/s on a fixed heading
    (the 4-14 Hz vibration is low-passed away first: Gaussian σ = 0.1 s)."""
    from scipy.ndimage import gaussian_filter1d

    from companion.sim.flight import DT, build_trajectory

    cfg = PRESETS["city_drift"]
    traj = build_trajectory(cfg, 0.0, 10.0, np.random.default_rng(1))
    rate = gaussian_filter1d(np.degrees(np.gradient(traj.rpy[:, 2], traj.t)), 0.1 / DT)
    peak = 2 * math.pi * cfg.flight.yaw_osc_deg / cfg.flight.yaw_osc_period_s
    assert 0.9 * peak < np.abs(rate).max() < 1.25 * peak   # + the hover wander's slow yaw noise
    speed = np.hypot(traj.vel[:, 0], traj.vel[:, 1])
    assert abs(np.median(speed) - cfg.flight.speed_mps) < 0.3


def test_new_presets_cover_the_issue():
    assert PRESETS["highway_fast"].targets.vehicle_speed_mps >= 30 and PRESETS["highway_fast"].mount_pitch_deg > -45
    assert PRESETS["jerky"].flight.yaw_steps_deg > 0 and PRESETS["jerky"].flight.vibration_deg >= 0.3
    dense = PRESETS["dense"].targets
    assert dense.n_car + dense.n_van + dense.n_truck + dense.n_bus + dense.n_pedestrian >= 100


def test_suite_recipe_split_and_coverage():
    sys.path.insert(0, str(BENCH))
    import make_suite

    test, tune = make_suite.recipe_configs("test"), make_suite.recipe_configs("tune")
    assert len(test) >= 16 and [n for n, _ in test] == [n for n, _ in tune]
    assert {split_of(c.seed) for _, c in test} == {"test"} and {split_of(c.seed) for _, c in tune} == {"tune"}
    assert {c.detector.model for _, c in test} == {"clean", "visdrone"}
    assert {c.fps for _, c in test} == {10.0, 15.0, 30.0, 60.0}
    assert sum(c.video for _, c in test) >= 4
    assert {"city_drift", "dense", "highway_fast", "jerky"} <= {c.preset for _, c in test}


def test_bench_suite_scores_one_short_sequence(tmp_path, capsys):
    """The CI-sized run: one 60-frame test-split recording, dmtrack KF+IoU, TrackEval; and a
    train-seed recording in the folder is refused (tables never mix splits)."""
    sys.path.insert(0, str(BENCH))
    import bench_suite
    from companion.sim import generate

    suite = tmp_path / "suite"
    generate(get_preset("orbit", seed=2003, frames=60, width=640, height=360, video=False), suite / "orbit")
    rc = bench_suite.main(["--suite", str(suite), "--trackers", "dmtrack-kf-iou", "--json", str(tmp_path / "s.json")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "split test: 1 sequences" in out and "| orbit |" in out
    hota = json.loads((tmp_path / "s.json").read_text())["scores"]["dmtrack-kf-iou"]["all"]["HOTA"]
    assert 20.0 < hota < 90.0
    generate(get_preset("orbit", seed=3, frames=5, width=160, height=90, video=False), suite / "train_seed")
    with pytest.raises(SystemExit, match="train_seed is in split 'train'"):
        bench_suite.load_suite(suite, "test")
