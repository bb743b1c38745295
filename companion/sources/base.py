"""`Frame`, the `VideoSource` ABC, per-source counters and the source registry.

A source yields frames in order: ``read() -> Frame | None`` (None once the stream has ended).
Replay mode calls ``read()`` for every frame; live mode wraps a source in
:class:`companion.sources.live.LiveReader` (a capture thread, newest frame wins).

Time (DESIGN.md §2): ``Frame.time`` is the frame's *stamp* in UNIX seconds; the exposure happened
``latency_s`` earlier (camera.yaml) — sources never apply the latency.
"""
from __future__ import annotations

import logging
import re
from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Callable

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["Frame", "as_bgr8", "SourceError", "SourceStats", "VideoSource", "SOURCES", "register_source",
           "make_source"]


class SourceError(RuntimeError):
    """A video source cannot be opened or read (the message names the file or URL)."""


@dataclass(frozen=True, eq=False)
class Frame:
    """One decoded video frame.

    index  int      1-based frame number in the source (the frames.csv / MOT frame column)
    time   float    UNIX seconds, the frame's stamp (exposure = time - latency_s, not applied here)
    image  (H, W, 3) uint8 BGR, or (H, W) uint8 gray; a frame carries its own shape, which may
           differ from the source's nominal width/height (e.g. a camera that changed resolution;
           see SourceStats). Other types are converted on construction (``as_bgr8``: 16-bit and
           float images scaled to uint8, NaN → 0, (H, W, 1) → gray, BGRA → BGR); an image that
           cannot be one (no pixels, wrong rank or channel count) is kept but reports width and
           height 0, so that the app drops it as a frame of the wrong size instead of crashing.
    gray   (H, W) uint8, computed on first use and cached
    """

    index: int
    time: float
    image: np.ndarray

    def __post_init__(self) -> None:
        img = self.image
        if isinstance(img, np.ndarray):
            fixed = as_bgr8(img)
            if fixed is not img:
                object.__setattr__(self, "image", fixed)

    @property
    def usable(self) -> bool:
        """The image is (H, W) or (H, W, 3) uint8 with at least one pixel."""
        img = self.image
        return (isinstance(img, np.ndarray) and img.dtype == np.uint8 and img.size > 0
                and (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)))

    @property
    def height(self) -> int:
        return int(self.image.shape[0]) if self.usable else 0

    @property
    def width(self) -> int:
        return int(self.image.shape[1]) if self.usable else 0

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.image.shape)

    @cached_property
    def gray(self) -> np.ndarray:
        """(H, W) uint8 luminance (cv2 BGR→GRAY); the image itself when it is already 2-D."""
        import cv2

        img = self.image
        if img.ndim == 2:
            return img
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


