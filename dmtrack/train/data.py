"""Ground-truth tracks for training from `KIND:PATH` specs.

KIND  PATH
mot       a sequence folder (gt/gt.txt), a gt file, or a folder of sequence folders
visdrone  an annotations .txt file or a folder of them (categories 0 and 11 and score-0 rows dropped)
uavdt     a *_gt_whole.txt / *_gt.txt file or a folder holding them
sim       a recording (gt/gt.txt) or a folder of recordings made by `dmtrack-sim`

Each object id becomes one track per run of consecutive frames (a frame gap splits it); tracks
shorter than MIN_TRACK frames are dropped.

With ``observed=True`` (mot / sim recordings holding a det.txt beside gt/), every ground-truth box
gets the detection the recording's detector model produced for it: per frame, det.txt rows and gt
boxes are matched one-to-one by maximum IoU (>= OBS_IOU, Hungarian); an unmatched gt box is a
miss (NaN). Tracks are then (L, 8) [gt cx, cy, a, h, observed cx, cy, a, h]
(dmtrack.train.windows reads the misses and the detector's own jitter from them).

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
OBS_IOU = 0.5  # a detection counts as the observation of a gt box at this IoU or more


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


def observed_boxes(frame: np.ndarray, xyxy: np.ndarray, det_path: Path) -> np.ndarray:
    """The det.txt box matched to every gt row (module docstring) -> (N, 4) xyxy, NaN where missed."""
    from dmtrack.association import assign
    from dmtrack.boxes import iou_matrix
    from dmtrack.formats import read_mot_detections

    dets = read_mot_detections(det_path)
    out = np.full((len(frame), 4), np.nan)
    by_frame = {f: np.flatnonzero(dets.frame == f) for f in np.unique(dets.frame)}
    for f in np.unique(frame):
        rows, cand = np.flatnonzero(frame == f), by_frame.get(f)
        if cand is None or not len(cand):
            continue
        iou = iou_matrix(xyxy[rows], dets.xyxy[cand])
        pairs, _, _ = assign(iou, iou >= OBS_IOU)
        out[rows[pairs[:, 0]]] = dets.xyxy[cand[pairs[:, 1]]]
    return out


def tracks_from_rows(frame: np.ndarray, ids: np.ndarray, xyxy: np.ndarray, min_len: int = MIN_TRACK,
                     obs: np.ndarray | None = None) -> list[np.ndarray]:
    """Split rows into per-id runs of consecutive frames -> list of states (L, 4), or (L, 8)
    [gt state, observed state (NaN: missed)] when obs (N, 4) xyxy per row is given."""
    out = []
    order = np.lexsort((frame, ids))
    frame, ids, states = frame[order], ids[order], xyxy_to_state(xyxy[order])
    if obs is not None:
        o = obs[order]
        ok = np.isfinite(o).all(1)
        obs_states = np.full_like(states, np.nan)
        obs_states[ok] = xyxy_to_state(o[ok])
        states = np.concatenate([states, obs_states], axis=1)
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


def load_tracks(specs: list[str], observed: bool = False) -> tuple[list[np.ndarray], list[str]]:
    """-> (tracks, files used). Raises DataError on a bad spec, missing data or evaluation data.
    observed: (L, 8) tracks with the recording's detections (module docstring)."""
    tracks, used = [], []
    for spec in specs:
        kind, path = parse_spec(spec)
        for f in _files(kind, path):
            check_split(kind, f)
            try:
                rows = _read(kind, f)
                obs = None
                if observed:
                    det = (f.parent.parent if f.parent.name == "gt" else f.parent) / "det.txt"
                    if kind not in ("mot", "sim") or not det.is_file():
                        raise DataError(f"{f}: observed=True needs a det.txt beside gt/ ({det} not found)")
                    obs = observed_boxes(rows[0], rows[2], det)
                tracks += tracks_from_rows(*rows, obs=obs)
            except ValueError as exc:  # FormatError is a ValueError naming file and line
                raise DataError(str(exc)) from exc
            used.append(str(f))
    if not tracks:
        raise DataError(f"no track of {MIN_TRACK}+ consecutive frames in {', '.join(specs)}")
    return tracks, used
