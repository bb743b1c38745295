"""The companion: video → detector → tracker → MAVLink, live or as a replay of a recording.

One loop, the same in both modes; only the clock and the sources differ (DESIGN.md §1b):

    replay (--mav x.tlog)   every frame is processed; the run clock is the frame's time stamp;
                            the tlog's messages (telemetry, the ground station's commands) take
                            effect when their record time has passed on that clock
    live (--mav udp:...)    the clock is the wall clock; the newest frame wins (dropped frames are
                            counted); messages are handled as they arrive

Per frame:
  1. take the MAVLink messages due (telemetry store, autopilot heartbeat, commands → ACKs)
  2. camera motion between the previous and this frame's exposure (telemetry, image or none)
  3. detect (the camera motion is given to the motion detector)
  4. track: `Tracker.update(detections, frame_time, camera_motion)`
  5. the selected target: status, geolocation; scheduled reports (heartbeat, 275, 276, track list)
  6. following (opt-in, behind the safety gate)
  7. outputs: tracks.txt, annotated video, companion.tlog (everything sent), run summary
"""
from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from dmtrack import Tracker, load_tracker_config
from dmtrack.geometry.camera import CameraModel
from dmtrack.geometry.cmc import make_cmc_source
from dmtrack.types import Track

from companion.outputs import json_default
from companion.follow_step import FollowStep
from companion.pipeline import FramePipeline, FrameResult, PoseOnce
from companion.reports import target_box, target_report, track_entries
from companion.target import Target, TargetConfig, TargetState, TargetStatus

log = logging.getLogger(__name__)

FOLLOW_MODES = ("off", "gimbal", "vehicle")
_LATENCY_TELEMETRY_MARGIN_S = 0.02  # a frame goes to the latency estimator once telemetry is this much newer


