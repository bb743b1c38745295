"""frames.csv: per-frame UNIX time stamps beside a video (DESIGN.md §2).

Layout: a header row ``frame,unix_time``, then one row per frame, frames numbered from 1 in
order, UNIX seconds as floats (the frame's stamp; exposure = stamp - latency_s). Extra columns
after the two are allowed and ignored. Blank lines are skipped. Every problem raises
:class:`dmtrack.formats.FormatError` naming the file, the 1-based line and the field.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dmtrack.formats.errors import FormatError

__all__ = ["HEADER", "read_frames_csv", "write_frames_csv"]

HEADER = ("frame", "unix_time")


def read_frames_csv(path: str | Path) -> np.ndarray:
    """Read frames.csv -> times (N,) float64, ``times[i]`` = stamp of frame ``i + 1``.

    Errors (FormatError): unreadable file, missing/wrong header, a row with fewer than two
    fields, a frame that is not the next integer (frames must be 1, 2, 3, ...), a time that is not
    a finite number, or a time earlier than the previous frame's. An empty table is an error too.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise FormatError(str(path), 0, f"cannot read frames.csv: {exc}") from exc
    except UnicodeDecodeError as exc:  # a binary or mis-encoded file: say where, not a bare codec error
        line = path.read_bytes()[:exc.start].count(b"\n") + 1
        raise FormatError(str(path), line, f"not a text file (byte {exc.start}: {exc.reason})") from None
    lines = text.splitlines()
    header_line = next((i for i, line in enumerate(lines) if line.strip()), None)
    if header_line is None:
        raise FormatError(str(path), 1, "empty file; expected a header 'frame,unix_time' and one row per frame")
    header = tuple(h.strip().lower() for h in lines[header_line].split(","))
    if header[:2] != HEADER:
        raise FormatError(str(path), header_line + 1,
                          f"header must start with 'frame,unix_time', got {lines[header_line].strip()!r}")
    times: list[float] = []
    for lineno, line in enumerate(lines[header_line + 1:], start=header_line + 2):
        if not line.strip():
            continue
        parts = [p.strip() for p in line.split(",")]
        if len(parts) < 2:
            raise FormatError(str(path), lineno, f"expected 2 fields (frame,unix_time), got {len(parts)}")
        expected = len(times) + 1
        try:
            frame_f = float(parts[0])
        except ValueError:
            raise FormatError(str(path), lineno, f"field 1 (frame) {parts[0]!r} is not a number", 1, "frame") from None
        if not frame_f.is_integer():
            raise FormatError(str(path), lineno, f"field 1 (frame) {parts[0]!r} is not a whole number", 1, "frame")
        if int(frame_f) != expected:
            raise FormatError(str(path), lineno,
                              f"field 1 (frame) is {int(frame_f)}, expected {expected} (one row per frame, from 1, in order)",
                              1, "frame")
        try:
            t = float(parts[1])
        except ValueError:
            raise FormatError(str(path), lineno, f"field 2 (unix_time) {parts[1]!r} is not a number", 2, "unix_time") from None
        if not math.isfinite(t):
            raise FormatError(str(path), lineno, f"field 2 (unix_time) {parts[1]!r} is not finite", 2, "unix_time")
        if times and t < times[-1]:
            raise FormatError(str(path), lineno,
                              f"field 2 (unix_time) {t!r} is earlier than frame {expected - 1}'s {times[-1]!r}",
                              2, "unix_time")
        times.append(t)
    if not times:
        raise FormatError(str(path), header_line + 1, "no frame rows after the header")
    return np.asarray(times, dtype=np.float64)


def write_frames_csv(path: str | Path, times) -> None:
    """Write times (N,) (UNIX seconds of frames 1..N) as frames.csv (microsecond precision)."""
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    rows = ["frame,unix_time"] + [f"{i},{t:.6f}" for i, t in enumerate(times, start=1)]
    Path(path).write_text("\n".join(rows) + "\n")
