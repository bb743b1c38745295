"""A real client: MAVSDK (PyPI ``mavsdk``, its C++ core in the wheel) as a ground station with its
default options lists the camera served by ``CommandHandler`` + ``CameraReporter`` on 127.0.0.1.

MAVSDK's defaults as a ground station (ComponentType.GROUND_STATION) are system id 245,
component 190; its Camera plugin discovers a camera by its HEARTBEAT and asks for
CAMERA_INFORMATION with MAV_CMD_REQUEST_MESSAGE. The camera is configured to allow control
commands from 255 only: discovery must not depend on the sender list. Skips without ``mavsdk``.
"""
from __future__ import annotations

import threading
import time

import pytest

from mav.camera_protocol import CameraIdentity, CameraReporter
from mav.commands import CommandConfig, CommandHandler
from mav.connection import MavLink
from net_helpers import free_port  # noqa: E402

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.camera import Camera  # noqa: E402


def test_mavsdk_camera_plugin_lists_the_camera_with_default_options():
    port = free_port()
    link = MavLink(f"udpin:127.0.0.1:{port}", source_system=1, source_component=100)
    handler = CommandHandler(CommandConfig(allowed_senders=((255, None),)))
    reporter = CameraReporter(CameraIdentity(vendor="dmtrack", model="dmtrack-companion"))
    stop = threading.Event()

    def serve():                                   # the companion's MAVLink side, on the wall clock
        last_hb = -1.0
        while not stop.is_set():
            now = time.monotonic()
            if now - last_hb >= 1.0:
                link.send(reporter.heartbeat())
                last_hb = now
            msg = link.recv(0.01)
            if msg is not None:
                for out in handler.handle(msg, now):
                    link.send(out)
            for m in reporter.messages_for([mid for mid in handler.schedule.due(now) if mid == 259]):
                link.send(m)

    server = threading.Thread(target=serve, daemon=True)
    server.start()
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    try:
        assert sdk.add_any_connection(f"udpout://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
        t0 = time.monotonic()
        deadline = t0 + 20.0
        cameras = []
        while not cameras and time.monotonic() < deadline:
            systems = sdk.get_systems()
            if systems:
                plugin = Camera(systems[0])
                while not cameras and time.monotonic() < deadline:
                    cameras = plugin.camera_list().cameras
                    time.sleep(0.1)
            time.sleep(0.1)
        assert len(cameras) == 1, handler.summary()
        print(f"MAVSDK Camera plugin listed the camera {time.monotonic() - t0:.1f} s after connecting")
        info = cameras[0]
        assert info.component_id == 100 and info.vendor_name == "dmtrack" and info.model_name == "dmtrack-companion"
        s = handler.summary()
        assert s["accepted"] >= 1 and s["denied"] == 0          # 245 was never refused
    finally:
        stop.set()
        server.join(timeout=2)
        sdk.destroy()
        link.close()
