"""`dmtrack track --tlog` on every generated recording: results written, the summary names the CMC
sources and the latency, and telemetry CMC scores at least as well as none on the aggressive one."""
from __future__ import annotations

from pathlib import Path

import pytest

from companion.cli.main import main
from dmtrack.eval import evaluate_mot

REC = Path(__file__).parent / "recordings"
NAMES = sorted(p.name for p in REC.iterdir() if (p / "flight.tlog").is_file())


def _track(rec: Path, out: Path, *extra) -> int:
    return main(["track", str(rec / "det.txt"), "--out", str(out), "--tlog", str(rec / "flight.tlog"),
                 "--camera", str(rec / "camera.yaml"), "--frame-times", str(rec / "frames.csv"), *extra])


@pytest.mark.parametrize("name", NAMES)
def test_track_tlog_end_to_end(name, tmp_path, capsys):
    rec = REC / name
    out = tmp_path / f"{name}.txt"
    assert _track(rec, out) == 0
    err = capsys.readouterr().err
    assert out.is_file() and len(out.read_text().splitlines()) > 100
    assert "camera motion (auto): frames by source: telemetry" in err
    assert "capture latency:" in err


def test_auto_with_video_estimates_from_the_images(tmp_path, capsys):
    rec = REC / "aggressive_gimbal"
    assert _track(rec, tmp_path / "r.txt", "--video", str(rec / "video.mp4"), "--latency", "auto") == 0
    err = capsys.readouterr().err
    assert "estimated (video)" in err or "estimate unobservable" in err


def test_telemetry_cmc_not_worse_than_none_on_aggressive_gimbal(tmp_path, capsys):
    rec = REC / "aggressive_gimbal"
    gt = rec / "gt" / "gt.txt"
    scores = {}
    for mode in ("none", "telemetry"):
        out = tmp_path / f"{mode}.txt"
        assert _track(rec, out, "--cmc", mode, "--latency", "0.08") == 0
        scores[mode] = evaluate_mot(gt, out).combined
    capsys.readouterr()
    assert scores["telemetry"]["IDF1"] >= scores["none"]["IDF1"] - 1.0, scores
    assert scores["telemetry"]["HOTA"] >= scores["none"]["HOTA"] - 1.0, scores
