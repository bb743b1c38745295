"""MOTChallenge text files: detections, tracker results and ground truth.

Layouts (one box per line, comma-separated, frames and ids from 1, boxes as x, y, w, h in pixels
with (x, y) the top-left corner):

  det, 10 columns      frame,-1,x,y,w,h,score,cls,-1,-1   cls >= 0 is a class id; -1 = one class -> 0
  det, 7 columns       frame,-1,x,y,w,h,score             one class -> 0
  results / MOT15 gt   frame,id,x,y,w,h,conf,-1,-1,-1     (columns 8-10: MOT15 world x,y,z, unused)
  MOT16/17 gt, 9 cols  frame,id,x,y,w,h,conf,cls,vis      conf 0 = "do not evaluate"; cls 1 = pedestrian
  results, 7 columns   frame,id,x,y,w,h,conf

Readers return a `FrameTable` (corners in `xyxy`); ``cls`` of results and MOT15 gt is -1. Any
malformed line (wrong column count, a token that is not a number, NaN/inf, a non-integer frame/id/
class, frame < 1, negative width or height) raises `FormatError` naming file, line and field;
with ``skip_bad_lines=True`` such lines are dropped, counted in ``table.skipped`` and one warning is
logged. Empty files give an empty table.

Writers: `write_mot_results` writes a whole file atomically (temporary file + rename);
`MotResultWriter` appends frame by frame, each frame as complete lines followed by a flush, so a
crash never leaves a torn last record. Floats are written with 2 decimals.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

import numpy as np

from dmtrack.boxes import xywh_to_xyxy
from dmtrack.formats.table import FrameTable, Layout, parse_rows
from dmtrack.types import Track

_BOX = {0: 1.0, 4: 0.0, 5: 0.0}  # frame >= 1, w >= 0, h >= 0

DET_LAYOUTS = {
    10: Layout(("frame", "id", "x", "y", "w", "h", "score", "cls", "unused", "unused"), (0, 1, 7), _BOX),
    7: Layout(("frame", "id", "x", "y", "w", "h", "score"), (0, 1), _BOX),
}
MOT_LAYOUTS = {
    10: Layout(("frame", "id", "x", "y", "w", "h", "conf", "x_world", "y_world", "z_world"), (0, 1), _BOX),
    9: Layout(("frame", "id", "x", "y", "w", "h", "conf", "cls", "visibility"), (0, 1, 7), _BOX),
    7: Layout(("frame", "id", "x", "y", "w", "h", "conf"), (0, 1), _BOX),
}


def _table(values: np.ndarray, score: np.ndarray, cls: np.ndarray, path, ncols: int, skipped: int,
           extra: dict | None = None) -> FrameTable:
    """FrameTable from parsed (N, C) values whose first 6 columns are frame,id,x,y,w,h."""
    if len(values) == 0:
        table = FrameTable.empty(str(path), ncols)
        return table.replace(skipped=skipped, extra={k: np.zeros(0) for k in (extra or {})})
    table = FrameTable(values[:, 0], values[:, 1], xywh_to_xyxy(values[:, 2:6]), score, cls,
                       extra or {}, str(path), ncols, skipped)
    return table.sorted()


def read_mot_detections(path: str | Path, skip_bad_lines: bool = False) -> FrameTable:
    """Read a MOTChallenge det file (10 or 7 columns, see the module docstring).

    ``cls`` is the 8th column where it is >= 0, else 0 (one-class detector); ``id`` is the file's
    second column (normally -1). Rows are sorted by frame.
    """
    values, ncols, skipped = parse_rows(path, DET_LAYOUTS, skip_bad_lines)
    cls = np.maximum(values[:, 7], 0) if ncols == 10 else np.zeros(len(values))
    return _table(values, values[:, 6], cls, path, ncols, skipped)


def read_mot_results(path: str | Path, skip_bad_lines: bool = False) -> FrameTable:
    """Read MOT results or ground truth (10-column MOT15 / results, 9-column MOT16/17 gt, 7 columns).

    ``score`` is the conf column (in gt: 0 marks a box not to evaluate). For 9-column gt ``cls`` is
    the class column and ``extra["visibility"]`` the visibility; otherwise ``cls`` is -1.
    """
    values, ncols, skipped = parse_rows(path, MOT_LAYOUTS, skip_bad_lines)
    if ncols == 9:
        return _table(values, values[:, 6], values[:, 7], path, ncols, skipped, {"visibility": values[:, 8]})
    return _table(values, values[:, 6], np.full(len(values), -1), path, ncols, skipped)


read_mot_gt = read_mot_results


def as_table(rows) -> FrameTable:
    """Rows to write, as a FrameTable. Accepted:

    - a FrameTable;
    - an array-like (N, 7) ``[frame, id, x1, y1, x2, y2, conf]`` (corners, the boundary format)
      or (N, 8) with ``cls`` appended;
    - an iterable of ``(frame, tracks)`` pairs, tracks being `dmtrack.types.Track` objects.
    """
    if isinstance(rows, FrameTable):
        return rows
    if not isinstance(rows, np.ndarray):
        rows = list(rows)
        if not rows:
            return FrameTable.empty()
        first = rows[0]
        is_pairs = len(first) == 2 and not np.isscalar(first[1])  # (frame, [Track, ...])
    if isinstance(rows, np.ndarray) or not is_pairs:
        arr = np.asarray(rows, dtype=np.float64)
        if arr.size == 0:
            return FrameTable.empty()
        if arr.ndim != 2 or arr.shape[1] not in (7, 8):
            raise ValueError(f"rows must be (N, 7) [frame, id, x1, y1, x2, y2, conf] or (N, 8) [..., cls], got {arr.shape}")
        cls = arr[:, 7] if arr.shape[1] == 8 else np.full(len(arr), -1)
        return FrameTable(arr[:, 0], arr[:, 1], arr[:, 2:6], arr[:, 6], cls)
    frames, ids, boxes, scores, classes = [], [], [], [], []
    for frame, tracks in rows:
        for t in tracks:
            frames.append(frame)
            ids.append(t.track_id)
            boxes.append(np.asarray(t.xyxy, dtype=np.float64))
            scores.append(t.score)
            classes.append(t.cls)
    if not frames:
        return FrameTable.empty()
    return FrameTable(frames, ids, np.stack(boxes), scores, classes)


def format_rows(table: FrameTable, class_column: bool = False) -> str:
    """Text lines ``frame,id,x,y,w,h,conf,-1,-1,-1`` (or ``...,conf,cls,-1,-1`` with class_column)."""
    xywh = table.xywh.tolist()
    frames, ids, scores = table.frame.tolist(), table.id.tolist(), table.score.tolist()
    if class_column:
        tail = [f",{c},-1,-1\n" for c in table.cls.tolist()]
    else:
        tail = [",-1,-1,-1\n"] * len(table)
    return "".join(_line(f, i, b, s, t) for f, i, b, s, t in zip(frames, ids, xywh, scores, tail))


def _line(f: int, i: int, b, s: float, tail: str) -> str:
    """One results line; b = (x, y, w, h)."""
    return f"{f},{i},{b[0]:.2f},{b[1]:.2f},{b[2]:.2f},{b[3]:.2f},{s:.2f}{tail}"


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write a file so that readers see either the old file or the complete new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_mot_results(path: str | Path, rows) -> int:
    """Write MOT results ``frame,id,x,y,w,h,conf,-1,-1,-1`` atomically; returns the row count.

    `rows`: see `as_table` (a FrameTable, an (N, 7) corner array, or (frame, tracks) pairs).
    Rows are written sorted by frame.
    """
    table = as_table(rows).sorted()
    write_text_atomic(path, format_rows(table))
    return len(table)


class MotResultWriter:
    """Streams results frame by frame: each call writes complete lines and flushes. Used as a
    context manager, an exception inside the block removes the file (no partial results).

    >>> with MotResultWriter("out/seq.txt") as w:
    ...     w.write_frame(1, tracks)

    With ``class_column=True`` the 8th column holds the track's class (the VisDrone result layout
    ``frame,id,x,y,w,h,score,category,-1,-1``).
    """

    def __init__(self, path: str | Path, class_column: bool = False) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.class_column = class_column
        self.rows_written = 0
        self._fh = open(self.path, "w", encoding="utf-8", newline="\n")

    def write_frame(self, frame: int, tracks: Iterable[Track]) -> None:
        """Write one frame's tracks (dmtrack.types.Track): the lines format_rows would write for
        as_table([(frame, tracks)]), formatted straight from the tracks (no table per frame: this
        runs once per frame of every `dmtrack track`)."""
        f = int(frame)
        lines = []
        for t in tracks:
            x1, y1, x2, y2 = t.xyxy.tolist()
            tail = f",{int(t.cls)},-1,-1\n" if self.class_column else ",-1,-1,-1\n"
            lines.append(_line(f, int(t.track_id), (x1, y1, x2 - x1, y2 - y1), float(t.score), tail))
        if lines:
            self._fh.write("".join(lines))
            self._fh.flush()
            self.rows_written += len(lines)

    def write_table(self, table: FrameTable) -> None:
        """Write the rows of a FrameTable in their order."""
        if len(table):
            self._fh.write(format_rows(table, self.class_column))
            self._fh.flush()
            self.rows_written += len(table)

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()

    def __enter__(self) -> "MotResultWriter":
        return self

    def __exit__(self, exc_type, *_) -> None:
        self.close()
        if exc_type is not None:  # a failed run leaves no partial results that look complete
            self.path.unlink(missing_ok=True)
