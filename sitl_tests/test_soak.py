"""Soak: the companion replaying a long synthetic recording as fast as it runs (bench/bench_soak.py):
selections and releases every 4 s, a crowd of crossing targets renewed all along.

CI runs the short variant (3 minutes at 10 fps = 1,800 frames, a few seconds). The 30-minute soak
(54,000 frames at 30 fps) runs with ``DMTRACK_SOAK=1``; its figures are in sitl_tests/RELIABILITY.md.
Pass criteria: no crash, every frame in the summary, every command answered, RSS growth < 50 MB
after warm-up (2 minutes), p99 frame time of the last minute within 20 % of the second minute's
(the short variant allows 50 % plus 2 ms: one minute of 600 frames on a shared CI machine is noisy).
"""
from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def bench_soak():
    spec = importlib.util.spec_from_file_location("bench_soak", ROOT / "bench" / "bench_soak.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def check(f: dict, creep: float, slack_ms: float) -> None:
    assert f["frames_in_summary"] == f["frames_fed"] and f["dropped_frames"] == 0
    assert f["acks"] == f["commands"] and f["accepted"] >= 0.9 * f["commands"]
    assert f["ids_unique_per_frame"]
    assert f["rss_growth_after_warmup_mb"] < 50
    second, last = f["frame_ms_second_minute"]["p99"], f["frame_ms_last_minute"]["p99"]
    assert last <= second * (1 + creep) + slack_ms, f["minute_p99_ms"]


def test_soak_short(tmp_path):
    f = bench_soak().soak(tmp_path, minutes=3, fps=10)
    check(f, creep=0.5, slack_ms=2.0)
    assert f["tracks_created"] > 100


@pytest.mark.skipif(os.environ.get("DMTRACK_SOAK") != "1", reason="30-minute soak (54,000 frames): set DMTRACK_SOAK=1")
@pytest.mark.timeout(3600)
def test_soak_30_minutes(tmp_path):
    f = bench_soak().soak(tmp_path, minutes=30, fps=30)
    check(f, creep=0.2, slack_ms=0.0)
