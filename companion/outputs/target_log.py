"""target.csv: the selected target in every processed frame (what the ground station was told).

Header ``frame,time,state,track_id,x1,y1,x2,y2,reacquired``: frame number, its stamp (UNIX s),
the Target state (idle | tracking | coasting | error), the selected track id and its box in the
displayed image's pixels (empty when there is none), 1 in the frame a re-acquisition happened.
Read it back with :func:`read_target_log`.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

__all__ = ["TargetLog", "read_target_log", "HEADER"]

HEADER = ("frame", "time", "state", "track_id", "x1", "y1", "x2", "y2", "reacquired")


class TargetLog:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._f = open(self.path, "w", newline="")
        self._w = csv.writer(self._f)
        self._w.writerow(HEADER)

    def write(self, frame: int, time: float | None, state: str, track_id: int | None, xyxy, reacquired: bool) -> None:
        box = [""] * 4 if xyxy is None else [f"{float(v):.2f}" for v in xyxy]
        self._w.writerow([int(frame), "" if time is None else f"{time:.6f}", state,
                          "" if track_id is None else int(track_id), *box, int(bool(reacquired))])

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


def read_target_log(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a target.csv: frame (N,) int, time (N,), state (N,) str, track_id (N,) int (-1
    none), xyxy (N, 4) (NaN none), reacquired (N,) bool."""
    rows = list(csv.DictReader(open(path, newline="")))

    def num(v: str) -> float:
        return float(v) if v != "" else math.nan

    return {
        "frame": np.array([int(r["frame"]) for r in rows], int),
        "time": np.array([num(r["time"]) for r in rows]),
        "state": np.array([r["state"] for r in rows], dtype=object),
        "track_id": np.array([int(r["track_id"]) if r["track_id"] else -1 for r in rows], int),
        "xyxy": np.array([[num(r[k]) for k in ("x1", "y1", "x2", "y2")] for r in rows]).reshape(-1, 4),
        "reacquired": np.array([r["reacquired"] == "1" for r in rows], bool),
    }
