"""UAVDT ground truth (``*_gt_whole.txt`` / ``*_gt.txt``).

Layout (9 columns, one box per line, frames from 1, boxes x, y, w, h in pixels):

  frame,id,x,y,w,h,out_of_view,occlusion,category

``out_of_view`` 1 no-out .. 3 large, ``occlusion`` 1 no-occ .. 4 large; categories 1 car,
2 truck, 3 bus (ignore-region files ``*_gt_ignore.txt`` use -1 for id and the flags).

`read_uavdt` returns a `FrameTable` with ``cls`` = category, ``score`` = 1, and
``extra["out_of_view"]``, ``extra["occlusion"]``. Malformed lines raise `FormatError`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from dmtrack.formats.mot import _BOX, _table
from dmtrack.formats.table import FrameTable, Layout, parse_rows

CATEGORIES = {1: "car", 2: "truck", 3: "bus"}

UAVDT_LAYOUTS = {
    9: Layout(("frame", "id", "x", "y", "w", "h", "out_of_view", "occlusion", "category"), (0, 1, 6, 7, 8), _BOX),
}


def read_uavdt(path: str | Path, skip_bad_lines: bool = False) -> FrameTable:
    """Read a UAVDT ground-truth file (rows sorted by frame)."""
    values, ncols, skipped = parse_rows(path, UAVDT_LAYOUTS, skip_bad_lines)
    return _table(values, np.ones(len(values)), values[:, 8], path, ncols, skipped,
                  {"out_of_view": values[:, 6], "occlusion": values[:, 7]})
