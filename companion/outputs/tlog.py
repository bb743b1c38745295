"""companion.tlog: every message the companion sends, stamped with the run's clock.

A tlog record is an 8-byte big-endian UNIX time in microseconds followed by the raw MAVLink
packet (what `mavutil.mavlink_connection("x.tlog")` and mavlogdump.py read). Each record is written
whole and flushed, so a run that stops abruptly leaves no torn last record.
"""
from __future__ import annotations

import os
import struct
from pathlib import Path


class TlogWriter:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "wb")
        self.records = 0

    def write(self, unix_time: float, packet: bytes) -> None:
        self._fh.write(struct.pack(">Q", int(round(unix_time * 1e6))) + bytes(packet))
        self._fh.flush()
        self.records += 1

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
