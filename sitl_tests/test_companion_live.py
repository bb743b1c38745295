"""The companion live on UDP, against an autopilot replayed in real time from a recording.

The test process plays the autopilot: it re-sends the raw bytes of every packet of
``orbit_track/flight.tlog`` (``msg.get_msgbuf()``) at its recorded time offset from one UDP socket
on 127.0.0.1, and it is also the ground station (sysid 255, compid 190) on the same socket, as
an autopilot that routes the GCS link would be: the tlog's own COMMAND_LONGs are left out and the
test sends its own TRACK_POINT (at the centre of a track the companion reports in its DMT_TRK track
list) and STOP. The companion runs as ``dmtrack-companion --mav udp:127.0.0.1:PORT`` in a
subprocess, live: the wall clock, the video file paced like a camera.

Everything waits with a deadline; the recording is 8 s of video.
"""
from __future__ import annotations

import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from mav.camera_protocol import decode_track_list  # noqa: E402
from net_helpers import free_port  # noqa: E402 - tests/, on sys.path through the root conftest

REC = Path(__file__).parent / "recordings" / "orbit_track"
ACTIVE, COASTING, IDLE = 1, 8, 0
GCS = (255, 190)
CAMERA = (1, 100)
STARTUP_S = 20.0            # interpreter + imports to the first camera HEARTBEAT on a loaded 2-core machine
READY_S = 60.0              # ... to the first processed frame (the tracker's models load meanwhile)
FIRST_FRAME_IN_TLOG_S = 2.0  # the recordings' tlogs start 2 s before their first frame


def read_tlog(path: Path, skip=lambda m: False) -> list[tuple[float, bytes]]:
    """[(offset s from the first record, raw packet bytes)] of a tlog, in record order."""
    conn = mavutil.mavlink_connection(str(path))
    out, t0 = [], None
    try:
        while (m := conn.recv_match()) is not None:
            if m.get_type() == "BAD_DATA" or skip(m):
                continue
            t0 = m._timestamp if t0 is None else t0
            out.append((m._timestamp - t0, bytes(m.get_msgbuf())))
    finally:
        conn.close()
    return out


@dataclass
class Received:
    t: float           # time.monotonic() at reception
    msg: object


