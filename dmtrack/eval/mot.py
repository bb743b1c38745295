"""MOTChallenge evaluation with TrackEval's metrics (HOTA, CLEAR, Identity).

Layouts (``gt_path`` / ``res_path`` may be files, for one sequence, or folders):

  GT/<seq>/gt/gt.txt  or  GT/<seq>/gt.txt  (or GT/<seq>.txt)     RESULTS/<seq>.txt
  GT/<seq>/seqinfo.ini  (optional, [Sequence] seqLength and frameRate)

A folder that itself holds gt/gt.txt or gt.txt is one sequence named after the folder. The frame
count T comes from seqinfo.ini beside the gt (in its folder or the folder above gt/), else from the
largest frame in the gt and result files. Rows past T are dropped with a warning. A missing
result file for a gt sequence is scored as an empty result (warning).

Preprocessing as TrackEval's MotChallenge2DBox:
- MOT16/17 gt (9 columns, a class column): tracker boxes matched (Hungarian at IoU >= 0.5) to gt
  boxes of the distractor classes (2 person_on_vehicle, 7 static_person, 8 distractor,
  12 reflection) are removed; only gt boxes with class 1 (pedestrian) and conf != 0 are scored.
- MOT15 gt (10 or 7 columns, no class): gt boxes with conf != 0 are scored, nothing else.
Tracker classes are ignored. CLEAR and Identity match at IoU >= 0.5; HOTA averages alpha
0.05..0.95.
"""
from __future__ import annotations

import configparser
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dmtrack.eval import metrics
from dmtrack.eval.errors import EvalError
from dmtrack.eval.result import EvalResult
from dmtrack.formats.mot import read_mot_results
from dmtrack.formats.table import FrameTable

log = logging.getLogger(__name__)

PEDESTRIAN = 1
DISTRACTOR_CLASSES = (2, 7, 8, 12)  # person_on_vehicle, static_person, distractor, reflection


@dataclass(frozen=True)
class SequenceFiles:
    """One sequence to evaluate: its name, gt file, result file (None = missing), seqinfo values."""

    name: str
    gt: Path
    res: Path | None
    num_frames: int | None = None
    frame_rate: float | None = None


def evaluate_mot(gt_path: str | Path, res_path: str | Path) -> EvalResult:
    """Score MOT results against MOT ground truth; see the module docstring for layouts.

    Returns EvalResult with one entry per gt sequence and "combined" over all of them.
    Raises FormatError for a malformed file, EvalError for unusable inputs, FileNotFoundError
    when gt_path does not exist.
    """
    sequences = find_mot_sequences(gt_path, res_path)
    raw, scores, info = {}, {}, {}
    for seq in sequences:
        gt = read_mot_results(seq.gt)
        res = read_mot_results(seq.res) if seq.res is not None else FrameTable.empty()
        num_frames = seq.num_frames or max(gt.num_frames, res.num_frames)
        raw[seq.name] = metrics.score(mot_sequence_data(gt, res, num_frames, seq.name))
        scores[seq.name] = metrics.summary(raw[seq.name])
        info[seq.name] = {"gt": str(seq.gt), "res": None if seq.res is None else str(seq.res),
                          "num_frames": num_frames, "frame_rate": seq.frame_rate,
                          "gt_columns": gt.columns}
    combined = metrics.summary(metrics.combine(raw))
    return EvalResult("mot", scores, combined, info=info)


def mot_sequence_data(gt: FrameTable, res: FrameTable, num_frames: int, name: str = "") -> dict:
    """TrackEval data dict of one MOT sequence, with MOTChallenge preprocessing (module docstring)."""
    metrics.check_unique_ids(gt, f"{name} gt {gt.source}".strip())
    metrics.check_unique_ids(res, f"{name} results {res.source}".strip())
    gt, res = clip_frames(gt, num_frames, name), clip_frames(res, num_frames, name)
    marked = gt.score.astype(int) != 0  # TrackEval's "zero_marked": int(conf) == 0 is not scored
    if gt.columns == 9:  # MOT16/17: a class column
        scored = marked & (gt.cls == PEDESTRIAN)
        distractor = np.isin(gt.cls, DISTRACTOR_CLASSES)
    else:
        scored, distractor = marked, None
    return metrics.sequence_data(gt, res, num_frames, scored, distractor)


