"""companion.outputs.stream: the RTP/H.264 sender against a receiver that is no part of the project
(PyAV / FFmpeg opening an SDP of its own, tests/rtp_receiver.py) on 127.0.0.1; the SDP it writes;
its options; a full queue dropping (and counting) stream frames; VIDEO_STREAM_INFORMATION /
VIDEO_STREAM_STATUS as encoded for QGroundControl.

FFmpeg's libx264 and rtp muxer must be in PyAV's FFmpeg (``av.codecs_available``,
``av.formats_available``); the tests skip with that reason otherwise.
"""
from __future__ import annotations

import time

import numpy as np
import pytest

av = pytest.importorskip("av")
if "libx264" not in av.codecs_available or "rtp" not in av.formats_available:
    pytest.skip("PyAV's FFmpeg has no libx264 encoder or rtp muxer", allow_module_level=True)

from companion.outputs.stream import PAYLOAD_TYPE, RTP_CLOCK_HZ, StreamConfig, VideoStream, sdp_text, stream_size  # noqa: E402
from dmtrack.types import Track, TrackState  # noqa: E402
from mav._pymavlink import mavlink  # noqa: E402
from mav.camera_protocol import CameraIdentity, CameraReporter, VideoStreamInfo  # noqa: E402
from net_helpers import free_port  # noqa: E402
from rtp_receiver import RtpReceiver  # noqa: E402


def scene(i: int, w: int = 320, h: int = 240) -> np.ndarray:
    """A frame with a moving grey ramp (so that the encoder has something to code)."""
    x = np.arange(w)[None, :, None]
    return np.broadcast_to(((x + 4 * i) % 200 + 20).astype(np.uint8), (h, w, 3)).copy()


def track(tid: int, xyxy) -> Track:
    return Track(track_id=tid, xyxy=np.asarray(xyxy, float), score=0.9, cls=0, state=TrackState.TRACKED,
                 velocity=np.zeros(2), sigma=np.ones(2), age=5, time_since_update=0)


def send(stream: VideoStream, n: int, tracks=(), selected=None, first: int = 1, fps: float = 30.0) -> None:
    for i in range(first, first + n):
        stream.submit(i, scene(i), tracks, (), selected, "")
        time.sleep(1.0 / fps)
    stream.close()


def test_parse_and_validation_errors_name_the_text():
    c = StreamConfig.parse("udp:127.0.0.1:5600", width=640)
    assert (c.host, c.port, c.width, c.overlay) == ("127.0.0.1", 5600, 640, True)
    assert StreamConfig.parse("udp:gcs.local:5601").host == "gcs.local"
    for bad in ("udp:127.0.0.1", "tcp:127.0.0.1:5600", "udp::5600", "udp:1.2.3.4:port", "5600"):
        with pytest.raises(ValueError, match="expected udp:HOST:PORT"):
            StreamConfig.parse(bad)
    with pytest.raises(ValueError, match="port must be 1..65534"):
        StreamConfig.parse("udp:127.0.0.1:65535")
    with pytest.raises(ValueError, match="width"):
        StreamConfig.parse("udp:127.0.0.1:5600", width=7)
    with pytest.raises(ValueError, match="bitrate"):
        StreamConfig.parse("udp:127.0.0.1:5600", bitrate=10)
    assert stream_size((1280, 720), 0) == (1280, 720)
    assert stream_size((1280, 720), 640) == (640, 360)
    assert stream_size((641, 481), 0) == (640, 480)          # H.264 4:2:0: even sizes


def test_sdp_announces_h264_payload_96_on_the_port():
    text = sdp_text("192.168.1.10", 5600)
    lines = text.split("\r\n")
    assert "m=video 5600 RTP/AVP 96" in lines and "a=rtpmap:96 H264/90000" in lines
    assert "c=IN IP4 192.168.1.10" in lines and lines[0] == "v=0"
    assert PAYLOAD_TYPE == 96 and RTP_CLOCK_HZ == 90000


def test_raw_frames_decode_at_the_stream_size_with_the_frame_index_in_the_rtp_timestamp(tmp_path):
    """block=True (as in a replay) so that a loaded machine drops nothing: the drops have their own test."""
    port = free_port()
    rx = RtpReceiver(port, tmp_path).start()
    stream = VideoStream(StreamConfig.parse(f"udp:127.0.0.1:{port}", overlay=False), (320, 240), fps=25.0,
                         sdp_path=tmp_path / "stream.sdp", log_path=tmp_path / "frames.csv", block=True)
    assert stream.ticks == 3600                                   # 90000 / 25
    send(stream, 40, first=101, fps=25.0)
    pics = rx.stop()
    assert rx.error is None and rx.codec == "h264"
    assert len(pics) >= 38 and all((p.width, p.height) == (320, 240) for p in pics)
    # pts / ticks: the source frame numbers. FFmpeg's demuxer parses access units by the start of the
    # next one, so the very last frame stays in its parser (a GStreamer depayloader, QGC's, uses the
    # RTP marker bit instead)
    got = [i for i, _ in rx.indices(stream.ticks)]
    assert len(got) >= 37 and set(got) <= set(range(101, 141)) and got == sorted(set(got)) and got[-1] >= 139
    assert stream.stats.sent == 40 and stream.stats.dropped == 0 and stream.stats.errors == 0
    assert (tmp_path / "stream.sdp").read_bytes().decode() == sdp_text("127.0.0.1", port)
    assert len((tmp_path / "frames.csv").read_text().splitlines()) == 41


