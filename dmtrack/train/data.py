"""Ground-truth tracks for training from `KIND:PATH` specs.

KIND  PATH
mot       a sequence folder (gt/gt.txt), a gt file, or a folder of sequence folders
visdrone  an annotations .txt file or a folder of them (categories 0 and 11 and score-0 rows dropped)
uavdt     a *_gt_whole.txt / *_gt.txt file or a folder holding them
sim       a recording (gt/gt.txt) or a folder of recordings made by `dmtrack-sim`

Each object id becomes one track per run of consecutive frames (a frame gap splits it); tracks
shorter than MIN_TRACK frames are dropped.

The split (:mod:`dmtrack.splits`) is enforced here: the MOT15 TUD sequences are evaluation data,
and a generated recording (``meta.json`` from ``companion.sim``, whatever KIND it is passed as)
must have a seed in the ``train`` range; tune, test and out-of-range seeds are refused, naming
the recording. ``sim:`` data must carry that meta.json (its split cannot be known otherwise).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from dmtrack.boxes import xyxy_to_state
from dmtrack.splits import EVAL_ONLY, SPLITS, recording_seed, recording_split

KINDS = ("mot", "visdrone", "uavdt", "sim")
MIN_TRACK = 3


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


def check_split(kind: str, f: Path) -> None:
    """DataError unless the recording holding gt file ``f`` may be trained on (module docstring)."""
    if any(name in part for part in f.resolve().parts for name in EVAL_ONLY):
        raise DataError(f"{f}: MOT15 {'/'.join(EVAL_ONLY)} is evaluation data; never train on it")
    if kind not in ("mot", "sim"):
        return
    root = f.parent.parent if f.parent.name == "gt" else f.parent
    try:
        split = recording_split(root)
    except ValueError as exc:  # a generated recording with a seed in no split, or a bad meta.json
        raise DataError(f"recording {root}: {exc}; training takes train seeds "
                        f"{SPLITS['train'][0]}–{SPLITS['train'][1]} only") from exc
    if split in ("tune", "test"):
        raise DataError(f"recording {root}: seed {recording_seed(root)} is in the {split} split; training never "
                        f"sees tune or test (train seeds are {SPLITS['train'][0]}–{SPLITS['train'][1]}, dmtrack/splits.py)")
    if kind == "sim" and split is None:
        raise DataError(f"recording {root}: no meta.json from companion.sim, so its seed and split are unknown; "
                        f"regenerate it with dmtrack-sim (train seeds {SPLITS['train'][0]}–{SPLITS['train'][1]})")


def load_tracks(specs: list[str]) -> tuple[list[np.ndarray], list[str]]:
    """-> (tracks, files used). Raises DataError on a bad spec, missing data or evaluation data."""
    tracks, used = [], []
    for spec in specs:
        kind, path = parse_spec(spec)
        for f in _files(kind, path):
            check_split(kind, f)
            try:
                tracks += tracks_from_rows(*_read(kind, f))
            except ValueError as exc:  # FormatError is a ValueError naming file and line
                raise DataError(str(exc)) from exc
            used.append(str(f))
    if not tracks:
        raise DataError(f"no track of {MIN_TRACK}+ consecutive frames in {', '.join(specs)}")
    return tracks, used
