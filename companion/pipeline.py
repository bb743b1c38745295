"""One frame through the tracking pipeline — the same steps for ``dmtrack-companion`` and ``dmtrack track``.

    frame k, stamp t_k
      pose       P_k = poses(t_k − latency_s)                        queried once (cached for the CMC)
      motion     H_k, source = cmc.motion_for_frame(k, t_k, gray_k)  fused | telemetry | image | none
      detect     detector.detect(frame, camera_motion=H_k), or the saved detections of frame k
      lens in    boxes → undistorted pixels (once, when camera.yaml has ``dist`` and the boxes are
                 in the image's own pixels)
      track      tracker.update(dets, frame_time=t_k, camera_motion=H_k)
      lens out   every reported box (tracked and coasting) → the displayed image's pixels, once:
                 ``FrameResult.display`` serves the reports, the track list, tracks.txt, the
                 annotated video and the matching of the operator's clicks

Geometry (rays, homographies, geolocation, the tracker) stays in undistorted pixels
(DESIGN.md §2). The selected target (:mod:`companion.target`) is updated by the caller with
:meth:`FramePipeline.locate`, which geolocates a box with the frame's pose ``P_k``.

Hooks: ``detector`` is any object with ``detect(frame, camera_motion=None)`` (and optionally
``pixels``); ``on_result`` callbacks receive each FrameResult (e.g. a video stream writer).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from dmtrack.geometry.geolocate import geolocate_box
from dmtrack.types import Detections, Track

__all__ = ["FrameResult", "FramePipeline", "PoseOnce"]


@dataclass
class FrameResult:
    """What the pipeline made of one frame.

    index, time    frame number (1-based) and stamp (UNIX s); time None for a frame without one
    tracks, lost   confirmed tracks matched in this frame / coasting (boxes in undistorted pixels)
    display        {track_id: (4,) box in the displayed image's pixels} for tracks and lost
    camera_motion  (3, 3) homography previous → this frame, or None
    cmc_source     'fused' | 'telemetry' | 'image' | 'none'
    pose           CameraPose at the exposure (t − latency_s), or None
    detections     number of detections
    """

    index: int
    time: float | None
    tracks: list[Track]
    lost: list[Track]
    display: dict[int, np.ndarray] = field(default_factory=dict)
    camera_motion: np.ndarray | None = None
    cmc_source: str = "none"
    pose: object | None = None
    detections: int = 0

    def displayed(self, track: Track) -> Track:
        """The track with its box in the displayed image's pixels."""
        box = self.display.get(track.track_id)
        if box is None or box is track.xyxy:
            return track
        from dataclasses import replace

        return replace(track, xyxy=box)


class PoseOnce:
    """A pose provider that answers the same time from a one-entry cache, so that the CMC source
    and the geolocation share one query per frame."""

    def __init__(self, provider: Callable) -> None:
        self.provider = provider
        self._key: float | None = None
        self._pose = None
        self.queries = 0

    def __call__(self, t: float):
        if t != self._key:
            self._key, self._pose = t, self.provider(t)
            self.queries += 1
        return self._pose

    @property
    def last_reason(self) -> str:
        """Why the provider gave no pose (the telemetry store's ``last_reason``), for the CMC's counts."""
        owner = getattr(self.provider, "__self__", self.provider)
        return str(getattr(owner, "last_reason", "no pose"))


class FramePipeline:
    """Per-frame steps of the module docstring.

    tracker          dmtrack.Tracker
    camera           CameraModel (None: no lens mapping, no geolocation)
    cmc              a CMC source (dmtrack.geometry.cmc.make_cmc_source), built over ``poses``
    detector         used when ``step`` gets no detections (None: detections must be given)
    poses            PoseOnce over the pose provider (None: no telemetry)
    latency_s        exposure = stamp − latency_s (``set_latency`` changes it here and in the CMC)
    global_position  pose -> (3,) vehicle NED in the geolocation's frame (default pose.position_ned)
    """

    def __init__(self, tracker, camera=None, cmc=None, *, detector=None, poses: PoseOnce | None = None,
                 latency_s: float = 0.0, global_position: Callable | None = None) -> None:
        self.tracker = tracker
        self.camera = camera
        self.cmc = cmc
        self.detector = detector
        self.poses = poses
        self.latency_s = float(latency_s)
        self.global_position = global_position or (lambda pose: np.asarray(pose.position_ned, float))
        self.on_result: list[Callable[[FrameResult], None]] = []
        self.seconds = {"cmc": 0.0, "detect": 0.0, "track": 0.0}   # wall time per step, summed
        self._distorted = camera is not None and camera.has_distortion

    def set_latency(self, latency_s: float) -> None:
        """Adopt a capture latency (here and in the CMC); the fused CMC may now use telemetry as its prior."""
        self.latency_s = float(latency_s)
        if hasattr(self.cmc, "latency_known"):
            self.cmc.latency_known = True
        for source in (self.cmc, getattr(self.cmc, "telemetry", None)):
            if source is not None and hasattr(source, "latency_s"):
                source.latency_s = self.latency_s

    def step(self, index: int, t: float | None, *, frame=None, gray=None,
             detections: Detections | None = None, measurable: bool = True) -> FrameResult:
        """One frame. ``frame`` (a sources.Frame) feeds the detector and the image CMC; ``gray``
        alone feeds the image CMC; ``detections`` (image pixels) replace the detector.
        ``measurable`` False (a frame of the wrong size, a frame without a time): nothing is
        detected or compensated, the tracks coast."""
        H, source, pose = None, "none", None
        if not measurable or t is None:
            if self.cmc is not None and t is None:
                self.cmc.reset()
            dets = Detections.empty()
        else:
            if gray is None and frame is not None:
                gray = frame.gray
            t0 = time.perf_counter()
            if self.poses is not None:
                pose = self.poses(t - self.latency_s)
            if self.cmc is not None:
                H, source = self.cmc.motion_for_frame(index, t, gray)
            t1 = time.perf_counter()
            if detections is None:
                extra = {"pose": pose} if getattr(self.detector, "uses_pose", False) else {}
                detections = self.detector.detect(frame, camera_motion=H, **extra)
                in_image = getattr(self.detector, "pixels", "image") == "image"
            else:
                in_image = True
            dets = self._lens_in(detections) if in_image else detections
            self.seconds["cmc"] += t1 - t0
            self.seconds["detect"] += time.perf_counter() - t1
        t0 = time.perf_counter()
        tracks = self.tracker.update(dets, frame_time=t, camera_motion=H)
        lost = self.tracker.lost_tracks()
        self.seconds["track"] += time.perf_counter() - t0
        result = FrameResult(index, t, tracks, lost, self._lens_out(tracks + lost), H, source, pose, len(dets))
        for hook in self.on_result:
            hook(result)
        return result

    def _lens_in(self, dets: Detections) -> Detections:
        if not self._distorted or not len(dets):
            return dets
        from companion.detectors.undistort import undistort_detections

        return undistort_detections(dets, self.camera)

    def _lens_out(self, tracks: list[Track]) -> dict[int, np.ndarray]:
        if not tracks:
            return {}
        if not self._distorted:
            return {t.track_id: t.xyxy for t in tracks}
        from companion.detectors.undistort import distort_boxes

        boxes = distort_boxes(np.array([t.xyxy for t in tracks]), self.camera)
        return {t.track_id: b for t, b in zip(tracks, boxes)}

    def display_box(self, xyxy: np.ndarray) -> np.ndarray:
        """One undistorted box (4,) in the displayed image's pixels (a box no track holds)."""
        if not self._distorted:
            return np.asarray(xyxy, float)
        from companion.detectors.undistort import distort_boxes

        return distort_boxes(np.asarray(xyxy, float), self.camera)[0]

    def locate(self, result: FrameResult):
        """``locate(xyxy, pixel_sigma) -> GroundFix | None`` with this frame's pose, or None when
        the pose has no position or height (no geometry: the target gates in the image)."""
        pose = result.pose
        if self.camera is None or pose is None or pose.position_ned is None or not pose.height_agl:
            return None
        position = self.global_position(pose)
        R = pose.camera_rotation(self.camera)

        def locate(xyxy, pixel_sigma: float = 1.0):
            return geolocate_box(self.camera, xyxy, position, R, pose.height_agl, pixel_sigma=pixel_sigma)

        return locate
