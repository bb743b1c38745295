"""The re-acquisition metric of bench/reacquisition.py on hand-made cases (issue 16)."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from reacquisition import reacquisition  # noqa: E402

BOX = np.array([100.0, 100.0, 120.0, 140.0])


def _rows(frames, ident, shift=0.0):
    frames = np.asarray(list(frames))
    return frames, np.full(len(frames), ident), np.repeat((BOX + shift)[None], len(frames), 0)


def _cat(*parts):
    return tuple(np.concatenate(x) for x in zip(*parts))


def test_hand_made_events_at_30_fps():
    # gt object 7 on frames 1..60; object 8 on frames 1..60 elsewhere (shift 300 px)
    gt = _cat(_rows(range(1, 61), 7), _rows(range(1, 61), 8, 300.0))
    # detections: object 7 missed on 11..20 (10 frames = 0.33 s: an event), and on 31..33 (3 frames:
    # too short); object 8 missed on 11..20 as well
    det7 = [f for f in range(1, 61) if not (11 <= f <= 20 or 31 <= f <= 33)]
    det8 = [f for f in range(1, 61) if not 11 <= f <= 20]
    f7, _, b7 = _rows(det7, -1)
    f8, _, b8 = _rows(det8, -1, 300.0)
    det = (np.concatenate([f7, f8]), np.concatenate([b7, b8]))
    # tracker: object 7 keeps id 1 (first matched again on frame 22, within 0.5 s = 15 frames of 21);
    # object 8 is id 2 before the gap and comes back as id 3 -> one of two events re-acquired
    res = _cat(_rows([f for f in range(1, 61) if not 11 <= f <= 21], 1),
               _rows(range(1, 11), 2, 300.0), _rows(range(21, 61), 3, 300.0))
    r = reacquisition(gt, det, res, fps=30.0)
    assert (r["events"], r["reacquired"], r["no_match_after"]) == (2, 1, 0)
    assert r["share"] == 0.5
    assert (r["new_track"], r["other_track"]) == (1, 0)  # id 3 was first reported on frame 21
    # the same, but object 8 comes back as id 1's neighbour id 9 reported since frame 1 far away:
    # an id the tracker already had before the gap
    res9 = _cat(_rows([f for f in range(1, 61) if not 11 <= f <= 21], 1), _rows(range(1, 11), 2, 300.0),
                _rows(range(1, 11), 9, 900.0), _rows(range(21, 61), 9, 300.0))
    r = reacquisition(gt, det, res9, fps=30.0)
    assert (r["reacquired"], r["new_track"], r["other_track"]) == (1, 0, 1)


def test_gap_limits_and_late_match():
    gt = _rows(range(1, 200), 5)
    # gaps: 9 frames (< 0.33 s · 30 = 9.9: out), 60 frames (= 2 s: in), 61 frames (out)
    missed = set(range(20, 29)) | set(range(40, 100)) | set(range(120, 181))
    f, _, b = _rows([x for x in range(1, 200) if x not in missed], -1)
    # the tracker has id 4 everywhere except: after the 60-frame gap it first matches on frame 116,
    # 16 frames after 100 (> 15 = 0.5 s): no match in the window
    res = _rows([x for x in range(1, 200) if x not in missed and not 100 <= x <= 115], 4)
    r = reacquisition(gt, (f, b), res, fps=30.0)
    assert (r["events"], r["reacquired"], r["no_match_after"]) == (1, 0, 1)
    # no result box before the gap: the event does not count
    r = reacquisition(gt, (f, b), _rows(range(100, 200), 4), fps=30.0)
    assert r["events"] == 0
