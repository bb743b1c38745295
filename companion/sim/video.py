"""H.264 video writer (PyAV, libx264) with exact per-frame timestamps.

PTS are in a 1/90000 s time base: ``pts_i = round((t_i - t_1) · 90000)`` for the frame stamps
t_i of frames.csv, so the video's own timing matches frames.csv to ≤ 6 µs. Frames go in as BGR
and are converted to I420 with OpenCV (faster than swscale here).
"""
from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

__all__ = ["VideoWriter", "TIME_BASE"]

TIME_BASE = Fraction(1, 90000)


class VideoWriter:
    def __init__(self, path: str | Path, width: int, height: int, fps: float, crf: int = 28, preset: str = "veryfast"):
        import av

        self._container = av.open(str(path), mode="w")
        self._stream = self._container.add_stream("libx264", rate=Fraction(round(fps * 1000), 1000))
        self._stream.width, self._stream.height = int(width), int(height)
        self._stream.pix_fmt = "yuv420p"
        self._stream.time_base = TIME_BASE
        self._stream.codec_context.time_base = TIME_BASE
        self._stream.options = {"crf": str(int(crf)), "preset": preset}
        self._t0: float | None = None
        self._last_pts = -1
        self._av = av

    def write(self, bgr: np.ndarray, t: float) -> None:
        """Encode one frame stamped ``t`` (seconds; only differences matter)."""
        if self._t0 is None:
            self._t0 = t
        yuv = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420)
        frame = self._av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        pts = max(int(round((t - self._t0) / TIME_BASE)), self._last_pts + 1)
        self._last_pts = pts
        frame.pts = pts
        frame.time_base = TIME_BASE
        for packet in self._stream.encode(frame):
            self._container.mux(packet)

    def close(self) -> None:
        for packet in self._stream.encode(None):
            self._container.mux(packet)
        self._container.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