class Autopilot:
    """A UDP peer of the companion: replays recorded packets in real time (``start()`` then
    ``poll()``), sends ground-station commands as 255/190 and collects what the companion sends.

    ``peer``: where packets go (the companion's port); ``forward_to``: optional callable given
    every raw datagram received (a router, for the MAVProxy test).
    """

    def __init__(self, records: list[tuple[float, bytes]], peer: tuple[str, int], forward_to=None) -> None:
        self.records = records
        self.peer = peer
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.gcs = mavlink.MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1])
        self.forward_to = forward_to
        self.edit = None          # optional callable(raw packet) -> raw packet, applied to the records sent
        self.received: list[Received] = []
        self._t0: float | None = None
        self._next = 0

    def start(self, offset_s: float = 0.0) -> None:
        """Replay from ``offset_s`` into the recording (earlier records go out at once)."""
        self._t0 = time.monotonic() - offset_s

    def wait_ready(self, timeout: float) -> bool:
        """Before the replay: GCS heartbeats every 0.5 s (a UDP peer learns where to send from what
        it receives) until the companion's first track list, i.e. its first processed frame. The
        companion serves MAVLink while its models load and plays a video file from when it is ready."""
        end = time.monotonic() + timeout
        next_hb = 0.0
        while time.monotonic() < end:
            if time.monotonic() >= next_hb:
                next_hb = time.monotonic() + 0.5
                self.send_raw(self.gcs.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                                        0, 0, 0).pack(self.gcs))
            self.poll(0.1)
            # frame ≥ 1 (frame 0: loading), and a heartbeat: with the Kalman default the models load in
            # well under a second, so frames may flow before the companion has heard from us to reply
            if self.of_type("HEARTBEAT") and any(r.msg.array_id > 0 for r in self.of_type("DEBUG_FLOAT_ARRAY")):
                return True
        return False

    @property
    def elapsed(self) -> float:
        return time.monotonic() - self._t0

    @property
    def done(self) -> bool:
        return self._next >= len(self.records)

    def send_raw(self, buf: bytes) -> None:
        try:
            self.sock.sendto(buf, self.peer)
        except OSError:  # the companion's port not open yet (ICMP unreachable): UDP, lost
            pass

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send_raw(self.gcs.command_long_encode(*CAMERA, cmd, 0, *p).pack(self.gcs))

    def poll(self, duration: float) -> list[Received]:
        """Send the records due and receive for `duration` seconds; returns what came in."""
        end = time.monotonic() + duration
        new: list[Received] = []
        while True:
            now = time.monotonic()
            if self._t0 is not None:
                while self._next < len(self.records) and self.records[self._next][0] <= now - self._t0:
                    buf = self.records[self._next][1]
                    self.send_raw(buf if self.edit is None else self.edit(buf))
                    self._next += 1
            wait = end - now
            if self._t0 is not None and self._next < len(self.records):
                wait = min(wait, self.records[self._next][0] - (now - self._t0))
            if wait <= 0 and now >= end:
                break
            r, _, _ = select.select([self.sock], [], [], max(0.0, min(wait, 0.02)))
            if not r:
                continue
            while True:
                try:
                    data, _ = self.sock.recvfrom(65536)
                except (BlockingIOError, ConnectionRefusedError):
                    break
                if self.forward_to is not None:
                    self.forward_to(data)
                for m in self.parser.parse_buffer(data) or []:
                    new.append(Received(time.monotonic(), m))
        self.received.extend(new)
        return new

    def wait_for(self, pred, timeout: float):
        """Poll until `pred(Received)` holds for a newly received message; returns it or None."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for r in self.poll(0.02):
                if pred(r):
                    return r
        return None

    def of_type(self, mtype: str, since: float = -math.inf) -> list[Received]:
        return [r for r in self.received if r.msg.get_type() == mtype and r.t >= since
                and (r.msg.get_srcSystem(), r.msg.get_srcComponent()) == CAMERA]

    def silence(self) -> None:
        """Send no more records (the autopilot out of radio range); commands still go out."""
        self._next = len(self.records)

    def close(self) -> None:
        self.sock.close()


def companion_cmd(port: int, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "companion.app_cli", "--mav", f"udp:127.0.0.1:{port}",
            "--video", str(REC / "video.mp4"), "--frame-times", str(REC / "frames.csv"),
            "--camera", str(REC / "camera.yaml"), "--detector", f"dets:{REC / 'det.txt'}",
            "--latency", "0.03", "--no-annotate", "--out", str(out), *extra]


def start_companion(port: int, out: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen(companion_cmd(port, out, *extra), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env, cwd=Path(__file__).resolve().parents[1])


def stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.kill()
    try:
        out, _ = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        out = ""
    return out or ""


def is_type(mtype: str):
    return lambda r: r.msg.get_type() == mtype and (r.msg.get_srcSystem(), r.msg.get_srcComponent()) == CAMERA


def without_gcs_commands(m) -> bool:
    return m.get_type() == "COMMAND_LONG"


def pick_track(ap: Autopilot, frames_seen: int = 5, avoid=None):
    """A track matched (ACTIVE) in each of the last `frames_seen` track lists, well inside the image
    (and not the track id ``avoid``)."""
    lists = decode_track_list([r.msg for r in ap.of_type("DEBUG_FLOAT_ARRAY")])
    recent = [lists[k] for k in sorted(lists)][-frames_seen:]
    if len(recent) < frames_seen:
        return None
    ids = set.intersection(*({t.track_id for t in tl if t.flags & ACTIVE and not t.flags & COASTING} for tl in recent))
    for t in recent[-1]:
        if t.track_id in ids and t.track_id != avoid and 0.15 < t.cx < 0.85 and 0.15 < t.cy < 0.85:
            return t
    return None


@pytest.fixture(scope="module")
def live_session(tmp_path_factory):
    """One live run: select a reported track, keep it ~2 s, STOP, let the video end."""
    out = tmp_path_factory.mktemp("live")
    port = free_port()
    records = read_tlog(REC / "flight.tlog", skip=without_gcs_commands)
    ap = Autopilot(records, ("127.0.0.1", port))
    launched = time.monotonic()
    proc = start_companion(port, out)
    log = ""
    events: dict = {}
    try:
        assert ap.wait_ready(READY_S), "the companion never processed a frame"
        events["ready"] = time.monotonic()
        hbs = ap.of_type("HEARTBEAT")
        assert hbs and hbs[0].t - launched < STARTUP_S, "no HEARTBEAT while the companion started"
        ap.start(FIRST_FRAME_IN_TLOG_S)   # telemetry and video start together
        deadline = time.monotonic() + 8.0
        target = None
        while target is None and time.monotonic() < deadline:
            ap.poll(0.1)
            target = pick_track(ap)
        assert target is not None, "the companion's track list never showed a steady track"
        events["select"] = time.monotonic()
        events["target"] = target
        ap.command(mavlink.MAV_CMD_CAMERA_TRACK_POINT, target.cx, target.cy, 0.02, 0)
        events["select_ack"] = ap.wait_for(is_type("COMMAND_ACK"), 2.0)
        ap.poll(2.0)
        events["stop"] = time.monotonic()
        ap.command(mavlink.MAV_CMD_CAMERA_STOP_TRACKING, 0)
        events["stop_ack"] = ap.wait_for(is_type("COMMAND_ACK"), 2.0)
        end = time.monotonic() + 20.0          # the video (8 s) ends: the companion exits by itself
        while proc.poll() is None and time.monotonic() < end:
            ap.poll(0.1)
        events["exited_by_itself"] = proc.poll() is not None
        events["rc"] = proc.poll()
    finally:
        log = stop(proc)
        ap.close()
    return out, ap, events, log


def test_heartbeat_at_1hz_as_a_camera(live_session):
    """1 Hz once frames flow; while the models load (torch may hold the interpreter for seconds)
    never a gap long enough for QGroundControl to drop the camera (src/Camera/QGCCameraManager.cc,
    QGCCameraManager::_cameraTimeout: a camera silent for more than 5 s is removed)."""
    _, ap, events, log = live_session
    hbs = ap.of_type("HEARTBEAT")
    assert len(hbs) >= 4, log
    for r in hbs:
        assert r.msg.type == mavlink.MAV_TYPE_CAMERA and r.msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    loading = [b.t - a.t for a, b in zip(hbs, hbs[1:]) if b.t <= events["ready"]]
    assert max(loading, default=0.0) < 5.0, loading
    running = [r for r in hbs if r.t > events["ready"]]
    gaps = sorted(b.t - a.t for a, b in zip(running, running[1:]))
    median = gaps[len(gaps) // 2]
    assert 0.8 <= median <= 1.2, gaps
    assert max(gaps) <= 2.0, gaps


def test_commands_are_acknowledged(live_session):
    _, _, events, log = live_session
    ack = events["select_ack"]
    assert ack is not None, log
    m = ack.msg
    assert (m.command, m.result, m.target_system, m.target_component) == (2004, 0, *GCS), m
    assert ack.t - events["select"] < 0.5           # answered within a few frames
    m = events["stop_ack"].msg
    assert (m.command, m.result, m.target_system, m.target_component) == (2010, 0, *GCS), m


def test_status_stream_active_after_selection_idle_after_stop(live_session):
    _, ap, events, log = live_session
    status = ap.of_type("CAMERA_TRACKING_IMAGE_STATUS", since=events["ready"])   # frames flowing
    assert status, log
    t_first, t_last = status[0].t, status[-1].t
    rate = (len(status) - 1) / (t_last - t_first)
    assert rate >= 9.5, f"CAMERA_TRACKING_IMAGE_STATUS at {rate:.1f} Hz"
    # no window of a second without at least 9 of them
    times = [r.t for r in status]
    j = 0
    for i, t in enumerate(times):
        while times[j] < t - 1.0:
            j += 1
        if t - t_first >= 1.0:
            assert i - j + 1 >= 9, f"only {i - j + 1} status messages in the second before {t - t_first:.2f} s"
    before = [r.msg.tracking_status for r in status if r.t < events["select"]]
    assert before and set(before) == {IDLE}
    selected = [r.msg for r in status if events["select_ack"].t + 0.2 < r.t < events["stop"]]
    assert len(selected) >= 15
    assert all(m.tracking_status & ACTIVE and m.tracking_mode == 2 for m in selected)
    tgt = events["target"]
    first = selected[0]
    cx, cy = (first.rec_top_x + first.rec_bottom_x) / 2, (first.rec_top_y + first.rec_bottom_y) / 2
    assert math.hypot(cx - tgt.cx, cy - tgt.cy) < 0.1   # the reported rectangle is the selected track
    after = [r.msg for r in status if r.t > events["stop_ack"].t + 0.2]
    assert len(after) >= 5 and all(m.tracking_status == IDLE and math.isnan(m.rec_top_x) for m in after)


def test_summary_written_when_the_video_ends(live_session):
    out, _, events, log = live_session
    assert events["exited_by_itself"] and events["rc"] == 0, log
    # a file on a live link is a camera: stamped on this computer's clock, frames.csv not used
    assert log.count(f"--frame-times {REC / 'frames.csv'} ignored") == 1, log
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "live"
    assert summary["frames"] + summary["dropped_frames"] >= 200, summary
    assert summary["commands"]["accepted"] == 2
    assert summary["messages_received"] > 100     # the replayed telemetry reached the companion
    assert summary["telemetry"], summary


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_summary_written_on_signal(tmp_path, sig):
    port = free_port()
    ap = Autopilot(read_tlog(REC / "flight.tlog", skip=without_gcs_commands), ("127.0.0.1", port))
    out = tmp_path / "out"
    proc = start_companion(port, out)
    try:
        assert ap.wait_ready(READY_S), stop(proc)
        ap.start(FIRST_FRAME_IN_TLOG_S)
        ap.poll(1.0)
        proc.send_signal(sig)
        end = time.monotonic() + 10.0
        while proc.poll() is None and time.monotonic() < end:
            ap.poll(0.05)
        rc = proc.poll()
        assert rc is not None, f"still running 10 s after {sig.name}"
        log = stop(proc)
        assert (out / "summary.json").exists(), f"no summary.json after {sig.name} (rc {rc}):\n{log}"
        assert "dmtrack-companion: interrupted" in log, log[-3000:]   # ended by the signal, not by the video's end
        summary = json.loads((out / "summary.json").read_text())
        assert 0 < summary["frames"] < 240 and summary["mode"] == "live"
        assert (out / "companion.tlog").stat().st_size > 0 and (out / "tracks.txt").exists()
    finally:
        stop(proc)
        ap.close()


# -- following, live: the stop reaches the autopilot within 1 s, nothing moves after it ---------------
PITCHYAW, VELOCITY = "GIMBAL_MANAGER_SET_PITCHYAW", "SET_POSITION_TARGET_LOCAL_NED"
LOITER = 5                  # ArduCopter/mode.h enum class Number: GUIDED 4, LOITER 5


def moving(m) -> bool:
    """A follow command that moves something: a non-zero gimbal rate or velocity."""
    if m.get_type() == PITCHYAW:
        return m.pitch_rate != 0 or m.yaw_rate != 0
    return m.get_type() == VELOCITY and (m.vx, m.vy, m.vz) != (0, 0, 0)


def stop_text(reason: str):
    return lambda r: is_type("STATUSTEXT")(r) and r.msg.text == f"follow stopped: {reason}"


def check_live_stop(ap: Autopilot, reason: str, t_event: float, within_s: float, what: str = PITCHYAW,
                    quiet_s: float = 1.0, resumes: bool = False) -> None:
    """STATUSTEXT "follow stopped: <reason>" within ``within_s`` of the event, a zero command of
    ``what`` before it, nothing moving for ``quiet_s`` after it (unless ``resumes``: a new target
    is followed). Why zeros: a MAVLink rate target stays the mount's target until replaced
    (libraries/AP_Mount/AP_Mount_Backend.cpp, AP_Mount_Backend::set_rate_target sets
    ``mnt_target.target_type = MountTargetType::RATE`` and MAV_MOUNT_MODE_MAVLINK_TARGETING, with
    no timeout), and ArduCopter flies the last guided velocity until GUID_TIMEOUT (3 s;
    ArduCopter/mode_guided.cpp, ModeGuided::velaccel_control_run: ``if (tnow - update_time_ms >
    get_timeout_ms()) { guided_vel_target_cms.zero(); ...}``)."""
    pred = stop_text(reason)
    text = next((r for r in ap.received if r.t >= t_event and pred(r)), None) or ap.wait_for(pred, within_s + 1.0)
    assert text is not None, [r.msg.text for r in ap.of_type("STATUSTEXT")]
    assert text.t - t_event <= within_s, (reason, text.t - t_event)
    zeros = [r for r in ap.of_type(what, since=t_event) if r.t <= text.t and not moving(r.msg)]
    assert zeros, f"{reason}: no zero {what} before the STATUSTEXT"
    if quiet_s and not resumes:
        ap.poll(quiet_s)
        assert not [r for r in ap.of_type(what, since=zeros[-1].t) if moving(r.msg)], f"{reason}: moving after the stop"
    return text


def select_and_follow(ap: Autopilot, what: str = PITCHYAW, avoid=None):
    """TRACK_POINT on a steady track (not ``avoid``'s id) and wait for the first moving command."""
    deadline = time.monotonic() + 4.0
    target = None
    while target is None and time.monotonic() < deadline:
        ap.poll(0.1)
        target = pick_track(ap, frames_seen=3, avoid=avoid)
    assert target is not None, "no steady track to select"
    since = time.monotonic()
    ap.command(mavlink.MAV_CMD_CAMERA_TRACK_POINT, target.cx, target.cy, 0.01, 0)
    assert ap.wait_for(lambda r: is_type(what)(r) and moving(r.msg) and r.t >= since, 3.0), "following never started"
    return target


def replace_selection(ap: Autopilot, avoid: int) -> float:
    """Select another steady track by id (MAV_CMD_USER_1, this project's select-by-id: the choice
    does not depend on where boxes overlap); returns when it was sent, once it is ACCEPTED."""
    for _ in range(3):
        other = None
        deadline = time.monotonic() + 4.0
        while other is None and time.monotonic() < deadline:
            ap.poll(0.1)
            other = pick_track(ap, frames_seen=3, avoid=avoid)
        assert other is not None, "no second steady track"
        sent = time.monotonic()
        ap.command(mavlink.MAV_CMD_USER_1, float(other.track_id))
        ack = ap.wait_for(lambda r: is_type("COMMAND_ACK")(r) and r.msg.command == mavlink.MAV_CMD_USER_1, 3.0)
        if ack is not None and ack.msg.result == mavlink.MAV_RESULT_ACCEPTED:
            return sent
    raise AssertionError("select-by-id of a second track never accepted")


def run_live(tmp_path, *extra: str, det: Path | None = None):
    port = free_port()
    ap = Autopilot(read_tlog(REC / "flight.tlog", skip=without_gcs_commands), ("127.0.0.1", port))
    args = list(extra) + (["--detector", f"dets:{det}"] if det else [])
    proc = start_companion(port, tmp_path / "out", *args)
    assert ap.wait_ready(READY_S), stop(proc)
    ap.start(FIRST_FRAME_IN_TLOG_S)
    return ap, proc


def test_live_gimbal_follow_stops_on_stop_and_on_a_silent_autopilot(tmp_path):
    """``--follow gimbal`` live: (1) the operator's STOP, (2) after a new selection the autopilot
    falls silent (no record sent any more: a radio out of range): the telemetry is stale after
    SafetyConfig.telemetry_timeout_s (0.5 s), the first check of the gate that fails, before the
    heartbeat's and the link's 3 s. Each ends following with a zero rate and its STATUSTEXT within
    1 s of the cause."""
    ap, proc = run_live(tmp_path, "--follow", "gimbal")
    try:
        select_and_follow(ap)
        ap.poll(0.5)
        t_stop = time.monotonic()
        ap.command(mavlink.MAV_CMD_CAMERA_STOP_TRACKING, 0)
        check_live_stop(ap, "stopped by the operator", t_stop, 1.0)
        select_and_follow(ap)
        ap.poll(0.3)
        t_silent = time.monotonic()
        ap.silence()
        check_live_stop(ap, "telemetry stale", t_silent, 0.5 + 1.0)
    finally:
        log = stop(proc)
        ap.close()
    assert "Traceback" not in log, log[-3000:]


def test_live_vehicle_follow_stops_on_replacement_mode_change_and_shutdown(tmp_path):
    """``--follow vehicle`` (ArduCopter GUIDED: velocity setpoints) live: (1) a selection of
    another target (by id) replaces it: zero velocity + "selection replaced", then the new
    target is followed; (2) the autopilot's HEARTBEATs switch to LOITER: "mode changed"; (3) back in
    GUIDED following resumes, and SIGINT ends the companion: "shutdown" reaches the autopilot
    before it exits."""
    ap, proc = run_live(tmp_path, "--follow", "vehicle")
    try:
        first = select_and_follow(ap, VELOCITY)
        ap.poll(0.3)
        t_event = replace_selection(ap, avoid=first.track_id)
        check_live_stop(ap, "selection replaced", t_event, 1.0, VELOCITY, resumes=True)
        assert ap.wait_for(lambda r: is_type(VELOCITY)(r) and moving(r.msg), 3.0), "the new target was not followed"
        ap.poll(0.3)
        t_event = time.monotonic()
        ap.edit = lambda buf: heartbeat_mode(buf, LOITER)
        check_live_stop(ap, "mode changed", t_event, 1.0 + 1.0, VELOCITY, quiet_s=0.5)   # HEARTBEAT at 1 Hz
        ap.edit = None
        assert ap.wait_for(lambda r: is_type(VELOCITY)(r) and moving(r.msg), 3.0), "no resume back in GUIDED"
        t_event = time.monotonic()
        proc.send_signal(signal.SIGINT)
        text = check_live_stop(ap, "shutdown", t_event, 1.0 + 2.0, VELOCITY, quiet_s=0.0)   # the loop ends first
        end = time.monotonic() + 10.0
        while proc.poll() is None and time.monotonic() < end:
            ap.poll(0.05)
        assert proc.poll() is not None, "still running 10 s after SIGINT"
        assert not [r for r in ap.of_type(VELOCITY, since=text.t) if moving(r.msg)]
    finally:
        log = stop(proc)
        ap.close()
    assert "Traceback" not in log, log[-3000:]


@pytest.mark.parametrize("case", ["target lost", "selection released"])
def test_live_gimbal_follow_stops_when_the_target_is_gone(tmp_path, case):
    """The detections end at frame 150 (5 s into the video): the target coasts, then is lost
    (coast_timeout_s 2 s: ERROR, "target lost") or, with --lost-timeout 1 (= the coast timeout),
    released at once ("selection released")."""
    det = tmp_path / "det.txt"
    det.write_text("\n".join(ln for ln in (REC / "det.txt").read_text().splitlines()
                             if ln and int(float(ln.split(",")[0])) <= 150) + "\n")
    extra = ["--lost-timeout", "1"] if case == "selection released" else []
    ap, proc = run_live(tmp_path, "--follow", "gimbal", *extra, det=det)
    try:
        select_and_follow(ap)
        t_end = ap._t0 + FIRST_FRAME_IN_TLOG_S + 150 / 30.0          # wall time of frame 150
        while time.monotonic() < t_end:
            ap.poll(0.05)
        within = (2.0 if case == "target lost" else 1.0) + 1.0
        ap.wait_for(stop_text(case), within + 2.0)
        # the event's time on the companion's own clock: its last track list of a frame <= 150 (its
        # video is paced from its own start, not in step with this tlog replay's frame estimate t_end)
        lists = [r for r in ap.of_type("DEBUG_FLOAT_ARRAY") if r.msg.array_id <= 150]
        check_live_stop(ap, case, lists[-1].t if lists else t_end, within, quiet_s=0.5)
    finally:
        log = stop(proc)
        ap.close()
    assert "Traceback" not in log, log[-3000:]


def test_live_gimbal_follow_link_stale(tmp_path):
    """With the gate's telemetry and heartbeat timeouts raised to 4 s (--config safety:) and the
    link's lowered to 1 s (--config link:), a silent autopilot is first caught by the link:
    MavLink.link_ok is False after LinkConfig.link_timeout_s without a message, "link stale".
    (With the 3 s default the target itself was sometimes lost first in CI: without telemetry the
    orbit's camera motion is no longer compensated, and "target lost" comes 2 s after its last match.)"""
    cfg = tmp_path / "c.yaml"
    cfg.write_text("safety: {telemetry_timeout_s: 4.0, heartbeat_timeout_s: 4.0}\nlink: {link_timeout_s: 1.0}\n")
    ap, proc = run_live(tmp_path, "--follow", "gimbal", "--config", str(cfg))
    try:
        select_and_follow(ap)
        ap.poll(0.3)
        t_silent = time.monotonic()
        ap.silence()
        check_live_stop(ap, "link stale", t_silent, 1.0 + 1.0, quiet_s=0.5)
    finally:
        log = stop(proc)
        ap.close()
    assert "Traceback" not in log, log[-3000:]


def heartbeat_mode(buf: bytes, custom_mode: int) -> bytes:
    """The autopilot's (1/1) HEARTBEAT packet with another custom_mode; any other packet as it is."""
    m = mavlink.MAVLink(None).parse_char(bytearray(buf))
    if m is None or m.get_type() != "HEARTBEAT" or (m.get_srcSystem(), m.get_srcComponent()) != (1, 1):
        return buf
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    enc.seq = m.get_seq()
    return enc.heartbeat_encode(m.type, m.autopilot, m.base_mode, custom_mode, m.system_status, m.mavlink_version).pack(enc)
