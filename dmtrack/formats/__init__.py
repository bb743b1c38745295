"""Readers and writers for tracking text files: MOTChallenge, VisDrone-MOT, UAVDT.

Every reader returns a `FrameTable` (frame, id, xyxy, score, cls arrays + format extras; iterate
with ``table.by_frame()`` for `dmtrack.types.Detections`) and raises `FormatError` naming file,
line and field for a malformed line (``skip_bad_lines=True`` skips and counts them instead).
"""
from dmtrack.formats.errors import FormatError
from dmtrack.formats.mot import (MotResultWriter, as_table, read_mot_detections, read_mot_gt,
                                 read_mot_results, write_mot_results)
from dmtrack.formats.table import FrameTable
from dmtrack.formats.uavdt import read_uavdt
from dmtrack.formats.visdrone import read_visdrone, write_visdrone_results

__all__ = [
    "FormatError", "FrameTable", "MotResultWriter", "as_table", "read_mot_detections", "read_mot_gt",
    "read_mot_results", "read_uavdt", "read_visdrone", "write_mot_results", "write_visdrone_results",
]
