"""Hard-registration presets (issue 14): each generated recording has the property its preset claims,
checked against values computed here independently of the generator's own formulas."""
from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from companion.sim import PRESETS, get_preset
from companion.sim.generate import build_scenario, exposure_motion_px
from companion.sim.renderer import Renderer
from dmtrack.splits import split_of

BENCH = Path(__file__).resolve().parents[1] / "bench"


def _angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) of each (N, 3, 3) rotation, from its trace."""
    return np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1))


def test_wobble_moves_the_camera_but_not_the_telemetry():
    """jerky_wobble against itself with the wobble off (same seed and preset name, so the same random
    streams): the same airframe trajectory (so the same ATTITUDE telemetry), but the camera rotates against it by ≈ 1° RMS per axis (angle RMS ≈ √3 · 1°), and
    a frame pair's centre pixel moves by 8–25 px that the airframe attitude does not explain."""
    a, _ = build_scenario(get_preset("jerky_wobble", seed=1234, frames=300, mount_wobble_deg=0.0), with_texture=False)
    b, _ = build_scenario(get_preset("jerky_wobble", seed=1234, frames=300), with_texture=False)
    assert np.array_equal(a.traj.rpy, b.traj.rpy) and np.array_equal(a.traj.pos, b.traj.pos)
    rel = np.einsum("nji,njk->nik", a.cam_R, b.cam_R)           # R_a^T R_b per frame
    rms_deg = math.degrees(float(np.sqrt(np.mean(_angle(rel) ** 2))))
    assert 0.75 * math.sqrt(3) < rms_deg < 1.25 * math.sqrt(3)
    # the ground point at the image centre in frame f, seen in frame f+1: telemetry (rigid) vs real
    cam = a.camera
    c = np.array([[a.cfg.width / 2, a.cfg.height / 2]])
    miss = []
    for f in range(len(a.cam_R) - 1):
        Xa = cam.intersect_ground(c, a.cam_pos[f], a.cam_R[f])
        Xb = cam.intersect_ground(c, b.cam_pos[f], b.cam_R[f])
        da = cam.project(Xa, a.cam_pos[f + 1], a.cam_R[f + 1])[0] - c[0]
        db = cam.project(Xb, b.cam_pos[f + 1], b.cam_R[f + 1])[0] - c[0]
        miss.append(np.linalg.norm(db - da))
    assert 8.0 < float(np.sqrt(np.mean(np.square(miss)))) < 25.0
    with pytest.raises(ValueError, match="mount_wobble_deg"):
        get_preset("jerky", mount_wobble_deg=-1.0)
    with pytest.raises(ValueError, match="gimbal"):
        build_scenario(get_preset("orbit_gimbal", seed=1, frames=5, mount_wobble_deg=0.5), with_texture=False)


def test_spin_blur_length_is_exposure_times_image_speed():
    """jerky_spin: the blur the renderer applies (exposure_motion_px) equals the centre ground
    point's frame-to-frame image speed × exposure (20 ms), and the ±30° @ 3 s yaw makes it far
    longer than jerky's (which has the same flight otherwise and an 8 ms exposure)."""
    sc, _ = build_scenario(get_preset("jerky_spin", seed=1300, frames=90), with_texture=False)
    cam, c = sc.camera, np.array([[sc.cfg.width / 2, sc.cfg.height / 2]])
    blur, pred = [], []
    for f in range(len(sc.cam_R) - 1):
        m = exposure_motion_px(sc, f)
        X = cam.intersect_ground(c, sc.cam_pos[f], sc.cam_R[f])
        uv1 = cam.project(X, sc.cam_pos[f + 1], sc.cam_R[f + 1])[0]
        speed = np.linalg.norm(uv1 - c[0]) / (sc.exposure[f + 1] - sc.exposure[f])
        blur.append(np.linalg.norm(m))
        pred.append(speed * sc.cfg.render.exposure_s)
    blur, pred = np.array(blur), np.array(pred)
    big = pred > 3.0
    assert big.sum() > 30
    assert 0.85 < np.median(blur[big] / pred[big]) < 1.15
    base, _ = build_scenario(get_preset("jerky", seed=1300, frames=90), with_texture=False)
    base_blur = [np.linalg.norm(exposure_motion_px(base, f)) for f in range(89)]
    assert np.median(blur) > 3 * np.median(base_blur)


def _ground_energy(name: str) -> float:
    """Mean squared Laplacian of the rendered ground (no targets, no sensor noise) where it is ground."""
    sc, tex = build_scenario(get_preset(name, seed=1400, frames=3, width=320, height=180))
    r = Renderer(tex, sc.camera.K, 320, 180, np.random.default_rng(0), 0.0)
    g = cv2.cvtColor(r.ground(sc.cam_pos[1], sc.cam_R[1]), cv2.COLOR_BGR2GRAY).astype(np.float32)
    lap = cv2.Laplacian(g, cv2.CV_32F)[2:-2, 2:-2]
    return float(np.mean(lap ** 2))


