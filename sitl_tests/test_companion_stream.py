"""`dmtrack-companion --stream udp:127.0.0.1:PORT` decoded by a receiver that is no part of the
project (PyAV / FFmpeg opening an SDP of its own, tests/rtp_receiver.py), in replay (every frame:
a replay's stream waits for its encoder) and live (what was sent; the rest counted as dropped),
and the stream as the camera advertises it over MAVLink.

QGroundControl finds the video through the camera: CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM in
CAMERA_INFORMATION, then MAV_CMD_REQUEST_MESSAGE(VIDEO_STREAM_INFORMATION) (handled in
src/Camera/QGCCameraManager.cc, ``_mavlinkMessageReceived`` → ``_handleVideoStreamInfo``), and
for VIDEO_STREAM_TYPE_RTPUDP + H264 it listens where the URI says (src/VideoManager/VideoManager.cpp,
``VideoManager::_updateAutoStream``: ``"udp://0.0.0.0:%1".arg(uri)`` for a bare port number). The
live test plays that ground station: it asks for the three messages and checks that size, rate and
URI are those of the stream its receiver decodes on that port.
"""
from __future__ import annotations

import json
import math
import os
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

av = pytest.importorskip("av")
if "libx264" not in av.codecs_available or "rtp" not in av.formats_available:
    pytest.skip("PyAV's FFmpeg has no libx264 encoder or rtp muxer", allow_module_level=True)

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from net_helpers import free_port  # noqa: E402
from rtp_receiver import RtpReceiver  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REC = Path(__file__).parent / "recordings" / "orbit_track"
CAMERA = (1, 100)
GCS = (255, 190)


def companion(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "companion.app_cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, cwd=ROOT,
                            env=dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1"))


def finish(proc: subprocess.Popen, timeout: float = 120) -> str:
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out or ""


def test_replay_stream_decodes_every_frame_at_the_video_size(tmp_path):
    port = free_port()
    rx = RtpReceiver(port, tmp_path).start()
    out = tmp_path / "out"
    proc = companion("--demo", "--out", str(out), "--stream", f"udp:127.0.0.1:{port}", "--no-annotate",
                     "--max-frames", "90", "--speed", "1")
    log = finish(proc)
    pics = rx.stop()
    assert proc.returncode == 0, log
    summary = json.loads((out / "summary.json").read_text())
    s = summary["stream"]
    assert s["size"] == [640, 360] and s["dropped"] == 0 and s["errors"] == 0, s
    at_size = [p for p in pics if (p.width, p.height) == (640, 360)]
    assert len(at_size) >= 0.95 * summary["frames"], (len(pics), summary["frames"], rx.error)
    # the RTP timestamps carry the demo's frame numbers, in order
    ticks = round(90000 / s["fps"])
    got = [i for i, _ in rx.indices(ticks)]
    assert got == sorted(set(got)) and set(got) <= set(range(1, 91)) and got[-1] >= 89
    assert (out / "stream.sdp").is_file() and "H264/90000" in (out / "stream.sdp").read_text()


class GroundStation:
    """MAVLink peer of a live companion on 127.0.0.1 (sysid 255, compid 190)."""

    def __init__(self, peer: tuple[str, int]) -> None:
        self.peer = peer
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1])
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.got: dict[str, list] = {}

    def request(self, msg_id: int, param2: float = 0.0) -> None:
        buf = self.mav.command_long_encode(*CAMERA, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, param2,
                                           0, 0, 0, 0, 0).pack(self.mav)
        try:
            self.sock.sendto(buf, self.peer)
        except OSError:  # not listening yet
            pass

    def poll(self, duration: float) -> None:
        end = time.monotonic() + duration
        while (left := end - time.monotonic()) > 0:
            if not select.select([self.sock], [], [], min(left, 0.05))[0]:
                continue
            try:
                data, _ = self.sock.recvfrom(65536)
            except (BlockingIOError, ConnectionRefusedError):
                continue
            for m in self.parser.parse_buffer(data) or []:
                if (m.get_srcSystem(), m.get_srcComponent()) == CAMERA:
                    self.got.setdefault(m.get_type(), []).append(m)


