"""Camera-motion compensation sources: per frame, the homography the tracker removes.

Each source answers ``motion_for_frame(frame_index, unix_time, gray_frame=None) -> (H, name)``:
``H`` (3, 3) maps the previous frame's pixels to this frame's (the tracker's ``camera_motion``),
or ``None`` for no compensation; ``name`` says which source produced it ('telemetry', 'image' or
'none') and is counted in ``counts`` for the run summary.

=============  ========================================================================================
name           what
=============  ========================================================================================
``telemetry``  poses from a *pose provider* ``provider(t) -> CameraPose | None`` (e.g. a
               ``mav.telemetry.TelemetryStore``, which is callable) at the exposure time
               ``t = unix_time − latency_s``; ``telemetry_homography(pose_prev, pose_cur, camera)``
``image``      :class:`dmtrack.geometry.image_cmc.ImageMotionEstimator` on the gray frames
``none``       always None
``auto``       telemetry when both poses exist (fresh), else image when frames are given, else none;
               transitions are logged
=============  ========================================================================================

No MAVLink here: the telemetry source only sees a callable. ``make_cmc_source(name, ...)`` builds one
by name and lists the valid names when the name is unknown.
"""
from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections import Counter
from typing import Callable

import numpy as np

from dmtrack.geometry.homography import TelemetryHomography
from dmtrack.geometry.image_cmc import ImageMotionConfig, ImageMotionEstimator

log = logging.getLogger(__name__)

__all__ = [
    "CameraMotionSource",
    "TelemetryMotionSource",
    "ImageMotionSource",
    "NoMotionSource",
    "AutoMotionSource",
    "register_cmc_source",
    "cmc_source_names",
    "make_cmc_source",
]

_REGISTRY: dict[str, type] = {}


def register_cmc_source(name: str):
    """Class decorator: make a CameraMotionSource available to make_cmc_source under ``name``."""

    def deco(cls):
        if name in _REGISTRY:
            raise ValueError(f"CMC source {name!r} is already registered ({_REGISTRY[name].__name__})")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def cmc_source_names() -> list[str]:
    return sorted(_REGISTRY)


class CameraMotionSource(ABC):
    """Per-frame camera motion. Subclasses implement :meth:`_motion`.

    Attributes
    ----------
    counts : Counter    frames per producing source ('telemetry' | 'image' | 'none')
    reasons : Counter   why a frame got no compensation
    """

    name = "base"

    def __init__(self) -> None:
        self.counts: Counter = Counter()
        self.reasons: Counter = Counter()

    def motion_for_frame(self, frame_index: int, unix_time: float, gray_frame=None) -> tuple[np.ndarray | None, str]:
        """(H (3, 3) | None, producing source name) for this frame (previous → current pixels)."""
        H, src = self._motion(int(frame_index), float(unix_time), gray_frame)
        self.counts[src] += 1
        return H, src

    @abstractmethod
    def _motion(self, frame_index: int, unix_time: float, gray_frame) -> tuple[np.ndarray | None, str]:
        ...

    def reset(self) -> None:
        """Forget the previous frame (e.g. after a seek)."""

    def summary(self) -> dict:
        return {"source": self.name, "frames": dict(self.counts), "no_compensation_reasons": dict(self.reasons)}


@register_cmc_source("none")
class NoMotionSource(CameraMotionSource):
    """No compensation."""

    def _motion(self, frame_index, unix_time, gray_frame):
        return None, "none"


@register_cmc_source("telemetry")
class TelemetryMotionSource(CameraMotionSource):
    """H from two telemetry poses (dmtrack.geometry.homography.telemetry_homography).

    Parameters
    ----------
    pose_provider : callable(unix_time) -> CameraPose | None
        e.g. a ``mav.telemetry.TelemetryStore``; its ``last_reason`` (when present) is counted.
    camera : CameraModel
    latency_s : float | None
        exposure = frame time − latency_s; None takes camera.latency_s, and when that is unknown
        too, 0 with a warning (DESIGN.md §2: never silently zero).
    use_translation, min_height_m : see telemetry_homography
    """

    def __init__(
        self,
        pose_provider: Callable,
        camera,
        latency_s: float | None = None,
        use_translation: bool = True,
        min_height_m: float = 1.0,
    ) -> None:
        super().__init__()
        if pose_provider is None or not callable(pose_provider):
            raise ValueError("telemetry CMC needs a pose provider: a callable unix_time -> CameraPose | None")
        if camera is None:
            raise ValueError("telemetry CMC needs a CameraModel (camera.yaml)")
        self.pose_provider = pose_provider
        self.camera = camera
        if latency_s is None:
            latency_s = getattr(camera, "latency_s", None)
        if latency_s is None:
            log.warning("telemetry CMC: camera latency unknown (no latency_s in camera.yaml); assumed 0 s")
            latency_s = 0.0
        self.latency_s = float(latency_s)
        self.use_translation = use_translation
        self.min_height_m = min_height_m
        self._homography = TelemetryHomography(camera, use_translation=use_translation, min_height_m=min_height_m)
        self._prev = None
        self.last_reason = "first frame"

    def reset(self) -> None:
        self._prev = None

    def pose(self, unix_time: float):
        """The provider's pose at this frame's exposure time (None with ``last_reason``)."""
        pose = self.pose_provider(unix_time - self.latency_s)
        if pose is None:
            owner = getattr(self.pose_provider, "__self__", self.pose_provider)   # store or store.pose_at
            self.last_reason = str(getattr(owner, "last_reason", "no pose"))
        return pose

    def homography(self, unix_time: float) -> np.ndarray | None:
        """H from the previous call's pose to this one's; updates the previous pose."""
        pose = self.pose(unix_time)
        prev, self._prev = self._prev, pose
        if pose is None:
            return None
        if prev is None:
            self.last_reason = "no pose for the previous frame"
            return None
        return self._homography(prev, pose)

    def _motion(self, frame_index, unix_time, gray_frame):
        H = self.homography(unix_time)
        if H is None:
            self.reasons[self.last_reason] += 1
            return None, "none"
        return H, "telemetry"


