"""`dmtrack-companion` — the companion app's command line.

    dmtrack-companion --mav udp:14550 --video cam.mp4 --camera camera.yaml        (live)
    dmtrack-companion --mav flight.tlog --video video.mp4 --camera camera.yaml    (replay)
    dmtrack-companion --demo                                                       (bundled recording)

Every flag can also come from a YAML file (`--config companion.yaml`, keys = flag names with
underscores, e.g. `status_hz: 10`); flags given on the command line win. Nested settings are
sections of that file (``CONFIG_SECTIONS``): ``telemetry:`` (mav.telemetry.TelemetryConfig) and
``detector:`` (the sections of configs/detector.yaml: ``motion:``, ``onnx:``, ``dets:``), e.g.

    detector: onnx:yolo11n.onnx        # a string: the detector spec, as --detector
    detector_config: my_detector.yaml  # a file, as --detector-config
    telemetry: {smoothing: {...}}
    # or, instead of detector_config, the detector's settings inline (a mapping):
    # detector: {onnx: {layout: yolov8, score_thresh: 0.4}}
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import signal
import sys
from pathlib import Path

from dmtrack.config import ConfigError, read_yaml

from companion.app import FOLLOW_MODES, AppConfig
from companion.cli.errors import CliError

log = logging.getLogger("dmtrack-companion")


def _latency_arg(text: str):
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or seconds, got {text!r}") from None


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
    p.add_argument("--frame-times", help="frames.csv (frame,unix_time) giving each frame's stamp")
    p.add_argument("--camera", help="camera.yaml: intrinsics, mount {roll, pitch, yaw} deg, optional latency_s, dist")
    p.add_argument("--detector", help="motion (default) | onnx:model.onnx | dets:det.txt")
    p.add_argument("--detector-config", help="detector YAML (sections motion, onnx, dets; default configs/detector.yaml)")
    p.add_argument("--tracker-config", help="tracker YAML (default configs/tracker.yaml values)")
    p.add_argument("--out", help="output folder: tracks.txt, annotated.mp4, companion.tlog, summary.json (default out)")
    p.add_argument("--cmc", choices=("auto", "telemetry", "image", "none"), help="camera-motion compensation (default auto)")
    p.add_argument("--latency", type=_latency_arg,
                   help="capture latency: seconds, or auto to estimate it online from the video against the "
                        "telemetry (default: camera.yaml latency_s when present, else auto)")
    p.add_argument("--follow", choices=FOLLOW_MODES, help="follow the selected target with the gimbal or the vehicle (default off)")
    p.add_argument("--speed", type=float, help="replay pacing, x real time (default: as fast as it runs)")
    p.add_argument("--no-annotate", dest="annotate", action="store_false", default=None, help="skip the annotated video")
    p.add_argument("--max-frames", type=int, help="stop after this many frames")
    p.add_argument("--sysid", type=int, help="our MAVLink system id (default 1, the vehicle's)")
    p.add_argument("--compid", type=int, help="our component id (default 100, MAV_COMP_ID_CAMERA)")
    p.add_argument("--allowed-senders", nargs="+", metavar="SYSID[:COMPID]",
                   help="who may select/follow/stop: a sysid (any component) or sysid:compid (default 255)")
    p.add_argument("--beacon-sysid", type=int, help="sysid of the follow beacon = ArduPilot FOLL_SYSID (default 2)")
    p.add_argument("--signing-key", help="MAVLink 2 signing key file (32 bytes or 64 hex chars)")
    p.add_argument("--require-signing", action="store_true", default=None, help="drop unsigned commands")
    p.add_argument("--status-hz", type=float, help="CAMERA_TRACKING_IMAGE_STATUS rate (default 10)")
    p.add_argument("--stream", metavar="udp:HOST:PORT",
                   help="send the frames the tracker saw as H.264 RTP to the ground station (QGroundControl listens "
                        "on port 5600), advertised by VIDEO_STREAM_INFORMATION; an SDP for players in OUT/stream.sdp "
                        "(default off)")
    p.add_argument("--stream-overlay", action=argparse.BooleanOptionalAction, default=None,
                   help="draw the tracks on the stream (default on; --no-stream-overlay: the raw frames)")
    p.add_argument("--stream-width", type=int, help="stream width in pixels, the aspect kept (default: the camera's)")
    p.add_argument("--stream-bitrate", type=int, help="stream bits/s (default 2000000)")
    p.add_argument("--stream-gop", type=int, help="frames between key frames (default 15)")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return p


def _telemetry_section(data, file: str, prefix: str):
    from mav.telemetry import telemetry_config_from_dict

    return telemetry_config_from_dict(data, file=file)


def _detector_section(data, file: str, prefix: str):
    from companion.detectors.config import detector_config_from_dict

    return detector_config_from_dict(data, source=file, prefix=prefix)


#: --config sections holding nested settings: key -> (AppConfig field it fills, parser(data, file,
#: prefix) -> frozen config raising ConfigError naming file and field). A section whose key is also a
#: flag (``detector``) is a section when its value is a mapping, the flag's value otherwise.
CONFIG_SECTIONS = {
    "telemetry": ("telemetry", _telemetry_section),
    "detector": ("detector_config", _detector_section),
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
        unknown = sorted(set(data) - known)
        if unknown:
            raise CliError(f"{args.config}: unknown option(s) {', '.join(unknown)}; valid: {', '.join(sorted(known))}")
        for key in CONFIG_SECTIONS:
            if isinstance(data.get(key), dict) or (key == "telemetry" and data.get(key) is not None):
                sections[key] = data.pop(key)
        values.update(data)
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
        raise CliError(str(exc)) from None


def open_pipeline(cfg: AppConfig):
    """Camera, video source, detector and link for a configuration (clear errors for each)."""
    from dmtrack.geometry.camera import CameraConfigError, load_camera_yaml

    from companion.detectors.base import make_detector
    from companion.sources import LiveReader, SourceError, make_source

    if not cfg.video:
        raise CliError("no video: give --video (or --recording/--demo)")
    if not cfg.camera:
        raise CliError("no camera model: give --camera camera.yaml (intrinsics and mount)")
    try:
        camera = load_camera_yaml(cfg.camera)
    except CameraConfigError as exc:
        raise CliError(str(exc)) from None
    try:
        source = make_source(cfg.video, **({"frame_times": cfg.frame_times} if cfg.frame_times else {}))
    except (SourceError, ValueError, TypeError) as exc:
        raise CliError(str(exc)) from None
    if not cfg.replay and getattr(source, "live", False) is False:
        # a file played like a camera, from its first frame once the app runs (Companion.run starts it),
        # however long the start-up takes (seconds on a loaded machine: the whole file was "missed")
        source = LiveReader(source, paced=True, speed=cfg.speed or 1.0, start=False)
    elif not cfg.replay:
        source = LiveReader(source)
    try:
        detector = make_detector(cfg.detector, cfg.detector_config, camera=camera, safe=True)
    except (ValueError, OSError) as exc:
        raise CliError(f"detector {cfg.detector!r}: {exc}") from None
    link = None
    if cfg.mav:
        from mav.connection import LinkURLError, MavLink

        try:
            link = MavLink(cfg.mav, cfg.sysid, cfg.compid)
        except (LinkURLError, FileNotFoundError, ValueError, RuntimeError) as exc:
            raise CliError(f"--mav {cfg.mav}: {exc}") from None
    return camera, source, detector, link


def _terminate(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        cfg = config_from_args(args)
        camera, source, detector, link = open_pipeline(cfg)
    except CliError as exc:
        print(f"dmtrack-companion: error: {exc}", file=sys.stderr)
        return 2
    from companion.app import Companion

    try:
        app = Companion(cfg, camera, source, detector, link)
    except (ValueError, OSError) as exc:  # bad ids, unreadable key file, bad tracker config...
        print(f"dmtrack-companion: error: {exc}", file=sys.stderr)
        return 2
    # SIGTERM (systemd stop, kill) ends the run like Ctrl-C: outputs closed, summary written
    signal.signal(signal.SIGTERM, _terminate)
    try:
        summary = app.run()
    except KeyboardInterrupt:
        summary = app.summary()
        print("dmtrack-companion: interrupted", file=sys.stderr)
    except Exception as exc:  # noqa: BLE001 - outputs and summary are already closed by run()
        log.debug("run failed", exc_info=True)
        print(f"dmtrack-companion: error: the run stopped: {type(exc).__name__}: {exc} "
              f"(outputs so far are in {cfg.out}/; -v shows the traceback)", file=sys.stderr)
        return 1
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