@dataclass(frozen=True)
class AppConfig:
    """Everything a run needs; every field is also a command-line flag (companion/app_cli.py).

    video          video file, camera device or stream URL (None: a recording folder's video.mp4)
    frame_times    frames.csv (frame,unix_time); default: beside the video, else the video's PTS
    mav            MAVLink connection (udp:14550, tcp:host:port, /dev/ttyACM0,57600) or a .tlog
                   to replay
    camera         camera.yaml (intrinsics, mount, optional latency_s and dist)
    detector       'motion' | 'onnx:model.onnx' | 'dets:det.txt'
    detector_config  companion.detectors.DetectorConfig (--detector-config FILE, or the detector:
                   section of --config); None: configs/detector.yaml
    tracker_config tracker YAML (default: the built-in defaults = configs/tracker.yaml)
    out            output folder (tracks.txt, annotated.mp4, companion.tlog, summary.json)
    cmc            camera-motion source: auto | telemetry | image | none
    latency        seconds from exposure to frame stamp, or "auto" (estimated online from the images
                   against the telemetry, dmtrack.geometry.latency); None: camera.yaml's latency_s
                   when it has one, else auto
    follow         off | gimbal | vehicle
    speed          replay pacing (× real time); None = as fast as it runs
    annotate       write the annotated video
    max_frames     stop after this many frames (None: the whole source)
    sysid, compid  the companion's MAVLink ids (the vehicle's sysid, MAV_COMP_ID_CAMERA)
    autopilot      (sysid, compid) telemetry and heartbeats are taken from
    gimbal         (sysid, compid) of the gimbal device
    allowed_senders  who may send control commands besides the autopilot: "SYSID" (any component) or
                   "SYSID:COMPID" entries (default 255 and 245: QGroundControl / MAVProxy / Mission
                   Planner and MAVSDK); read-only requests are answered for anyone
    heartbeat_type camera | onboard_controller (mav.camera_protocol: which ArduPilot looks for)
    beacon_sysid   sysid of the follow beacon (ArduPilot FOLL_SYSID)
    signing_key    MAVLink 2 signing key file (32 raw bytes or 64 hex characters); never logged
    require_signing  drop unsigned commands
    coast_timeout_s  the target is reported COASTING this long after its last match, then ERROR
    lost_timeout_s the selection is released after its target has been lost this long
    max_target_speed_m_s  bound of the target velocity reported and fed to following
    status_hz      CAMERA_TRACKING_IMAGE_STATUS rate
    loop           live mode on a file: start again at its end
    hfov_deg       without --camera: the horizontal field of view of the assumed camera
    stream         udp:HOST:PORT: the frames the tracker saw as H.264 RTP to the ground station
                   (companion.outputs.stream), advertised by VIDEO_STREAM_INFORMATION; None = off
    stream_overlay, stream_width, stream_bitrate, stream_gop   StreamConfig's overlay, width,
                   bitrate, gop
    track_list_hz, track_list_max_tracks  the DEBUG_FLOAT_ARRAY track list's rate and size (defaults
                   fit a 57.6 kbit/s radio: mav/camera_protocol.py)
    follow_settings  companion.follow.FollowSettings (--config's follow: section); None: defaults
    safety         mav.follow.SafetyConfig (--config's safety: section); None: defaults, with any
                   mode allowed for gimbal following and the profile's modes for vehicle following
    click_history_s  a click inside no box of this frame is matched against the last this-many seconds
                   of boxes (companion.target.TargetConfig; 0 = off, the default)
    link           mav.connection.LinkConfig (--config's link: section: reconnect, link timeout); None: defaults
    """

    video: str | None = None
    frame_times: str | None = None
    mav: str | None = None
    camera: str | None = None
    detector: str = "motion"
    detector_config: object = None   # companion.detectors.DetectorConfig; None: configs/detector.yaml
    tracker_config: str | None = None
    out: str | None = "out"
    cmc: str = "auto"
    latency: float | str | None = None
    follow: str = "off"
    speed: float | None = None
    annotate: bool = True
    max_frames: int | None = None
    sysid: int = 1
    compid: int = 100
    autopilot: tuple[int, int] = (1, 1)
    gimbal: tuple[int, int] = (1, 154)
    allowed_senders: tuple[int | str, ...] = (255, 245)
    heartbeat_type: str = "camera"
    beacon_sysid: int = 2
    signing_key: str | None = None
    telemetry: object = None   # mav.telemetry.TelemetryConfig (--config's telemetry: section); None: defaults
    require_signing: bool = False
    coast_timeout_s: float = 2.0
    lost_timeout_s: float = 10.0
    max_target_speed_m_s: float = 50.0
    click_history_s: float = 0.0
    status_hz: float = 10.0
    loop: bool = False
    hfov_deg: float = 60.0
    stream: str | None = None
    stream_overlay: bool = True
    stream_width: int = 640
    stream_bitrate: int = 2_000_000
    stream_gop: int = 15
    track_list_hz: float = 2.0
    track_list_max_tracks: int = 8
    follow_settings: object = None
    safety: object = None
    link: object = None

    def __post_init__(self) -> None:
        if self.follow not in FOLLOW_MODES:
            raise ValueError(f"follow must be one of {', '.join(FOLLOW_MODES)}, got {self.follow!r}")
        if self.speed is not None and not self.speed > 0:
            raise ValueError(f"speed must be > 0, got {self.speed!r}")
        if self.latency is not None and self.latency != "auto" and not (
                isinstance(self.latency, (int, float)) and math.isfinite(self.latency) and 0 <= self.latency < 1.0):
            raise ValueError(f"latency must be 'auto' or seconds in [0, 1), got {self.latency!r}")
        if not (isinstance(self.hfov_deg, (int, float)) and 1 <= self.hfov_deg <= 179):
            raise ValueError(f"hfov_deg must be degrees in [1, 179], got {self.hfov_deg!r}")
        self.target_config()  # validates coast/lost timeouts and the speed bound

    def target_config(self) -> TargetConfig:
        return TargetConfig(coast_timeout_s=min(self.coast_timeout_s, self.lost_timeout_s),
                            lost_timeout_s=self.lost_timeout_s, max_target_speed_m_s=self.max_target_speed_m_s,
                            click_history_s=self.click_history_s)

    @property
    def replay(self) -> bool:
        return self.mav is not None and str(self.mav).lower().endswith(".tlog")


class StartupError(RuntimeError):
    """The detector or the tracker could not be made (bad model file, bad tracker config)."""


@dataclass
class RunStats:
    """What the run summary reports (summary.json)."""

    frames: int = 0
    dropped_frames: int = 0
    wrong_size_frames: int = 0
    detections: int = 0
    tracks_created: int = 0
    wall_s: float = 0.0
    latency_ms: list = field(default_factory=list)   # frame arrival → its reports sent
    cmc_sources: Counter = field(default_factory=Counter)
    detector_errors: int = 0
    selection_events: list = field(default_factory=list)
    messages_sent: Counter = field(default_factory=Counter)
    messages_received: int = 0


