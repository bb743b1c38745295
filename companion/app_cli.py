"""`dmtrack-companion` — the companion app's command line.

    dmtrack-companion --mav udp:14550 --video cam.mp4                              (live, any video)
    dmtrack-companion --mav udp:14550 --video cam.mp4 --camera camera.yaml        (live, known camera)
    dmtrack-companion --mav flight.tlog --video video.mp4 --camera camera.yaml    (replay)
    dmtrack-companion --demo                                                       (bundled recording)

Every flag can also come from a YAML file (`--config companion.yaml`, keys = flag names with
underscores, e.g. `status_hz: 10`); flags given on the command line win.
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
    p.add_argument("--frame-times", help="frames.csv (frame,unix_time) giving each frame's stamp (replays; on a "
                                         "live link a file is stamped with the wall clock as it is read)")
    p.add_argument("--loop", action="store_true", default=None, help="live: play the video file again at its end")
    p.add_argument("--camera", help="camera.yaml: intrinsics, mount {roll, pitch, yaw} deg, optional latency_s, dist "
                                    "(without it: a camera assumed from the frame size and --hfov, no mount: "
                                    "image camera-motion compensation, no geolocation, no following)")
    p.add_argument("--hfov", dest="hfov_deg", type=float, help="without --camera: the assumed horizontal field of "
                                                                "view in degrees (default 60)")
    p.add_argument("--detector", help="motion (default) | onnx:model.onnx | dets:det.txt")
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
    p.add_argument("--max-target-speed", dest="max_target_speed_m_s", type=float,
                   help="bound of the target velocity reported and followed, m/s (default 50)")
    p.add_argument("--coast-timeout", dest="coast_timeout_s", type=float,
                   help="report the target ACTIVE|COASTING this long after its last match, then ERROR, s (default 2)")
    p.add_argument("--lost-timeout", dest="lost_timeout_s", type=float,
                   help="release the selection after its target has been lost this long, s (default 10)")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return p


def config_from_args(args: argparse.Namespace) -> AppConfig:
    values: dict = {}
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
        values.update(data)
    for f in dataclasses.fields(AppConfig):
        v = getattr(args, f.name, None)
        if v is not None:
            values[f.name] = v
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
    if values.get("telemetry") is not None:
        from mav.telemetry import telemetry_config_from_dict

        try:
            values["telemetry"] = telemetry_config_from_dict(values["telemetry"], file=args.config)
        except ConfigError as exc:
            raise CliError(str(exc)) from None
    try:
        return AppConfig(**values)
    except (TypeError, ValueError) as exc:
        raise CliError(str(exc)) from None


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
            from mav.connection import LinkURLError, MavLink

            try:
                link = MavLink(cfg.mav, cfg.sysid, cfg.compid)
            except (LinkURLError, FileNotFoundError, ValueError, RuntimeError) as exc:
                raise CliError(f"--mav {cfg.mav}: {exc}") from None

        def detector_factory():
            try:
                return make_detector(cfg.detector, camera=camera, safe=True)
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
    try:
        summary = app.run()
    except StartupError as exc:
        print(f"dmtrack-companion: error: {exc}", file=sys.stderr)
        return 2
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
