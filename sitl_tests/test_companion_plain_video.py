"""The design card's command as written: ``dmtrack-companion --mav udp:PORT --video plain.mp4``.

No other option: no camera.yaml, no frames.csv, no creation_time in the mp4 (the recordings'
videos carry none; the file is copied alone into an empty folder). The test process is the
autopilot and the ground station on one UDP socket on 127.0.0.1 (the Autopilot helper of
test_companion_live.py): it replays the demo's flight.tlog in real time, whose SYSTEM_TIME says
2026-01-01 — an autopilot clock that disagrees with this computer's, as a log played back as a
live link does — and sends MAV_CMD_REQUEST_MESSAGE(CAMERA_INFORMATION), a TRACK_POINT on a track
of the companion's track list, then SIGINT. The video is the package demo's (an orbit) played three times in one
file: the default motion detector is precision-first (companion/detectors/motion.py: k-of-n
persistence, calibrated score) and confirms few cars in one 6.7-s pass, so one pass could end
before the test has watched a track for three track lists.

MAVLink behaviour relied on: the camera protocol's MAV_CMD_REQUEST_MESSAGE answered by the
requested message and a COMMAND_ACK (mavlink/mavlink common.xml, MAV_CMD_REQUEST_MESSAGE: "The
receiver should ACK the command and then emit its response"), and a camera component identified
by its HEARTBEAT type MAV_TYPE_CAMERA (QGroundControl src/Camera/QGCCameraManager.cc,
_vehicleReady / _handleHeartbeat: a camera is discovered from its heartbeat).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from test_companion_live import (  # noqa: I001 - helpers of the sibling live test
    GCS, STARTUP_S, Autopilot, is_type, pick_track, read_tlog, stop, without_gcs_commands)
from net_helpers import free_port  # noqa: E402 - tests/, on sys.path through the root conftest
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402
import av  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REC = ROOT / "companion" / "data" / "demo"   # an orbit (sitl_tests/recordings/MAKE.md): the default detector finds its cars


def request_camera_information(ap: Autopilot):
    """MAV_CMD_REQUEST_MESSAGE(CAMERA_INFORMATION) until answered, as QGroundControl does
    (src/Camera/QGCCameraManager.cc, QGCCameraManager::_handleHeartbeat: on a camera heartbeat
    without camera info yet, the request is repeated after 2 s, up to 4 tries)."""
    for _ in range(5):
        ap.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION)
        info = ap.wait_for(is_type("CAMERA_INFORMATION"), 2.0)
        if info is not None:
            return info
    return None


def repeat_mp4(src: Path, dst: Path, times: int) -> None:
    """``src``'s video stream ``times`` over in one plain mp4 (remuxed, time stamps continued;
    no metadata copied, so no creation_time)."""
    with av.open(str(src)) as inp:
        pts = [p.pts for p in inp.demux(inp.streams.video[0]) if p.pts is not None]
    span = max(pts) + (sorted(pts)[1] - sorted(pts)[0])   # one pass, plus one frame's duration
    with av.open(str(dst), "w") as out:
        s_out = None
        for k in range(times):
            with av.open(str(src)) as inp:
                s_in = inp.streams.video[0]
                s_out = s_out or out.add_stream_from_template(s_in)
                for p in inp.demux(s_in):
                    if p.dts is None:   # the demuxer's end-of-stream flush packet
                        continue
                    p.pts += k * span
                    p.dts += k * span
                    p.stream = s_out
                    out.mux(p)


def test_plain_mp4_runs_live_with_no_other_option(tmp_path):
    video = tmp_path / "plain.mp4"
    repeat_mp4(REC / "video.mp4", video, 3)
    port = free_port()
    ap = Autopilot(read_tlog(REC / "flight.tlog", skip=without_gcs_commands), ("127.0.0.1", port))
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1", PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "companion.app_cli", "--mav", f"udp:127.0.0.1:{port}",
                             "--video", str(video)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env, cwd=tmp_path)
    launched = time.monotonic()
    log = ""
    try:
        ap.start()
        hb = None
        while hb is None and time.monotonic() - launched < STARTUP_S:   # the replay gives it our address
            hb = ap.wait_for(is_type("HEARTBEAT"), 0.5)
        assert hb is not None, f"no camera HEARTBEAT within {STARTUP_S:.0f} s:\n{stop(proc)}"
        assert hb.msg.type == mavlink.MAV_TYPE_CAMERA
        info = request_camera_information(ap)
        assert info is not None, f"CAMERA_INFORMATION not answered:\n{stop(proc)}"
        assert (info.msg.resolution_h, info.msg.resolution_v) == (640, 360)   # the video's own frame size
        target = None
        deadline = time.monotonic() + 60.0   # the tracker's models load first (~20 s on a loaded 2-core machine)
        while target is None and time.monotonic() < deadline:
            ap.poll(0.1)
            target = pick_track(ap, frames_seen=3)
        assert target is not None, "the companion's track list never showed a steady track"
        sent = time.monotonic()
        ap.command(mavlink.MAV_CMD_CAMERA_TRACK_POINT, target.cx, target.cy, 0.02, 0)
        ack = ap.wait_for(lambda r: is_type("COMMAND_ACK")(r) and r.msg.command == mavlink.MAV_CMD_CAMERA_TRACK_POINT,
                          2.0)
        assert ack is not None and ack.msg.result == mavlink.MAV_RESULT_ACCEPTED, ack
        assert (ack.msg.target_system, ack.msg.target_component) == GCS
        ap.poll(0.5)
        status = [r.msg for r in ap.of_type("CAMERA_TRACKING_IMAGE_STATUS", since=ack.t + 0.1)]
        assert status and status[0].tracking_status & 1, status[:1]   # ACTIVE after the selection
        assert time.monotonic() - sent < 5.0
        proc.send_signal(signal.SIGINT)
        end = time.monotonic() + 10.0
        while proc.poll() is None and time.monotonic() < end:
            ap.poll(0.05)
        rc = proc.poll()
        log = stop(proc)
        assert rc == 0, f"exit status {rc} after SIGINT:\n{log}"
    finally:
        log = log or stop(proc)
        ap.close()
    out = tmp_path / "out"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "live" and summary["camera_assumed"] and summary["frames"] > 10
    assert summary["cmc_sources"].get("telemetry", 0) == 0 and summary["cmc_sources"].get("image", 0) > 0
    assert summary["commands"]["accepted"] >= 2
    for name in ("companion.tlog", "tracks.txt", "target.csv", "annotated.mp4"):
        assert (out / name).stat().st_size > 0, name
    assert log.count("no --camera: assuming a 640x360 pinhole camera") == 1, log
    assert log.count("telemetry is mapped on the receive clock") == 1, log
    assert "Traceback" not in log, log
