"""`dmtrack track` — offline tracking of a saved detection file.

    dmtrack track DETS --out RESULTS [--format mot|visdrone] [--config FILE]
                  [--motion ...] [--fusion ...] [--assoc ...] [--weights FILE]
    dmtrack track --demo --out RESULTS          (the small recording bundled with the package)

With camera-motion compensation (companion/offline.py; DESIGN.md §2):

    dmtrack track DETS --out RESULTS --tlog TLOG --camera CAMERA.yaml --frame-times FRAMES.csv
                  [--video VIDEO [--video-start UNIX_TIME]] [--cmc auto|telemetry|image|none]
                  [--latency auto|lookahead|SECONDS] [--frame-clock autopilot|receive]

Poses come from the tlog (mav.logs.load_tlog_store, mav.poses.StorePoseProvider); the homography
per frame from the CMC source (dmtrack.geometry.cmc) goes to ``tracker.update(camera_motion=H)``.
``--cmc`` defaults to auto with a tlog (telemetry when fresh, image when not and a video is given,
none otherwise), image with only a video, none otherwise. Without --frame-times, frame times are
the video's PTS anchored at --video-start or the container's creation_time. ``--latency``: a value,
or auto (estimated from the video when given, else from the detections, online as dmtrack-companion
does it: 0 s until the estimate is adopted, no look at later frames), or lookahead (the same
estimate over the whole recording before tracking: a best case, for comparison); without it
camera.yaml's latency_s, else auto.
"""
from __future__ import annotations

import argparse
import configparser
import logging
import sys
import time
from importlib import resources
from pathlib import Path

from companion.cli.errors import CliError

log = logging.getLogger(__name__)


def demo_dir() -> Path:
    """The recording bundled inside the installed package (companion/data/demo)."""
    return Path(str(resources.files("companion") / "data" / "demo"))


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("track", help="track a detection file (MOTChallenge det format)",
                       description="Track objects in a saved detection file and write MOTChallenge results.")
    p.add_argument("dets", nargs="?",
                   help="detections file (frame,-1,x,y,w,h,score,cls_or_-1,-1,-1), or a folder of sequences "
                        "(<seq>/det/det.txt or <seq>/det.txt): then --out is a folder and gets <seq>.txt each")
    p.add_argument("--demo", action="store_true", help="use the detections of the bundled demo recording")
    p.add_argument("--out", required=True, help="results file to write (a folder when DETS is a folder)")
    p.add_argument("--format", choices=("mot", "visdrone"), default="mot",
                   help="results layout: MOTChallenge, or VisDrone-MOT with the class column (default mot)")
    p.add_argument("--config", help="tracker YAML (default: built-in defaults = configs/tracker.yaml)")
    p.add_argument("--motion", choices=("kalman", "lstm", "mamba", "deform"), help="motion predictor")
    p.add_argument("--fusion", choices=("none", "average", "gate"), help="how the learned prediction meets the Kalman one")
    p.add_argument("--assoc", choices=("iou", "sigma", "uam"), help="association score")
    p.add_argument("--weights", help="learned motion-model weights (default: the shipped ones)")
    p.add_argument("--frame-rate", type=float,
                   help="frames per second (default: seqinfo.ini beside DETS, else the config's)")
    p.add_argument("--class-agnostic", action="store_true", help="match detections across classes")
    p.add_argument("--skip-bad-lines", action="store_true",
                   help="skip malformed detection lines (counted and reported) instead of stopping")
    g = p.add_argument_group("camera-motion compensation (one detection file)")
    g.add_argument("--tlog", help="MAVLink telemetry log of the flight (poses for telemetry CMC)")
    g.add_argument("--camera", help="camera.yaml: intrinsics, mount, optional latency_s and dist")
    g.add_argument("--frame-times", metavar="FRAMES.csv", help="frame stamps: header frame,unix_time, one row per frame from 1")
    g.add_argument("--video", help="the video the detections came from (image CMC, auto fallback, latency from the images)")
    g.add_argument("--video-start", type=float, metavar="UNIX_TIME",
                   help="UNIX time of the video's first frame (frame times from PTS when there is no --frame-times)")
    g.add_argument("--cmc", choices=("auto", "telemetry", "image", "none"),
                   help="camera-motion source (default: auto with --tlog, image with only --video, else none)")
    g.add_argument("--latency", type=_latency_arg, metavar="auto|lookahead|SECONDS",
                   help="capture latency: exposure = frame time - latency; auto: estimated online as the app does, "
                        "lookahead: estimated over the whole recording first (default: camera.yaml latency_s, else auto)")
    g.add_argument("--frame-clock", choices=("autopilot", "receive"), default="autopilot",
                   help="clock of the frame stamps: the autopilot's UNIX time (default) or the tlog's receive time")
    return p


