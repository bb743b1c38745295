"""A selection made by a real MAVProxy, its commands typed on its stdin, routed to the live companion.

Topology, as on a vehicle whose autopilot routes between its links (ArduPilot does):

    MAVProxy --master=udpout:ROUTER ──► test router/autopilot ──► dmtrack-companion --mav udp:PORT
             (GCS 255/230)               (orbit_track/flight.tlog                (camera 1/100)
                                          replayed in real time)

The router forwards MAVProxy's packets to the companion and the companion's packets (and the
replayed autopilot telemetry) to MAVProxy. MAVProxy is told ``--target-system 1
--target-component 100`` so that its ``long`` commands address the camera, not the autopilot.

MAVProxy is not a project dependency (its wheel pulls opencv-python, vtk, matplotlib). The test
runs when ``import MAVProxy`` works, or when ``MAVPROXY_PYTHONPATH`` names a folder holding it,
e.g. ``pip install --no-deps --target /tmp/mavproxy_env mavproxy pyserial defusedxml pynmeagps``
and ``MAVPROXY_PYTHONPATH=/tmp/mavproxy_env``; otherwise it skips.
"""
from __future__ import annotations

import json
import math
import queue
import socket
import subprocess
import sys
import threading
import time

import pytest

from test_companion_live import (  # noqa: I001 - helpers of the sibling live test
    ACTIVE, IDLE, READY_S, REC, STARTUP_S, Autopilot, free_port, pick_track, read_tlog, start_companion, stop,
)
from net_helpers import mavproxy_env  # noqa: E402 - tests/, on sys.path through the root conftest

ENV = mavproxy_env()
pytestmark = pytest.mark.skipif(ENV is None, reason="MAVProxy not installed: set MAVPROXY_PYTHONPATH to a folder "
                                "holding it (see the module docstring) to run this test")


class Router(Autopilot):
    """The autopilot of test_companion_live plus a second socket for MAVProxy, forwarding both ways."""

    def __init__(self, records, companion):
        self.gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs_sock.bind(("127.0.0.1", 0))
        self.gcs_sock.setblocking(False)
        self.gcs_addr = None
        self.from_gcs = 0
        super().__init__(records, companion, forward_to=self._to_gcs)

    @property
    def gcs_port(self) -> int:
        return self.gcs_sock.getsockname()[1]

    def _to_gcs(self, data: bytes) -> None:
        if self.gcs_addr is not None:
            self.gcs_sock.sendto(data, self.gcs_addr)

    def send_raw(self, buf: bytes) -> None:          # autopilot telemetry: to both links
        super().send_raw(buf)
        self._to_gcs(buf)

    def poll(self, duration: float):
        end = time.monotonic() + duration
        new = []
        while True:
            new += super().poll(min(0.01, max(0.0, end - time.monotonic())))
            while True:
                try:
                    data, addr = self.gcs_sock.recvfrom(65536)
                except (BlockingIOError, ConnectionRefusedError):
                    break
                self.gcs_addr = addr
                self.from_gcs += 1
                Autopilot.send_raw(self, data)     # MAVProxy → companion only
            if time.monotonic() >= end:
                return new

    def close(self) -> None:
        super().close()
        self.gcs_sock.close()


def test_mavproxy_selects_and_stops_a_track(tmp_path):
    port = free_port()
    records = read_tlog(REC / "flight.tlog", skip=lambda m: m.get_srcSystem() == 255)  # MAVProxy is the GCS
    router = Router(records, ("127.0.0.1", port))
    mpx = subprocess.Popen(
        [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{router.gcs_port}", "--nowait",
         "--default-modules=cmdlong", "--target-system=1", "--target-component=100",
         f"--state-basedir={tmp_path}"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV, cwd=tmp_path,
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in mpx.stdout], daemon=True).start()
    seen: list[str] = []

    def mavproxy_said(text: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            router.poll(0.05)
            while not lines.empty():
                seen.append(lines.get())
            if any(text in x for x in seen):
                return True
        return False

    def type_in(line: str) -> float:
        mpx.stdin.write(line + "\n")
        mpx.stdin.flush()
        return time.monotonic()

    out = tmp_path / "out"
    comp = None
    try:
        end = time.monotonic() + 20.0
        while router.gcs_addr is None and time.monotonic() < end:   # MAVProxy up: its heartbeat reached us
            router.poll(0.1)
        assert router.gcs_addr is not None, "no packet from MAVProxy"
        comp = start_companion(port, out)
        router.start()
        assert mavproxy_said("Detected vehicle 1:100", STARTUP_S), "".join(seen) + stop(comp)
        target = None
        end = time.monotonic() + READY_S      # the companion's models load, then its video plays
        while target is None and time.monotonic() < end:
            router.poll(0.1)
            target = pick_track(router)
        assert target is not None, "no steady track in the companion's track list"
        t_sel = type_in(f"long CAMERA_TRACK_POINT {target.cx:.4f} {target.cy:.4f} 0.02 0")
        assert mavproxy_said("Got COMMAND_ACK: CAMERA_TRACK_POINT: ACCEPTED", 5.0), "".join(seen)
        router.poll(1.5)
        t_stop = type_in("long CAMERA_STOP_TRACKING 0")
        assert mavproxy_said("Got COMMAND_ACK: CAMERA_STOP_TRACKING: ACCEPTED", 5.0), "".join(seen)
        router.poll(1.0)

        acks = router.of_type("COMMAND_ACK")
        assert [(a.msg.command, a.msg.result, a.msg.target_system, a.msg.target_component) for a in acks] == [
            (2004, 0, 255, 230), (2010, 0, 255, 230)]                     # addressed to MAVProxy's ids
        status = router.of_type("CAMERA_TRACKING_IMAGE_STATUS")
        assert {r.msg.tracking_status for r in status if r.t < t_sel} == {IDLE}
        selected = [r.msg for r in status if acks[0].t + 0.2 < r.t < t_stop]
        assert len(selected) >= 10 and all(m.tracking_status & ACTIVE for m in selected)
        m = selected[0]
        assert math.hypot((m.rec_top_x + m.rec_bottom_x) / 2 - target.cx, (m.rec_top_y + m.rec_bottom_y) / 2 - target.cy) < 0.1
        after = [r.msg for r in status if r.t > acks[1].t + 0.2]
        assert len(after) >= 5 and {m.tracking_status for m in after} == {IDLE}
        assert router.from_gcs > 0
    finally:
        if comp is not None:
            comp.send_signal(2)   # SIGINT: the companion writes its summary
            try:
                comp.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
            stop(comp)
        try:
            mpx.stdin.write("exit\n")
            mpx.stdin.flush()
            mpx.wait(timeout=5)
        except (OSError, subprocess.TimeoutExpired):
            mpx.kill()
            mpx.wait(timeout=5)
        router.close()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["commands"]["accepted"] == 2 and summary["commands"]["denied"] == 0
