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
    assert "online (video)" in capsys.readouterr().err
    assert _track(rec, tmp_path / "l.txt", "--video", str(rec / "video.mp4"), "--latency", "lookahead") == 0
    err = capsys.readouterr().err
    assert "estimated (video)" in err or "estimate unobservable" in err


def _rows_upto(path: Path, last: int) -> list[str]:
    return [ln for ln in path.read_text().splitlines() if int(ln.split(",")[0]) <= last]


@pytest.mark.parametrize("mode", ["auto", "lookahead"])
def test_latency_auto_never_looks_ahead(mode, tmp_path, capsys):
    """``--latency auto`` estimates online (companion/offline.py OnlineLatency, the app's rule): the
    tracks of frames 1..K are the same whether the recording goes on after K or not. The
    whole-recording estimate (``lookahead``) uses later frames, so it changes them: the check can
    tell the two apart. K is after the online adoption (frame ~18 on aggressive_gimbal, 80 ms). The
    ByteTrack profile reports the Kalman posterior, which moves with the latency used."""
    rec = REC / "aggressive_gimbal"
    last = 60
    cut = tmp_path / "det_cut.txt"
    cut.write_text("".join(ln + "\n" for ln in (rec / "det.txt").read_text().splitlines()
                           if ln.strip() and int(float(ln.split(",")[0])) <= last))
    full, part = tmp_path / "full.txt", tmp_path / "part.txt"
    profile = ["--config", str(Path(__file__).parents[1] / "configs" / "profiles" / "bytetrack.yaml")]
    assert _track(rec, full, "--latency", mode, *profile) == 0
    err = capsys.readouterr().err
    assert main(["track", str(cut), "--out", str(part), "--tlog", str(rec / "flight.tlog"), "--camera",
                 str(rec / "camera.yaml"), "--frame-times", str(rec / "frames.csv"), "--latency", mode, *profile]) == 0
    capsys.readouterr()
    same = _rows_upto(full, last) == _rows_upto(part, last)
    if mode == "auto":
        assert "online (detections), adopted at frame" in err, err
        assert same
    else:
        assert not same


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


def test_online_rule_observable_early_provisional_late_changes_beyond_the_error():
    """dmtrack.geometry.latency.online_value, the one rule of the app and `dmtrack track --latency
    auto`, on hand-made estimates: an observable one is taken from 16 pairs, a provisional one (no
    camera.yaml latency_s) only from 60 and never over a camera.yaml value, and an adopted value
    changes only by more than the standard error (at least 1 ms)."""
    from dmtrack.geometry.latency import LatencyEstimate, online_value

    def est(n, observable, value=0.05, stderr=0.002):
        return LatencyEstimate(value if observable else None, 0.9, observable, n, "detections", stderr,
                               provisional_s=value)

    assert online_value(est(15, True), 0.0, False, None) is None
    assert online_value(est(16, True), 0.0, False, None) == 0.05
    assert online_value(est(59, False), 0.0, False, None) is None
    assert online_value(est(60, False), 0.0, False, None) == 0.05
    assert online_value(est(200, False), 0.03, False, 0.03) is None            # camera.yaml's value stays
    assert online_value(est(200, True, 0.0515), 0.05, True, None) is None       # within the 2 ms error
    assert online_value(est(200, True, 0.0530), 0.05, True, None) == 0.053
    assert online_value(est(200, True, 0.0530), 0.05, False, None) == 0.053     # not adopted yet: taken