def _latency_arg(text: str):
    if text in ("auto", "lookahead"):
        return text
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto', 'lookahead' or seconds, got {text!r}") from None
    if not 0.0 <= v <= 2.0:
        raise argparse.ArgumentTypeError(f"latency must be in [0, 2] s, got {v!r}")
    return v


def wants_cmc(args: argparse.Namespace) -> bool:
    """True when any camera-motion option is given (the offline CMC path)."""
    return any(getattr(args, k, None) is not None for k in ("tlog", "video", "frame_times", "camera", "latency")) \
        or getattr(args, "cmc", None) not in (None, "none")


def run(args: argparse.Namespace) -> int:
    dets_path = _dets_path(args)
    if dets_path.is_dir():
        if wants_cmc(args):
            raise CliError(f"{dets_path}: --tlog/--camera/--frame-times/--video/--cmc/--latency work on one detection "
                           f"file, not a folder of sequences")
        sequences = find_sequences(dets_path)
        if not sequences:
            raise CliError(f"{dets_path}: no <seq>/det/det.txt or <seq>/det.txt inside")
        for name, path in sequences:
            track_file(args, path, Path(args.out) / f"{name}.txt")
        return 0
    track_file(args, dets_path, Path(args.out))
    return 0


def find_sequences(folder: Path) -> list[tuple[str, Path]]:
    """(name, det file) of every sequence folder inside `folder`, sorted by name."""
    found = []
    for sub in sorted(p for p in folder.iterdir() if p.is_dir()):
        for candidate in (sub / "det" / "det.txt", sub / "det.txt"):
            if candidate.is_file():
                found.append((sub.name, candidate))
                break
    return found


def track_file(args: argparse.Namespace, dets_path: Path, out_path: Path) -> None:
    from dmtrack import ConfigError, Tracker, load_tracker_config
    from dmtrack.formats.errors import FormatError
    from dmtrack.formats.mot import MotResultWriter, read_mot_detections

    try:
        table = read_mot_detections(dets_path, skip_bad_lines=args.skip_bad_lines)
    except FormatError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"{dets_path}: cannot read: {exc.strerror}") from None
    if table.skipped:
        print(f"dmtrack track: skipped {table.skipped} malformed line(s) of {dets_path}", file=sys.stderr)

    seqinfo = read_seqinfo(dets_path)
    try:
        config = load_tracker_config(
            args.config, motion=args.motion, fusion=args.fusion, assoc=args.assoc, weights=args.weights,
            frame_rate=args.frame_rate or seqinfo.get("frame_rate"),
            class_aware=False if args.class_agnostic else None,
        )
        tracker = Tracker(config)
    except (ConfigError, ValueError) as exc:
        raise CliError(str(exc)) from None

    num_frames = max(table.num_frames, seqinfo.get("num_frames", 0))
    if wants_cmc(args):
        _track_with_cmc(args, dets_path, out_path, table, num_frames, seqinfo)
        return
    from tqdm import tqdm

    started = time.perf_counter()
    tracker_seconds = 0.0
    with MotResultWriter(out_path, class_column=args.format == "visdrone") as writer:
        for frame, dets in tqdm(table.by_frame(num_frames), total=num_frames, unit="frame",
                                disable=not sys.stderr.isatty(), desc=dets_path.parent.name or "tracking"):
            t0 = time.perf_counter()
            tracks = tracker.update(dets)
            tracker_seconds += time.perf_counter() - t0
            writer.write_frame(frame, tracks)
    wall = time.perf_counter() - started
    print(
        f"dmtrack track: {num_frames} frames, {tracker.tracks_created} tracks, {writer.rows_written} rows -> {out_path} "
        f"({config.motion}+{config.fusion}, assoc {config.assoc}; tracker {1000 * tracker_seconds / max(num_frames, 1):.2f} ms/frame, "
        f"{num_frames / max(wall, 1e-9):.0f} frames/s overall)",
        file=sys.stderr,
    )


