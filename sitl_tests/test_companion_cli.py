"""`dmtrack-companion` as a user runs it: the bundled demo's outputs, and bad inputs.

The demo (companion/data/demo: orbit, 200 frames, TRACK_POINT on car gt 12 at frame 20, STOP at
190; its generation command is in its meta.json and sitl_tests/recordings/MAKE.md) must leave an
annotated video that PyAV decodes frame by frame, a companion.tlog that pymavlink's own
``mavlogdump`` reads, tracks.txt, target.csv and summary.json. The car is lost twice while
selected (undetected for 0.3 s from frame 45 while the tracker's id drifts off it, then hidden
from frame ~115 to ~147) and is re-acquired each time once the tracker has dropped the id: summary.json
counts the re-acquisitions and each re-acquired box overlaps the car's ground truth.
A bad input gives one error line on stderr (``dmtrack-companion: error: ...``, no traceback) and
exit status 2.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from companion.cli.track import demo_dir
from dmtrack.formats.mot import read_mot_results

ROOT = Path(__file__).resolve().parents[1]
DEMO = Path(demo_dir())
TIMEOUT_S = 120   # the demo replays 200 frames; a loaded 2-core machine runs it at ~5 FPS


def companion(*args: str, timeout: float = TIMEOUT_S) -> subprocess.CompletedProcess:
    exe = shutil.which("dmtrack-companion")
    cmd = [exe] if exe else [sys.executable, "-m", "companion.app_cli"]
    return subprocess.run(cmd + list(args), capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          env=dict(os.environ, MAVLINK20="1"))


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    r = companion("--demo", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out, r


def test_demo_annotated_video_decodes(demo):
    import av

    out, _ = demo
    with av.open(str(out / "annotated.mp4")) as c:
        stream = c.streams.video[0]
        frames = [f for f in c.decode(stream)]
    assert len(frames) == 200
    assert (frames[0].width, frames[0].height) == (640, 360)


def test_demo_tlog_reads_with_mavlogdump(demo):
    out, _ = demo
    r = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--format", "json", str(out / "companion.tlog")],
                       capture_output=True, text=True, timeout=TIMEOUT_S, env=dict(os.environ, MAVLINK20="1"))
    assert r.returncode == 0, r.stderr
    msgs = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    types = Counter(m["meta"]["type"] for m in msgs)
    assert types["HEARTBEAT"] >= 4                                   # 5 s at 1 Hz
    assert types["CAMERA_TRACKING_IMAGE_STATUS"] >= 45               # 10 Hz
    assert types["CAMERA_TRACKING_GEO_STATUS"] >= 20
    assert types["DEBUG_FLOAT_ARRAY"] >= 9                          # 2 Hz, one message: the radio budget
    assert "BAD_DATA" not in types
    acks = [(m["data"]["command"], m["data"]["result"]) for m in msgs if m["meta"]["type"] == "COMMAND_ACK"]
    assert acks == [(2004, 0), (2010, 0)]
    hb = next(m["data"] for m in msgs if m["meta"]["type"] == "HEARTBEAT")
    assert (hb["type"], hb["autopilot"]) == (30, 8)
    names = {m["data"]["name"] for m in msgs if m["meta"]["type"] == "DEBUG_FLOAT_ARRAY"}
    assert names == {"DMT_TRK"}


def test_demo_tracks_and_summary(demo):
    out, r = demo
    tracks = read_mot_results(out / "tracks.txt")
    assert tracks.num_frames >= 195 and len(tracks.frame) > 1000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 200 and summary["mode"] == "replay"
    assert summary["commands"]["accepted"] == 2
    assert "200 frames" in r.stderr.strip().splitlines()[-1]


def test_demo_reacquires_the_selected_car(demo):
    """summary.json counts the re-acquisitions; target.csv marks each, and in that frame the
    re-acquired box has IoU >= 0.5 with the selected car's ground-truth box (gt/gt.txt), and the
    target is ACTIVE on it until the STOP."""
    from companion.outputs.target_log import read_target_log
    from dmtrack.boxes import iou_matrix

    out, _ = demo
    meta = json.loads((DEMO / "meta.json").read_text())
    car = next(c["target_id"] for c in meta["commands"] if c["kind"] == "track_point")
    stop = next(c["frame"] for c in meta["commands"] if c["kind"] == "stop")
    summary = json.loads((out / "summary.json").read_text())
    log = read_target_log(out / "target.csv")
    marked = np.flatnonzero(log["reacquired"])
    assert summary["reacquisitions"] == len(marked) >= 1
    assert [e["frame"] for e in summary["selection_events"] if e["event"] == "reacquired"] == list(log["frame"][marked])
    gt = read_mot_results(DEMO / "gt" / "gt.txt")
    for i in marked:
        f = log["frame"][i]
        row = (gt.frame == f) & (gt.id == car)
        assert row.any() and iou_matrix(gt.xyxy[row], log["xyxy"][i][None])[0, 0] >= 0.5, f"frame {f}"
    last = marked[-1]
    after = (log["frame"] > log["frame"][last]) & (log["frame"] < stop)
    assert set(log["track_id"][after]) == {log["track_id"][last]}    # kept until the STOP


def _no_fx(tmp_path: Path) -> list[str]:
    bad = tmp_path / "camera.yaml"
    bad.write_text("".join(line for line in (DEMO / "camera.yaml").read_text().splitlines(True) if not line.startswith("fx")))
    return ["--camera", str(bad)]


BAD_INPUTS = {
    "camera-missing-field": (_no_fx, "'fx'"),
    "camera-missing-file": (lambda p: ["--camera", str(p / "nope.yaml")], "nope.yaml"),
    "video-missing": (lambda p: ["--video", str(p / "missing.mp4")], "missing.mp4"),
    "mav-bad-port": (lambda p: ["--mav", "udp:notaport"], "udp:notaport"),
    "mav-bad-scheme": (lambda p: ["--mav", "bogus://x"], "bogus://x"),
    "mav-missing-tlog": (lambda p: ["--mav", str(p / "gone.tlog")], "gone.tlog"),
    "recording-missing": (lambda p: ["--recording", str(p / "norec")], "norec"),
    "config-unknown-key": (lambda p: (p / "c.yaml").write_text("status_hertz: 5\n") and ["--config", str(p / "c.yaml")],
                           "status_hertz"),
    "config-bad-telemetry-key": (lambda p: (p / "c.yaml").write_text("telemetry: {smooth_attitdue: false}\n")
                                 and ["--config", str(p / "c.yaml")], "c.yaml: telemetry.smooth_attitdue"),
    "detector-config-bad-field": (lambda p: (p / "d.yaml").write_text("onnx: {layout: yolo9}\n")
                                  and ["--detector-config", str(p / "d.yaml")], "d.yaml: field 'onnx.layout'"),
    "config-bad-detector-section": (lambda p: (p / "c.yaml").write_text("detector: {motion: {gap: 0}}\n")
                                    and ["--config", str(p / "c.yaml")], "c.yaml: field 'detector.motion.gap'"),
    "onnx-not-a-model": (lambda p: (p / "m.onnx").write_text("junk") and ["--detector", f"onnx:{p / 'm.onnx'}"],
                         "m.onnx: not a model onnxruntime can load"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_one_line_error_exit_2(tmp_path, case):
    make_args, must_name = BAD_INPUTS[case]
    out = tmp_path / "out"
    args = make_args(tmp_path)
    if "--recording" not in args:
        args = ["--demo", *args]
    r = companion(*args, "--out", str(out))
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and r.stdout == ""
    errors = [line for line in r.stderr.splitlines() if line.startswith("dmtrack-companion: error:")]
    others = [line for line in r.stderr.splitlines()
              if line and not line.startswith(("dmtrack-companion: error:", "INFO ", "WARNING ", "DEBUG "))]
    assert len(errors) == 1 and not others, r.stderr
    assert must_name in errors[0], errors[0]
    assert not (out / "summary.json").exists()


def test_shipped_mavlink_yaml_gives_the_default_telemetry_settings_and_a_section_changes_them(tmp_path):
    import dataclasses

    from companion.app_cli import build_parser, config_from_args
    from mav.telemetry import TelemetryConfig

    root = Path(__file__).resolve().parents[1]
    cfg = config_from_args(build_parser().parse_args(["--demo", "--config", str(root / "configs" / "mavlink.yaml")]))
    shipped = {f.name: getattr(cfg.telemetry, f.name) for f in dataclasses.fields(TelemetryConfig)}
    assert shipped == {f.name: getattr(TelemetryConfig(), f.name) for f in dataclasses.fields(TelemetryConfig)}
    (tmp_path / "c.yaml").write_text("telemetry:\n  smooth_attitude: false\n  stale_after_s: 0.8\n")
    cfg = config_from_args(build_parser().parse_args(["--demo", "--config", str(tmp_path / "c.yaml"), "--out", str(tmp_path)]))
    assert cfg.telemetry.smooth_attitude is False and cfg.telemetry.stale_after_s == 0.8
    from companion.app import Companion
    from companion.app_cli import open_pipeline

    camera, source, detector, link = open_pipeline(cfg)
    try:   # the store the app reads telemetry with has the section's settings and the ids of the flags
        store = Companion(cfg, camera, source, detector, link).store
        assert store.config.smooth_attitude is False and store.config.stale_after_s == 0.8
        assert store.config.autopilot == cfg.autopilot
    finally:
        link.close()
        source.close()
