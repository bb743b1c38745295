"""companion.target.Target: selection events, status timers, re-acquisition, velocity."""
from types import SimpleNamespace

import numpy as np
import pytest

from companion.target import Target, TargetConfig, TargetState
from dmtrack.types import Track, TrackState
from mav.commands import Select

W, H = 640, 480


def trk(i, x1, y1, x2, y2, state=TrackState.TRACKED, age=30, v=(0.0, 0.0)):
    return Track(i, np.array([x1, y1, x2, y2], float), 0.9, 0, state, velocity=np.array(v, float), age=age)


TRACKS = [trk(1, 100, 100, 200, 200), trk(2, 150, 150, 400, 400), trk(3, 600, 300, 640, 340)]
BOXES = [t.xyxy for t in TRACKS]


def point(x, y, r=0.0):
    return Select("point", x=x / W, y=y / H, radius=r)


def test_point_inside_picks_the_smallest_containing_box():
    tg = Target()
    assert tg.select(point(175, 175), TRACKS, BOXES, (W, H)) == 1        # inside 1 and 2
    assert tg.select(point(300, 300), TRACKS, BOXES, (W, H)) == 2


def test_a_point_prefers_a_matched_track_over_a_coasting_prediction():
    """(175, 175) is inside coasting track 4 (the smaller box) and matched track 2: the matched one
    is taken; (120, 120), inside only the coasting box, still selects it."""
    tracks = [trk(4, 100, 100, 200, 200, TrackState.LOST), trk(2, 150, 150, 400, 400)]
    boxes = [t.xyxy for t in tracks]
    assert Target().select(point(175, 175), tracks, boxes, (W, H)) == 2
    assert Target().select(point(120, 120), tracks, boxes, (W, H)) == 4


def test_point_outside_takes_nearest_centre_within_radius_and_keeps_the_old_one_otherwise():
    tg = Target()
    # (560, 320) is 60 px from track 3's centre (620, 320); radius 0.1 * 640 = 64 px
    assert tg.select(point(560, 320, 0.1), TRACKS, BOXES, (W, H)) == 3
    assert tg.select(point(560, 320, 0.05), TRACKS, BOXES, (W, H)) is None
    assert tg.selected_id == 3                                              # nothing there: kept


def test_a_late_click_takes_the_track_that_was_under_it_within_click_history_s():
    """Car 7 drove from (100..140) to (160..200) px in x. A click at x = 120 reaches us after the box
    left it: nothing in this frame contains it; the frame of 0.2 s ago did (and track 7 still exists),
    so 7 is chosen with click_history_s 0.5. The same click with the history older than that, or
    with click_history_s 0 (the default), is refused; a box of a track that no longer exists is never taken."""
    now_box = trk(7, 160, 100, 200, 140)
    tracks, boxes = [now_box, trk(8, 400, 400, 440, 440)], [now_box.xyxy, np.array([400, 400, 440, 440.0])]
    recent = [(9.7, {7: np.array([100, 100, 140, 140.0])}), (9.8, {7: np.array([130, 100, 170, 140.0])}),
              (10.0, {7: now_box.xyxy})]
    click = point(120, 120)
    late = TargetConfig(click_history_s=0.5)
    assert Target(late).select(click, tracks, boxes, (W, H), now=10.0) is None      # this frame only
    assert Target(late).select(click, tracks, boxes, (W, H), now=10.0, recent=recent) == 7
    assert Target(late).select(click, tracks, boxes, (W, H), now=10.6, recent=recent) is None   # 0.9 s ago: too old
    assert Target().select(click, tracks, boxes, (W, H), now=10.0, recent=recent) is None       # the default: off
    gone = [(9.8, {5: np.array([100, 100, 140, 140.0])})]                           # track 5 was dropped since
    assert Target(late).select(click, tracks, boxes, (W, H), now=10.0, recent=gone) is None
    # the most recent frame under the point wins: 9 was there 0.1 s ago, 7 0.3 s ago
    both = [(9.7, {7: np.array([110, 110, 130, 130.0])}), (9.9, {9: np.array([100, 100, 150, 150.0])})]
    t9 = trk(9, 300, 100, 350, 150)
    assert Target(late).select(click, tracks + [t9], boxes + [t9.xyxy], (W, H), now=10.0, recent=both) == 9
    with pytest.raises(ValueError, match="click_history_s"):
        TargetConfig(click_history_s=-1)


