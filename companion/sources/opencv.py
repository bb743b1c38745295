"""`OpenCVSource`: cameras (device index, /dev/video*) and network / GStreamer streams.

Frames are stamped with the wall clock (``time.time()``) right after they are grabbed; the
exposure was ``latency_s`` earlier (camera.yaml), which the source does not apply. When a read
fails the stream is reopened with exponential back-off (``stats.reconnects`` counts the
successful reopens); after ``max_reconnects`` reopen attempts in all (None = never give up)
read() returns None.
"""
from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Callable


from companion.sources.base import Frame, SourceError, VideoSource, register_source

log = logging.getLogger(__name__)

__all__ = ["OpenCVSource"]


def _target(url_or_device: str | int | Path) -> str | int:
    if isinstance(url_or_device, int):
        return url_or_device
    text = str(url_or_device)
    return int(text) if text.isdigit() else text


class OpenCVSource(VideoSource):
    """cv2.VideoCapture behind the VideoSource interface.

    url_or_device   int index, "0", "/dev/video0", "rtsp://...", or a GStreamer pipeline ending
                    in ``appsink`` (detected by a ``!``; opened with cv2.CAP_GSTREAMER)
    backoff_s       first wait before reopening a dropped stream; doubled per failed try ...
    backoff_max_s   ... up to this
    max_reconnects  reopen attempts over the source's life before giving up (read() -> None);
                    None = retry forever (what a companion computer wants)
    width, height, fps  requested capture settings for devices (None = the device's default)
    clock, sleep    injectable for tests (default time.time, time.sleep)
    """

    live = True

    def __init__(self, url_or_device: str | int | Path, backoff_s: float = 0.5, backoff_max_s: float = 10.0,
                 max_reconnects: int | None = None, width: int | None = None, height: int | None = None,
                 fps: float | None = None, clock: Callable[[], float] = time.time,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        super().__init__()
        import cv2

        self._cv2 = cv2
        self.target = _target(url_or_device)
        self.backoff_s = float(backoff_s)
        self.backoff_max_s = float(backoff_max_s)
        self.max_reconnects = max_reconnects
        self._request = (width, height, fps)
        self._clock = clock
        self._sleep = sleep
        self._index = 0
        self._attempts = 0
        self._closed = False
        self._cap = self._open()
        if self._cap is None:
            raise SourceError(f"{self.target!r}: cannot open the camera / stream with OpenCV")

    def _open(self):
        cv2 = self._cv2
        if isinstance(self.target, str) and "!" in self.target:
            cap = cv2.VideoCapture(self.target, cv2.CAP_GSTREAMER)
        else:
            cap = cv2.VideoCapture(self.target)
        if not cap.isOpened():
            cap.release()
            return None
        w, h, fps = self._request
        if w:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(w))
        if h:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(h))
        if fps:
            cap.set(cv2.CAP_PROP_FPS, float(fps))
        return cap

    @property
    def width(self) -> int:
        return int(self._cap.get(self._cv2.CAP_PROP_FRAME_WIDTH)) if self._cap is not None else 0

    @property
    def height(self) -> int:
        return int(self._cap.get(self._cv2.CAP_PROP_FRAME_HEIGHT)) if self._cap is not None else 0

    @property
    def fps(self) -> float:
        return float(self._cap.get(self._cv2.CAP_PROP_FPS) or 0.0) if self._cap is not None else 0.0

    def _reconnect(self) -> bool:
        """Reopen with back-off; False when max_reconnects tries failed (or closed meanwhile)."""
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        wait = self.backoff_s
        while not self._closed:
            if self.max_reconnects is not None and self._attempts >= self.max_reconnects:
                log.error("%r: stream lost after frame %d; gave up after %d reconnect attempts",
                          self.target, self._index, self._attempts)
                return False
            log.warning("%r: stream dropped after frame %d; reconnecting in %.1f s", self.target, self._index, wait)
            self._sleep(wait)
            self._attempts += 1
            self._cap = self._open()
            if self._cap is not None:
                self.stats.reconnects += 1
                return True
            wait = min(wait * 2.0, self.backoff_max_s)
        return False

    def read(self) -> Frame | None:
        """The next frame stamped with clock(), reconnecting when the stream drops."""
        while not self._closed:
            ok, image = (False, None) if self._cap is None else self._cap.read()
            if ok and image is not None and image.size:
                t = self._clock()
                self._note_shape(image, str(self.target))
                self._index += 1
                self.stats.frames += 1
                return Frame(index=self._index, time=t, image=image)
            if not self._reconnect():
                return None
        return None

    def close(self) -> None:
        self._closed = True
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def __repr__(self) -> str:
        return f"OpenCVSource({self.target!r})"


register_source("opencv", OpenCVSource)
