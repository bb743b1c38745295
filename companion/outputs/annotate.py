"""The annotated video: boxes, ids, trails, and the selected target, encoded with PyAV (H.264).

Drawing happens in the caller's thread; encoding (the expensive part, ~15 ms per 1280×720 frame
with x264 ultrafast here) in a worker thread behind a small bounded queue, so that on a multi-core
companion computer it overlaps with detection and tracking. A full queue blocks the caller:
the video never silently loses frames.
"""
from __future__ import annotations

import logging
import queue
import threading
from collections import deque
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from dmtrack.types import Track

log = logging.getLogger(__name__)

_SELECTED = (0, 0, 255)  # BGR red
_LOST = (160, 160, 160)


def _colour(track_id: int) -> tuple[int, int, int]:
    rng = np.random.default_rng(track_id * 7919)
    return tuple(int(c) for c in rng.integers(64, 256, 3))


class Overlay:
    """Draws tracks on a frame: boxes, ids, trails (the last ``trail`` centres), the selected target
    (red, thick; dashed while it is lost) and one line of status text. Owns the trails, so one
    Overlay per output (the annotated video, the live stream).
    """

    def __init__(self, trail: int = 20) -> None:
        self._trails: dict[int, deque] = {}
        self._trail_len = trail

    def draw(self, image: np.ndarray, tracks: list[Track], lost: list[Track], selected_id: int | None,
             status_text: str = "", size: tuple[int, int] | None = None) -> np.ndarray:
        """A BGR copy of ``image`` (gray cameras too) resized to ``size`` (w, h) if given, drawn on.

        Boxes are in ``image`` pixels and are scaled with it.
        """
        canvas = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
        sx = sy = 1.0
        if size is not None and (canvas.shape[1], canvas.shape[0]) != tuple(size):
            sx, sy = size[0] / canvas.shape[1], size[1] / canvas.shape[0]
            canvas = cv2.resize(canvas, tuple(size), interpolation=cv2.INTER_AREA if sx < 1 else cv2.INTER_LINEAR)
        scale = np.array([sx, sy, sx, sy])
        seen = set()
        for t in tracks:
            seen.add(t.track_id)
            b = t.xyxy * scale
            trail = self._trails.setdefault(t.track_id, deque(maxlen=self._trail_len))
            trail.append(((b[0] + b[2]) / 2, (b[1] + b[3]) / 2))
            sel = t.track_id == selected_id
            self._draw(canvas, t.track_id, b, _SELECTED if sel else _colour(t.track_id), 3 if sel else 1)
        lost_ids = {t.track_id for t in lost}
        for t in lost:
            if t.track_id == selected_id:
                self._draw(canvas, t.track_id, t.xyxy * scale, _SELECTED, 1, dashed=True)
        for tid in list(self._trails):
            if tid not in seen and tid not in lost_ids:
                del self._trails[tid]
        if status_text:
            cv2.putText(canvas, status_text, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
        return canvas

    def _draw(self, canvas, track_id: int, xyxy, colour, thickness, dashed=False) -> None:
        x1, y1, x2, y2 = (int(round(v)) for v in xyxy)
        if dashed:
            for x in range(x1, x2, 8):
                cv2.line(canvas, (x, y1), (min(x + 4, x2), y1), colour, 1)
                cv2.line(canvas, (x, y2), (min(x + 4, x2), y2), colour, 1)
        else:
            cv2.rectangle(canvas, (x1, y1), (x2, y2), colour, thickness)
        cv2.putText(canvas, str(track_id), (x1, max(y1 - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
        trail = self._trails.get(track_id)
        if trail and len(trail) > 1:
            pts = np.array(trail, dtype=np.int32).reshape(-1, 1, 2)
            cv2.polylines(canvas, [pts], False, colour, 1)


class AnnotatedVideoWriter:
    """Draws tracks on frames and encodes them; frames of another size are resized to the first."""

    def __init__(self, path: str | Path, fps: float, trail: int = 20, codec: str = "libx264",
                 preset: str = "ultrafast", queue_size: int = 4) -> None:
        import av

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(self.path), mode="w")
        self._fps = Fraction(fps).limit_denominator(1000) if fps > 0 else Fraction(30)
        self._codec = codec
        self._stream = None
        self._size: tuple[int, int] | None = None
        self._overlay = Overlay(trail)
        self._preset = preset
        self.frames = 0
        self.error: BaseException | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._worker = threading.Thread(target=self._encode_loop, name="annotated-video", daemon=True)
        self._worker.start()

    def write(self, image: np.ndarray, tracks: list[Track], lost: list[Track], selected_id: int | None,
              status_text: str = "") -> None:
        if self._stream is None:
            h, w = image.shape[:2]
            self._size = (w - w % 2, h - h % 2)  # H.264 wants even sizes
            self._stream = self._container.add_stream(self._codec, rate=self._fps)
            self._stream.width, self._stream.height = self._size
            self._stream.pix_fmt = "yuv420p"
            self._stream.options = {"crf": "28", "preset": self._preset}
        canvas = self._overlay.draw(image, tracks, lost, selected_id, status_text, self._size)
        if self.error is None:
            self._queue.put(canvas)
            self.frames += 1

    def _encode_loop(self) -> None:
        import av

        while True:
            canvas = self._queue.get()
            if canvas is None:
                return
            if self.error is not None:
                continue
            try:
                for packet in self._stream.encode(av.VideoFrame.from_ndarray(canvas, format="bgr24")):
                    self._container.mux(packet)
            except Exception as exc:  # noqa: BLE001 - a broken encoder must not stop the companion
                self.error = exc
                log.exception("annotated video %s: encoding failed; no more frames are written", self.path)

    def close(self) -> None:
        self._queue.put(None)
        self._worker.join()
        if self._stream is not None and self.error is None:
            for packet in self._stream.encode():
                self._container.mux(packet)
        self._container.close()
