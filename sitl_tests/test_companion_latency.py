"""The companion estimates the capture latency online when camera.yaml has none (issue 6).

The recordings' camera.yaml files carry no latency_s; the true delay is meta.json
capture_delay_s. The app feeds the video to dmtrack.geometry.latency.LatencyEstimator against the
replayed telemetry and adopts the estimate (dmtrack.geometry.latency.online_value: observable from
16 pairs on, provisional from 60).
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from app_helpers import run_recording as run

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["aggressive_gimbal", "orbit_track"])
def test_latency_estimated_on_a_moving_camera(tmp_path, name):
    rec = ROOT / "sitl_tests" / "recordings" / name
    truth = json.loads((rec / "meta.json").read_text())["capture_delay_s"]
    summary = run(rec, tmp_path)
    assert summary["latency_estimate"]["pairs"] >= 60
    assert summary["capture_latency_s"] == pytest.approx(truth, abs=0.005)


def test_latency_on_the_hover_demo_is_right_or_withheld(tmp_path):
    """The demo hovers, but its airframe vibration (0.04°, 6-14 Hz) turns the camera by ~1 mrad per
    10 ms of error: weakly observable. Whatever is adopted must be the truth, not a guess."""
    rec = ROOT / "companion" / "data" / "demo"
    truth = json.loads((rec / "meta.json").read_text())["capture_delay_s"]
    summary = run(rec, tmp_path)
    est = summary["latency_estimate"]
    if est["observable"]:
        assert est["stderr_s"] <= 0.004
    if summary["capture_latency_s"] != 0.0:        # adopted (observable or provisional): the truth
        assert summary["capture_latency_s"] == pytest.approx(truth, abs=0.005)
    else:
        assert est["provisional_s"] is None         # nothing adopted: stays at the (logged) default
