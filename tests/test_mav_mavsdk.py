"""A real client: MAVSDK (PyPI ``mavsdk``, its C++ core in the wheel) as a ground station with its
default options, against ``CommandHandler`` + ``CameraReporter`` on 127.0.0.1.

MAVSDK's defaults as a ground station (ComponentType.GROUND_STATION) are system id 245,
component 190; its Camera plugin discovers a camera by its HEARTBEAT and asks for
CAMERA_INFORMATION with MAV_CMD_REQUEST_MESSAGE. The camera is configured to allow control
commands from 255 only: discovery must not depend on the sender list. Skips without ``mavsdk``.
"""
from __future__ import annotations

import threading
import time

import pytest

from mav._pymavlink import mavlink
from mav.camera_protocol import VIDEO_STREAM_MSG_IDS, CameraIdentity, CameraReporter, VideoStreamInfo
from mav.commands import CommandConfig, CommandHandler
from mav.connection import MavLink
from net_helpers import free_port  # noqa: E402

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.camera import Camera, CameraError  # noqa: E402

SERVED = (mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION,) + VIDEO_STREAM_MSG_IDS


class Companion:
    """The companion's MAVLink side on the wall clock, in a thread: 1 Hz HEARTBEAT, commands
    answered, requested messages sent; ``sent`` keeps every message it sent."""

    def __init__(self, handler: CommandHandler, reporter: CameraReporter) -> None:
        self.port = free_port()
        self.link = MavLink(f"udpin:127.0.0.1:{self.port}", source_system=1, source_component=100)
        self.handler, self.reporter = handler, reporter
        self.sent: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def _send(self, msg) -> None:
        self.link.send(msg)
        self.sent.append(msg)

    def _serve(self) -> None:
        last_hb = -1.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last_hb >= 1.0:
                self._send(self.reporter.heartbeat())
                last_hb = now
            msg = self.link.recv(0.01)
            if msg is not None:
                for out in self.handler.handle(msg, now):
                    self._send(out)
            for m in self.reporter.messages_for([mid for mid in self.handler.schedule.due(now) if mid in SERVED]):
                self._send(m)

    def __enter__(self) -> "Companion":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.link.close()