def test_featureless_ground_has_no_texture():
    """jerky_featureless: contrast 0 leaves a uniform ground (zero Laplacian energy), where jerky's
    ground is textured; the only image structure left is movers, sensor noise and compression."""
    assert _ground_energy("jerky_featureless") == 0.0
    assert _ground_energy("jerky") > 20.0


def test_large_movers_fill_the_view():
    """large_movers: buses and trucks seen from 14 m; the gt boxes cover ≥ 25 % of the frame in the
    median frame and the largest box alone ≥ 10 % (jerky: under 5 % for the largest)."""
    def cover(name):
        sc, _ = build_scenario(get_preset(name, seed=1500, frames=60, width=320, height=180), with_texture=False)
        union, largest = [], []
        for tr in sc.truth:
            mask = np.zeros((180, 320), bool)
            for x0, y0, x1, y1 in np.clip(tr.box, 0, [320, 180, 320, 180]).round().astype(int):
                mask[y0:y1, x0:x1] = True
            b = np.clip(tr.box, 0, [320, 180, 320, 180])
            union.append(mask.mean())
            largest.append(((b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])).max() / (320 * 180) if len(b) else 0.0)
        return np.median(union), np.median(largest)

    u, l = cover("large_movers")
    assert u >= 0.25 and l >= 0.10
    assert cover("jerky")[1] < 0.05


def test_sea_leaves_too_few_corners_for_an_image_fit():
    """jerky_sea: uniform ground and 7 movers; the Shi–Tomasi corners of a rendered frame (the image
    CMC's own detector settings) are far fewer than on jerky_featureless (35–40 movers)."""
    from dmtrack.geometry.image_cmc import ImageMotionConfig

    def corners(name):
        sc, tex = build_scenario(get_preset(name, seed=1600, frames=3, width=640, height=360))
        from companion.sim.targets import box_corners

        r = Renderer(tex, sc.camera.K, 640, 360, np.random.default_rng(0), 0.0)
        T = sc.targets
        idx = np.flatnonzero(T.alive[1])
        img = r.render(sc.cam_pos[1], sc.cam_R[1], box_corners(T.pos[1, idx], T.heading[1, idx], T.size[idx]),
                       T.color[idx], 1)
        c = ImageMotionConfig()
        g = cv2.resize(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), (320, 180), interpolation=cv2.INTER_AREA)
        pts = cv2.goodFeaturesToTrack(g, maxCorners=c.max_corners, qualityLevel=c.quality_level,
                                      minDistance=c.min_distance, blockSize=c.block_size)
        return 0 if pts is None else len(pts), len(idx)

    (n_sea, movers_sea), (n_fl, movers_fl) = corners("jerky_sea"), corners("jerky_featureless")
    assert movers_sea < movers_fl / 3
    assert n_sea < n_fl / 2


def test_hard_presets_differ_from_jerky_only_where_they_say():
    j = PRESETS["jerky"]
    assert replace(PRESETS["jerky_featureless"], preset="jerky") == replace(
        j, render=replace(j.render, texture_contrast=0.0), targets=replace(j.targets, static_fraction=0.0))
    assert replace(PRESETS["jerky_wobble"], preset="jerky") == replace(j, mount_wobble_deg=1.0)
    spin = PRESETS["jerky_spin"]
    assert spin.flight.yaw_osc_deg == 30.0 and spin.render.exposure_s == 0.020
    assert 2 * math.pi * spin.flight.yaw_osc_deg / spin.flight.yaw_osc_period_s > 60    # peak °/s


def test_hard_suite_recipe():
    """--hard: its own seeds in the split, disjoint from RECIPE's; RECIPE itself unchanged (18 entries)."""
    sys.path.insert(0, str(BENCH))
    import make_suite

    assert len(make_suite.RECIPE) == 18 and make_suite.RECIPE[0] == ("city_drift", "clean", 30, True)
    for split in ("tune", "test"):
        hard = make_suite.recipe_configs(split, frames=10, hard=True)
        base = make_suite.recipe_configs(split, frames=10)
        assert {split_of(c.seed) for _, c in hard} == {split}
        assert not {c.seed for _, c in hard} & {c.seed for _, c in base}
        assert all(c.video and (c.width, c.height) == (1280, 720) for _, c in hard)
        assert {"jerky_featureless", "jerky_wobble", "large_movers", "jerky_spin"} <= {c.preset for _, c in hard}