def test_live_stream_matches_video_stream_information_and_status(tmp_path):
    vport, mport = free_port(), free_port()
    rx = RtpReceiver(vport, tmp_path).start()
    out = tmp_path / "out"
    proc = companion("--mav", f"udp:127.0.0.1:{mport}", "--video", str(REC / "video.mp4"),
                     "--frame-times", str(REC / "frames.csv"), "--camera", str(REC / "camera.yaml"),
                     "--detector", f"dets:{REC / 'det.txt'}", "--latency", "0.03", "--no-annotate",
                     "--out", str(out), "--stream", f"udp:127.0.0.1:{vport}")
    gcs = GroundStation(("127.0.0.1", mport))
    wanted = {"CAMERA_INFORMATION": mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION,
              "VIDEO_STREAM_INFORMATION": mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION,
              "VIDEO_STREAM_STATUS": mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_STATUS}
    try:
        end = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < end:
            for name, mid in wanted.items():
                if name not in gcs.got:
                    gcs.request(mid)
            gcs.poll(0.5)
    finally:
        log = finish(proc, timeout=30)
    pics = rx.stop()
    assert proc.returncode == 0, log
    assert set(wanted) <= set(gcs.got), (sorted(gcs.got), log[-2000:])
    summary = json.loads((out / "summary.json").read_text())

    info = gcs.got["CAMERA_INFORMATION"][0]
    assert info.flags & mavlink.CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
    # requests repeated until answered may queue up while the companion starts: beyond its burst the
    # command handler's token bucket answers TEMPORARILY_REJECTED (RATE_LIMITED), as documented in mav/commands.py
    acks = [(m.result, m.result_param2) for m in gcs.got.get("COMMAND_ACK", [])
            if m.command == mavlink.MAV_CMD_REQUEST_MESSAGE]
    assert (mavlink.MAV_RESULT_ACCEPTED, 0) in acks
    assert set(acks) <= {(mavlink.MAV_RESULT_ACCEPTED, 0), (mavlink.MAV_RESULT_TEMPORARILY_REJECTED, 8)}, acks

    # what the receiver listening at the URI's port decoded
    # live, the stream drops frames rather than slow the tracker (on a loaded machine, many: its encoder
    # thread runs niced); what it sent must arrive and decode, and every frame is either sent or counted
    st = summary["stream"]
    assert st["submitted"] == summary["frames"] and st["sent"] + st["dropped"] == st["submitted"], st
    assert len(pics) >= 0.95 * st["sent"] and st["sent"] >= 20, (len(pics), st)
    sizes = {(p.width, p.height) for p in pics}
    steps = [b.pts - a.pts for a, b in zip(pics, pics[1:]) if a.pts is not None and b.pts is not None and b.pts > a.pts]
    # frames are dropped live (newest wins, full encoder queue): the pts steps are whole numbers of one
    # frame's 90 kHz ticks (a little slack kept for rounding); the frame period is their approximate greatest
    # common divisor: the largest min(steps) / n that every step is a multiple of
    def fits(period):
        return all(abs(d - period * round(d / period)) <= 2 + 2 * d / period / 1000 for d in steps)

    period = next(min(steps) / n for n in range(1, 31) if fits(min(steps) / n))
    rate = 90000 / period

    for vsi in (gcs.got["VIDEO_STREAM_INFORMATION"][0], gcs.got["VIDEO_STREAM_STATUS"][0]):
        assert {(vsi.resolution_h, vsi.resolution_v)} == sizes == {(640, 360)}
        assert vsi.framerate == pytest.approx(rate, rel=0.01)
        assert vsi.bitrate == 2_000_000 and vsi.flags & mavlink.VIDEO_STREAM_STATUS_FLAGS_RUNNING
        assert vsi.hfov == round(math.degrees(2 * math.atan(640 / (2 * 457.0073621574767))))   # camera.yaml fx
    vsi = gcs.got["VIDEO_STREAM_INFORMATION"][0]
    assert (vsi.type, vsi.encoding, vsi.stream_id, vsi.count) == (
        mavlink.VIDEO_STREAM_TYPE_RTPUDP, mavlink.VIDEO_STREAM_ENCODING_H264, 1, 1)
    assert vsi.uri == str(vport)           # QGC: udp://0.0.0.0:<uri>, where our receiver got the pictures
    assert st["errors"] == 0 and st["sent"] >= len(pics)
