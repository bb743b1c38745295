"""Typed values that cross the tracker's public boundary: detections in, tracks out."""
from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np


class TrackState(enum.IntEnum):
    """Lifecycle of a track (ByteTrack): New -> Tracked <-> Lost -> Removed."""

    NEW = 0       # born this frame from an unmatched high-score detection, not yet confirmed
    TRACKED = 1   # confirmed and matched in the current frame
    LOST = 2      # confirmed, unmatched for 1..max_time_lost frames; still predicted (coasting)
    REMOVED = 3   # gone; its id is never reused by this tracker


@dataclass(frozen=True)
class Detections:
    """One frame's detections.

    xyxy    (M, 4) float64  corners in pixels
    scores  (M,)   float64  detector confidence in [0, 1]
    classes (M,)   int64    class id (0 when the detector has one class)
    """

    xyxy: np.ndarray
    scores: np.ndarray
    classes: np.ndarray

    def __post_init__(self) -> None:
        xyxy = np.asarray(self.xyxy, dtype=np.float64).reshape(-1, 4)
        scores = np.asarray(self.scores, dtype=np.float64).reshape(-1)
        classes = np.asarray(self.classes, dtype=np.int64).reshape(-1)
        if not (len(xyxy) == len(scores) == len(classes)):
            raise ValueError(
                f"Detections: xyxy has {len(xyxy)} rows, scores {len(scores)}, classes {len(classes)}; they must match"
            )
        object.__setattr__(self, "xyxy", xyxy)
        object.__setattr__(self, "scores", scores)
        object.__setattr__(self, "classes", classes)

    @classmethod
    def from_array(cls, arr: np.ndarray) -> "Detections":
        """(M, 5) [x1, y1, x2, y2, score] or (M, 6) [..., cls] -> Detections."""
        arr = np.asarray(arr, dtype=np.float64)
        if arr.size == 0:
            return cls.empty()
        if arr.ndim != 2 or arr.shape[1] not in (5, 6):
            raise ValueError(f"detections must be (M, 5) or (M, 6) [x1, y1, x2, y2, score(, cls)], got {arr.shape}")
        classes = arr[:, 5] if arr.shape[1] == 6 else np.zeros(len(arr))
        return cls(arr[:, :4], arr[:, 4], classes.astype(np.int64))

    @classmethod
    def empty(cls) -> "Detections":
        return cls(np.zeros((0, 4)), np.zeros(0), np.zeros(0, dtype=np.int64))

    def __len__(self) -> int:
        return len(self.scores)

    def subset(self, index: np.ndarray) -> "Detections":
        return Detections(self.xyxy[index], self.scores[index], self.classes[index])


@dataclass(slots=True)
class Track:
    """A track as the tracker reports it for one frame (a snapshot: changing it changes nothing in
    the tracker; slotted rather than frozen because it is built for every track on every frame).

    xyxy      (4,) box in pixels: the matched detection's box after the Kalman update, or the
              prediction while the track is lost (coasting)
    velocity  (2,) centre velocity in pixels per frame, in the current frame's image
    sigma     (2,) predicted standard deviation of the centre (σ_cx, σ_cy) in pixels
    age       frames since the track was born; time_since_update: frames since its last match
    """

    track_id: int
    xyxy: np.ndarray
    score: float
    cls: int
    state: TrackState
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    sigma: np.ndarray = field(default_factory=lambda: np.zeros(2))
    age: int = 0
    time_since_update: int = 0
