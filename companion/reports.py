"""Step 5's reports: what the ground station is told about the selected target and the tracks.

Every box reported is in the *displayed* image's pixels (the space of the operator's clicks,
:mod:`companion.pipeline`): the tracker's boxes through ``FrameResult.display``; the Target's own
prediction (the tracker dropped the id, or switched it onto another object:
``TargetStatus.predicted``) through the lens once, ``FramePipeline.display_box``.

* :func:`target_box`     the target's box, or None (ERROR, IDLE)
* :func:`target_report`  mav.camera_protocol.TargetReport for CAMERA_TRACKING_IMAGE_STATUS /
                         GEO_STATUS: ERROR → NaN box (searching), IDLE → None (nothing to send),
                         else the box and, with a ground fix and a home, lat/lon/alt, accuracy,
                         slant range and the Target's velocity filter
* :func:`track_entries`  the DEBUG_FLOAT_ARRAY track list (tracked and coasting, selected flagged)
"""
from __future__ import annotations

import math

import numpy as np

from companion.target import TargetState, TargetStatus
from dmtrack.geometry.geodetic import ned_to_geodetic
from dmtrack.types import TrackState

__all__ = ["target_box", "target_report", "track_entries"]


def target_box(status: TargetStatus, result, display_box) -> np.ndarray | None:
    """(4,) displayed-image box of the target, or None. ``result``: the frame's FrameResult;
    ``display_box(xyxy)``: an undistorted box through the lens (FramePipeline.display_box)."""
    t = status.track
    if t is None:
        return None
    xyxy = None if status.predicted else result.display.get(t.track_id)
    return display_box(t.xyxy) if xyxy is None else xyxy


def target_report(status: TargetStatus, selected_id: int | None, box, image_size: tuple[int, int], home):
    """TargetReport of this frame's status (module docstring); ``box`` from :func:`target_box`,
    ``home`` (lat, lon, alt) of the geolocation's NED frame or None."""
    from mav.camera_protocol import GeoFix, TargetReport

    if status.state == TargetState.IDLE:
        return None
    if status.track is None:   # ERROR: lost, searching
        return TargetReport(selected_id or 0, (math.nan,) * 4, image_size, state="error")
    fix, geo = status.fix, None
    if fix is not None and home is not None:
        lat, lon, alt = ned_to_geodetic(*fix.position_ned, *home)
        geo = GeoFix(float(lat), float(lon), float(alt), h_acc_m=fix.h_accuracy,
                     vel_ned=tuple(float(v) for v in status.velocity), dist_m=fix.slant_range)
    return TargetReport(status.track.track_id, tuple(float(v) for v in box), image_size,
                        state=status.state.value, geo=geo)


def track_entries(result, selected_id: int | None) -> list:
    """TrackEntry per tracked and coasting track of ``result`` (displayed boxes)."""
    from mav.camera_protocol import TrackEntry

    return [TrackEntry(t.track_id, tuple(float(v) for v in result.display[t.track_id]), t.score,
                       "tracking" if t.state == TrackState.TRACKED else "coasting", t.track_id == selected_id)
            for t in result.tracks + result.lost]