def test_rectangle_and_id():
    tg = Target()
    assert tg.select(Select("rect", x1=140 / W, y1=140 / H, x2=410 / W, y2=410 / H), TRACKS, BOXES, (W, H)) == 2
    assert tg.select(Select("rect", x1=0, y1=0, x2=0.01, y2=0.01), TRACKS, BOXES, (W, H)) is None
    assert tg.select(Select("id", track_id=3), TRACKS, BOXES, (W, H)) == 3
    assert tg.select(Select("id", track_id=9), TRACKS, BOXES, (W, H)) is None


def test_a_rectangle_that_only_grazes_a_track_is_refused():
    """IoU by hand: rectangle (100..200)² against a box shifted 50 px right: 5000 / 15000 = 0.33
    (≥ rect_min_iou 0.3: taken); shifted 60 px: 4000 / 16000 = 0.25 (refused, the old selection kept)."""
    rect = Select("rect", x1=100 / W, y1=100 / H, x2=200 / W, y2=200 / H)
    tg = Target()
    assert tg.select(Select("id", track_id=3), TRACKS, BOXES, (W, H)) == 3
    grazed = [trk(5, 160, 100, 260, 200)]
    assert tg.select(rect, grazed, [t.xyxy for t in grazed], (W, H)) is None and tg.selected_id == 3
    overlapping = [trk(6, 150, 100, 250, 200)]
    assert tg.select(rect, overlapping, [t.xyxy for t in overlapping], (W, H)) == 6
    assert Target(TargetConfig(rect_min_iou=0.2)).select(rect, grazed, [t.xyxy for t in grazed], (W, H)) == 5


def test_a_click_is_matched_against_the_displayed_boxes_not_the_undistorted_ones():
    """Track 1 is at (100..200) in undistorted pixels but displayed at (300..400) (a lens): a
    click at 350 means track 1, a click at 150 (where only its undistorted box is) nothing."""
    tracks = [trk(1, 100, 100, 200, 200)]
    display = [np.array([300.0, 300, 400, 400])]
    tg = Target()
    assert tg.select(point(150, 150), tracks, display, (W, H)) is None
    assert tg.select(point(350, 350), tracks, display, (W, H)) == 1


def test_tracking_coasting_error_then_idle():
    tg = Target(TargetConfig(coast_timeout_s=1.0, lost_timeout_s=3.0))
    a = trk(1, 100, 100, 140, 140)
    tg.select(Select("id", track_id=1), [a], [a.xyxy], (W, H), now=0.0)
    assert tg.update([a], [], 0.0).state == TargetState.TRACKING
    lost = [trk(1, 100, 100, 140, 140, TrackState.LOST)]
    assert tg.update([], lost, 0.5).state == TargetState.COASTING
    assert tg.update([], lost, 1.0).state == TargetState.COASTING
    s = tg.update([], [], 1.5)                   # the tracker dropped it; searching
    assert s.state == TargetState.ERROR and s.track is None and tg.selected_id == 1
    assert tg.update([], [], 2.9).state == TargetState.ERROR
    assert tg.update([], [], 3.1).state == TargetState.IDLE and tg.selected_id is None
    assert "lost for more than 3" in tg.released_reason


def test_coasting_after_the_tracker_dropped_the_id_reports_the_prediction():
    tg = Target(TargetConfig(coast_timeout_s=1.0))
    a = trk(1, 100, 100, 140, 140, v=(3.0, 0.0))
    tg.select(Select("id", track_id=1), [a], [a.xyxy], (W, H), now=0.0)
    tg.update([a], [], 0.0)
    s = tg.update([], [], 0.1)
    assert s.state == TargetState.COASTING and s.track.track_id == 1
    assert s.track.xyxy[0] == pytest.approx(103.0)                  # moved by its own velocity


def run_gap(tg, target_id, candidate, frames_lost_in_tracker):
    """Target 1 matched at t = 0, then unmatched; the tracker holds it for
    ``frames_lost_in_tracker`` frames, then drops it. ``candidate`` is present from frame 1 on."""
    a = trk(target_id, 100, 100, 140, 140)
    tg.select(Select("id", track_id=target_id), [a], [a.xyxy], (W, H), now=0.0)
    tg.update([a], [], 0.0)
    states = []
    for k in range(1, 20):
        lost = [trk(target_id, 100, 100, 140, 140, TrackState.LOST)] if k <= frames_lost_in_tracker else []
        c = [candidate(k)] if candidate(k) is not None else []
        states.append(tg.update(c, lost, k / 30))
    return states


