"""Shared pieces of the fault-injection tests (no tests here; imported by sitl_tests/test_fault_*.py,
test_soak.py and bench/bench_soak.py).

* :class:`FakeSource` — a VideoSource yielding one shared synthetic image per frame at given time
  stamps (no decoding: tens of thousands of frames per second), with per-frame overrides (wrong
  size / type, a stall, an exception) to inject video faults.
* :class:`FakeDetector` — detections from a function of the frame (or a MOT det table).
* :class:`SynthTlog` — a synthetic autopilot tlog: a vehicle hovering over its home, camera looking
  straight down, HEARTBEAT armed GUIDED, SYSTEM_TIME, ATTITUDE, positions, the ground station's
  commands; windows without ATTITUDE, a reboot, other systems, packet damage, signing.
* :func:`run_app` — one replay through :class:`companion.app.Companion`; returns the summary and
  every message read back from companion.tlog.
"""
from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from companion.app import AppConfig, Companion  # noqa: E402
from companion.detectors.base import Detector  # noqa: E402
from companion.sources.base import Frame, VideoSource  # noqa: E402
from dmtrack.geometry.camera import load_camera_yaml  # noqa: E402
from dmtrack.types import Detections  # noqa: E402

VEHICLE, GCS, CAMERA = (1, 1), (255, 190), (1, 100)
W, H = 320, 180
FPS = 30.0
T0 = 1767225600.0                       # 2026-01-01, like the generator's recordings
HOME = (47.397742, 8.545594, 488.0)
ALT_AGL = 40.0
ARMED_GUIDED = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
                | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED, 4)
TRACK_POINT, STOP, SELECT_ID = 2004, 2010, 31010
IDLE, ACTIVE, COASTING = 0, 1, 8

CAMERA_YAML = f"""width: {W}
height: {H}
fx: 250.0
fy: 250.0
cx: {W / 2}
cy: {H / 2}
mount: {{roll: 0.0, pitch: -90.0, yaw: 0.0}}
latency_s: 0.0
"""


def write_camera(folder: Path) -> Path:
    p = Path(folder) / "camera.yaml"
    p.write_text(CAMERA_YAML)
    return p


# -- video -----------------------------------------------------------------------------------------
class FakeSource(VideoSource):
    """Frames 1..n at ``times`` (UNIX s); ``image`` shared by every frame unless ``override[index]``
    gives another one (an ndarray), raises (an exception instance) or stalls (a float: seconds of
    sleep before the frame)."""

    def __init__(self, times, width: int = W, height: int = H, override: dict | None = None,
                 fps: float = FPS) -> None:
        super().__init__()
        self.times = np.asarray(times, float)
        self._w, self._h, self._fps = width, height, fps
        self.image = np.zeros((height, width, 3), np.uint8)
        self.override = override or {}
        self._i = 0
        self.closed = False

    def read(self):
        import time as _time

        if self.closed or self._i >= len(self.times):
            return None
        self._i += 1
        img = self.image
        o = self.override.get(self._i)
        if isinstance(o, BaseException):
            raise o
        if isinstance(o, float):
            _time.sleep(o)
        elif o is not None:
            img = o
        self.stats.frames += 1
        return Frame(self._i, float(self.times[self._i - 1]), img)

    def close(self) -> None:
        self.closed = True

    width = property(lambda self: self._w)
    height = property(lambda self: self._h)
    fps = property(lambda self: self._fps)


def frame_times(seconds: float, start: float = T0, fps: float = FPS) -> np.ndarray:
    return start + np.arange(int(round(seconds * fps))) / fps


class FakeDetector(Detector):
    """``fn(frame) -> (M, 6) array`` of x1, y1, x2, y2, score, cls (or Detections)."""

    name = "fake"

    def __init__(self, fn) -> None:
        self.fn = fn
        self.errors = 0

    def detect(self, frame, camera_motion=None):
        out = self.fn(frame)
        return out if isinstance(out, Detections) else Detections.from_array(np.asarray(out, float).reshape(-1, 6))


def one_target(frame) -> np.ndarray:
    """A 24×24 box near the image centre drifting slowly, and a static one: what an operator picks."""
    cx = W / 2 + 3 * math.sin(frame.index / 90.0)
    return np.array([[cx - 12, H / 2 - 12, cx + 12, H / 2 + 12, 0.9, 0],
                     [40, 40, 64, 70, 0.8, 0]])


