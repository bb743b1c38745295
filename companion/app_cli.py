"""`dmtrack-companion` — the companion app's command line.

    dmtrack-companion --mav udp:14550 --video cam.mp4                              (live, any video)
    dmtrack-companion --mav udp:14550 --video cam.mp4 --camera camera.yaml        (live, known camera)
    dmtrack-companion --mav flight.tlog --video video.mp4 --camera camera.yaml    (replay)
    dmtrack-companion --demo                                                       (bundled recording)

Every flag can also come from a YAML file (`--config companion.yaml`, keys = flag names with
underscores, e.g. `status_hz: 10`); flags given on the command line win. Nested settings are
sections of that file, one scheme for all (``CONFIG_SECTIONS``, dmtrack.config.section_from_dict):
``telemetry:`` (mav.telemetry.TelemetryConfig), ``detector:`` (the sections of
configs/detector.yaml: ``motion:``, ``onnx:``, ``dets:``), ``follow:`` (companion.follow.FollowSettings,
with ``mode``), ``safety:`` (mav.follow.SafetyConfig) and ``link:`` (mav.connection.LinkConfig), e.g.

    detector: onnx:yolo11n.onnx        # a string: the detector spec, as --detector
    detector_config: my_detector.yaml  # a file, as --detector-config
    telemetry: {smoothing: {...}}
    # or, instead of detector_config, the detector's settings inline (a mapping):
    # detector: {onnx: {layout: yolov8, score_thresh: 0.4}}
    follow: {mode: gimbal, stream_hz: 10, gimbal: {max_rate_deg_s: 30}}   # or just: follow: gimbal
    safety: {allowed_modes: [GUIDED], autopilot: auto}
    link: {link_timeout_s: 1.5}        # a fast radio: "link stale" sooner
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import signal
import sys
from pathlib import Path

from dmtrack.config import ConfigError, read_yaml

from companion.app import FOLLOW_MODES, AppConfig, parse_senders
from companion.cli.errors import CliError

log = logging.getLogger("dmtrack-companion")


def _latency_arg(text: str):
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or seconds, got {text!r}") from None


def _int_in(lo: int, hi: int | None):
    """argparse type: an integer in [lo, hi] (hi None: no upper bound); also checks --config values."""
    def parse(text) -> int:
        try:
            v = int(text) if not isinstance(text, (bool, float)) else None
        except (TypeError, ValueError):
            v = None
        if v is None or v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"expected an integer {f'in {lo}..{hi}' if hi is not None else f'>= {lo}'}, "
                                             f"got {text!r}")
        return v
    return parse


def _positive(text) -> float:
    """argparse type: a finite number > 0."""
    try:
        v = float(text) if not isinstance(text, bool) else math.nan
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dmtrack-companion",
        description="Track every object in the camera video with DMTrack and talk MAVLink to the "
                    "autopilot and ground station. A .tlog given to --mav means replay: every frame is "
                    "processed on the recording's clock; anything else is a live link.",
    )
    p.add_argument("--demo", action="store_true", help="replay the recording bundled with the package")
    p.add_argument("--recording", help="a recording folder: video.mp4, frames.csv, flight.tlog and camera.yaml fill "
                                       "--video/--frame-times/--mav/--camera; its det.txt is replayed unless --detector is given")
    p.add_argument("--config", help="YAML with any of these options (flags override it)")
    p.add_argument("--mav", help="MAVLink: udp:14550, udpout:host:port, tcp:host:port, /dev/ttyACM0,57600, or a .tlog to replay")
    p.add_argument("--video", help="video file, camera device (0, /dev/video0) or stream URL (rtsp://...)")
    p.add_argument("--frame-times", help="frames.csv (frame,unix_time) giving each frame's stamp (replays; on a "
                                         "live link a file is stamped with the wall clock as it is read)")
    p.add_argument("--loop", action="store_true", default=None, help="live: play the video file again at its end")
    p.add_argument("--camera", help="camera.yaml: intrinsics, mount {roll, pitch, yaw} deg, optional latency_s, dist "
                                    "(without it: a camera assumed from the frame size and --hfov, no mount: "
                                    "image camera-motion compensation, no geolocation, no following)")
    p.add_argument("--hfov", dest="hfov_deg", type=float, help="without --camera: the assumed horizontal field of "
                                                                "view in degrees (default 60)")
    p.add_argument("--detector", help="motion (default) | onnx:model.onnx | dets:det.txt")
    p.add_argument("--detector-config", help="detector YAML (sections motion, onnx, dets; default configs/detector.yaml)")
    p.add_argument("--tracker-config", help="tracker YAML (default configs/tracker.yaml values)")
    p.add_argument("--out", help="output folder: tracks.txt, annotated.mp4, companion.tlog, summary.json (default out)")
    p.add_argument("--cmc", choices=("auto", "telemetry", "image", "none"), help="camera-motion compensation (default auto)")
    p.add_argument("--latency", type=_latency_arg,
                   help="capture latency: seconds, or auto to estimate it online from the video against the "
                        "telemetry (default: camera.yaml latency_s when present, else auto)")
    p.add_argument("--follow", choices=FOLLOW_MODES, help="follow the selected target with the gimbal or the vehicle (default off)")
    p.add_argument("--speed", type=_positive, help="replay pacing, x real time (default: as fast as it runs)")
    p.add_argument("--no-annotate", dest="annotate", action="store_false", default=None, help="skip the annotated video")
    p.add_argument("--max-frames", type=_int_in(1, None), help="stop after this many frames")
    p.add_argument("--sysid", type=_int_in(1, 255), help="our MAVLink system id (default 1, the vehicle's)")
    p.add_argument("--compid", type=_int_in(0, 255), help="our component id (default 100, MAV_COMP_ID_CAMERA)")
    p.add_argument("--allowed-senders", nargs="+", metavar="SYSID[:COMPID]",
                   help="who may select/stop/set rates besides the own autopilot: a sysid (any component) or "
                        "sysid:compid (default 255 245: QGroundControl/MAVProxy/Mission Planner, MAVSDK)")
    p.add_argument("--heartbeat-type", choices=("camera", "onboard_controller"),
                   help="HEARTBEAT type: camera (ArduPilot CAMx_TYPE 5 finds it) or onboard_controller "
                        "(ArduPilot CAMx_TRK_ENABLE forwards tracking to it); default camera")
    p.add_argument("--beacon-sysid", type=_int_in(1, 255), help="sysid of the follow beacon = ArduPilot FOLL_SYSID (default 2)")
    p.add_argument("--signing-key", help="MAVLink 2 signing key file (32 bytes or 64 hex chars)")
    p.add_argument("--require-signing", action="store_true", default=None, help="drop unsigned commands")
    p.add_argument("--status-hz", type=_positive, help="CAMERA_TRACKING_IMAGE_STATUS rate (default 10)")
    p.add_argument("--stream", metavar="udp:HOST:PORT",
                   help="send the frames the tracker saw as H.264 RTP to the ground station (QGroundControl listens "
                        "on port 5600), advertised by VIDEO_STREAM_INFORMATION; an SDP for players in OUT/stream.sdp "
                        "(default off)")
    p.add_argument("--stream-overlay", action=argparse.BooleanOptionalAction, default=None,
                   help="draw the tracks on the stream (default on; --no-stream-overlay: the raw frames)")
    p.add_argument("--stream-width", type=_int_in(16, 8192), help="largest stream width in pixels: wider cameras are scaled down, the aspect kept (default 640)")
    p.add_argument("--stream-bitrate", type=_int_in(10_000, None), help="stream bits/s (default 2000000)")
    p.add_argument("--stream-gop", type=_int_in(1, 600), help="frames between key frames (default 15)")
    p.add_argument("--max-target-speed", dest="max_target_speed_m_s", type=_positive,
                   help="bound of the target velocity reported and followed, m/s (default 50)")
    p.add_argument("--coast-timeout", dest="coast_timeout_s", type=_positive,
                   help="report the target ACTIVE|COASTING this long after its last match, then ERROR, s (default 2)")
    p.add_argument("--lost-timeout", dest="lost_timeout_s", type=_positive,
                   help="release the selection after its target has been lost this long, s (default 10)")
    p.add_argument("--click-history", dest="click_history_s", type=float,
                   help="match a click inside no box against the boxes of the last this-many seconds: the ground "
                        "station's video and link delay (default 0 = this frame only)")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return p


def _telemetry_section(data, file: str, prefix: str):
    from mav.telemetry import telemetry_config_from_dict

    return telemetry_config_from_dict(data, file=file)


def _detector_section(data, file: str, prefix: str):
    from companion.detectors.config import detector_config_from_dict

    return detector_config_from_dict(data, source=file, prefix=prefix)


def _follow_section(data, file: str, prefix: str):
    from dmtrack.config import section_from_dict

    from companion.follow import FollowSettings

    data = {k: v for k, v in data.items() if k != "mode"}  # the mode is the --follow option
    return section_from_dict(FollowSettings, data, "follow", file)


def _dataclass_section(module: str, cls: str, key: str):
    """A section parser for a frozen dataclass taken as it is (imported when the section is used)."""
    def parse(data, file: str, prefix: str):
        from importlib import import_module

        from dmtrack.config import section_from_dict

        return section_from_dict(getattr(import_module(module), cls), data, key, file)
    return parse


#: --config sections holding nested settings: key -> (AppConfig field it fills, parser(data, file,
#: prefix) -> frozen config raising ConfigError naming file and field). A section whose key is also a
#: flag (``detector``) is a section when its value is a mapping, the flag's value otherwise.
CONFIG_SECTIONS = {
    "telemetry": ("telemetry", _telemetry_section),
    "detector": ("detector_config", _detector_section),
    "follow": ("follow_settings", _follow_section),
    "safety": ("safety", _dataclass_section("mav.follow", "SafetyConfig", "safety")),
    "link": ("link", _dataclass_section("mav.connection", "LinkConfig", "link")),
}


def config_from_args(args: argparse.Namespace) -> AppConfig:
    values: dict = {}
    sections: dict = {}
    if args.config:
        try:
            data = read_yaml(args.config)
        except ConfigError as exc:
            raise CliError(str(exc)) from None
        if not isinstance(data, dict):
            raise CliError(f"{args.config}: expected a mapping of options")
        known = {f.name for f in dataclasses.fields(AppConfig)} | {"recording"}
        unknown = sorted(str(k) for k in data if k not in known)  # YAML keys may be null or numbers
        if unknown:
            raise CliError(f"{args.config}: unknown option(s) {', '.join(unknown)}; valid: {', '.join(sorted(known))}")
        for key in CONFIG_SECTIONS:
            if isinstance(data.get(key), dict) or (key in ("telemetry", "safety", "link") and data.get(key) is not None):
                sections[key] = data.pop(key)
        if "mode" in sections.get("follow", {}):
            data["follow"] = sections["follow"]["mode"]     # follow: {mode: gimbal, ...}; --follow wins
        values.update(_checked_options(data, args.config))
    for f in dataclasses.fields(AppConfig):
        v = getattr(args, f.name, None)
        if v is not None:
            values[f.name] = v
    if isinstance(values.get("detector_config"), str):  # --detector-config FILE (or detector_config: FILE)
        from companion.detectors.config import load_detector_config

        sections.pop("detector", None)                   # the flag wins over the --config section
        try:
            values["detector_config"] = load_detector_config(values["detector_config"])
        except ConfigError as exc:
            raise CliError(str(exc)) from None
    for key, section in sections.items():
        field_name, parse = CONFIG_SECTIONS[key]
        try:
            values[field_name] = parse(section, args.config, f"{key}.")
        except ConfigError as exc:
            raise CliError(str(exc)) from None
    recording = values.pop("recording", None) or args.recording
    if args.demo:
        from companion.cli.track import demo_dir

        recording = demo_dir()
    if recording:
        rec = Path(recording)
        if not rec.is_dir():
            raise CliError(f"{rec}: no such recording folder")
        for key, name in (("video", "video.mp4"), ("frame_times", "frames.csv"), ("mav", "flight.tlog"),
                          ("camera", "camera.yaml")):
            if values.get(key) is None and (rec / name).exists():
                values[key] = str(rec / name)
        if values.get("detector") is None and (rec / "det.txt").exists():
            values["detector"] = f"dets:{rec / 'det.txt'}"  # the detections saved with the recording
    for key in ("allowed_senders", "autopilot", "gimbal"):
        if key in values and isinstance(values[key], list):
            values[key] = tuple(values[key])
    try:
        return AppConfig(**values)
    except (TypeError, ValueError) as exc:
        raise CliError(f"{args.config}: {exc}" if args.config else str(exc)) from None


def _checked_options(data: dict, path: str) -> dict:
    """--config values checked as the same flag on the command line would be (its argparse type,
    choices, on/off), so that a wrong type or range is an error naming the file and the field."""
    actions = {a.dest: a for a in build_parser()._actions}
    out = {}
    for key, v in data.items():
        a = actions.get(key)
        where = f"{path}: field '{key}'"
        if key in ("autopilot", "gimbal"):
            if not (isinstance(v, (list, tuple)) and len(v) == 2
                    and all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= 255 for x in v)):
                raise CliError(f"{where}: expected [system, component] integers in 0..255, got {v!r}")
        elif key == "allowed_senders":
            v = list(v) if isinstance(v, (list, tuple)) else [v]
            try:
                parse_senders(v)
            except ValueError as exc:
                raise CliError(f"{where}: {exc}") from None
        elif key == "telemetry" or a is None:
            pass  # telemetry: checked by telemetry_config_from_dict; AppConfig-only fields by AppConfig
        elif a.nargs == 0:  # store_true / store_false
            if not isinstance(v, bool):
                raise CliError(f"{where}: expected true or false, got {v!r}")
        elif v is not None:
            if a.type is None:
                if not isinstance(v, str):
                    raise CliError(f"{where}: expected a string, got {v!r}")
            elif isinstance(v, bool) or (a.type is int and not isinstance(v, int)) \
                    or (a.type is float and not isinstance(v, (int, float))):
                raise CliError(f"{where}: expected a number, got {v!r}")
            else:
                try:
                    v = a.type(v)
                except (argparse.ArgumentTypeError, TypeError, ValueError) as exc:
                    raise CliError(f"{where}: {exc}") from None
            if a.choices is not None and v not in a.choices:
                raise CliError(f"{where}: expected one of {', '.join(map(str, a.choices))}, got {v!r}")
        out[key] = v
    return out


def open_pipeline(cfg: AppConfig, defer_detector: bool = False):
    """Camera, video source, detector and link for a configuration (clear errors for each).

    ``defer_detector``: return a zero-argument callable that makes the detector instead (for
    ``Companion(load_in_background=True)``: models load while MAVLink is served)."""
    from dmtrack.geometry.camera import CameraConfigError, load_camera_yaml

    from companion.detectors.base import make_detector
    from companion.sources import SourceError

    if not cfg.video:
        raise CliError("no video: give --video (or --recording/--demo)")
    camera = None
    if cfg.camera:
        try:
            camera = load_camera_yaml(cfg.camera)
        except CameraConfigError as exc:
            raise CliError(str(exc)) from None
    elif cfg.cmc == "telemetry":
        raise CliError("--cmc telemetry needs --camera camera.yaml (the camera's mount on the vehicle)")
    try:
        source = open_video(cfg)
    except (SourceError, ValueError, TypeError) as exc:
        raise CliError(str(exc)) from None
    if camera is None:
        camera = assumed_camera(source, cfg.hfov_deg)
    link = None
    try:
        if cfg.mav:
            from mav.connection import LinkConfig, LinkURLError, MavLink

            try:
                link = MavLink(cfg.mav, cfg.sysid, cfg.compid, config=cfg.link or LinkConfig())
            except (LinkURLError, FileNotFoundError, ValueError, RuntimeError) as exc:
                raise CliError(f"--mav {cfg.mav}: {exc}") from None

        def detector_factory():
            try:
                return make_detector(cfg.detector, cfg.detector_config, camera=camera, safe=True)
            except (ValueError, OSError) as exc:
                raise CliError(f"detector {cfg.detector!r}: {exc}") from None

        detector = detector_factory if defer_detector else detector_factory()
    except BaseException:
        if link is not None:
            link.close()
        source.close()
        raise
    return camera, source, detector, link


def open_video(cfg: AppConfig):
    """The video source: every frame on the recording's stamps (replay), or paced like a camera
    and stamped with the wall clock as each frame is read (live on a file), or a camera/stream."""
    import time as _time

    from companion.sources import FileSource, LiveReader, make_source

    if cfg.replay:
        return make_source(cfg.video, **({"frame_times": cfg.frame_times} if cfg.frame_times else {}))
    source = make_source(cfg.video, video_start=0.0) if _is_file(cfg.video) else make_source(cfg.video)
    if not isinstance(source, FileSource):
        if cfg.loop:
            log.warning("--loop: %s is not a file; ignored", cfg.video)
        return LiveReader(source)
    if cfg.frame_times:
        log.warning("--frame-times %s ignored: on a live link the video file is played like a camera, each "
                    "frame stamped with this computer's clock as it is read", cfg.frame_times)
    reopen = (lambda: make_source(cfg.video, video_start=0.0)) if cfg.loop else None
    # started by Companion.run once the pipeline is ready: a file played live is not consumed while models load
    return LiveReader(source, paced=True, speed=cfg.speed or 1.0, stamp=_time.time, reopen=reopen, start=False)


def _is_file(spec) -> bool:
    text = str(spec)
    return Path(text).is_file() or text.startswith("file:")


def assumed_camera(source, hfov_deg: float):
    """A pinhole camera from the video's frame size and a horizontal field of view, no mount,
    no distortion; said once, with what it costs."""
    from dmtrack.geometry.camera import CameraModel

    inner = getattr(source, "source", source)
    w, h = int(inner.width), int(inner.height)
    if w <= 0 or h <= 0:
        raise CliError(f"{getattr(inner, 'path', 'the video')}: no frame size known; give --camera camera.yaml")
    camera = CameraModel.from_fov(w, h, hfov_deg)
    log.warning("no --camera: assuming a %dx%d pinhole camera with a %.0f deg horizontal field of view (fx = fy = "
                "%.1f px, centred, no lens distortion, mount unknown): camera motion from the images, no "
                "geolocation and no following until a camera.yaml gives the mount", w, h, hfov_deg, camera.fx)
    return camera


def _mark_failed(out: str | None, error: str) -> None:
    """summary.json of a run that stopped on an error says so: it is not a complete run's."""
    path = Path(out or "out") / "summary.json"
    try:
        summary = json.loads(path.read_text())
        summary.update(completed=False, error=error)
        path.write_text(json.dumps(summary, indent=2))
    except (OSError, ValueError):
        pass  # no summary was written: nothing looks complete