def test_reacquired_only_after_the_tracker_dropped_the_id():
    tg = Target()
    states = run_gap(tg, 1, lambda k: trk(7, 102, 101, 143, 141, age=k), frames_lost_in_tracker=5)
    assert [s.state for s in states[:5]] == [TargetState.COASTING] * 5      # id 1 still held: no take-over
    assert tg.selected_id == 7 and states[5].state == TargetState.TRACKING and states[5].reacquired
    assert states[5].track.track_id == 7 and tg.reacquisitions == 1
    assert all(s.state == TargetState.TRACKING and not s.reacquired for s in states[6:])


def test_the_tracker_rematching_the_id_changes_nothing():
    tg = Target()
    a = trk(1, 100, 100, 140, 140)
    tg.select(Select("id", track_id=1), [a], [a.xyxy], (W, H), now=0.0)
    tg.update([a], [], 0.0)
    tg.update([trk(7, 100, 100, 140, 140, age=1)], [trk(1, 100, 100, 140, 140, TrackState.LOST)], 0.1)
    s = tg.update([a, trk(7, 100, 100, 140, 140, age=2)], [], 0.2)
    assert s.state == TargetState.TRACKING and s.track.track_id == 1 and tg.reacquisitions == 0


@pytest.mark.parametrize("candidate, why", [
    (lambda k: trk(7, 102, 101, 143, 141, age=200), "a neighbour that existed before the loss"),
    (lambda k: trk(7, 90, 90, 160, 160, age=k), "twice the size"),
    (lambda k: trk(7, 400, 100, 440, 140, age=k), "far from the prediction"),
    (lambda k: trk(7, 102, 101, 143, 141, age=k + 10, v=(12.0, 0.0)), "moving differently"),
])
def test_no_takeover_by_an_incompatible_track(candidate, why):
    tg = Target()
    states = run_gap(tg, 1, candidate, frames_lost_in_tracker=2)
    assert tg.reacquisitions == 0 and tg.selected_id == 1, why
    assert states[-1].state == TargetState.COASTING                      # still searching (0.63 s < 2 s)


def run_switch(tg, jumped, frames=12):
    """Target 1 matched at (100, 100, 140, 140) for frames 0-4; from frame 5 the tracker's id 1 is
    ``jumped(k)`` (a box, or None: not matched) while the target's object stays where it was and
    comes back as new track 7 from frame 7 on."""
    a = trk(1, 100, 100, 140, 140)
    tg.select(Select("id", track_id=1), [a], [a.xyxy], (W, H), now=0.0)
    states = [tg.update([a], [], k / 30) for k in range(5)]
    for k in range(5, frames):
        box = jumped(k)
        tracked = [] if box is None else [trk(1, *box)]
        if k >= 7:
            tracked.append(trk(7, 101, 100, 141, 140, age=k - 6))
        states.append(tg.update(tracked, [], k / 30))
    return states


def test_an_id_switch_onto_another_object_keeps_the_object_not_the_id():
    """The tracker carries id 1 onto an object 200 px away (IoU 0 with the target's prediction):
    the target coasts on its own prediction, never reports the other object, and the new track
    born on the target's object takes over (brief of issue 13: "an id switch under the target does
    not lose it")."""
    tg = Target()
    states = run_switch(tg, lambda k: (300, 100, 340, 140))
    for s in states[5:7]:
        assert s.state == TargetState.COASTING and s.predicted and s.track.xyxy[0] == pytest.approx(100.0)
    assert states[7].state == TargetState.TRACKING and states[7].reacquired and states[7].track.track_id == 7
    assert tg.selected_id == 7 and tg.reacquisitions == 1
    assert all(s.track.track_id == 7 and s.track.xyxy[0] == 101 for s in states[7:])


def test_a_one_frame_jump_of_the_id_is_taken_back_when_it_returns():
    tg = Target()
    states = run_switch(tg, lambda k: (300, 100, 340, 140) if k == 5 else (100, 100, 140, 140))
    assert states[5].state == TargetState.COASTING and states[5].predicted
    assert all(s.state == TargetState.TRACKING and s.track.track_id == 1 for s in states[6:])
    assert tg.selected_id == 1 and tg.reacquisitions == 0