def wait_for(get, timeout: float):
    """get() until it returns something truthy (None after timeout)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = get()
        if got:
            return got
        time.sleep(0.1)
    return None


def gcs(port: int):
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    assert sdk.add_any_connection(f"udpout://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
    return sdk


def test_mavsdk_camera_plugin_lists_the_camera_with_default_options():
    handler = CommandHandler(CommandConfig(allowed_senders=((255, None),)))
    reporter = CameraReporter(CameraIdentity(vendor="dmtrack", model="dmtrack-companion"))
    with Companion(handler, reporter) as comp:
        sdk = gcs(comp.port)
        try:
            t0 = time.monotonic()
            systems = wait_for(sdk.get_systems, 20.0)
            assert systems, "MAVSDK never saw the camera's system"
            plugin = Camera(systems[0])
            cameras = wait_for(lambda: plugin.camera_list().cameras, 20.0)
            assert cameras and len(cameras) == 1, handler.summary()
            print(f"MAVSDK Camera plugin listed the camera {time.monotonic() - t0:.1f} s after connecting")
            info = cameras[0]
            assert info.component_id == 100 and info.vendor_name == "dmtrack" and info.model_name == "dmtrack-companion"
            s = handler.summary()
            assert s["accepted"] >= 1 and s["denied"] == 0          # 245 was never refused
        finally:
            sdk.destroy()


def test_mavsdk_video_stream_info_matches_the_stream(tmp_path):
    """With ``--stream udp:127.0.0.1:PORT --stream-width 320`` on a 640 × 480 camera at 25 fps
    (the VideoStreamInfo built as companion/app.py ``_stream_settings`` builds it), MAVSDK's Camera
    plugin reports the stream as the real stream is: URI = the port number (MAVLink spec,
    VIDEO_STREAM_TYPE_RTPUDP: "URI gives the port number"), the size of the decoded H.264
    pictures, the frame rate and the bit rate.

    MAVSDK (mavlink/MAVSDK, src/mavsdk/plugins/camera/camera_impl.cpp, ``CameraImpl::
    process_video_information``) decodes VIDEO_STREAM_INFORMATION into VideoStreamSettings field by
    field::

        camera.video_stream_info.status = (received_video_info.flags & VIDEO_STREAM_STATUS_FLAGS_RUNNING ?
                 Camera::VideoStreamInfo::VideoStreamStatus::InProgress : ...NotRunning);
        video_stream_info.frame_rate_hz = received_video_info.framerate;
        video_stream_info.horizontal_resolution_pix = received_video_info.resolution_h;
        video_stream_info.vertical_resolution_pix = received_video_info.resolution_v;
        video_stream_info.bit_rate_b_s = received_video_info.bitrate;
        video_stream_info.horizontal_fov_deg = static_cast<float>(received_video_info.hfov);
        video_stream_info.uri = received_video_info.uri;
        camera.video_stream_info.stream_id = received_video_info.stream_id;

    and asks for it every 20 s, the first time 20 s after it starts (``CameraImpl::init``:
    ``add_call_every([this]() { request_slower(); }, 20.0)``; ``CameraImpl::request_slower``:
    ``mavlink_request_message().request(MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION,
    fixup_component_target(camera.component_id), nullptr)`` for each camera) — so the companion
    sends it along with CAMERA_INFORMATION (mav.commands), which MAVSDK asks for at discovery. It keeps no
    ``encoding`` or ``type`` field, so those are checked on the message the companion sent: type
    VIDEO_STREAM_TYPE_RTPUDP, encoding VIDEO_STREAM_ENCODING_H264, as the decoder found the stream.
    """
    av = pytest.importorskip("av")
    if "libx264" not in av.codecs_available or "rtp" not in av.formats_available:
        pytest.skip("PyAV's FFmpeg has no libx264 encoder or rtp muxer")
    import numpy as np

    from companion.outputs.stream import StreamConfig, VideoStream, stream_size
    from rtp_receiver import RtpReceiver

    cam_size, fps, vport = (640, 480), 25.0, free_port()
    sc = StreamConfig.parse(f"udp:127.0.0.1:{vport}", width=320)
    info = VideoStreamInfo(port=sc.port, resolution=stream_size(cam_size, sc.width), framerate=fps,
                           bitrate=sc.bitrate, hfov_deg=62.0)
    rx = RtpReceiver(vport, tmp_path).start()
    stream = VideoStream(sc, cam_size, fps=fps, block=True)

    def play():                                    # the stream runs while MAVSDK discovers the camera
        x = np.arange(cam_size[0])[None, :, None]
        for i in range(1, 26):
            stream.submit(i, np.broadcast_to(((x + 4 * i) % 200 + 20).astype(np.uint8), (cam_size[1], cam_size[0], 3)).copy())
            time.sleep(1.0 / fps)
        stream.close()

    player = threading.Thread(target=play, daemon=True)
    player.start()
    handler = CommandHandler(CommandConfig(allowed_senders=((255, None),),
                                           requestable=CommandConfig().requestable + VIDEO_STREAM_MSG_IDS))
    reporter = CameraReporter(CameraIdentity(vendor="dmtrack", model="dmtrack-companion", video_stream=True),
                              video_stream=info)
    with Companion(handler, reporter) as comp:
        sdk = gcs(comp.port)
        t0 = time.monotonic()
        try:
            systems = wait_for(sdk.get_systems, 20.0)
            assert systems, "MAVSDK never saw the camera's system"
            plugin = Camera(systems[0])
            updates = []
            plugin.subscribe_video_stream_info(lambda u, _: updates.append(u))
            assert wait_for(lambda: plugin.camera_list().cameras, 20.0), handler.summary()

            def stream_info():
                try:
                    return plugin.get_video_stream_info(100)
                except CameraError:
                    return None

            got = wait_for(lambda: (stream_info() if updates else None), 20.0)
            time_to_info = time.monotonic() - t0
            print(f"MAVSDK reported the video stream {time_to_info:.1f} s after connecting")
            assert got is not None, (handler.summary(), [m.get_type() for m in comp.sent][-10:])
        finally:
            sdk.destroy()
    player.join(timeout=20)
    pics = rx.stop()
    assert rx.error is None and pics, "the stream itself was not received"
    s = got.settings
    assert s.uri == str(vport)                                        # RTPUDP: the port number
    assert (s.horizontal_resolution_pix, s.vertical_resolution_pix) == (pics[0].width, pics[0].height) == (320, 240)
    assert s.frame_rate_hz == pytest.approx(fps) and s.bit_rate_b_s == sc.bitrate
    assert s.horizontal_fov_deg == pytest.approx(62.0) and s.rotation_deg == 0
    assert got.stream_id == 1 and got.status == got.VideoStreamStatus.IN_PROGRESS
    vsi = [m for m in comp.sent if m.get_type() == "VIDEO_STREAM_INFORMATION"][-1]
    assert rx.codec == "h264" and vsi.encoding == mavlink.VIDEO_STREAM_ENCODING_H264
    assert vsi.type == mavlink.VIDEO_STREAM_TYPE_RTPUDP and (vsi.stream_id, vsi.count) == (1, 1)
    # MAVSDK asked for CAMERA_INFORMATION (accepted) and got VIDEO_STREAM_INFORMATION with it, within
    # seconds: it asks for 269 itself only every 20 s (CameraImpl::request_slower). Its requests for
    # CAMERA_SETTINGS / STORAGE_INFORMATION / CAMERA_CAPTURE_STATUS, which this camera does not
    # serve, are answered DENIED (MESSAGE_NOT_SUPPORTED)
    assert handler.summary()["accepted"] >= 1 and time_to_info < 15.0
