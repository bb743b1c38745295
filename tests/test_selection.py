import numpy as np
import pytest

from companion.selection import TargetSelection, TargetState
from dmtrack.types import Track, TrackState


def trk(i, x1, y1, x2, y2, state=TrackState.TRACKED):
    return Track(i, np.array([x1, y1, x2, y2], float), 0.9, 0, state)


TRACKS = [trk(1, 100, 100, 200, 200), trk(2, 150, 150, 400, 400), trk(3, 600, 300, 640, 340)]


def test_point_inside_picks_the_smallest_containing_box():
    sel = TargetSelection()
    assert sel.select_point(TRACKS, 175 / 640, 175 / 480, 0.0, 640, 480) == 1  # inside 1 and 2
    assert sel.select_point(TRACKS, 300 / 640, 300 / 480, 0.0, 640, 480) == 2


def test_point_outside_takes_nearest_centre_within_radius():
    sel = TargetSelection()
    # (560, 320) is 60 px from track 3's centre (620, 320); radius 0.1 * 640 = 64 px
    assert sel.select_point(TRACKS, 560 / 640, 320 / 480, 0.1, 640, 480) == 3
    sel.release()
    assert sel.select_point(TRACKS, 560 / 640, 320 / 480, 0.05, 640, 480) is None
    assert sel.selected_id is None


def test_rectangle_and_id():
    sel = TargetSelection()
    assert sel.select_rect(TRACKS, 140 / 640, 140 / 480, 410 / 640, 410 / 480, 640, 480) == 2
    assert sel.select_rect(TRACKS, 0, 0, 0.01, 0.01, 640, 480) is None
    assert sel.select_id(TRACKS, 3) == 3 and sel.select_id(TRACKS, 9) is None


def test_coasting_then_idle_after_timeout():
    sel = TargetSelection(lost_timeout_s=1.0)
    sel.select_id(TRACKS, 1)
    assert sel.status(TRACKS, [], now=0.0).state == TargetState.TRACKING
    lost = [trk(1, 100, 100, 200, 200, TrackState.LOST)]
    assert sel.status([], lost, now=0.5).state == TargetState.COASTING
    assert sel.status([], lost, now=1.4).state == TargetState.COASTING
    assert sel.status([], lost, now=1.6).state == TargetState.IDLE
    assert sel.selected_id is None and "lost" in sel.released_reason


def test_track_removed_releases():
    sel = TargetSelection()
    sel.select_id(TRACKS, 2)
    assert sel.status([], [], now=0).state == TargetState.IDLE
    assert sel.released_reason == "target track ended"