def test_a_detached_id_is_taken_back_only_at_the_prediction():
    """Id 1 jumps 200 px away at frame 5 (detached), then at frame 6 returns 30 px from the
    prediction: inside the re-acquisition image gate (1 · 56.6 px diagonal · (1 + 0.067 s) =
    60 px) but off the jump gate (0.6 · 40 px · 1.067 = 25.6 px) — a neighbour, not the object:
    with switch_strict_return it stays detached (the new track 7 at the prediction takes over at
    frame 7); without, the loose gate takes the neighbour back."""
    path = {5: (300, 100, 340, 140), 6: (130, 100, 170, 140)}
    strict = run_switch(Target(), lambda k: path.get(k, (130, 100, 170, 140)), frames=8)
    assert strict[6].state == TargetState.COASTING and strict[6].predicted
    assert strict[7].reacquired and strict[7].track.track_id == 7
    loose = run_switch(Target(TargetConfig(switch_strict_return=False)),
                       lambda k: path.get(k, (130, 100, 170, 140)), frames=8)
    assert loose[6].state == TargetState.TRACKING and loose[6].track.track_id == 1 and loose[6].track.xyxy[0] == 130
    # 20 px (0.5 √area) from the prediction: the object itself, taken back either way
    back = run_switch(Target(), lambda k: (300, 100, 340, 140) if k == 5 else (120, 100, 160, 140), frames=7)
    assert back[6].state == TargetState.TRACKING and back[6].track.track_id == 1


def test_a_return_from_a_short_excursion_onto_a_neighbour_is_no_switch():
    """The id slides 0.5 √area a frame onto a neighbour (each step inside switch_gate 0.6), then
    returns to the target in one step (1.0 √area off the prediction): the return lies on a box the
    target was matched at 2 frames before (inside switch_memory_s = 0.3 s), so it is kept."""
    tg = Target()
    path = {5: (120, 100, 160, 140), 6: (140, 100, 180, 140)}
    states = run_switch(tg, lambda k: path.get(k, (100, 100, 140, 140)), frames=9)
    assert all(s.state == TargetState.TRACKING and s.track.track_id == 1 and not s.predicted for s in states)
    assert not tg.detached and tg.reacquisitions == 0


def test_a_consistent_match_is_no_switch():
    """Moving 4 px a frame along its velocity, box 40 px: each match overlaps the prediction."""
    tg = Target()
    a = trk(1, 100, 100, 140, 140, v=(4.0, 0.0))
    tg.select(Select("id", track_id=1), [a], [a.xyxy], (W, H), now=0.0)
    for k in range(10):
        s = tg.update([trk(1, 100 + 4 * k, 100, 140 + 4 * k, 140, v=(4.0, 0.0))], [], k / 30)
        assert s.state == TargetState.TRACKING and not s.predicted and not tg.detached


def run_gap_rematch(tg, rematch, gap_frames, selected_state=TrackState.TRACKED):
    """Target 1 (40 px box at x 100) selected and matched at frame 0, coasted by the tracker for
    ``gap_frames`` frames, then re-matched by the tracker at ``rematch`` (x1 of the box)."""
    a = trk(1, 100, 100, 140, 140, state=selected_state)
    tg.select(Select("id", track_id=1), [a], [a.xyxy], (W, H), now=0.0)
    if selected_state == TrackState.TRACKED:
        tg.update([a], [], 0.0)
    else:
        tg.update([], [a], 0.0)
    for k in range(1, gap_frames + 1):
        tg.update([], [trk(1, 100, 100, 140, 140, TrackState.LOST)], k / 30)
    return tg.update([trk(1, rematch, 100, rematch + 40, 140)], [], (gap_frames + 1) / 30)


def test_a_rematch_after_a_gap_onto_another_object_is_an_id_switch():
    """After 2 frames coasting (Δt = 0.1 s) the tracker re-matches id 1 30 px away: 0.75 √area >
    0.6 · (1 + 0.1) = 0.66 √area from the prediction — detached with switch_after_gap_s 0.5,
    trusted with 0 (every re-match after a gap trusted) or with a gap longer than the setting."""
    s = run_gap_rematch(Target(TargetConfig(switch_after_gap_s=0.5)), 130, 2)
    assert s.state == TargetState.COASTING and s.predicted and s.track.xyxy[0] == pytest.approx(100.0)
    s = run_gap_rematch(Target(TargetConfig(switch_after_gap_s=0.0)), 130, 2)
    assert s.state == TargetState.TRACKING and s.track.xyxy[0] == 130
    s = run_gap_rematch(Target(TargetConfig(switch_after_gap_s=0.05)), 130, 2)
    assert s.state == TargetState.TRACKING and s.track.xyxy[0] == 130
    # 20 px: 0.5 √area, inside the grown gate: the same object
    s = run_gap_rematch(Target(TargetConfig(switch_after_gap_s=0.5)), 120, 2)
    assert s.state == TargetState.TRACKING and s.track.xyxy[0] == 120


def test_a_track_selected_while_coasting_is_trusted_on_its_first_match():
    """Selected while the tracker coasts it, the remembered box is the tracker's prediction, not a
    measurement: the first match (30 px away) is taken, not called an id switch."""
    s = run_gap_rematch(Target(TargetConfig(switch_after_gap_s=0.5)), 130, 2, selected_state=TrackState.LOST)
    assert s.state == TargetState.TRACKING and s.track.xyxy[0] == 130 and not s.predicted