class Companion:
    """Owns one run: sources, detector, tracker, MAVLink, outputs (see the module docstring)."""

    def __init__(self, config: AppConfig, camera: CameraModel, source, detector, link=None, *,
                 load_in_background: bool = False) -> None:
        """``detector``: the detector, or with ``load_in_background`` a zero-argument callable
        making it. In that mode the heavy start-up work (the detector's model, the tracker's
        motion models) runs in a thread at the start of :meth:`run` while the MAVLink side already
        serves (heartbeats, CAMERA_INFORMATION, ACKs: a ground station discovers the camera at
        once), and a file played live starts only when the pipeline is ready."""
        from mav.camera_protocol import (VIDEO_STREAM_MSG_IDS, CameraIdentity, CameraReporter, MessageSchedule,
                                         ReportRates)
        from mav.commands import CommandConfig, CommandHandler
        from mav.telemetry import TelemetryConfig, TelemetryStore

        self.config = config
        self.camera = camera
        self.source = source
        self.detector = detector
        self.link = link
        # Without camera.yaml the camera is assumed (app_cli.assumed_camera): its mount is unknown,
        # so telemetry can neither compensate camera motion nor geolocate, and following is off.
        self.geometry = config.camera is not None
        self.latency, auto_latency = self._latency()
        self._tracker_config = load_tracker_config(config.tracker_config, frame_rate=_fps(source) or None)
        self._detector_factory = detector if load_in_background else None
        self.tracker = None if load_in_background else Tracker(self._tracker_config)
        if load_in_background:
            detector = self.detector = None
        tel = config.telemetry or TelemetryConfig()
        if not config.replay:
            # frames are stamped on this computer's clock: an autopilot UNIX clock that disagrees
            # with it (no GPS time yet, boot-relative, a log played as a live link) is mapped on
            # the receive clock (mav.timesync, frames_on_receive_clock)
            tel = replace(tel, time=replace(tel.time, frames_on_receive_clock=True))
        self.store = TelemetryStore(replace(tel, autopilot=tuple(config.autopilot), gimbal=tuple(config.gimbal)))
        self.poses = PoseOnce(self.store.pose_at)
        cmc_name = config.cmc
        if not self.geometry and cmc_name == "auto":
            cmc_name = "image"
        self.cmc = make_cmc_source(cmc_name, pose_provider=self.poses if self.geometry else None, camera=camera,
                                   latency_s=self.latency)
        self.pipeline = FramePipeline(self.tracker, camera, self.cmc, detector=detector,
                                      poses=self.poses if self.geometry else None, latency_s=self.latency,
                                      global_position=self._global_position)
        self.latency_estimator = None
        self._latency_adopted = False
        self._latency_queue: deque = deque(maxlen=64)  # frames waiting for telemetry newer than them
        if auto_latency and self.geometry:
            from dmtrack.geometry.latency import LatencyEstimator

            self.latency_estimator = LatencyEstimator(self.store.pose_at, camera)
            # until an estimate is adopted a telemetry prior would be timed with a guessed delay:
            # the auto source registers the images unguided meanwhile (AutoMotionSource)
            if camera.latency_s is None and hasattr(self.cmc, "latency_known"):
                self.cmc.latency_known = False
        self.stream_config, video_info = self._stream_settings()
        self.identity = CameraIdentity(sysid=config.sysid, compid=config.compid,
                                       resolution=(camera.width, camera.height), heartbeat_type=config.heartbeat_type,
                                       video_stream=video_info is not None)
        rates = ReportRates(image_status_hz=config.status_hz, track_list_hz=config.track_list_hz,
                            track_list_max_tracks=config.track_list_max_tracks)
        self.reporter = CameraReporter(self.identity, video_stream=video_info, max_tracks=rates.track_list_max_tracks)
        self.schedule = MessageSchedule(rates.intervals())
        self.signing = None
        if config.signing_key:
            from mav.signing import Signing, SigningConfig

            self.signing = Signing(SigningConfig(key_path=config.signing_key))
        self.commands = CommandHandler(
            CommandConfig(sysid=config.sysid, compid=config.compid, autopilot=tuple(config.autopilot),
                          allowed_senders=parse_senders(config.allowed_senders),
                          require_signed=config.require_signing,
                          requestable=CommandConfig().requestable + (VIDEO_STREAM_MSG_IDS if video_info else ())),
            schedule=self.schedule, resolver=self._resolve, signing=self.signing,
        )
        self.target = Target(config.target_config(), fps=_fps(source) or 30.0)
        from mav.camera_protocol import OperatorNotices
        from mav.clock import RunClock
        from mav.streams import StreamRequestConfig, StreamRequests

        self.clock = RunClock(replay=config.replay)
        # live only: ask the autopilot for the streams CMC and geolocation need, and check them
        self.streams = None if config.replay else StreamRequests(
            StreamRequestConfig(), tuple(config.autopilot), sources={tuple(config.gimbal)}, mav=self.reporter.mav)
        self._prev_target_state = None
        self._detector_errors = 0

        self.follow = FollowStep(config, camera, self._send_follow, self._statustext, geometry=self.geometry)
        self.notices = OperatorNotices(self._statustext)
        self.stats = RunStats()
        self._result = FrameResult(0, None, [], [])
        self._recent_display: deque = deque(maxlen=256)   # (time, {track_id: displayed box}), the last click_history_s
        self._image_size = (camera.width, camera.height)
        self._vehicle_hb = None
        self._last_heard = None          # record stamp of the newest message handled (replay link state)
        self.stop_requested = threading.Event()   # set by request_stop (a signal handler): the run ends at the next frame
        self._pending_msg = None
        self._now = 0.0
        self._last_timesync = -math.inf
        self._tlog = None
        self._tracks_out = None
        self._target_out = None
        self._video_out = None
        self._stream_out = None
        self._out = Path(config.out) if config.out else None
        if not self.geometry and config.follow != "off":
            log.warning("follow %s: off until a camera.yaml gives the camera's mount (--camera)", config.follow)

    @property
    def _frame_index(self) -> int:
        return self._result.index

    # -- setup ------------------------------------------------------------------------------------
    def _stream_settings(self):
        """(StreamConfig, mav.camera_protocol.VideoStreamInfo) for --stream, (None, None) without it."""
        if not self.config.stream:
            return None, None
        from companion.outputs.stream import StreamConfig, stream_size
        from mav.camera_protocol import VideoStreamInfo

        c = self.config
        sc = StreamConfig.parse(c.stream, overlay=c.stream_overlay, width=c.stream_width, bitrate=c.stream_bitrate,
                                gop=c.stream_gop)
        cam = self.camera
        hfov = math.degrees(2 * math.atan(cam.width / (2 * cam.fx)))
        info = VideoStreamInfo(port=sc.port, resolution=stream_size((cam.width, cam.height), sc.width),
                               framerate=_fps(self.source) or 30.0, bitrate=sc.bitrate, hfov_deg=hfov)
        return sc, info

    def _latency(self) -> tuple[float, bool]:
        """(capture latency to start with, whether to estimate it online)."""
        if self.config.latency == "auto":
            return float(self.camera.latency_s or 0.0), True
        if self.config.latency is not None:
            return float(self.config.latency), False
        if self.camera.latency_s is not None:
            return float(self.camera.latency_s), False
        log.info("capture latency: no latency_s in camera.yaml; estimating it from the video (0 s until then)")
        return 0.0, True

    def _wrong_size(self, frame) -> None:
        self.stats.dropped_frames += 1
        self.stats.wrong_size_frames += 1
        n = self.stats.wrong_size_frames
        if n in (1, 10) or n % 300 == 0:
            log.warning("frame %d is %dx%d, the camera is %dx%d: not detected (%d such frames so far)", frame.index,
                        frame.width, frame.height, *self._image_size, n)

    def _update_latency(self, frame) -> None:
        """Feed the online latency estimator; adopt its value once it is observable.

        A frame is handed to the estimator only once every telemetry series a pose is made of
        (attitude, gimbal, position) has a sample newer than its stamp: the estimator compares
        poses at t − δ for δ ≥ 0 and caches them, and a pose held or extrapolated past the newest
        sample biases it (a position held for up to 100 ms between 10 Hz samples moved an
        80 ms estimate to 88 ms).
        """
        if self.latency_estimator is None:
            return
        q = self._latency_queue
        q.append((frame.time, frame.gray))
        newest = self.store.newest_complete_time()
        # At most one frame per loop iteration (two when the queue fills up): frames are released in
        # bursts when a 10 Hz position sample arrives, and a burst of dense sparse-flow pairs would
        # stall this frame's reports (p90 frame → report latency 44 ms instead of 10 at 1280x720).
        budget = 1 if len(q) < q.maxlen // 2 else 2
        while budget and q and newest is not None and q[0][0] + _LATENCY_TELEMETRY_MARGIN_S <= newest:
            budget -= 1
            t, gray = q.popleft()
            # an estimate costs 1-3 ms (8 + 8 jackknife fits over up to 1200 pairs): look every 8th pair
            if self.latency_estimator.add_frame(t, gray) and self.latency_estimator.pairs_added % 8 == 0:
                self._adopt_latency(frame.index)

    def _adopt_latency(self, frame_index: int) -> None:
        from dmtrack.geometry.latency import online_value

        est = self.latency_estimator.estimate
        # the one online rule (also `dmtrack track --latency auto`): observable from 16 pairs,
        # provisional (no camera.yaml latency_s) from 60, changed only by more than its std error
        value = online_value(est, self.latency, self._latency_adopted, self.camera.latency_s)
        if value is None:
            return
        self._latency_adopted = True
        log.info("frame %d: capture latency %.1f ms (%s%s)", frame_index, 1000 * value,
                 "" if est.observable else "provisional, ", est.describe())
        self.latency = float(value)
        self.pipeline.set_latency(self.latency)

    def _open_outputs(self) -> None:
        from dmtrack.formats.mot import MotResultWriter

        from companion.outputs.target_log import TargetLog
        from companion.outputs.tlog import TlogWriter

        if self._out is None:
            return
        self._out.mkdir(parents=True, exist_ok=True)
        self._tlog = TlogWriter(self._out / "companion.tlog")
        self._tracks_out = MotResultWriter(self._out / "tracks.txt")
        self._target_out = TargetLog(self._out / "target.csv")
        if self.config.annotate:
            from companion.outputs.annotate import AnnotatedVideoWriter

            self._video_out = AnnotatedVideoWriter(self._out / "annotated.mp4", fps=_fps(self.source) or 30.0)

    def _open_stream(self) -> None:
        if self.stream_config is not None:
            from companion.outputs.stream import VideoStream

            self._stream_out = VideoStream(self.stream_config, self._image_size, self.reporter.video_stream.framerate,
                                           sdp_path=None if self._out is None else self._out / "stream.sdp",
                                           log_path=None if self._out is None else self._out / "stream_frames.csv",
                                           block=self.config.replay)  # a replay's stream has every frame

    # -- the loop ---------------------------------------------------------------------------------
    def _load(self) -> None:
        """The heavy start-up work in a thread, MAVLink served meanwhile (see __init__)."""
        import threading

        failure: list[BaseException] = []

        def load():
            try:
                self.detector = self.pipeline.detector = self._detector_factory()
                self.tracker = self.pipeline.tracker = Tracker(self._tracker_config)
            except BaseException as exc:  # noqa: BLE001 - re-raised in the main thread
                failure.append(exc)

        worker = threading.Thread(target=load, name="companion-startup", daemon=True)
        t0 = time.monotonic()
        worker.start()
        while worker.is_alive():
            if self.stop_requested.is_set():   # stopped during start-up: no output was opened yet
                raise KeyboardInterrupt("stop requested during start-up")
            if not self.config.replay:   # a replay's messages are due on the frames' clock, not now
                now = time.time()
                self._pump(now)
                self._send_due(now)
            worker.join(0.05)
        if failure:
            raise StartupError(str(failure[0])) from failure[0]
        log.info("start-up: detector and tracker ready in %.1f s", time.monotonic() - t0)

    def run(self) -> dict:
        """Process the whole source (or max_frames); returns the run summary."""
        if self.tracker is None:
            self._load()      # before any output is opened: a start-up failure leaves none behind
        self._open_outputs()
        self._open_stream()
        started = time.perf_counter()   # FPS of the frames, not of the start-up
        wall0 = time.monotonic()
        first_frame_time = None
        try:
            if getattr(self.source, "started", True) is False:   # a file played live starts now (app_cli.open_pipeline)
                self.source.start()
            while ((self.config.max_frames is None or self.stats.frames < self.config.max_frames)
                   and not self.stop_requested.is_set()):
                frame = self._next_frame()
                if frame is None:
                    break
                arrived = time.perf_counter()
                if self.config.replay and self.config.speed and first_frame_time is not None:
                    due = wall0 + (frame.time - first_frame_time) / self.config.speed
                    time.sleep(max(0.0, due - time.monotonic()))
                if first_frame_time is None:
                    first_frame_time = frame.time
                self.process(frame, now=frame.time if self.config.replay else time.time(), arrived=arrived)
        finally:
            self._now = self.clock.unix()
            self.follow.stop("shutdown", self.clock.now(), self._vehicle_hb, self._boot_ms())
            self.stats.wall_s = time.perf_counter() - started
            if self._stream_out is not None:
                self._stream_out.close()   # flushed first: the summary counts every frame it sent
            summary = self.summary()
            self._close_outputs(summary)
        return summary

    def request_stop(self) -> None:
        """End the run at the next frame boundary (SIGINT / SIGTERM): following stopped, outputs
        closed, summary written. Only sets a flag, so it is safe from a signal handler; raising
        KeyboardInterrupt there instead could land inside a lock, an encoder or a socket call."""
        self.stop_requested.set()

    def _next_frame(self):
        if hasattr(self.source, "get"):  # LiveReader: newest frame wins
            while True:
                frame = self.source.get(timeout=0.1)
                if frame is not None or getattr(self.source, "ended", False) or self.stop_requested.is_set():
                    return frame
                self._pump(time.time())  # keep MAVLink served while the camera is silent
                self._send_due(time.time())
                self.follow.tick(self.clock.now(), self._vehicle_hb, self._boot_ms())
        return self.source.read()

    def process(self, frame, now: float, arrived: float | None = None) -> list[Track]:
        """One frame through the whole pipeline (module docstring, steps 1-7)."""
        arrived = time.perf_counter() if arrived is None else arrived
        self._now = now
        if self.config.replay:
            self.clock.advance(now)
        self._pump(now)                                                          # 1
        measurable = (frame.width, frame.height) == self._image_size
        if measurable:
            self._update_latency(frame)
        else:
            # A frame of another size cannot be measured against this camera model: it counts as a
            # frame in which nothing was seen, so tracks coast (and the target goes COASTING, then
            # ERROR) while heartbeats and reports go on.
            self._wrong_size(frame)
        result = self.pipeline.step(frame.index, frame.time, frame=frame, measurable=measurable)   # 2-4
        self._result = result
        self._recent_display.append((now, result.display))    # a late click is matched against these
        while now - self._recent_display[0][0] > self.target.config.click_history_s:
            self._recent_display.popleft()
        self.stats.cmc_sources[result.cmc_source] += 1
        self.stats.detections += result.detections
        locate = self.pipeline.locate(result) if self.geometry else None
        status = self.target.update(result.tracks, result.lost, now, camera_motion=result.camera_motion,
                                    locate=locate)                               # 5
        self._notify(status, now)
        if status.reacquired:
            self.stats.selection_events.append({"time": now, "frame": frame.index, "event": "reacquired",
                                                "selected": self.target.selected_id})
        report = self._report(status)
        self._send_due(now, report)
        self._follow(status, now)                                                # 6
        self._write_outputs(frame, status, time.time() - (time.perf_counter() - arrived))  # 7
        self.stats.frames += measurable  # others count as dropped
        self.stats.latency_ms.append(1000 * (time.perf_counter() - arrived))
        return result.tracks

    # -- MAVLink in -------------------------------------------------------------------------------
    def _pump(self, now: float) -> None:
        """Handle the messages due by `now`: all available (live) or those recorded up to now (replay)."""
        self._now = now
        if self.link is None:
            return
        if self.signing is not None and self.link.mav is not None:
            self.signing.ensure(self.link.mav)
        while True:
            msg = self._pending_msg or self.link.recv(0.0)
            self._pending_msg = None
            if msg is None:
                break
            if self.config.replay and getattr(msg, "_timestamp", now) > now:
                self._pending_msg = msg  # recorded after this frame: keep it for a later one
                break
            self._on_message(msg, now)
        for ack in self.commands.tick(self.clock.now()):
            self._send(ack, now)

    def _on_message(self, msg, now: float) -> None:
        self.stats.messages_received += 1
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            return
        self._last_heard = getattr(msg, "_timestamp", now)
        self.store.handle(msg)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.streams is not None:
            self.streams.observe(msg, self.clock.now())
            if mtype == "TIMESYNC":
                from mav.timesync import timesync_reply

                reply = timesync_reply(int(msg.tc1), int(msg.ts1), self.clock.unix())
                if reply is not None and src != (self.config.sysid, self.config.compid):
                    self._send(self.reporter.mav.timesync_encode(**reply), now)
        self.follow.on_message(msg, (self.config.sysid, self.config.compid), tuple(self.config.autopilot),
                               self.clock.now(), self._vehicle_hb, self._boot_ms())
        if mtype == "HEARTBEAT" and src == tuple(self.config.autopilot):
            from mav.follow import VehicleHeartbeat

            self._vehicle_hb = VehicleHeartbeat.from_msg(msg, now)
            self.commands.handle(msg, self.clock.now())   # the autopilot first heard: CAMERA_INFORMATION is pushed
        elif mtype in ("COMMAND_LONG", "COMMAND_INT"):
            for out in self.commands.handle(msg, self.clock.now()):
                self._send(out, now)
            for event in self.commands.events():
                self._on_event(event, now)

    def _on_event(self, event, now: float) -> None:
        from mav.commands import Stop

        if isinstance(event, Stop):
            self.target.release("stopped by the operator")
            self.follow.stop("stopped by the operator", self.clock.now(), self._vehicle_hb, self._boot_ms())
            self.stats.selection_events.append({"time": now, "frame": self._frame_index, "event": "stop"})

    def _resolve(self, select):
        """CommandHandler resolver: a selection against the tracks of the latest frame, matched
        in the displayed image (the space of the ground station's click)."""
        from mav.commands import Reason, Resolution

        if self._frame_index == 0:
            return Resolution.FAILED, Reason.NOT_READY
        r = self._result
        tracks = r.tracks + r.lost
        previous = self.target.selected_id
        chosen = self.target.select(select, tracks, [r.display[t.track_id] for t in tracks], self._image_size,
                                    now=self._now, recent=self._recent_display)
        self.stats.selection_events.append({"frame": self._frame_index, "event": select.kind,
                                            "selected": chosen})
        if chosen is None:
            return Resolution.NOTHING_THERE, Reason.NOTHING_THERE
        if previous is not None and chosen != previous:   # the old target's rates / velocity end here
            self.follow.stop("selection replaced", self.clock.now(), self._vehicle_hb, self._boot_ms())
        self.follow.selected()
        log.info("frame %d: target %d selected by %s", self._frame_index, chosen, select.kind)
        return Resolution.SELECTED

    # -- MAVLink out ------------------------------------------------------------------------------
    def _report(self, status: TargetStatus):
        """TargetReport (with its geolocation) for the selected target; None when IDLE."""
        return target_report(status, self.target.selected_id, self._target_box(status), self._image_size,
                             self.store.home)

    def _target_box(self, status: TargetStatus) -> np.ndarray | None:
        return target_box(status, self._result, self.pipeline.display_box)

    def _global_position(self, pose) -> np.ndarray:
        """The vehicle position in NED around the store's home (its first global fix), where the
        geolocation is converted to latitude/longitude (mav.telemetry.TelemetryStore.position_in_home)."""
        return self.store.position_in_home(pose)

    def _send_due(self, now: float, report=None) -> None:
        from mav.timesync import timesync_request

        tick = self.clock.now()
        if self.streams is not None:
            cmds, reports = self.streams.tick(tick)
            for m in cmds:
                self._send(m, now)
            for text in reports:
                self.notices.notify(text.split()[0], text, now)
        if not self.config.replay and tick - self._last_timesync >= 1.0:
            # TIMESYNC round trips give the store the autopilot clock where SYSTEM_TIME is absent
            self._last_timesync = tick
            self._send(self.reporter.mav.timesync_encode(**timesync_request(self.clock.unix())), now)
        due = self.schedule.due(tick)
        if not due:
            return
        entries = track_entries(self._result, self.target.selected_id)
        msgs = self.reporter.messages_for(due, report=report, tracks=entries, frame=self._frame_index,
                                          time_usec=int(now * 1e6), time_boot_ms=self.clock.boot_ms())
        for m in msgs:
            self._send(m, now)

    def _send(self, msg, now: float, as_ids: tuple[int, int] | None = None) -> None:
        """Send on the link (live) and record in companion.tlog, stamped with the run clock."""
        from mav.camera_protocol import pack
        from mav.follow import send_as

        sent = False
        if self.link is not None and not self.config.replay:
            sent = send_as(self.link, msg, *as_ids) if as_ids else self.link.send(msg)
        if self._tlog is not None:
            buf = msg.get_msgbuf() if sent else pack(msg, self._encoder(as_ids))
            self._tlog.write(now, buf)
        self.stats.messages_sent[msg.get_type()] += 1

    def _send_follow(self, msg, as_ids) -> None:
        """FollowSession's way out: on the link and into companion.tlog at the current run time."""
        self._send(msg, self._now, as_ids=as_ids)

    def _statustext(self, severity: int, text: str) -> None:
        self._send(self.reporter.statustext(severity, text), self._now)

    def _boot_ms(self) -> int:
        """time_boot_ms of what we send: since the companion's boot (mav.clock), not UNIX time."""
        return self.clock.boot_ms()

    def _notify(self, status, now: float) -> None:
        """STATUSTEXT on the operator's screen for target lost, telemetry stale, detector failing."""
        state, prev = status.state, self._prev_target_state
        self._prev_target_state = state
        if state == TargetState.TRACKING:
            self.notices.clear("target lost")
        elif state == TargetState.ERROR and prev != TargetState.ERROR:     # lost while still selected
            self.notices.notify("target lost", "target lost", now)
        last_att = self.store.attitude.last_time()
        if last_att is not None and now - last_att > self.follow.gate.config.telemetry_timeout_s:
            self.notices.notify("telemetry stale", "telemetry stale", now)
        elif last_att is not None:
            self.notices.clear("telemetry stale")
        errors = int(getattr(self.detector, "errors", 0) or 0)
        if errors > self._detector_errors:
            self.notices.notify("detector failing", "detector failing", now, severity=3)   # MAV_SEVERITY_ERROR
        else:
            self.notices.clear("detector failing")
        self._detector_errors = errors

    def _encoder(self, as_ids):
        if as_ids:
            return self.follow.encoder.beacon_mav
        return self.reporter.mav

    # -- following --------------------------------------------------------------------------------
    def _follow(self, status: TargetStatus, now: float) -> None:
        """Step 6: companion.follow_step.FollowStep with this frame's inputs."""
        self.follow.step(status, now, clock_now=self.clock.now(), vehicle_hb=self._vehicle_hb,
                         link_ok=self._link_ok(now),
                         last_attitude=self.store.attitude.last_time(), last_gimbal=self.store.gimbal.last_time(),
                         pose=self._result.pose, home=self.store.home, global_position=self._global_position,
                         boot_ms=self._boot_ms())

    def _link_ok(self, now: float) -> bool:
        """Live: the link's own state. Replay: its silence on the replay clock (the record stamp of
        the newest message handled against the link timeout)."""
        if not self.config.replay:
            return bool(self.link is not None and self.link.link_ok)
        return (self.link is not None and self._last_heard is not None
                and now - self._last_heard <= self.link.config.link_timeout_s)

    # -- outputs ----------------------------------------------------------------------------------
    def _write_outputs(self, frame, status: TargetStatus, arrived_wall: float | None = None) -> None:
        r = self._result
        if self._tracks_out is not None:
            self._tracks_out.write_frame(frame.index, [r.displayed(t) for t in r.tracks])
        if self._target_out is not None:
            t = status.track
            self._target_out.write(frame.index, frame.time, status.state.value,
                                   None if t is None else t.track_id, self._target_box(status), status.reacquired)
        if (self._video_out is not None or self._stream_out is not None) and (frame.width, frame.height) == self._image_size:
            text = f"frame {frame.index}  tracks {len(r.tracks)}  target: {status.state.value}"
            if status.track is not None:
                text += f" #{status.track.track_id}"
            if self.target.reacquisitions:
                text += f"  re-acquired x{self.target.reacquisitions}"
            tracks = [r.displayed(t) for t in r.tracks]
            lost = [r.displayed(t) for t in r.lost]
            # a predicted target: the tracker's box under its id (if any) is not the target's
            highlight = None if status.predicted else self.target.selected_id
            if self._video_out is not None:
                self._video_out.write(frame.image, tracks, lost, highlight, text)
            if self._stream_out is not None:  # live: never blocks; the stream's own thread draws and encodes
                self._stream_out.submit(frame.index, frame.image, tracks, lost, highlight, text,
                                        t_frame=arrived_wall)

    def summary(self) -> dict:
        lat = np.array(self.stats.latency_ms) if self.stats.latency_ms else np.zeros(1)
        s = self.stats
        source_stats = getattr(self.source, "stats", None)
        dropped = s.dropped_frames + (getattr(source_stats, "dropped", 0) or 0)
        return {
            "mode": "replay" if self.config.replay else "live",
            "frames": s.frames,
            "dropped_frames": int(dropped),
            "corrupt_frames": int(getattr(source_stats, "corrupt", 0) or 0),
            "wrong_size_frames": s.wrong_size_frames,
            "fps": s.frames / s.wall_s if s.wall_s > 0 else 0.0,
            "latency_ms": {"p50": float(np.percentile(lat, 50)), "p90": float(np.percentile(lat, 90)),
                           "p99": float(np.percentile(lat, 99)), "max": float(lat.max())},
            "detections": s.detections,
            "tracks_created": self.tracker.tracks_created if self.tracker else 0,
            "dropped_detections": self.tracker.dropped_detections if self.tracker else 0,
            "capture_latency_s": self.latency,
            "latency_estimate": None if self.latency_estimator is None else self.latency_estimator.summary(),
            "cmc_sources": dict(s.cmc_sources),
            "cmc": self.cmc.summary(),
            "detector_errors": int(getattr(self.detector, "errors", 0) or 0),
            "commands": self.commands.summary(),
            "selection_events": s.selection_events,
            "reacquisitions": self.target.reacquisitions,
            "camera_assumed": not self.geometry,
            "follow": dict(self.follow.decisions),
            "messages_sent": dict(s.messages_sent),
            "messages_received": s.messages_received,
            "telemetry": self.store.summary(),
            "link": dict(getattr(self.link, "stats", {}) or {}),
            "stream": None if self._stream_out is None else self._stream_out.summary(),
        }

    def _close_outputs(self, summary: dict) -> None:
        for out in (self._tracks_out, self._target_out, self._video_out, self._tlog):  # the stream: closed in run()
            if out is not None:
                try:
                    out.close()
                except Exception:  # noqa: BLE001 - a failing writer must not hide the others' data
                    log.exception("closing an output failed")
        if self._out is not None:
            (self._out / "summary.json").write_text(json.dumps(summary, indent=2, default=json_default))


def parse_senders(entries) -> tuple[tuple[int, int | None], ...]:
    """("255", "250:190", 42) -> ((255, None), (250, 190), (42, None)); a clear ValueError otherwise."""
    out = []
    for e in entries:
        text = str(e).strip()
        sys_text, _, comp_text = text.partition(":")
        try:
            sysid = int(sys_text)
            compid = int(comp_text) if comp_text else None
        except ValueError:
            raise ValueError(f"allowed sender {e!r}: expected SYSID or SYSID:COMPID") from None
        if not 1 <= sysid <= 255 or (compid is not None and not 0 <= compid <= 255):
            raise ValueError(f"allowed sender {e!r}: sysid must be 1..255 and compid 0..255")
        out.append((sysid, compid))
    return tuple(out)


def _fps(source) -> float:
    return float(getattr(getattr(source, "source", source), "fps", 0.0) or 0.0)
