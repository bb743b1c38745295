"""Ground-truth tracks for training from `KIND:PATH` specs.

KIND  PATH
mot       a sequence folder (gt/gt.txt), a gt file, or a folder of sequence folders
visdrone  an annotations .txt file or a folder of them (categories 0 and 11 and score-0 rows dropped)
uavdt     a *_gt_whole.txt / *_gt.txt file or a folder holding them
sim       a recording (gt/gt.txt) or a folder of recordings made by `dmtrack-sim`

Each object id becomes one track per run of consecutive frames (a frame gap splits it); tracks
shorter than MIN_TRACK frames are dropped. The MOT15 TUD sequences are evaluation data and are
refused.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from dmtrack.boxes import xyxy_to_state

KINDS = ("mot", "visdrone", "uavdt", "sim")
MIN_TRACK = 3
EVAL_ONLY = ("TUD-Campus", "TUD-Stadtmitte")  # MOT15 pair kept for evaluation: never train on it


class DataError(ValueError):
    """A bad --data spec or an unusable data folder; the message names it."""


def parse_spec(spec: str) -> tuple[str, Path]:
    kind, sep, path = spec.partition(":")
    if not sep or kind not in KINDS or not path:
        raise DataError(f"--data {spec!r}: expected KIND:PATH with KIND one of {', '.join(KINDS)}")
    return kind, Path(path)


def _files(kind: str, path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise DataError(f"{kind}:{path}: no such file or folder")
    if kind in ("mot", "sim"):
        if (path / "gt" / "gt.txt").is_file():
            return [path / "gt" / "gt.txt"]
        files = sorted(path.glob("*/gt/gt.txt"))
    elif kind == "visdrone":
        files = sorted((path / "annotations").glob("*.txt")) if (path / "annotations").is_dir() else sorted(path.glob("*.txt"))
    else:
        files = sorted(path.rglob("*_gt_whole.txt")) or sorted(path.rglob("*_gt.txt"))
    if not files:
        raise DataError(f"{kind}:{path}: no ground-truth files found")
    return files


def _read(kind: str, f: Path):
    """-> (frame (N,), id (N,), xyxy (N, 4)) rows to keep."""
    from dmtrack.formats import read_mot_gt, read_uavdt, read_visdrone

    if kind in ("mot", "sim"):
        t = read_mot_gt(f)
        keep = t.score != 0  # MOT16/17: conf 0 = not to evaluate
    elif kind == "visdrone":
        t = read_visdrone(f)
        keep = (t.cls != 0) & (t.cls != 11) & (t.score != 0)
    else:
        t = read_uavdt(f)
        keep = np.ones(len(t.frame), dtype=bool)
    return t.frame[keep], t.id[keep], t.xyxy[keep]


def tracks_from_rows(frame: np.ndarray, ids: np.ndarray, xyxy: np.ndarray, min_len: int = MIN_TRACK) -> list[np.ndarray]:
    """Split rows into per-id runs of consecutive frames -> list of states (L, 4)."""
    out = []
    order = np.lexsort((frame, ids))
    frame, ids, states = frame[order], ids[order], xyxy_to_state(xyxy[order])
    breaks = np.nonzero((np.diff(ids) != 0) | (np.diff(frame) != 1))[0] + 1
    for seg in np.split(np.arange(len(frame)), breaks):
        if len(seg) >= min_len:
            out.append(states[seg])
    return out


def load_tracks(specs: list[str]) -> tuple[list[np.ndarray], list[str]]:
    """-> (tracks, files used). Raises DataError on a bad spec, missing data or evaluation data."""
    tracks, used = [], []
    for spec in specs:
        kind, path = parse_spec(spec)
        for f in _files(kind, path):
            if any(name in part for part in f.resolve().parts for name in EVAL_ONLY):
                raise DataError(f"{f}: MOT15 {'/'.join(EVAL_ONLY)} is evaluation data; never train on it")
            try:
                tracks += tracks_from_rows(*_read(kind, f))
            except ValueError as exc:  # FormatError is a ValueError naming file and line
                raise DataError(str(exc)) from exc
            used.append(str(f))
    if not tracks:
        raise DataError(f"no track of {MIN_TRACK}+ consecutive frames in {', '.join(specs)}")
    return tracks, used
