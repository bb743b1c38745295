"""Which track the operator selected, and what to report about it each frame.

Selections arrive from the ground station in normalised image coordinates (MAVLink camera
protocol: 0..1 of the image width/height; a point's radius in 0..1 of the image width) or as a
track id. The selection follows that track id until it is released (STOP), or until the track has
been lost longer than `lost_timeout_s` or removed by the tracker.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from dmtrack.boxes import iou_matrix
from dmtrack.types import Track


class TargetState(enum.Enum):
    IDLE = "idle"            # nothing selected
    TRACKING = "tracking"    # the selected track was matched in this frame
    COASTING = "coasting"    # the selected track is lost but still predicted


@dataclass(frozen=True)
class TargetStatus:
    state: TargetState
    track: Track | None = None


class TargetSelection:
    """Holds the selected track id; resolves point / rectangle / id selections against tracks."""

    def __init__(self, lost_timeout_s: float = 3.0) -> None:
        self.lost_timeout_s = lost_timeout_s
        self.selected_id: int | None = None
        self._lost_since: float | None = None
        self.released_reason: str | None = None

    # --- selections: each returns the chosen track id, or None when nothing is there ---------
    def select_point(self, tracks: list[Track], x: float, y: float, radius: float, width: int, height: int) -> int | None:
        """The track whose box contains the point (smallest if several), else the nearest box
        centre within `radius` (normalised to the image width)."""
        if not tracks:
            return None
        px, py = x * width, y * height
        boxes = np.array([t.xyxy for t in tracks])
        inside = (boxes[:, 0] <= px) & (px <= boxes[:, 2]) & (boxes[:, 1] <= py) & (py <= boxes[:, 3])
        if inside.any():
            area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
            k = int(np.argmin(np.where(inside, area, np.inf)))
        else:
            centres = (boxes[:, :2] + boxes[:, 2:]) / 2
            dist = np.hypot(centres[:, 0] - px, centres[:, 1] - py)
            k = int(np.argmin(dist))
            if dist[k] > radius * width:
                return None
        return self._choose(tracks[k].track_id)

    def select_rect(self, tracks: list[Track], x1: float, y1: float, x2: float, y2: float, width: int, height: int) -> int | None:
        """The track overlapping the rectangle best (IoU > 0)."""
        if not tracks:
            return None
        rect = np.array([[x1 * width, y1 * height, x2 * width, y2 * height]])
        iou = iou_matrix(rect, np.array([t.xyxy for t in tracks]))[0]
        k = int(np.argmax(iou))
        return self._choose(tracks[k].track_id) if iou[k] > 0 else None

    def select_id(self, tracks: list[Track], track_id: int) -> int | None:
        return self._choose(track_id) if any(t.track_id == track_id for t in tracks) else None

    def release(self, reason: str = "stopped by the operator") -> None:
        self.selected_id = None
        self._lost_since = None
        self.released_reason = reason

    def _choose(self, track_id: int) -> int:
        self.selected_id = int(track_id)
        self._lost_since = None
        self.released_reason = None
        return self.selected_id

    # --- per frame -----------------------------------------------------------------------------
    def status(self, tracked: list[Track], lost: list[Track], now: float) -> TargetStatus:
        """Where the selected target is in this frame; releases it when it is gone for good."""
        if self.selected_id is None:
            return TargetStatus(TargetState.IDLE)
        for t in tracked:
            if t.track_id == self.selected_id:
                self._lost_since = None
                return TargetStatus(TargetState.TRACKING, t)
        for t in lost:
            if t.track_id == self.selected_id:
                if self._lost_since is None:
                    self._lost_since = now
                if now - self._lost_since <= self.lost_timeout_s:
                    return TargetStatus(TargetState.COASTING, t)
                self.release(f"target lost for more than {self.lost_timeout_s:g} s")
                return TargetStatus(TargetState.IDLE)
        self.release("target track ended")
        return TargetStatus(TargetState.IDLE)