# -- telemetry -------------------------------------------------------------------------------------
@dataclass
class SynthTlog:
    """A hovering vehicle's tlog from ``start`` for ``seconds`` (UNIX times; see the module doc).

    attitude_gaps   [(t0, t1)] windows (s from start) without ATTITUDE
    silent          [(t0, t1)] windows without any autopilot message at all
    reboot_at       s from start: time_boot_ms restarts from a few ms (and SYSTEM_TIME with it)
    base_mode, custom_mode   HEARTBEAT fields (armed GUIDED by default)
    """

    seconds: float
    start: float = T0
    attitude_hz: float = 20.0
    position_hz: float = 5.0
    attitude_gaps: list = field(default_factory=list)
    silent: list = field(default_factory=list)
    reboot_at: float | None = None
    base_mode: int = ARMED_GUIDED[0]
    custom_mode: int = ARMED_GUIDED[1]
    boot_age_s: float = 120.0

    def __post_init__(self) -> None:
        self.records: list[tuple[float, bytes]] = []
        self._enc: dict = {}
        self._vehicle()

    def enc(self, ids: tuple[int, int]):
        if ids not in self._enc:
            self._enc[ids] = mavlink.MAVLink(None, srcSystem=ids[0], srcComponent=ids[1])
        return self._enc[ids]

    def add(self, t_rel: float, msg, ids: tuple[int, int] = VEHICLE) -> None:
        self.records.append((self.start + t_rel, bytes(msg.pack(self.enc(ids)))))

    def _boot_ms(self, t: float) -> int:
        if self.reboot_at is not None and t >= self.reboot_at:
            return int(round((t - self.reboot_at) * 1000)) + 5
        return int(round((t + self.boot_age_s) * 1000))

    def _in(self, windows, t: float) -> bool:
        return any(a <= t < b for a, b in windows)

    def _vehicle(self) -> None:
        e = self.enc(VEHICLE)
        lead = 2.0        # telemetry starts before the first frame, as in the recordings
        t = -lead
        n = 0
        step = 1.0 / self.attitude_hz
        pos_every = max(1, int(round(self.attitude_hz / self.position_hz)))
        lat, lon, alt = HOME
        while t <= self.seconds + 0.5:
            if not self._in(self.silent, t):
                ms = self._boot_ms(t)
                if n % int(self.attitude_hz) == 0:
                    self.add(t, e.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                   self.base_mode, self.custom_mode, mavlink.MAV_STATE_ACTIVE, 3))
                    self.add(t, e.system_time_encode(int(round((self.start + t) * 1e6)), ms))
                    self.add(t + 0.3, mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                                                         0, 0, mavlink.MAV_STATE_ACTIVE, 3), GCS)
                if not self._in(self.attitude_gaps, t):
                    self.add(t, e.attitude_encode(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
                if n % pos_every == 0:
                    self.add(t, e.local_position_ned_encode(ms, 0.0, 0.0, -ALT_AGL, 0.0, 0.0, 0.0))
                    self.add(t, e.global_position_int_encode(ms, int(lat * 1e7), int(lon * 1e7),
                                                             int((alt + ALT_AGL) * 1000), int(ALT_AGL * 1000), 0, 0, 0, 0))
            n += 1
            t = -lead + n * step

    # -- the ground station and others ------------------------------------------------------------
    def command(self, t_rel: float, cmd: int, *params: float, src=GCS, target=CAMERA) -> None:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.add(t_rel, self.enc(src).command_long_encode(target[0], target[1], cmd, 0, *p), src)

    def packets(self) -> list[tuple[float, bytes]]:
        return sorted(self.records, key=lambda r: r[0])

    def write(self, path: Path, records=None) -> Path:
        write_tlog(path, self.packets() if records is None else records)
        return Path(path)


def write_tlog(path: Path, records) -> None:
    with open(path, "wb") as f:
        for t, buf in records:
            f.write(struct.pack(">Q", int(round(t * 1e6))) + bytes(buf))


def read_tlog_records(path: Path) -> list[tuple[float, bytes]]:
    """(record time, raw packet) for every record of a tlog, BAD_DATA left out."""
    conn = mavutil.mavlink_connection(str(path))
    out = []
    try:
        while (m := conn.recv_match()) is not None:
            if m.get_type() != "BAD_DATA":
                out.append((m._timestamp, bytes(m.get_msgbuf())))
    finally:
        conn.close()
    return out


def read_sent(path: Path) -> list:
    """Every message of a companion.tlog (parsed to the end: a torn record would show as BAD_DATA)."""
    conn = mavutil.mavlink_connection(str(path))
    msgs = []
    try:
        while (m := conn.recv_match()) is not None:
            msgs.append(m)
    finally:
        conn.close()
    return msgs


# -- one run -----------------------------------------------------------------------------------------
@dataclass
class Run:
    summary: dict
    sent: list
    out: Path

    def of(self, mtype: str) -> list:
        return [m for m in self.sent if m.get_type() == mtype]

    def acks(self) -> list[tuple[int, int]]:
        return [(m.command, m.result) for m in self.of("COMMAND_ACK")]

    def status_at(self, t_rel: float, start: float = T0) -> int | None:
        """tracking_status of the last CAMERA_TRACKING_IMAGE_STATUS sent at or before start + t_rel."""
        last = None
        for m in self.of("CAMERA_TRACKING_IMAGE_STATUS"):
            if m._timestamp <= start + t_rel + 1e-6:
                last = m.tracking_status
        return last


def run_app(out: Path, source: VideoSource, detector: Detector, tlog: Path | None, link=None, **overrides) -> Run:
    """Replay (``tlog`` given) or a link-less run of the app over a fake source; returns a Run."""
    from mav.connection import MavLink

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cam = write_camera(out.parent if out.parent.exists() else out)
    cfg = AppConfig(video="fake", mav=str(tlog) if tlog else overrides.pop("mav", None), camera=str(cam),
                    out=str(out), annotate=overrides.pop("annotate", False), cmc=overrides.pop("cmc", "telemetry"),
                    **overrides)
    camera = load_camera_yaml(cam)
    if link is None and tlog is not None:
        link = MavLink(str(tlog), cfg.sysid, cfg.compid)
    try:
        summary = Companion(cfg, camera, source, detector, link).run()
    finally:
        if link is not None:
            link.close()
        source.close()
    return Run(summary, read_sent(out / "companion.tlog"), out)