def ground_locate(metres_per_px):
    """A nadir-like geometry: ground NED = pixel centre × scale (fixed pose)."""
    def locate(xyxy, sigma=1.0):
        c = (np.asarray(xyxy[:2]) + np.asarray(xyxy[2:])) / 2
        return SimpleNamespace(position_ned=np.array([c[1] * metres_per_px, c[0] * metres_per_px, 0.0]),
                               h_accuracy=1.0, slant_range=30.0)
    return locate


def test_on_the_ground_when_geometry_is_given():
    """At 0.5 m/px a candidate 25 px away in the image is 12.5 m away on the ground: beyond the
    ground gate at Δt ≈ 0.1 s (4 + 4·0.1 m) although well inside the image gate."""
    near = Target()
    a = trk(1, 100, 100, 140, 140)
    for tg, scale in ((near, 0.05), (Target(), 0.5)):
        tg.select(Select("id", track_id=1), [a], [a.xyxy], (W, H), now=0.0)
        tg.update([a], [], 0.0, locate=ground_locate(scale))
        s = tg.update([trk(7, 125, 100, 165, 140, age=1)], [], 0.1, locate=ground_locate(scale))
        assert s.reacquired == (scale == 0.05)


def test_velocity_reset_on_every_select_and_bounded():
    """Object A at rest at north 0, object B at rest at north 2 m: selecting B right after A (no
    STOP) must not report the 2 m step as a velocity (60 m/s between consecutive fixes: below the
    jump rule, so only the reset on select keeps it out); a 10 m/s object under an 8 m/s bound
    reads 8 m/s in its own direction."""
    locate = ground_locate(1.0)     # 1 m per pixel: the box centre's row is north, its column east
    tg = Target()
    a, b = trk(1, 0, -20, 40, 20), trk(2, 0, -18, 40, 22)
    tg.select(Select("id", track_id=1), [a, b], [a.xyxy, b.xyxy], (W, H), now=0.0)
    for k in range(30):
        s = tg.update([a, b], [], k / 30, locate=locate)
    assert np.allclose(s.velocity, 0, atol=1e-9)
    tg.select(Select("id", track_id=2), [a, b], [a.xyxy, b.xyxy], (W, H), now=1.0)
    assert tg.last_seen == 1.0
    seen = [tg.update([a, b], [], 1.0 + k / 30, locate=locate).velocity for k in range(30)]
    assert all(np.all(np.isnan(v)) for v in seen[:9])                 # < velocity_min_span_s of B's fixes
    assert all(np.allclose(v, 0, atol=1e-9) for v in seen[10:])
    tg.release()
    assert tg.update([a, b], [], 2.0).state == TargetState.IDLE
    moving = Target(TargetConfig(max_target_speed_m_s=8.0))
    for k in range(30):
        x = 10.0 * k / 30               # 10 m/s east
        c = trk(3, x, 0, x + 40, 40, v=(10 / 30, 0))
        if k == 0:
            moving.select(Select("id", track_id=3), [c], [c.xyxy], (W, H), now=0.0)
        s = moving.update([c], [], k / 30, locate=locate)
    assert np.linalg.norm(s.velocity) == pytest.approx(8.0)            # clipped to max_target_speed_m_s
    assert s.velocity[1] > 0                                            # east, the direction kept


def test_a_jump_faster_than_the_bound_restarts_the_velocity_fit():
    locate = ground_locate(1.0)
    tg = Target(TargetConfig(switch_gate=0.0))   # the id-switch rule off: the fix itself is checked
    a = trk(1, 0, 0, 40, 40)
    tg.select(Select("id", track_id=1), [a], [a.xyxy], (W, H), now=0.0)
    for k in range(20):
        tg.update([a], [], k / 30, locate=locate)
    far = trk(1, 300, 0, 340, 40)           # 300 m in 1/30 s: not the same object
    s = tg.update([far], [], 20 / 30, locate=locate)
    assert np.all(np.isnan(s.velocity))


@pytest.mark.parametrize("field, value", [("coast_timeout_s", 0.0), ("max_target_speed_m_s", -1.0),
                                          ("size_ratio", 0.5), ("min_motion_age", 1.5), ("switch_gate", -1.0),
                                          ("rect_min_iou", 0.0), ("rect_min_iou", 1.5),
                                          ("switch_after_gap_s", -0.1), ("switch_strict_return", 1)])
def test_config_validated(field, value):
    with pytest.raises(ValueError, match=field):
        TargetConfig(**{field: value})