def _track_with_cmc(args, dets_path: Path, out_path: Path, table, num_frames: int, seqinfo: dict) -> None:
    """The offline CMC path: load and check the inputs (one clear error each), then companion.offline."""
    from dmtrack import ConfigError, Tracker, load_tracker_config
    from dmtrack.formats.errors import FormatError
    from dmtrack.formats.mot import MotResultWriter
    from dmtrack.geometry.camera import CameraConfigError, load_camera_yaml
    from companion.offline import OfflineError, frame_rate_of, track_offline
    from companion.sources import SourceError, read_frames_csv

    cmc = args.cmc or ("auto" if args.tlog else "image" if args.video else "none")
    if cmc == "telemetry" and not args.tlog:
        raise CliError("--cmc telemetry needs --tlog TLOG (and --camera CAMERA.yaml)")
    if cmc == "image" and not args.video:
        raise CliError("--cmc image needs --video VIDEO")
    if args.tlog and not args.camera:
        raise CliError("--tlog needs --camera CAMERA.yaml (intrinsics and mount)")
    camera = None
    if args.camera:
        try:
            camera = load_camera_yaml(args.camera)
        except CameraConfigError as exc:
            raise CliError(str(exc)) from None
    if args.video and not Path(args.video).is_file():
        raise CliError(f"{args.video}: video file not found")

    frame_times = None
    if args.frame_times:
        try:
            frame_times = read_frames_csv(args.frame_times)
        except FormatError as exc:
            raise CliError(str(exc)) from None
        if len(frame_times) < table.num_frames:
            raise CliError(f"{args.frame_times}: field 'frame': {len(frame_times)} rows, but {dets_path} has detections "
                           f"up to frame {table.num_frames}")
        num_frames = min(num_frames, len(frame_times)) if num_frames > len(frame_times) else num_frames
    elif args.tlog or args.video:
        if not args.video:
            raise CliError("--tlog needs frame times: give --frame-times FRAMES.csv, or --video VIDEO (its time stamps, "
                           "anchored by --video-start UNIX_TIME or the file's creation_time)")
        try:   # fail now, not after the latency pass, when the video has no usable time anchor
            from companion.sources import FileSource

            FileSource(args.video, video_start=args.video_start).close()
        except SourceError as exc:
            raise CliError(f"{exc}; give --frame-times FRAMES.csv or --video-start UNIX_TIME") from None

    provider = None
    if args.tlog and cmc in ("auto", "telemetry"):
        provider = _load_poses(args, frame_times)

    try:
        config = load_tracker_config(
            args.config, motion=args.motion, fusion=args.fusion, assoc=args.assoc, weights=args.weights,
            frame_rate=args.frame_rate or seqinfo.get("frame_rate") or frame_rate_of(frame_times),
            class_aware=False if args.class_agnostic else None,
        )
        tracker = Tracker(config)
    except (ConfigError, ValueError) as exc:
        raise CliError(str(exc)) from None

    try:
        with MotResultWriter(out_path, class_column=args.format == "visdrone") as writer:
            summary = track_offline(
                table, num_frames, tracker, writer, cmc_name=cmc, camera=camera, provider=provider,
                frame_times=frame_times, video=args.video, video_start=args.video_start, latency=args.latency)
    except (OfflineError, SourceError) as exc:
        raise CliError(str(exc)) from None
    counts = ", ".join(f"{k} {v}" for k, v in sorted(summary.cmc_counts.items(), key=lambda kv: -kv[1])) or "no frames"
    reasons = "; ".join(f"{k}: {v}" for k, v in sorted(summary.cmc_reasons.items(), key=lambda kv: -kv[1])[:4])
    lines = [
        f"dmtrack track: {summary.frames} frames, {summary.tracks} tracks, {summary.rows} rows -> {out_path} "
        f"({config.motion}+{config.fusion}, assoc {config.assoc}; tracker {summary.tracker_ms_per_frame:.2f} ms/frame, "
        f"{summary.frames / max(summary.wall_s, 1e-9):.0f} frames/s overall)",
        f"  camera motion ({cmc}): frames by source: {counts}; CMC {summary.cmc_ms_per_frame:.2f} ms/frame"
        + (f"; no compensation: {reasons}" if reasons else ""),
        f"  frame times: {summary.time_source}"
        + (f"; video decode {summary.decode_ms_per_frame:.2f} ms/frame" if args.video else ""),
    ]
    if summary.latency is not None:
        lines.append(f"  capture latency: {summary.latency.describe()}")
    print("\n".join(lines), file=sys.stderr)


