"""`dmtrack track` with camera-motion compensation: end to end on the recordings, summary lines, and
one clear error line per bad input (companion.cli.main.main)."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from companion.cli.main import main

REC = Path(__file__).resolve().parents[1] / "sitl_tests" / "recordings"


def _args(rec: Path, out: Path, *extra) -> list[str]:
    return ["track", str(rec / "det.txt"), "--out", str(out), "--tlog", str(rec / "flight.tlog"),
            "--camera", str(rec / "camera.yaml"), "--frame-times", str(rec / "frames.csv"), *extra]


def test_tlog_cli_writes_results_and_reports_sources_and_latency(tmp_path, capsys):
    rec = REC / "nadir_noiseoff"
    out = tmp_path / "res.txt"
    assert main(_args(rec, out)) == 0
    err = capsys.readouterr().err
    assert out.is_file() and out.stat().st_size > 0
    assert "camera motion (auto)" in err and "telemetry" in err
    assert "capture latency" in err and "online (detections)" in err   # estimated while tracking, as the app


def test_fixed_latency_and_telemetry_only(tmp_path, capsys):
    rec = REC / "orbit_track"
    assert main(_args(rec, tmp_path / "r.txt", "--cmc", "telemetry", "--latency", "0.03")) == 0
    err = capsys.readouterr().err
    assert "30.0 ms (--latency)" in err and "telemetry 239" in err


def test_camera_yaml_latency_is_used_without_the_flag(tmp_path, capsys):
    rec = REC / "orbit_track"
    cam = tmp_path / "camera.yaml"
    cam.write_text((rec / "camera.yaml").read_text() + "latency_s: 0.025\n")
    args = _args(rec, tmp_path / "r.txt")
    args[args.index("--camera") + 1] = str(cam)
    assert main(args) == 0
    assert "25.0 ms (camera.yaml)" in capsys.readouterr().err


def test_video_times_without_frames_csv_and_image_cmc(tmp_path, capsys):
    rec = REC / "aggressive_gimbal"
    out = tmp_path / "r.txt"
    assert main(["track", str(rec / "det.txt"), "--out", str(out), "--video", str(rec / "video.mp4"),
                 "--video-start", "1767225600.0", "--cmc", "image"]) == 0
    err = capsys.readouterr().err
    assert "camera motion (image)" in err and "image 149" in err and "frame times: video_start" in err


def test_legacy_tracking_unchanged(tmp_path, capsys):
    out = tmp_path / "r.txt"
    assert main(["track", str(REC / "orbit_track" / "det.txt"), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert out.is_file() and "camera motion" not in err


def _err(capsys) -> str:
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("dmtrack track: error")]
    assert len(lines) == 1, lines
    return lines[0]


def test_corrupt_tlog_is_one_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(bytes(range(256)) * 40)
    args = _args(REC / "orbit_track", tmp_path / "r.txt")
    args[args.index("--tlog") + 1] = str(bad)
    assert main(args) == 2
    line = _err(capsys)
    assert str(bad) in line and "ATTITUDE" in line


def test_camera_yaml_missing_a_field(tmp_path, capsys):
    cam = tmp_path / "camera.yaml"
    cam.write_text("\n".join(ln for ln in (REC / "orbit_track" / "camera.yaml").read_text().splitlines()
                             if not ln.startswith("fx")))
    args = _args(REC / "orbit_track", tmp_path / "r.txt")
    args[args.index("--camera") + 1] = str(cam)
    assert main(args) == 2
    line = _err(capsys)
    assert str(cam) in line and "'fx'" in line


def test_frames_csv_shorter_than_the_detections(tmp_path, capsys):
    fr = tmp_path / "frames.csv"
    fr.write_text("\n".join((REC / "orbit_track" / "frames.csv").read_text().splitlines()[:101]) + "\n")
    args = _args(REC / "orbit_track", tmp_path / "r.txt")
    args[args.index("--frame-times") + 1] = str(fr)
    assert main(args) == 2
    line = _err(capsys)
    assert str(fr) in line and "100 rows" in line and "frame 240" in line


@pytest.mark.parametrize("drop, extra, match", [
    ("--frame-times", [], "needs frame times"),
    ("--camera", [], "needs --camera"),
    (None, ["--cmc", "image"], "needs --video"),
])
def test_missing_inputs(tmp_path, capsys, drop, extra, match):
    args = _args(REC / "orbit_track", tmp_path / "r.txt", *extra)
    if drop:
        i = args.index(drop)
        del args[i:i + 2]
    assert main(args) == 2
    assert match in _err(capsys)


def test_video_without_time_anchor(tmp_path, capsys):
    vid = tmp_path / "video.mp4"     # no frames.csv beside it, no --video-start
    shutil.copy(REC / "orbit_track" / "video.mp4", vid)
    rc = main(["track", str(REC / "orbit_track" / "det.txt"), "--out", str(tmp_path / "r.txt"),
               "--tlog", str(REC / "orbit_track" / "flight.tlog"), "--camera", str(REC / "orbit_track" / "camera.yaml"),
               "--video", str(vid)])
    err = capsys.readouterr().err
    if rc == 0:      # the generator may write creation_time: then PTS + creation_time are the frame times
        assert "frame times: creation_time" in err
    else:
        assert rc == 2 and "--video-start" in err


def test_bad_latency_value_is_an_argparse_error(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(_args(REC / "orbit_track", tmp_path / "r.txt", "--latency", "fast"))
    assert "expected 'auto', 'lookahead' or seconds" in capsys.readouterr().err
