"""Recording generator: files and formats, determinism, CLI, trajectories mode, video timing,
non-linear target motion and the detector-noise model."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from companion.sim import PRESETS, generate, generate_trajectories, get_preset, parse_command
from companion.sim.cli import main as sim_main
from companion.sim.generate import build_scenario

FILES = ["flight.tlog", "frames.csv", "camera.yaml", "gt/gt.txt", "gt_visdrone.txt", "det.txt", "gt_world.csv", "meta.json"]


@pytest.fixture(scope="module")
def nadir(tmp_path_factory):
    cfg = get_preset("nadir", seed=4, frames=60, width=640, height=360, video=False)
    return generate(cfg, tmp_path_factory.mktemp("gen") / "nadir")


def test_presets_table():
    for name in ("hover", "nadir", "oblique", "orbit", "aggressive", "orbit_gimbal", "aggressive_gimbal"):
        assert PRESETS[name].preset == name
        assert 0.0 <= PRESETS[name].capture_delay_s <= 0.08
    assert 60 <= PRESETS["nadir"].flight.altitude_m <= 120 and PRESETS["nadir"].mount_pitch_deg == -90
    assert -50 <= PRESETS["oblique"].mount_pitch_deg <= -30
    assert PRESETS["orbit_gimbal"].gimbal.flags == 64 and PRESETS["aggressive_gimbal"].gimbal.flags == 32
    with pytest.raises(ValueError, match="valid presets"):
        get_preset("nope")


def test_files_and_formats(nadir):
    root = nadir.root
    for f in FILES:
        assert (root / f).is_file(), f
    assert not (root / "video.mp4").exists()
    meta = json.loads(nadir.meta.read_text())
    assert meta["capture_delay_s"] == PRESETS["nadir"].capture_delay_s
    assert meta["seed"] == 4 and meta["preset"] == "nadir"
    cam = yaml.safe_load(nadir.camera_yaml.read_text())
    assert "latency_s" not in cam and cam["mount"]["pitch"] == -90.0
    fr = np.loadtxt(nadir.frames_csv, delimiter=",", skiprows=1)
    assert nadir.frames_csv.read_text().startswith("frame,unix_time\n")
    assert list(fr[:, 0]) == list(range(1, 61)) and np.all(np.diff(fr[:, 1]) > 0.02)
    gt = np.loadtxt(nadir.gt, delimiter=",")
    assert gt.shape[1] == 9 and np.all(gt[:, 6] == 1) and np.all(gt[:, 7] == 1)
    assert np.all((gt[:, 8] > 0) & (gt[:, 8] <= 1))
    assert np.all(gt[:, 2] >= 0) and np.all(gt[:, 3] >= 0)
    assert np.all(gt[:, 2] + gt[:, 4] <= 640 + 1e-6) and np.all(gt[:, 3] + gt[:, 5] <= 360 + 1e-6)
    vd = np.loadtxt(nadir.gt_visdrone, delimiter=",")
    assert vd.shape[1] == 10
    obj = vd[vd[:, 7] != 0]
    assert set(np.unique(obj[:, 7]).astype(int)) <= {1, 4, 5, 6, 9} and {1, 4} <= set(obj[:, 7].astype(int))
    assert set(np.unique(obj[:, 8])) <= {0, 1} and set(np.unique(obj[:, 9])) <= {0, 1, 2}
    assert len(obj) == len(gt)
    det = np.loadtxt(nadir.det, delimiter=",")
    assert det.shape[1] == 10 and np.all(det[:, 1] == -1) and np.all(det[:, 7:] == -1)
    assert np.all((det[:, 6] > 0) & (det[:, 6] < 1))
    w = np.loadtxt(nadir.gt_world, delimiter=",", skiprows=1)
    assert w.shape == (len(gt), 5) and np.all(w[:, 4] == 0)
    np.testing.assert_array_equal(w[:, :2], gt[:, :2])


def test_ignored_regions_and_occlusion(tmp_path):
    cfg = get_preset("oblique", seed=5, frames=20, width=640, height=360, video=False)
    rec = generate(cfg, tmp_path / "obl")
    vd = np.loadtxt(rec.gt_visdrone, delimiter=",")
    ign = vd[vd[:, 7] == 0]
    assert len(ign) > 0 and np.all(ign[:, 1] == 0) and np.all(ign[:, 6] == 0)
    obj = vd[vd[:, 7] != 0]
    assert np.any(obj[:, 9] > 0), "some objects are occluded"
    assert np.any(obj[:, 8] > 0), "some objects are truncated by the border"


def test_deterministic_for_seed(tmp_path):
    cfg = get_preset("aggressive", seed=9, frames=25, width=320, height=180, video=False)
    a = generate(cfg, tmp_path / "a")
    b = generate(cfg, tmp_path / "b")
    for f in FILES[:-1]:
        assert (a.root / f).read_bytes() == (b.root / f).read_bytes(), f
    c = generate(cfg.with_(seed=10), tmp_path / "c")
    assert (a.root / "gt/gt.txt").read_bytes() != (c.root / "gt/gt.txt").read_bytes()


def test_nonlinear_target_motion():
    sc, _ = build_scenario(get_preset("hover", seed=2, frames=240, video=False), with_texture=False)
    T = sc.targets
    dt = np.diff(sc.exposure)[:, None]
    turn = np.abs(np.diff(np.unwrap(T.heading, axis=0), axis=0)) / dt
    acc = np.diff(T.speed, axis=0) / dt
    moving = np.nanmax(T.speed, axis=0) > 0.5
    assert np.nanmax(turn[:, moving]) > math.radians(10), "constant-rate turns / wandering"
    assert np.nanmin(acc) < -1.0 and np.nanmax(acc) > 1.0, "braking and accelerating"
    stopped = (np.nanmin(T.speed[:, moving], axis=0) < 0.05) & (T.speed[-1, moving] > 0.5)
    assert stopped.any(), "stop-and-go"
    assert T.alive[-1].sum() > T.alive[0].sum(), "targets enter during the sequence"


def test_detector_noise_statistics(nadir):
    meta = json.loads(nadir.meta.read_text())
    c = meta["counts"]
    assert 0.03 < c["missed_share"] < 0.6
    assert 0.15 < c["low_score_share_of_true"] < 0.4
    assert c["detector"]["false_pos"] > 0
    gt = np.loadtxt(nadir.gt, delimiter=",")
    det = np.loadtxt(nadir.det, delimiter=",")
    # misses grow for small objects: recall of the smallest third below that of the largest third
    size = np.sqrt(gt[:, 4] * gt[:, 5])
    lo, hi = np.quantile(size, [1 / 3, 2 / 3])

    def recall(mask):
        hit = 0
        for r in gt[mask]:
            d = det[det[:, 0] == r[0]]
            cx, cy = r[2] + r[4] / 2, r[3] + r[5] / 2
            hit += np.any((np.abs(d[:, 2] + d[:, 4] / 2 - cx) < max(r[4], 2)) & (np.abs(d[:, 3] + d[:, 5] / 2 - cy) < max(r[5], 2)))
        return hit / max(mask.sum(), 1)

    assert recall(size <= lo) < recall(size >= hi)


def test_noise_off_detections_equal_gt(tmp_path):
    rec = generate(get_preset("orbit", seed=1, frames=15, width=320, height=180, video=False).noise_off(), tmp_path / "o")
    gt = np.loadtxt(rec.gt, delimiter=",")
    det = np.loadtxt(rec.det, delimiter=",")
    assert len(det) == len(gt) and np.all(det[:, 6] == 1.0)


def test_video_timestamps_match_frames_csv(tmp_path):
    import av

    from companion.sim import RenderSpec

    cfg = get_preset("aggressive", seed=1, frames=20, width=320, height=180)
    rec = generate(cfg.with_(render=RenderSpec(motion_blur=True, texture_m_per_px=0.4)), tmp_path / "v")
    fr = np.loadtxt(rec.frames_csv, delimiter=",", skiprows=1)
    with av.open(str(rec.video)) as c:
        s = c.streams.video[0]
        pts = [float(f.pts * s.time_base) for f in c.decode(s)]
        assert (s.codec_context.width, s.codec_context.height) == (320, 180)
    assert len(pts) == 20
    np.testing.assert_allclose(np.array(pts) - pts[0], fr[:, 1] - fr[0, 1], atol=2e-5)


def test_cli_and_commands(tmp_path, capsys):
    out = tmp_path / "cli"
    rc = sim_main(["--preset", "orbit", "--seed", "7", "--frames", "40", "--width", "640", "--height", "360",
                   "--no-video", "--delay", "0.07", "--command", "30:track_point:10", "--command", "35:stop",
                   "--out", str(out)])
    assert rc == 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["capture_delay_s"] == 0.07
    assert meta["command"].startswith("dmtrack-sim --preset orbit")
    assert [c["command"] for c in meta["commands"]] == [2004, 2010]
    assert "wrote" in capsys.readouterr().out
    rc = sim_main(["--preset", "orbit", "--frames", "10", "--no-video", "--command", "5:track_point:999", "--out", str(tmp_path / "x")])
    assert rc == 2 and "not visible" in capsys.readouterr().err
    for bad in ("x:stop", "5:jump:1", "5:track_point", "5:stop:3"):
        with pytest.raises(ValueError):
            parse_command(bad)
    assert parse_command("12:select:4").target_id == 4


def test_trajectories_mode(tmp_path):
    paths = generate_trajectories(get_preset("nadir", seed=100, frames=30), tmp_path / "traj", 3)
    assert len(paths) == 3 and all(p.is_file() for p in paths)
    assert paths[0].parent.parent.name == "nadir_000100"
    g = np.loadtxt(paths[1], delimiter=",")
    assert g.shape[1] == 9 and g[:, 0].max() == 30


def test_hard_registration_presets_and_texture_contrast():
    """texture_contrast keeps that share of the drawn texture's deviation from its mean colour (same
    scenario and seed); jerky_water is jerky with contrast 0.04, the other hard presets change only
    exposure / crf."""
    from dataclasses import replace

    base = get_preset("jerky", seed=3, frames=5, width=320, height=180)
    _, tex1 = build_scenario(base)
    _, tex2 = build_scenario(base.with_(render=replace(base.render, texture_contrast=0.04)))
    a, b = tex1.image.astype(float), tex2.image.astype(float)
    mean = a.reshape(-1, 3).mean(0)
    assert np.abs((b - mean) - 0.04 * (a - mean)).max() <= 1.0        # uint8 rounding
    assert PRESETS["jerky_blur"].render.exposure_s == 0.033 and PRESETS["jerky_blur"].render.motion_blur
    assert PRESETS["jerky_lowbitrate"].render.crf == 44
    assert replace(PRESETS["jerky_water"], preset="jerky") == replace(
        PRESETS["jerky"], render=replace(PRESETS["jerky"].render, texture_contrast=0.04))
    for bad in (dict(texture_contrast=1.5), dict(crf=60), dict(exposure_s=-1.0)):
        with pytest.raises(ValueError, match="render."):
            replace(base.render, **bad)
