"""`FrameTable` (rows of boxes from a tracking text file) and the shared comma-separated parser.

Every format in this package is one row per box, comma-separated numbers, frames from 1. The
parser reads the whole file, checks the column count of every line, converts all lines in one
numpy call, then checks the values with vectorised masks (finite, integer where required, minimum
values). Only when a line is bad does it look at that line again, to explain what is wrong in a
`FormatError` (file, line, field). Blank lines are allowed and skipped; one trailing comma on a
line is tolerated (some published annotation files have it).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Mapping

import numpy as np

from dmtrack.boxes import xyxy_to_xywh
from dmtrack.formats.errors import FormatError
from dmtrack.types import Detections

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FrameTable:
    """Rows of one tracking file (detections, results or ground truth), N rows.

    frame   (N,)   int64    frame number, from 1
    id      (N,)   int64    track / object id (-1 in detection files)
    xyxy    (N, 4) float64  box corners in pixels (files store x, y, w, h; see `xywh`)
    score   (N,)   float64  detector score, tracker confidence, or the gt "consider" flag
    cls     (N,)   int64    class id in the format's own numbering (see each reader); -1 = none
    extra   dict of (N,) arrays holding the format's other columns (e.g. "visibility")
    source  the file it was read from ("" when built in memory)
    columns number of columns in the file (0 when built in memory)
    skipped malformed lines skipped by a reader called with skip_bad_lines=True
    """

    frame: np.ndarray
    id: np.ndarray
    xyxy: np.ndarray
    score: np.ndarray
    cls: np.ndarray
    extra: Mapping[str, np.ndarray] = field(default_factory=dict)
    source: str = ""
    columns: int = 0
    skipped: int = 0

    def __post_init__(self) -> None:
        frame = np.asarray(self.frame, dtype=np.int64).reshape(-1)
        n = len(frame)
        arrays = {
            "id": np.asarray(self.id, dtype=np.int64).reshape(-1),
            "xyxy": np.asarray(self.xyxy, dtype=np.float64).reshape(-1, 4),
            "score": np.asarray(self.score, dtype=np.float64).reshape(-1),
            "cls": np.asarray(self.cls, dtype=np.int64).reshape(-1),
        }
        extra = {k: np.asarray(v).reshape(-1) for k, v in dict(self.extra).items()}
        for name, arr in list(arrays.items()) + list(extra.items()):
            if len(arr) != n:
                raise ValueError(f"FrameTable: {name} has {len(arr)} rows, frame has {n}; they must match")
        object.__setattr__(self, "frame", frame)
        for name, arr in arrays.items():
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "extra", extra)

    @classmethod
    def empty(cls, source: str = "", columns: int = 0) -> "FrameTable":
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0),
                   np.zeros(0, np.int64), source=source, columns=columns)

    def __len__(self) -> int:
        return len(self.frame)

    @property
    def xywh(self) -> np.ndarray:
        """(N, 4) [x, y, w, h], the files' own box layout."""
        return xyxy_to_xywh(self.xyxy)

    @property
    def num_frames(self) -> int:
        """The largest frame number (0 for an empty table)."""
        return int(self.frame.max()) if len(self) else 0

    def select(self, index: np.ndarray) -> "FrameTable":
        """Rows picked by a boolean mask or an index array (extra columns follow)."""
        return FrameTable(self.frame[index], self.id[index], self.xyxy[index], self.score[index],
                          self.cls[index], {k: v[index] for k, v in self.extra.items()},
                          self.source, self.columns, self.skipped)

    def replace(self, **changes) -> "FrameTable":
        """A copy with some arrays replaced, e.g. ``table.replace(id=new_ids)``."""
        fields = dict(frame=self.frame, id=self.id, xyxy=self.xyxy, score=self.score, cls=self.cls,
                      extra=self.extra, source=self.source, columns=self.columns, skipped=self.skipped)
        fields.update(changes)
        return FrameTable(**fields)

    def sorted(self) -> "FrameTable":
        """Rows ordered by frame (stable: the file's order within a frame)."""
        if len(self) < 2 or bool(np.all(np.diff(self.frame) >= 0)):
            return self
        return self.select(np.argsort(self.frame, kind="stable"))

    def frame_slices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For a frame-sorted table: (frames present, start index, stop index), each (F,)."""
        frames, starts = np.unique(self.frame, return_index=True)
        stops = np.append(starts[1:], len(self.frame))
        return frames, starts, stops

    def by_frame(self, num_frames: int | None = None, include_empty: bool = True
                 ) -> Iterator[tuple[int, Detections]]:
        """Yield (frame, Detections) in frame order.

        With include_empty (the default) every frame from 1 to `num_frames` (default: the largest
        frame in the table) is yielded, empty ones as `Detections.empty()`, so a tracker is stepped
        through gaps; otherwise only frames that have rows. Detections.classes is `cls`.
        """
        table = self.sorted()
        frames, starts, stops = table.frame_slices()
        if not include_empty:
            for f, a, b in zip(frames, starts, stops):
                yield int(f), Detections(table.xyxy[a:b], table.score[a:b], table.cls[a:b])
            return
        last = self.num_frames if num_frames is None else int(num_frames)
        pos = {int(f): (int(a), int(b)) for f, a, b in zip(frames, starts, stops)}
        for f in range(1, last + 1):
            if f in pos:
                a, b = pos[f]
                yield f, Detections(table.xyxy[a:b], table.score[a:b], table.cls[a:b])
            else:
                yield f, Detections.empty()


#: largest frame number a file may hold (9.3 h at 30 fps): one corrupt frame number must not make
#: the tracker or the evaluation step through millions of empty frames
MAX_FRAME = 1_000_000


@dataclass(frozen=True)
class Layout:
    """The columns of one file layout.

    names     one name per column (used in error messages)
    integer   0-based columns that must hold whole numbers
    minimum   0-based column -> smallest allowed value
    maximum   0-based column -> largest allowed value (default: the frame, column 0, <= MAX_FRAME)
    """

    names: tuple[str, ...]
    integer: tuple[int, ...] = ()
    minimum: Mapping[int, float] = field(default_factory=dict)
    maximum: Mapping[int, float] = field(default_factory=lambda: {0: MAX_FRAME})


def parse_rows(path: str | Path, layouts: Mapping[int, Layout], skip_bad_lines: bool = False
               ) -> tuple[np.ndarray, int, int]:
    """Read a comma-separated numeric file whose lines all have one of the `layouts`' column counts.

    The file's layout is that of its first line with an allowed count; other lines must match it.
    Returns (values (N, C) float64, C, skipped); an empty file gives C = 0 and values of shape
    (0, the largest layout's column count).
    Raises FormatError for the first bad line, or with skip_bad_lines drops the bad lines and
    logs one warning with their count. Raises FileNotFoundError when the file is missing.
    """
    path_s = str(path)
    text = Path(path).read_text(encoding="utf-8", errors="replace")
    lines = [s[:-1] if s.endswith(",") else s for s in (raw.strip() for raw in text.splitlines())]
    keep = [i for i, s in enumerate(lines) if s]
    if not keep:
        return np.zeros((0, max(layouts))), 0, 0
    rows = [lines[i] for i in keep]
    counts = np.fromiter((s.count(",") + 1 for s in rows), dtype=np.int64, count=len(rows))
    allowed = np.isin(counts, list(layouts))
    if not allowed.any():
        if not skip_bad_lines:
            raise _explain(path_s, keep[0] + 1, rows[0], 0, layouts)
        log.warning("%s: skipped all %d lines: none has %s fields", path_s, len(rows), _counts_text(layouts))
        return np.zeros((0, max(layouts))), 0, len(rows)
    ncols = int(counts[np.argmax(allowed)])
    layout = layouts[ncols]

    bad = counts != ncols
    values = np.full((len(rows), ncols), np.nan)
    good = np.flatnonzero(~bad)
    try:
        values[good] = np.array(",".join(rows[k] for k in good).split(","), dtype=np.float64).reshape(-1, ncols)
    except ValueError:  # some token is not a number: find the lines one by one
        for k in good:
            try:
                values[k] = np.array(rows[k].split(","), dtype=np.float64)
            except ValueError:
                bad[k] = True
    bad |= ~np.isfinite(values).all(axis=1)
    for j in layout.integer:
        bad |= values[:, j] != np.round(values[:, j])
    for j, low in layout.minimum.items():
        bad |= values[:, j] < low
    for j, high in layout.maximum.items():
        bad |= values[:, j] > high

    skipped = int(bad.sum())
    if skipped:
        first = int(np.argmax(bad))
        err = _explain(path_s, keep[first] + 1, rows[first], ncols, layouts)
        if not skip_bad_lines:
            raise err
        log.warning("%s: skipped %d malformed line(s); first: %s", path_s, skipped, err)
        values = values[~bad]
    return values, ncols, skipped


def _counts_text(layouts: Mapping[int, Layout]) -> str:
    return " or ".join(str(n) for n in sorted(layouts, reverse=True))


def _explain(path: str, lineno: int, line: str, ncols: int, layouts: Mapping[int, Layout]) -> FormatError:
    """The FormatError for one bad line (re-examined token by token)."""
    tokens = [t.strip() for t in line.split(",")]
    if len(tokens) not in layouts:
        names = ",".join(layouts[max(layouts)].names)
        return FormatError(path, lineno, f"expected {_counts_text(layouts)} fields ({names}), got {len(tokens)}")
    if ncols and len(tokens) != ncols:
        return FormatError(path, lineno, f"expected {ncols} fields like the rest of the file "
                                         f"({','.join(layouts[ncols].names)}), got {len(tokens)}")
    layout = layouts[len(tokens)]
    for j, tok in enumerate(tokens):
        where = dict(field=j + 1, field_name=layout.names[j])
        prefix = f"field {j + 1} ({layout.names[j]}) {tok!r}"
        try:
            v = float(tok)
        except ValueError:
            return FormatError(path, lineno, f"{prefix} is not a number", **where)
        if not np.isfinite(v):
            return FormatError(path, lineno, f"{prefix} is not finite", **where)
        if j in layout.integer and v != round(v):
            return FormatError(path, lineno, f"{prefix} is not an integer", **where)
        if j in layout.minimum and v < layout.minimum[j]:
            return FormatError(path, lineno, f"{prefix} must be >= {layout.minimum[j]:g}", **where)
        if j in layout.maximum and v > layout.maximum[j]:
            return FormatError(path, lineno, f"{prefix} must be <= {layout.maximum[j]:g}", **where)
    return FormatError(path, lineno, "could not be parsed")