def _load_poses(args, frame_times):
    """The tlog's TelemetryStore behind a pose provider; a clear error when it holds no attitude."""
    from mav.logs import load_tlog_store
    from mav.poses import StorePoseProvider

    path = Path(args.tlog)
    if not path.is_file():
        raise CliError(f"{path}: tlog not found")
    try:
        store = load_tlog_store(path)
    except (OSError, ValueError) as exc:
        raise CliError(f"{path}: cannot read the tlog: {exc}") from None
    rep = getattr(store, "tlog_report", None)
    rng = store.time_range()
    if rng is None:
        what = f"{rep.messages} packets, {rep.bad_data} corrupt" if rep is not None else "no packets"
        raise CliError(f"{path}: field 'ATTITUDE': no attitude samples in the tlog ({what}); a corrupt file or not a tlog?")
    if rep is not None and (rep.bad_data or rep.truncated_bytes):
        log.warning("%s: %d corrupt packet(s) skipped, %d truncated byte(s); tracking goes on with the rest",
                    path, rep.bad_data, rep.truncated_bytes)
    provider = StorePoseProvider(store, frame_clock=args.frame_clock)
    if frame_times is not None:
        a, b = provider.to_store_time(frame_times[0]), provider.to_store_time(frame_times[-1])
        if b < rng[0] or a > rng[1]:
            log.warning("%s: the frame times [%.3f, %.3f] lie outside the tlog's attitude [%.3f, %.3f]; no telemetry "
                        "compensation (wrong --frame-clock, or a tlog of another flight?)", path, a, b, rng[0], rng[1])
    return provider


def _dets_path(args: argparse.Namespace) -> Path:
    if args.demo:
        if args.dets:
            raise CliError("give either DETS or --demo, not both")
        path = demo_dir() / "det.txt"
        if not path.is_file():
            raise CliError(f"the bundled demo detections are missing from the installation ({path})")
        return path
    if not args.dets:
        raise CliError("DETS is required (or --demo for the bundled recording)")
    path = Path(args.dets)
    if not path.exists():
        raise CliError(f"{path}: no such detection file or folder")
    return path


def read_seqinfo(dets_path: Path) -> dict:
    """frame rate / length from a MOTChallenge seqinfo.ini beside the file or one folder up."""
    for folder in (dets_path.parent, dets_path.parent.parent):
        ini = folder / "seqinfo.ini"
        if ini.is_file():
            parser = configparser.ConfigParser()
            try:
                parser.read(ini)
                seq = parser["Sequence"]
                return {"frame_rate": float(seq.get("frameRate", 0)) or None,
                        "num_frames": int(seq.get("seqLength", 0))}
            except (configparser.Error, KeyError, ValueError) as exc:
                log.warning("%s: ignored (%s)", ini, exc)
    return {}
