"""A real client: MAVProxy's ``long`` command (typed on its stdin) reaches the handler over UDP
and MAVProxy prints the COMMAND_ACK result.

MAVProxy is not a project dependency (its wheel pulls opencv-python, vtk, matplotlib). The test
runs when ``import MAVProxy`` works, or when ``MAVPROXY_PYTHONPATH`` names a folder holding it,
e.g. ``pip install --no-deps --target /tmp/mavproxy_env mavproxy pyserial defusedxml pynmeagps``
and ``MAVPROXY_PYTHONPATH=/tmp/mavproxy_env``; otherwise it skips.
"""
from __future__ import annotations

import queue
import subprocess
import sys
import threading
import time

import pytest

from mav.camera_protocol import CameraReporter
from mav.commands import CommandHandler, Resolution
from mav.connection import MavLink
from net_helpers import free_port, mavproxy_env  # noqa: E402


ENV = mavproxy_env()
pytestmark = pytest.mark.skipif(ENV is None, reason="MAVProxy not installed (see the module docstring to run this test)")


def test_mavproxy_long_commands_get_acks(tmp_path):
    port = free_port()
    link = MavLink(f"udpin:127.0.0.1:{port}", source_system=1, source_component=100)
    handler = CommandHandler(resolver=lambda ev: Resolution.SELECTED)
    reporter = CameraReporter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{port}", "--nowait",
         "--default-modules=cmdlong", f"--state-basedir={tmp_path}"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV, cwd=tmp_path,
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in proc.stdout], daemon=True).start()
    seen: list[str] = []
    try:
        sent, last_hb = False, 0.0
        deadline = time.monotonic() + 30.0          # MAVProxy starts slowly on a loaded machine
        while time.monotonic() < deadline and sum("Got COMMAND_ACK" in x for x in seen) < 2:
            now = time.monotonic()
            if now - last_hb > 0.5:                         # MAVProxy detects us by our heartbeat
                link.send(reporter.heartbeat())
                last_hb = now
            msg = link.recv(0.02)
            if msg is not None:
                for out in handler.handle(msg, now):
                    link.send(out)
            while not lines.empty():
                seen.append(lines.get())
            if not sent and any("Detected vehicle 1:100" in x for x in seen):
                proc.stdin.write("long CAMERA_TRACK_POINT 0.5 0.5 0.05 0\nlong CAMERA_TRACK_RECTANGLE 0.1 0.1 2.0 0.2\n")
                proc.stdin.flush()
                sent = True
        text = "".join(seen)
        assert "Got COMMAND_ACK: CAMERA_TRACK_POINT: ACCEPTED" in text, text
        assert "Got COMMAND_ACK: CAMERA_TRACK_RECTANGLE: DENIED" in text, text   # 2.0 is out of range
        s = handler.summary()
        assert (s["accepted"], s["denied"]) == (1, 1)
    finally:
        try:
            proc.stdin.write("exit\n")
            proc.stdin.flush()
            proc.wait(timeout=5)
        except (OSError, subprocess.TimeoutExpired):
            proc.kill()
            proc.wait()
        link.close()
