"""VisDrone-MOT annotation and result files.

Layout (10 columns, one box per line, frames from 1, boxes x, y, w, h in pixels):

  frame,id,x,y,w,h,score,category,truncation,occlusion

- gt: ``score`` 1 = considered, 0 = ignored; ``truncation`` 0 none .. 2 heavy;
  ``occlusion`` 0 none, 1 partial, 2 heavy. Ignored-region rows (category 0) use id 0.
- results: the same columns; truncation and occlusion are written as -1.

Categories: 0 ignored region, 1 pedestrian, 2 people, 3 bicycle, 4 car, 5 van, 6 truck,
7 tricycle, 8 awning-tricycle, 9 bus, 10 motor, 11 others.

`read_visdrone` returns a `FrameTable` with ``cls`` = category and ``extra["truncation"]``,
``extra["occlusion"]``. Malformed lines raise `FormatError` (see `dmtrack.formats.mot`), a
category outside 0..11 included.
"""
from __future__ import annotations

from pathlib import Path

from dmtrack.formats.mot import _BOX, _table, as_table, format_rows, write_text_atomic
from dmtrack.formats.table import MAX_FRAME, FrameTable, Layout, parse_rows

CATEGORIES = {
    0: "ignored", 1: "pedestrian", 2: "people", 3: "bicycle", 4: "car", 5: "van", 6: "truck",
    7: "tricycle", 8: "awning-tricycle", 9: "bus", 10: "motor", 11: "others",
}
IGNORED_REGION, OTHERS = 0, 11

VISDRONE_LAYOUTS = {
    10: Layout(("frame", "id", "x", "y", "w", "h", "score", "category", "truncation", "occlusion"),
               (0, 1, 7), {**_BOX, 7: 0.0}, {0: MAX_FRAME, 7: float(OTHERS)}),
}


def read_visdrone(path: str | Path, skip_bad_lines: bool = False) -> FrameTable:
    """Read a VisDrone-MOT annotation or result file (rows sorted by frame)."""
    values, ncols, skipped = parse_rows(path, VISDRONE_LAYOUTS, skip_bad_lines)
    return _table(values, values[:, 6], values[:, 7], path, ncols, skipped,
                  {"truncation": values[:, 8], "occlusion": values[:, 9]})


def write_visdrone_results(path: str | Path, rows) -> int:
    """Write VisDrone-MOT results ``frame,id,x,y,w,h,score,category,-1,-1`` atomically.

    `rows`: as for `dmtrack.formats.mot.write_mot_results`; ``cls`` must hold VisDrone categories.
    Returns the row count.
    """
    table = as_table(rows).sorted()
    write_text_atomic(path, format_rows(table, class_column=True))
    return len(table)