def _terminate(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    # SIGTERM (systemd stop, kill) ends the run like Ctrl-C: outputs closed, summary written
    signal.signal(signal.SIGTERM, _terminate)
    try:
        cfg = config_from_args(args)
    except CliError as exc:
        print(f"dmtrack-companion: error: {exc}", file=sys.stderr)
        return 2
    from companion.app import Companion, StartupError

    try:
        camera, source, detector, link = open_pipeline(cfg, defer_detector=True)
        try:
            app = Companion(cfg, camera, source, detector, link, load_in_background=True)
        except (ValueError, OSError) as exc:  # bad ids, unreadable key file, bad tracker config...
            if link is not None:
                link.close()
            source.close()
            raise CliError(str(exc)) from None
    except CliError as exc:
        print(f"dmtrack-companion: error: {exc}", file=sys.stderr)
        return 2
    def request_stop(signum, frame):   # the first signal ends the run cleanly, a second one at once
        if app.stop_requested.is_set():
            raise KeyboardInterrupt(f"signal {signum}")
        app.request_stop()

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    try:
        summary = app.run()
        if app.stop_requested.is_set():
            print("dmtrack-companion: interrupted", file=sys.stderr)
    except StartupError as exc:
        print(f"dmtrack-companion: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        summary = app.summary()
        print("dmtrack-companion: interrupted", file=sys.stderr)
    except Exception as exc:  # noqa: BLE001 - outputs and summary are already closed by run()
        from companion.sources import SourceError

        log.debug("run failed", exc_info=True)
        bad_input = isinstance(exc, SourceError)  # the video / frames.csv, named in the message
        what = str(exc) if bad_input else f"{type(exc).__name__}: {exc}"
        _mark_failed(cfg.out, what)
        print(f"dmtrack-companion: error: the run stopped: {what} (outputs so far are in {cfg.out}/, "
              f"summary.json marked \"completed\": false; -v shows the traceback)", file=sys.stderr)
        return 2 if bad_input else 1
    finally:
        if link is not None:
            link.close()
        source.close()
    lat = summary["latency_ms"]
    print(f"dmtrack-companion: {summary['frames']} frames ({summary['dropped_frames']} dropped) at "
          f"{summary['fps']:.1f} FPS, latency p50 {lat['p50']:.1f} ms, {summary['tracks_created']} tracks, "
          f"camera motion {summary['cmc_sources']}; outputs in {cfg.out}/", file=sys.stderr)
    if args.verbose:
        print(json.dumps(summary["commands"]), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
