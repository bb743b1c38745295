"""`Detector` ABC, the spec-string registry (`make_detector`) and `SafeDetector`.

Specs: ``motion`` (the weight-free default), ``onnx:PATH.onnx`` (YOLOX-style model),
``dets:PATH/det.txt`` (replay of saved MOT detections). ``make_detector`` raises ValueError
listing the valid names for an unknown one.

Boxes: ``Detector.pixels`` says which pixels the boxes are in: ``"image"`` (the frame's own,
distorted pixels; map them with :func:`companion.detectors.undistort.undistort_detections` when
camera.yaml has ``dist``) or ``"undistorted"`` (the detector already works in undistorted pixels,
e.g. the motion detector given a camera with distortion).
"""
from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Union

import numpy as np

from companion.detectors.config import DetectorConfig, load_detector_config
from companion.sources.base import Frame
from dmtrack.geometry.camera import CameraModel
from dmtrack.types import Detections

log = logging.getLogger(__name__)

__all__ = ["Detector", "DETECTORS", "register_detector", "make_detector", "parse_spec", "SafeDetector",
           "frame_image"]

FrameLike = Union[Frame, np.ndarray]


def frame_image(frame: FrameLike) -> np.ndarray:
    """The image of a Frame (or an ndarray passed directly)."""
    return frame.image if isinstance(frame, Frame) else np.asarray(frame)


class Detector(ABC):
    """One frame in, detections out.

    name         registry name ("motion", "onnx", "dets")
    pixels       "image" or "undistorted": the pixels the boxes are in (module docstring)
    class_names  {class id: name} of the classes it reports
    """

    name: str = "?"
    pixels: str = "image"
    class_names: dict[int, str] = {}

    @abstractmethod
    def detect(self, frame: FrameLike, camera_motion: np.ndarray | None = None) -> Detections:
        """Detections of one frame.

        frame          Frame (image (H, W, 3) uint8 BGR) — an ndarray image is accepted by the
                       image-based detectors
        camera_motion  (3, 3) homography mapping the previous frame's pixels to this frame's
                       (from telemetry or image CMC); None = unknown (identity)
        Returns Detections (xyxy (M, 4) pixels, scores (M,), classes (M,) int).
        """

    def reset(self) -> None:
        """Forget any state carried between frames (e.g. after a seek or a source reconnect)."""

    def close(self) -> None:
        """Release resources (sessions, files)."""


# -- registry ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Entry:
    factory: Callable[..., Detector]   # factory(arg, config: DetectorConfig, camera) -> Detector
    needs_arg: bool
    usage: str


DETECTORS: dict[str, _Entry] = {}


def register_detector(name: str, factory: Callable[..., Detector], needs_arg: bool, usage: str) -> None:
    """Register ``factory(arg: str | None, config: DetectorConfig, camera: CameraModel | None)``."""
    DETECTORS[name] = _Entry(factory, needs_arg, usage)


def parse_spec(spec: str) -> tuple[str, str | None]:
    """``"onnx:model.onnx"`` -> ("onnx", "model.onnx"); ``"motion"`` -> ("motion", None)."""
    name, sep, arg = str(spec).strip().partition(":")
    name = name.strip().lower()
    if name not in DETECTORS:
        raise ValueError(f"unknown detector {name!r} (spec {spec!r}); valid names: "
                         f"{', '.join(e.usage for _, e in sorted(DETECTORS.items()))}")
    entry = DETECTORS[name]
    if entry.needs_arg and not (sep and arg.strip()):
        raise ValueError(f"detector {name!r} needs a path: {entry.usage}")
    if not entry.needs_arg and sep:
        raise ValueError(f"detector {name!r} takes no argument (got {spec!r}); use {entry.usage}")
    return name, (arg.strip() if sep else None)


def make_detector(spec: str = "motion", config: DetectorConfig | str | Path | None = None,
                  camera: CameraModel | None = None, safe: bool = False) -> Detector:
    """Build a detector from a spec string (module docstring).

    config  DetectorConfig, a detector.yaml path, or None (defaults)
    camera  the camera model: the motion detector then works in undistorted pixels when it has
            lens distortion (``pixels == "undistorted"``)
    safe    wrap it in SafeDetector (exceptions on a frame -> logged, counted, empty detections)
    """
    _ensure_builtin()
    name, arg = parse_spec(spec)
    if config is None or isinstance(config, (str, Path)):
        config = load_detector_config(config)
    det = DETECTORS[name].factory(arg, config, camera)
    return SafeDetector(det) if safe else det


def _ensure_builtin() -> None:
    """Import the built-in detectors (they register themselves)."""
    import companion.detectors.motion  # noqa: F401
    import companion.detectors.onnx  # noqa: F401
    import companion.detectors.replay  # noqa: F401


# -- safety wrapper ------------------------------------------------------------------------------

class SafeDetector(Detector):
    """A detector whose exceptions never reach the caller.

    An exception (or a result that is not Detections) on one frame is logged — with traceback
    the first ``log_first`` times, then one line every ``log_every`` errors — counted in
    ``errors``, and turned into empty detections; the wrapped detector is reset so that its
    frame-to-frame state does not mix frames across the failure.

    errors      frames whose detection failed
    frames      frames seen
    last_error  the most recent exception (or None)
    """

    def __init__(self, detector: Detector, log_first: int = 3, log_every: int = 100) -> None:
        self.detector = detector
        self.log_first = int(log_first)
        self.log_every = max(1, int(log_every))
        self.errors = 0
        self.frames = 0
        self.last_error: BaseException | None = None

    @property
    def name(self) -> str:  # type: ignore[override]
        return self.detector.name

    @property
    def pixels(self) -> str:  # type: ignore[override]
        return self.detector.pixels

    @property
    def class_names(self) -> dict[int, str]:  # type: ignore[override]
        return self.detector.class_names

    @property
    def uses_pose(self) -> bool:
        return bool(getattr(self.detector, "uses_pose", False))

    def detect(self, frame: FrameLike, camera_motion: np.ndarray | None = None, **kw) -> Detections:
        self.frames += 1
        try:
            out = self.detector.detect(frame, camera_motion, **kw)
            if not isinstance(out, Detections):
                raise TypeError(f"{type(self.detector).__name__}.detect returned {type(out).__name__}, not Detections")
            return out
        except Exception as exc:  # noqa: BLE001 - the point of this wrapper
            self.errors += 1
            self.last_error = exc
            index = getattr(frame, "index", "?")
            if self.errors <= self.log_first:
                log.exception("detector %s failed on frame %s (error %d); returning no detections",
                              self.name, index, self.errors)
            elif self.errors % self.log_every == 0:
                log.error("detector %s failed on frame %s: %s (%d errors so far)", self.name, index, exc, self.errors)
            try:
                self.detector.reset()
            except Exception:  # noqa: BLE001
                log.exception("detector %s: reset after an error failed too", self.name)
            return Detections.empty()

    def reset(self) -> None:
        self.detector.reset()

    def close(self) -> None:
        self.detector.close()
