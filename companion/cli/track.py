"""`dmtrack track` — offline tracking of a saved detection file.

    dmtrack track DETS --out RESULTS [--format mot|visdrone] [--config FILE]
                  [--motion ...] [--fusion ...] [--assoc ...] [--weights FILE]
    dmtrack track --demo --out RESULTS          (the small recording bundled with the package)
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
    return p


def run(args: argparse.Namespace) -> int:
    dets_path = _dets_path(args)
    if dets_path.is_dir():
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