def test_overlay_and_width_option_reach_the_decoded_picture(tmp_path):
    """--stream-width 160 of a 320 x 240 camera: 160 x 120 pictures, the selected track a thick red
    box at half its coordinates; --no-stream-overlay: the frames as they are."""
    port = free_port()
    rx = RtpReceiver(port, tmp_path, keep_last=True).start()
    stream = VideoStream(StreamConfig.parse(f"udp:127.0.0.1:{port}", width=160), (320, 240), fps=30.0, block=True)
    send(stream, 20, tracks=[track(7, [100, 60, 200, 180])], selected=7)
    pics = rx.stop()
    img = rx.last_image.astype(int)
    assert len(pics) >= 18 and {(p.width, p.height) for p in pics} == {(160, 120)}
    edge = img[30:90, 50]                                        # the box's left edge x = 100 * 0.5
    inside = img[35:50, 60]                                      # inside, away from the trail at the centre
    assert (edge[:, 2] > 150).all() and (edge[:, 2] - edge[:, 1] > 80).all()          # red (BGR)
    assert (np.abs(inside[:, 2] - inside[:, 1]) < 30).all()                            # grey ramp
    # raw: no red anywhere
    port = free_port()
    rx = RtpReceiver(port, tmp_path, keep_last=True).start()
    stream = VideoStream(StreamConfig.parse(f"udp:127.0.0.1:{port}", width=160, overlay=False), (320, 240), fps=30.0,
                         block=True)
    send(stream, 20, tracks=[track(7, [100, 60, 200, 180])], selected=7)
    rx.stop()
    raw = rx.last_image.astype(int)
    assert (raw[:, :, 2] - raw[:, :, 1] < 40).all()


def test_a_full_queue_drops_live_stream_frames_and_counts_them_a_replay_waits(tmp_path):
    port = free_port()
    stream = VideoStream(StreamConfig.parse(f"udp:127.0.0.1:{port}", queue_size=1), (640, 480), fps=30.0)
    image = scene(0, 640, 480)
    accepted = [stream.submit(i, image) for i in range(1, 61)]     # back to back (µs each): faster than x264
    stream.close()
    s = stream.stats
    assert s.submitted == 60 and s.dropped == accepted.count(False) > 0
    assert s.sent + s.dropped == 60 and stream.summary()["dropped"] == s.dropped
    # a replay's stream (block=True) waits for the encoder instead: every frame is sent
    stream = VideoStream(StreamConfig.parse(f"udp:127.0.0.1:{port}", queue_size=1), (640, 480), fps=30.0, block=True)
    assert all(stream.submit(i, image) for i in range(1, 61))
    stream.close()
    assert (stream.stats.sent, stream.stats.dropped) == (60, 0)


def test_video_stream_information_and_status_as_qgc_reads_them():
    """QGroundControl (src/VideoManager/VideoManager.cpp, VideoManager::_updateAutoStream): for
    VIDEO_STREAM_TYPE_RTPUDP with VIDEO_STREAM_ENCODING_H264, ``url = uri.contains("udp://") ? uri :
    "udp://0.0.0.0:%1".arg(uri)`` — a bare port number is where it listens; the MAVLink spec's
    RTPUDP: "URI gives the port number"."""
    info = VideoStreamInfo(port=5600, resolution=(640, 360), framerate=30.0, bitrate=2_000_000, hfov_deg=69.6)
    rep = CameraReporter(CameraIdentity(video_stream=True), video_stream=info)
    mav = mavlink.MAVLink(None)
    m = mav.decode(bytearray(rep.video_stream_information(info).pack(rep.mav)))
    assert (m.stream_id, m.count, m.type, m.encoding, m.flags) == (
        1, 1, mavlink.VIDEO_STREAM_TYPE_RTPUDP, mavlink.VIDEO_STREAM_ENCODING_H264, mavlink.VIDEO_STREAM_STATUS_FLAGS_RUNNING)
    assert (m.resolution_h, m.resolution_v, m.framerate, m.bitrate, m.hfov, m.rotation) == (640, 360, 30.0, 2_000_000, 70, 0)
    assert m.uri == "5600" and m.name == "dmtrack"
    s = mav.decode(bytearray(rep.video_stream_status(info).pack(rep.mav)))
    assert (s.stream_id, s.flags, s.resolution_h, s.resolution_v, s.framerate, s.bitrate, s.hfov) == (
        1, 1, 640, 360, 30.0, 2_000_000, 70)
    # answered through the schedule's REQUEST_MESSAGE ids; none without a stream
    ids = (mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION, mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_STATUS)
    assert [x.get_type() for x in rep.messages_for(ids)] == ["VIDEO_STREAM_INFORMATION", "VIDEO_STREAM_STATUS"]
    assert CameraReporter(CameraIdentity()).messages_for(ids) == []
    flags = mav.decode(bytearray(rep.camera_information().pack(rep.mav))).flags
    assert flags & mavlink.CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
    assert not CameraIdentity().flags & mavlink.CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