def as_bgr8(img: np.ndarray) -> np.ndarray:
    """An image as uint8 BGR (H, W, 3) or gray (H, W); ``img`` itself when it already is one, or
    when it cannot be converted (no pixels, rank not 2/3, channels not 1/3/4)."""
    if img.dtype == np.uint8 and (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
        return img
    if img.size == 0 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (1, 3, 4)):
        return img
    if img.dtype == np.uint8:
        out = img
    elif img.dtype == np.bool_:
        out = img.astype(np.uint8) * 255
    elif img.dtype == np.uint16:
        out = (img >> 8).astype(np.uint8)
    elif np.issubdtype(img.dtype, np.floating):
        f = np.nan_to_num(img.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        if f.size and float(f.max()) <= 1.0:
            f = f * 255.0
        out = np.clip(f, 0, 255).astype(np.uint8)
    elif np.issubdtype(img.dtype, np.integer):
        out = np.clip(img, 0, 255).astype(np.uint8)
    else:
        return img
    if out.ndim == 3 and out.shape[2] == 1:
        out = out[:, :, 0]
    elif out.ndim == 3 and out.shape[2] == 4:
        out = out[:, :, :3]
    return np.ascontiguousarray(out)


@dataclass
class SourceStats:
    """Counters a source keeps (mutable, read them any time).

    frames              frames returned by read()
    corrupt             frames (packets) that could not be decoded and were skipped
    resolution_changes  times a frame's size differed from the previous frame's
    reconnects          times a live stream was reopened after it dropped
    dropped             frames overwritten before the consumer took them (LiveReader)
    truncated           True when a file ended before the frame count its header announced
    """

    frames: int = 0
    corrupt: int = 0
    resolution_changes: int = 0
    reconnects: int = 0
    dropped: int = 0
    truncated: bool = False

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class VideoSource(ABC):
    """A stream of frames; see the module docstring.

    width, height  nominal frame size in pixels (of the stream as opened)
    fps            nominal frame rate (frames per second; 0.0 when unknown)
    live           True for cameras / network streams (frames stamped on arrival)
    stats          SourceStats
    """

    live: bool = False

    def __init__(self) -> None:
        self.stats = SourceStats()
        self._last_shape: tuple[int, ...] | None = None

    @abstractmethod
    def read(self) -> Frame | None:
        """The next frame, or None once the stream has ended (or was closed)."""

    @abstractmethod
    def close(self) -> None:
        """Release the file / device; read() returns None afterwards. Idempotent."""

    @property
    @abstractmethod
    def width(self) -> int: ...

    @property
    @abstractmethod
    def height(self) -> int: ...

    @property
    @abstractmethod
    def fps(self) -> float: ...

    def _note_shape(self, image: np.ndarray, name: str) -> None:
        """Count and log a change of frame size/type (downstream decides what to do)."""
        shape = (image.shape, image.dtype)
        if self._last_shape is not None and shape != self._last_shape:
            self.stats.resolution_changes += 1
            log.warning("%s: frame %d has shape %s %s, previous %s %s", name, self.stats.frames + 1,
                        image.shape, image.dtype, self._last_shape[0], self._last_shape[1])
        self._last_shape = shape

    def __iter__(self):
        while True:
            frame = self.read()
            if frame is None:
                return
            yield frame

    def __enter__(self) -> "VideoSource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# -- registry ------------------------------------------------------------------------------------

SOURCES: dict[str, Callable[..., VideoSource]] = {}


def register_source(name: str, factory: Callable[..., VideoSource]) -> None:
    """Register ``factory(target: str, **kwargs) -> VideoSource`` under ``name`` (spec ``name:target``)."""
    SOURCES[name] = factory


_VIDEO_SUFFIXES = (".mp4", ".mkv", ".avi", ".mov", ".m4v", ".ts", ".h264", ".webm")
_SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*://")


def make_source(spec: str | int, **kwargs) -> VideoSource:
    """Open a source from a spec string.

    ``file:PATH`` (FileSource), ``opencv:URL_OR_DEVICE`` (OpenCVSource); without a prefix: an int
    or digits, ``/dev/video*``, ``scheme://...`` URLs and GStreamer pipelines (containing ``!``)
    go to OpenCV, anything else is a file. ``kwargs`` go to the source's constructor
    (e.g. ``frame_times=``, ``video_start=`` for files). Unknown prefixes raise ValueError listing
    the valid names.
    """
    if isinstance(spec, int):
        return SOURCES["opencv"](spec, **kwargs)
    spec = str(spec)
    name, sep, target = spec.partition(":")
    if sep and not _SCHEME.match(spec) and len(name) > 1:  # "C:\..." style drive letters stay paths
        if name not in SOURCES:
            raise ValueError(f"unknown video source {name!r} in {spec!r}; valid names: {', '.join(sorted(SOURCES))}")
        return SOURCES[name](target, **kwargs)
    if spec.isdigit() or spec.startswith("/dev/video") or _SCHEME.match(spec) or "!" in spec:
        return SOURCES["opencv"](spec, **kwargs)
    if not Path(spec).suffix.lower() in _VIDEO_SUFFIXES:
        log.debug("make_source: %r has no known video suffix; opening it as a file", spec)
    return SOURCES["file"](spec, **kwargs)