@register_cmc_source("image")
class ImageMotionSource(CameraMotionSource):
    """H from consecutive gray frames (ImageMotionEstimator)."""

    def __init__(
        self, config: ImageMotionConfig | None = None, estimator: ImageMotionEstimator | None = None, camera=None
    ) -> None:
        """camera: optional CameraModel; with lens distortion H is in undistorted pixels like telemetry's."""
        super().__init__()
        self.estimator = estimator if estimator is not None else ImageMotionEstimator(config or ImageMotionConfig(), camera)
        self._warned = False

    def reset(self) -> None:
        self.estimator.reset()

    def push(self, gray_frame) -> None:
        self.estimator.push(gray_frame)

    def _motion(self, frame_index, unix_time, gray_frame):
        if gray_frame is None:
            if not self._warned:
                self._warned = True
                log.warning("image CMC: no frame given (frame %d); no compensation", frame_index)
            self.reasons["no frame"] += 1
            return None, "none"
        H = self.estimator.update(gray_frame)
        if H is None:
            self.reasons[f"image: {self.estimator.last.reason}"] += 1
            return None, "none"
        return H, "image"


@register_cmc_source("auto")
class AutoMotionSource(CameraMotionSource):
    """Telemetry when fresh, image when not (and frames are given), none otherwise.

    While telemetry is used the frames are still handed to the image estimator (``push``, no
    estimation) so that the first fallback frame has a predecessor.
    """

    def __init__(self, telemetry: TelemetryMotionSource | None, image: ImageMotionSource | None) -> None:
        super().__init__()
        self.telemetry = telemetry
        self.image = image
        self._using: str | None = None

    def reset(self) -> None:
        for s in (self.telemetry, self.image):
            if s is not None:
                s.reset()

    def _switch(self, to: str, frame_index: int, why: str) -> None:
        if to == self._using:
            return
        if self._using is None:
            log.info("camera motion: using %s from frame %d", to, frame_index)
        elif to == "telemetry":
            log.info("camera motion: telemetry back at frame %d", frame_index)
        else:
            log.warning("camera motion: telemetry unavailable at frame %d (%s); falling back to %s", frame_index, why, to)
        self._using = to

    def _motion(self, frame_index, unix_time, gray_frame):
        why = "no telemetry source"
        if self.telemetry is not None:
            H = self.telemetry.homography(unix_time)
            if H is not None:
                if self.image is not None and gray_frame is not None:
                    self.image.push(gray_frame)
                self._switch("telemetry", frame_index, "")
                return H, "telemetry"
            why = self.telemetry.last_reason
        if self.image is not None and gray_frame is not None:
            H = self.image.estimator.update(gray_frame)
            self._switch("image", frame_index, why)
            if H is not None:
                return H, "image"
            self.reasons[f"{why}; image: {self.image.estimator.last.reason}"] += 1
            return None, "none"
        self._switch("none", frame_index, why)
        self.reasons[why] += 1
        return None, "none"


def make_cmc_source(
    name: str,
    *,
    pose_provider: Callable | None = None,
    camera=None,
    latency_s: float | None = None,
    image_config: ImageMotionConfig | None = None,
    use_translation: bool = True,
    min_height_m: float = 1.0,
) -> CameraMotionSource:
    """Build a CMC source by name ('auto', 'image', 'none', 'telemetry' or a registered one).

    telemetry needs ``pose_provider`` and ``camera``; auto uses them when given (else image only);
    image/auto take ``image_config`` (and ``camera``: with lens distortion the image estimate is made
    in undistorted pixels too). Raises ValueError listing the valid names for an unknown one.
    """
    if name not in _REGISTRY:
        raise ValueError(f"unknown camera-motion source {name!r}; valid: {', '.join(cmc_source_names())}")

    def tel():
        return TelemetryMotionSource(pose_provider, camera, latency_s, use_translation, min_height_m)

    if name == "telemetry":
        return tel()
    if name == "image":
        return ImageMotionSource(image_config, camera=camera)
    if name == "none":
        return NoMotionSource()
    if name == "auto":
        t = tel() if (pose_provider is not None and camera is not None) else None
        if t is None:
            log.info("camera motion auto: no telemetry/camera given; image only")
        return AutoMotionSource(t, ImageMotionSource(image_config, camera=camera))
    return _REGISTRY[name]()