def clip_frames(table: FrameTable, num_frames: int, name: str = "") -> FrameTable:
    """Drop rows with frame > num_frames (warning)."""
    late = table.frame > num_frames
    if late.any():
        log.warning("%s: %d rows of %s are past the last frame %d and are ignored",
                    name, int(late.sum()), table.source or "the table", num_frames)
        return table.select(~late)
    return table


def find_mot_sequences(gt_path: str | Path, res_path: str | Path) -> list[SequenceFiles]:
    """Pair each gt sequence with its result file (None when missing, with a warning)."""
    gt_path, res_path = Path(gt_path), Path(res_path)
    if not gt_path.exists():
        raise FileNotFoundError(f"ground truth {gt_path} does not exist")
    gt_files = _mot_gt_files(gt_path)
    out = []
    for name, gt_file in gt_files.items():
        if res_path.is_file():
            if len(gt_files) > 1:
                raise EvalError(f"{res_path} is one result file but {gt_path} holds {len(gt_files)} "
                                f"sequences; pass a results folder with <seq>.txt files")
            res = res_path
        else:
            res = res_path / f"{name}.txt"
            if not res.is_file():
                log.warning("%s: no result file %s; scored as an empty result", name, res)
                res = None
        num_frames, frame_rate = read_seqinfo(gt_file)
        out.append(SequenceFiles(name, gt_file, res, num_frames, frame_rate))
    if res_path.is_dir():
        extra = sorted(p.stem for p in res_path.glob("*.txt") if p.stem not in gt_files)
        if extra:
            log.warning("result files without ground truth are ignored: %s", ", ".join(extra))
    elif not res_path.exists():
        log.warning("results %s do not exist; every sequence is scored as an empty result", res_path)
    return out


def _gt_in(folder: Path) -> Path | None:
    for candidate in (folder / "gt" / "gt.txt", folder / "gt.txt"):
        if candidate.is_file():
            return candidate
    return None


def _mot_gt_files(gt_path: Path) -> dict[str, Path]:
    """Sequence name -> gt file, in name order."""
    if gt_path.is_file():
        return {_sequence_name(gt_path): gt_path}
    single = _gt_in(gt_path)
    if single is not None:
        return {gt_path.name: single}
    found = {d.name: f for d in sorted(gt_path.iterdir()) if d.is_dir() and (f := _gt_in(d)) is not None}
    if not found:
        found = {f.stem: f for f in sorted(gt_path.glob("*.txt"))}
    if not found:
        raise EvalError(f"{gt_path}: no ground truth found (expected <seq>/gt/gt.txt, <seq>/gt.txt or <seq>.txt)")
    return found


def _sequence_name(gt_file: Path) -> str:
    """GT/<seq>/gt/gt.txt and GT/<seq>/gt.txt -> <seq>; other files -> their stem."""
    if gt_file.name != "gt.txt":
        return gt_file.stem
    folder = gt_file.parent.parent if gt_file.parent.name == "gt" else gt_file.parent
    return folder.name or gt_file.stem


def read_seqinfo(gt_file: Path) -> tuple[int | None, float | None]:
    """(seqLength, frameRate) from the seqinfo.ini beside a gt file, or (None, None)."""
    folders = [gt_file.parent] + ([gt_file.parent.parent] if gt_file.parent.name == "gt" else [])
    for folder in folders:
        ini = folder / "seqinfo.ini"
        if ini.is_file():
            return _parse_seqinfo(ini)
    return None, None


def _parse_seqinfo(ini: Path) -> tuple[int | None, float | None]:
    parser = configparser.ConfigParser()
    try:
        parser.read(ini, encoding="utf-8")
    except configparser.Error as exc:
        raise EvalError(f"{ini}: not a valid ini file ({exc})") from exc
    if not parser.has_section("Sequence"):
        raise EvalError(f"{ini}: missing section [Sequence]")
    section = parser["Sequence"]
    values: list[float | None] = []
    for key, kind in (("seqLength", int), ("frameRate", float)):
        text = section.get(key)
        if text is None:
            values.append(None)
            continue
        try:
            value = kind(text)
        except ValueError:
            raise EvalError(f"{ini}: field {key} {text!r} is not a number") from None
        if value <= 0:
            raise EvalError(f"{ini}: field {key} {text!r} must be > 0")
        values.append(value)
    return values[0], values[1]
