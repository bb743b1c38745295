"""Generated recordings (companion.sim) through the whole chain: flight.tlog → TelemetryStore →
telemetry CMC at frames.csv stamps − latency → H, checked on static ground points projected with
the generator's *true* camera poses (noise off: < 1 px)."""
from __future__ import annotations

import csv
import json
import logging

import numpy as np
import pytest

sim = pytest.importorskip("companion.sim", reason="needs the recording generator companion.sim")

from dmtrack.geometry.camera import load_camera_yaml, project  # noqa: E402
from dmtrack.geometry.cmc import make_cmc_source  # noqa: E402
from dmtrack.geometry.homography import apply_homography  # noqa: E402
from mav.logs import load_tlog_store  # noqa: E402
from mav.telemetry import TelemetryConfig  # noqa: E402


def true_poses(cfg):
    from companion.sim.generate import build_scenario

    sc, _ = build_scenario(cfg, with_texture=False)
    return sc.cam_pos, sc.cam_R, sc.camera


def run(preset, tmp_path, noise=False, frames=40):
    cfg = sim.get_preset(preset, seed=5, frames=frames, width=640, height=360, video=False)
    if not noise:
        cfg = cfg.noise_off()
    rec = sim.generate(cfg, tmp_path / preset)
    meta = json.loads(rec.meta.read_text())
    cam = load_camera_yaml(rec.camera_yaml)
    g = meta.get("gimbal") and meta["ids"]["gimbal"]
    config = TelemetryConfig(gimbal=tuple(g)) if g else TelemetryConfig()
    store = load_tlog_store(rec.tlog, config)
    with open(rec.frames_csv) as f:
        stamps = [float(r["unix_time"]) for r in csv.DictReader(f)]
    src = make_cmc_source("telemetry", pose_provider=store, camera=cam, latency_s=meta["capture_delay_s"])
    pos, R, _ = true_poses(cfg)
    rng = np.random.default_rng(0)
    errs, used = [], 0
    for k, t in enumerate(stamps):
        H, name = src.motion_for_frame(k + 1, t)
        if k == 0:
            assert H is None
            continue
        assert name == "telemetry", (k, src.last_reason)
        used += 1
        # static ground points seen in frame k-1 (ground at down = 0)
        px = np.column_stack([rng.uniform(40, cam.width - 40, 60), rng.uniform(40, cam.height - 40, 60)])
        P = cam.intersect_ground(px, pos[k - 1], R[k - 1], 0.0)
        P = P[np.all(np.isfinite(P), axis=1)]
        u1 = project(cam.K, P, pos[k - 1], R[k - 1])
        u2 = project(cam.K, P, pos[k], R[k])
        ok = np.all(np.isfinite(u2), axis=1)
        errs.append(np.linalg.norm(apply_homography(H, u1[ok]) - u2[ok], axis=1).max())
    return np.array(errs), store, used


@pytest.mark.parametrize("preset", ["nadir", "orbit", "aggressive", "orbit_gimbal", "aggressive_gimbal"])
def test_telemetry_homography_on_recordings_noise_off(preset, tmp_path, caplog):
    with caplog.at_level(logging.WARNING):
        errs, store, used = run(preset, tmp_path)
    assert used == len(errs) > 30
    assert errs.max() < 1.0, f"{preset}: worst static-ground transfer error {errs.max():.3f} px"
    assert store.clock.source == "system_time" and store.clock.reboots == 0
    assert sum(store.dropped.values()) == 0, store.dropped


def test_telemetry_homography_on_recording_with_noise(tmp_path):
    errs, store, _ = run("orbit_gimbal", tmp_path, noise=True)
    # σ 0.05° attitude/gimbal noise ≈ 0.4 px at f ≈ 457 px per pose: a pixel or two between frames
    assert np.median(errs) < 2.0 and errs.max() < 6.0
