"""The operator's selected target: selection, status, re-acquisition, geolocation and velocity.

One object owns everything about the target (the safety gate reads its state, the reports and the
follow outputs read its status), so that a new selection resets all of it at once.

Selection — typed events (:class:`mav.commands.Select`: point / rect / id) through one path,
:meth:`Target.select`. Points and rectangles arrive normalised to the *displayed* image (MAVLink
camera protocol: 0..1 of width/height, a point's radius in image widths); they are compared with
the tracks' boxes in that same space (the pipeline's distorted "display" boxes), never with
undistorted ones. A point inside several boxes takes the smallest, among the tracks matched in
this frame when it is inside one (a coasting track's box is a prediction that may lie over the
object the operator sees: tune, oblique_1019 / 39). A point inside no box of this frame (nor
within its radius of one) is matched against the boxes of the frames of the last
``click_history_s`` (off by default), the most recent first, among the tracks that still exist: the ground
station's video and the command's link are both late, so the operator clicked on what was there a
moment ago (bench_selection --live: a click on a moving car reached the companion 15 frames after
the frame it was aimed at, and was refused). A rectangle takes the track of highest IoU with it when that IoU is at least
``rect_min_iou``; below it the selection is refused (NOTHING_THERE: the ground station is told, the
previous selection is kept) — a rectangle drawn on an object the tracker does not hold must not
hand the selection to whichever neighbour it grazes (tune seeds 1000-1040, 40 rectangles: the best
track's IoU 0.50-0.95, the second best at most 0.23).

Status per frame (CAMERA_TRACKING_STATUS_FLAGS, with the meaning of the closest onboard tracker,
tridge/AP_CameraGimbal docs/image-tracking.md: "ACTIVE means image-confirmed; ACTIVE|COASTING means
predicted during a short occlusion; ERROR means lost; IDLE means stopped or acquisition pending";
it coasts at most 500 ms and then needs a new selection — this target re-acquires instead):

    TRACKING  (ACTIVE)           the selected track was matched in this frame's image
    COASTING  (ACTIVE|COASTING)  unmatched for at most ``coast_timeout_s``: predicted, searching
    ERROR     (ERROR)            unmatched longer, still selected: searching
    IDLE      (IDLE)             nothing selected, stopped, or lost longer than ``lost_timeout_s``

Re-acquisition. While the tracker still holds the selected id (matched or coasting) nothing else
can take the selection: when the tracker re-matches the id nothing changes. Once the tracker has
dropped the id, a confirmed track matched in this frame takes over when it

  * was born after the target was last matched (``age ≤ frames unmatched + age_margin``; a
    neighbour that was always there is not the target), and
  * lies where the target is predicted: on the ground when telemetry gives the geometry,
    ``|p_c − (p_last + v·τ_s(1 − e^{−Δt/τ_s}))| ≤ ground_gate_m + ground_gate_growth_m_s·Δt``; in the
    image otherwise, ``|c_c − c_pred| ≤ image_gate·diag_pred·(1 + Δt)``, where the image
    prediction is the last box warped by each frame's camera motion H and moved by its last
    velocity decaying with ``prediction_tau_s`` (the velocity at the moment of loss is the least
    reliable: an object being occluded shrinks from one side, and it may stop behind the occluder;
    the growing gate covers the rest), and
  * has a compatible size (√area within a factor ``size_ratio`` of the target's last matched box:
    the area survives a turn of the object that swaps its box's width and height) and, once it is
    ``min_motion_age`` frames old, motion: ``|v_c − v_last| ≤ motion_tol_px + 0.5·|v_last|``.

The nearest such candidate (distance / gate) is taken; ``reacquisitions`` counts them.

Id switches. The Target keeps the *object*, not the id: it predicts the object itself (the box
above, moved every frame by H and the decaying velocity) and checks the tracker's box for the
selected id against that prediction. A match that jumps away from it in one frame,

    |c(box_k) − c(pred_k)| > switch_gate · √area(pred_k)     (the id was matched in frame k − 1 too)

and lies as far from every box the target was matched at in the last ``switch_memory_s`` (moved
by H; a return from a short excursion onto a neighbour is no switch), is the tracker carrying the
id onto another object (a false detection, a neighbour): the id is *detached*. The match is not
taken (the Target coasts on its own prediction, COASTING then ERROR by the same timers; status
``predicted``), and re-acquisition is open at once, as if the tracker had dropped the id; the
target's object typically comes back as a new track, born at the prediction. The detached id
itself is taken back only by a match that passes the re-acquisition gates above (all but the age:
the tracker brought the id back onto the object) and, with ``switch_strict_return``, lies within
the jump gate of the prediction grown with the time since the last match,
``|c(box) − c(pred)| ≤ switch_gate · √area(pred) · (1 + Δt)`` — the re-acquisition gate (a box
diagonal, or 4 m on the ground) is wide enough to take back the neighbour the id switched onto.
After a gap (the id coasting in the tracker) the tracker's own re-match is trusted as it is
(``switch_after_gap_s`` = 0): when the tracker re-matches the id nothing changes. A track selected
while the tracker coasts it has no measured box yet: its first match is never called a switch.
Defaults (bench/RESULTS_selection.md): clean consecutive matches move at most 0.29 √area from the
prediction (tune seeds 1000-1010), so switch_gate = 0.6; a memory of 0.1 s mistook a return from a
3-frame excursion for a switch, 0.3 s does not; on tune seeds 1000-1040 (82 windows) the strict
return lifts hover_1027 / 8 from 74 to 98 % and hover_1036 / 3 from 32 to 93 % and lowers none,
while checking re-matches after gaps of up to 0.2 / 0.5 s changes nothing / trades one window
for another. A gradual drift of the id onto a
neighbour that overlaps the target (two objects crossing) passes every such test: without
appearance it cannot be told from the target.

Velocity (NED, m/s). A least-squares slope over the matched ground fixes of the last
``velocity_window_s``, reported once they span ``velocity_min_span_s``:

    v = Σ (t_i − t̄)(p_i − p̄) / Σ (t_i − t̄)²,   |v| clipped to max_target_speed_m_s

A fix implying a jump faster than twice ``max_target_speed_m_s`` from the previous one restarts the
window (a new object, a bad fix; twice, since consecutive fixes are noisy: 0.5 m of noise at
30 fps reads 15 m/s): a velocity never differences two objects. The window is cleared
on every select, release and re-acquisition.
"""
from __future__ import annotations

import enum
import logging
import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from dmtrack.boxes import iou_matrix
from dmtrack.types import Track, TrackState

log = logging.getLogger(__name__)

__all__ = ["TargetConfig", "TargetState", "TargetStatus", "Target", "Locate"]

#: locate(xyxy_undistorted (4,), pixel_sigma) -> GroundFix | None (the frame's pose, queried once)
Locate = Callable[[np.ndarray, float], object]


class TargetState(enum.Enum):
    IDLE = "idle"            # nothing selected / stopped / lost for good
    TRACKING = "tracking"    # matched in this frame (ACTIVE)
    COASTING = "coasting"    # predicted through a short gap (ACTIVE|COASTING), searching
    ERROR = "error"          # lost while still selected (ERROR), searching


@dataclass(frozen=True)
class TargetConfig:
    """Target settings (all validated; see the module docstring for the rules they enter).

    rect_min_iou            -     a rectangle selects a track only at this IoU with its box or more (higher:
                                  refuses loose rectangles; lower: takes a neighbour the rectangle grazes)
    click_history_s         s     a point inside no box of this frame is matched against the boxes of the frames
                                  of this last span (the video and link delay of the click; longer: late clicks
                                  still land, and a click on empty ground may take a track that passed there; 0:
                                  this frame only, the default: on tune, 0.5 s turned 2 of 12 live refusals into
                                  selections without adding a window >= 80 % (7 / 12 either way) and one replayed
                                  click on an undetected car into a wrong selection, bench/RESULTS_selection.md)
    coast_timeout_s         s     COASTING at most this long after the last match, then ERROR
    lost_timeout_s          s     released (IDLE) after this long without a match (≥ coast_timeout_s)
    image_gate              boxes image re-acquisition radius, in predicted box diagonals (× (1 + Δt))
    ground_gate_m           m     ground re-acquisition radius at Δt = 0
    ground_gate_growth_m_s  m/s   ... growing with the time since the last match
    size_ratio              -     a candidate's √area within this factor of the target's
    motion_tol_px           px/frame  motion compatibility tolerance (plus half the target's speed)
    min_motion_age          frames    candidates younger than this skip the motion test (velocity unknown)
    age_margin              frames    a candidate may be born this many frames before the last match
    prediction_tau_s        s     decay time of the velocity used to predict the lost target
    switch_gate             boxes a consecutive match of the selected id whose centre lies farther than
                                  this many √area of the Target's own prediction from it is an id switch
                                  (0: never) ...
    switch_memory_s         s     ... and from every box it was matched at in this last span
    switch_strict_return    bool  a detached id is taken back only when it also passes the jump test against the
                                  prediction (gate × (1 + Δt)); False: the re-acquisition gates alone (looser)
    switch_after_gap_s      s     the same test (gate × (1 + Δt)) on the tracker's re-match of the id after a
                                  gap of at most this long (0: every re-match after a gap is trusted; longer:
                                  refuses more re-matches onto neighbours, and more true ones after long gaps)
    max_target_speed_m_s    m/s   bound of the reported velocity and of a plausible jump between fixes
    velocity_window_s       s     fixes in the velocity fit
    velocity_min_span_s     s     the fit is reported once its fixes span this long
    """

    rect_min_iou: float = 0.3
    click_history_s: float = 0.0
    coast_timeout_s: float = 2.0
    lost_timeout_s: float = 10.0
    image_gate: float = 1.0
    ground_gate_m: float = 4.0
    ground_gate_growth_m_s: float = 4.0
    size_ratio: float = 1.4
    motion_tol_px: float = 4.0
    min_motion_age: int = 5
    age_margin: int = 2
    prediction_tau_s: float = 0.3
    switch_gate: float = 0.6
    switch_memory_s: float = 0.3
    switch_after_gap_s: float = 0.0
    switch_strict_return: bool = True
    max_target_speed_m_s: float = 50.0
    velocity_window_s: float = 1.0
    velocity_min_span_s: float = 0.3

    def __post_init__(self) -> None:
        for name in ("coast_timeout_s", "lost_timeout_s", "image_gate", "ground_gate_m", "size_ratio", "prediction_tau_s",
                     "switch_memory_s",
                     "max_target_speed_m_s", "velocity_window_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"TargetConfig.{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.rect_min_iou, (int, float)) and 0 < self.rect_min_iou <= 1):
            raise ValueError(f"TargetConfig.rect_min_iou must be in (0, 1], got {self.rect_min_iou!r}")
        for name in ("ground_gate_growth_m_s", "motion_tol_px", "velocity_min_span_s", "switch_gate",
                     "switch_after_gap_s", "click_history_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"TargetConfig.{name} must be a finite number >= 0, got {v!r}")
        for name in ("min_motion_age", "age_margin"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 0):
                raise ValueError(f"TargetConfig.{name} must be an integer >= 0, got {v!r}")
        if not isinstance(self.switch_strict_return, bool):
            raise ValueError(f"TargetConfig.switch_strict_return must be true or false, got {self.switch_strict_return!r}")
        if self.size_ratio < 1:
            raise ValueError(f"TargetConfig.size_ratio must be >= 1, got {self.size_ratio!r}")
        if self.velocity_min_span_s >= self.velocity_window_s:
            raise ValueError("TargetConfig.velocity_min_span_s must be shorter than velocity_window_s")


@dataclass(frozen=True)
class TargetStatus:
    """This frame's target.

    state      TargetState
    track      the selected track (TRACKING), its prediction (COASTING), else None; boxes in
               undistorted pixels
    fix        GroundFix of ``track`` (None without geometry)
    velocity   (3,) NED m/s, NaN while unknown
    reacquired True in the frame a candidate took the selection over
    predicted  True when ``track`` carries the Target's own prediction, not a box of the tracker's
               (the id may then be the tracker's on another object: draw and report ``track.xyxy``)
    """

    state: TargetState
    track: Track | None = None
    fix: object | None = None
    velocity: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    reacquired: bool = False
    predicted: bool = False


class Target:
    """The selected target (module docstring)."""

    def __init__(self, config: TargetConfig = TargetConfig(), fps: float = 30.0) -> None:
        if config.lost_timeout_s < config.coast_timeout_s:
            config = replace(config, coast_timeout_s=config.lost_timeout_s)
        self.config = config
        self._fps = float(fps) if fps and fps > 0 else 30.0   # frames per second of the tracks' velocities
        self.selected_id: int | None = None
        self.released_reason: str | None = None
        self.reacquisitions = 0
        self.last_seen: float | None = None     # run-clock time of the last match since the selection
        self._reset_tracking()

    # -- selection ------------------------------------------------------------------------------
    def select(self, event, tracks: Sequence[Track], display: Sequence[np.ndarray], image_size: tuple[int, int],
               now: float | None = None, recent: Sequence[tuple[float, dict]] = ()) -> int | None:
        """Resolve a :class:`mav.commands.Select` against ``tracks`` (tracked and lost), whose
        boxes in the displayed image are ``display`` (same order). ``recent``: earlier frames'
        (time, {track_id: displayed box}), oldest first, for a point inside no box of this frame
        (module docstring). Returns the chosen id, or None (the previous selection is then kept)."""
        if not tracks:
            return None
        w, h = image_size
        boxes = np.array([np.asarray(b, float) for b in display]).reshape(-1, 4)
        if event.kind == "point":
            px, py, r = event.x * w, event.y * h, event.radius * w
            k = _point_choice(boxes, px, py, r, np.array([t.state == TrackState.TRACKED for t in tracks]))
            if k is None and now is not None:
                k = self._late_click(tracks, recent, px, py, r, now)
        elif event.kind == "rect":
            rect = np.array([[event.x1 * w, event.y1 * h, event.x2 * w, event.y2 * h]])
            iou = iou_matrix(rect, boxes)[0]
            k = int(np.argmax(iou)) if iou.max() >= self.config.rect_min_iou else None
        elif event.kind == "id":
            ids = [t.track_id for t in tracks]
            k = ids.index(int(event.track_id)) if int(event.track_id) in ids else None
        else:
            raise ValueError(f"unknown selection kind {event.kind!r}")
        if k is None:
            return None
        chosen = tracks[k]
        self._reset_tracking()
        self.selected_id = int(chosen.track_id)
        self.released_reason = None
        self.last_seen = now
        self._remember(chosen)
        # a track selected while the tracker coasts it is a prediction, not a measurement: the
        # id-switch tests have nothing to compare the tracker's next match with
        self._measured = chosen.state == TrackState.TRACKED
        return self.selected_id

    def _late_click(self, tracks: Sequence[Track], recent, px: float, py: float, radius_px: float,
                    now: float) -> int | None:
        """Index into ``tracks`` of the track under the point in the most recent of the ``recent``
        frames within ``click_history_s`` of ``now`` that has one, or None."""
        index = {t.track_id: k for k, t in enumerate(tracks)}
        for t_frame, disp in reversed(recent):
            if now - t_frame > self.config.click_history_s:
                break
            ids = [i for i in disp if i in index]
            if ids:
                j = _point_choice(np.array([np.asarray(disp[i], float) for i in ids]).reshape(-1, 4), px, py, radius_px)
                if j is not None:
                    return index[ids[j]]
        return None

    def release(self, reason: str = "stopped by the operator") -> None:
        self.selected_id = None
        self.released_reason = reason
        self.last_seen = None
        self._reset_tracking()

    def _reset_tracking(self) -> None:
        self._box: np.ndarray | None = None         # predicted box (undistorted px)
        self._recent: deque = deque()               # the last matched boxes (moved by H each frame)
        self._vel_px = np.zeros(2)                  # px/frame of the last matched box
        self._size = None                           # (w, h) of the last matched box
        self._last_track: Track | None = None
        self._frames_unmatched = 0
        self._measured = False                      # the remembered box is a matched box (not a prediction)
        self.detached = False                       # the selected id switched onto another object
        self._fixes: deque = deque()                # (t, p (3,)) matched ground fixes
        self._velocity = np.full(3, np.nan)

    def _remember(self, track: Track) -> None:
        b = np.asarray(track.xyxy, float)
        self._box = b.copy()
        self._recent.append(b.copy())
        while len(self._recent) > max(1, round(self.config.switch_memory_s * self._fps)):
            self._recent.popleft()
        self._size = (b[2] - b[0], b[3] - b[1])
        self._vel_px = np.asarray(track.velocity, float) if track.velocity is not None else np.zeros(2)
        self._last_track = track

    # -- per frame ------------------------------------------------------------------------------
    def update(self, tracked: Sequence[Track], lost: Sequence[Track], now: float, *,
               camera_motion: np.ndarray | None = None, locate: Locate | None = None) -> TargetStatus:
        """This frame's status (module docstring); ``locate`` geolocates an undistorted box with
        this frame's pose (None without geometry)."""
        if self.selected_id is None:
            return TargetStatus(TargetState.IDLE)
        self._predict(camera_motion, self._frames_unmatched)
        track = next((t for t in tracked if t.track_id == self.selected_id), None)
        if track is not None and not self._same_object(track, now, locate):
            if not self.detached:
                log.info("target: track %d jumped away from the target's prediction (an id switch); "
                         "searching for the target", self.selected_id)
            self.detached = True
            track = None
        elif track is not None:
            self.detached = False
        reacquired = False
        if track is None and (self.detached or not any(t.track_id == self.selected_id for t in lost)):
            track = self._reacquire(tracked, now, locate)   # the tracker dropped (or switched) the id
            reacquired = track is not None
        if track is not None:
            return self._matched(track, now, locate, reacquired)
        self._frames_unmatched += 1
        gap = math.inf if self.last_seen is None else now - self.last_seen
        if gap > self.config.lost_timeout_s:
            self.release(f"target lost for more than {self.config.lost_timeout_s:g} s")
            log.info("target released: %s", self.released_reason)
            return TargetStatus(TargetState.IDLE)
        if gap > self.config.coast_timeout_s or self._last_track is None:
            return TargetStatus(TargetState.ERROR, velocity=self._velocity.copy())
        coasting = None if self.detached else next((t for t in lost if t.track_id == self.selected_id), None)
        pred = coasting if coasting is not None else replace(self._last_track, xyxy=self._box.copy())
        fix = None if locate is None else locate(pred.xyxy, _pixel_sigma(pred))
        return TargetStatus(TargetState.COASTING, pred, fix, self._velocity.copy(), predicted=coasting is None)

    def _same_object(self, track: Track, now: float, locate: Locate | None) -> bool:
        """Whether the tracker's match of the selected id is still the target's object (module
        docstring, "Id switches")."""
        if self._box is None or self.config.switch_gate <= 0 or not self._measured:
            return True
        if self.detached:
            # back on the object: inside the re-acquisition gates? (its velocity was spoilt by the
            # wrong match: no motion test) — with switch_strict_return, also no jump from the
            # prediction (gate × (1 + Δt)): the loose re-acquisition gate takes a neighbour back
            back = self._fit(track, now, locate, self._ground_prediction(max(0.0, now - self.last_seen))
                             if locate is not None and self.last_seen is not None else None, motion=False) is not None
            if back and self.config.switch_strict_return and self.last_seen is not None:
                back = not self._jumped(track.xyxy, self._box, 1.0 + max(0.0, now - self.last_seen))
            return back
        scale = 1.0
        if self._frames_unmatched > 0:
            # the tracker re-matched the id after a gap: checked like a consecutive match with a
            # gate grown by (1 + Δt), for gaps up to switch_after_gap_s; longer ones are trusted
            dt = math.inf if self.last_seen is None else max(0.0, now - self.last_seen)
            if dt > self.config.switch_after_gap_s:
                return True
            scale = 1.0 + dt
        # off the prediction, and off every box the target was matched at in the last
        # switch_memory_s (a return from an excursion onto another object is no switch)
        return not (self._jumped(track.xyxy, self._box, scale)
                    and all(self._jumped(track.xyxy, b, scale) for b in self._recent))

    def _jumped(self, box: np.ndarray, pred: np.ndarray, scale: float = 1.0) -> bool:
        """|c_box − c_pred| > scale · switch_gate · √area(pred)."""
        b, p = np.asarray(box, float), np.asarray(pred, float)
        d = float(np.hypot(*((b[:2] + b[2:]) / 2 - (p[:2] + p[2:]) / 2)))
        root = math.sqrt(max(p[2] - p[0], 1e-6) * max(p[3] - p[1], 1e-6))
        return d > scale * self.config.switch_gate * root

    def _matched(self, track: Track, now: float, locate: Locate | None, reacquired: bool) -> TargetStatus:
        if reacquired:
            log.info("target re-acquired: track %d takes over from %d", track.track_id, self.selected_id)
            self.selected_id = int(track.track_id)
            self.reacquisitions += 1
            self._fixes.clear()
        self.detached = False
        self.last_seen = now
        self._frames_unmatched = 0
        self._measured = True
        self._remember(track)
        fix = None if locate is None else locate(track.xyxy, _pixel_sigma(track))
        if fix is not None:
            self._add_fix(now, np.asarray(fix.position_ned, float))
        return TargetStatus(TargetState.TRACKING, track, fix, self._velocity.copy(), reacquired)

    def _predict(self, H: np.ndarray | None, frames_unmatched: int) -> None:
        """Move the predicted box by the camera motion, then by the target's own image velocity
        decaying as e^{−n/τ} over the n frames since the last match (τ in frames: the track's rate)."""
        if self._box is None:
            return
        tau = self.config.prediction_tau_s * self._fps
        if H is not None:
            self._recent = deque(_warp(b, H) for b in self._recent)
        self._box = _warp(self._box, H) + np.tile(self._vel_px, 2) * math.exp(-frames_unmatched / max(tau, 1e-6))

    # -- re-acquisition -------------------------------------------------------------------------
    def _reacquire(self, tracked: Sequence[Track], now: float, locate: Locate | None) -> Track | None:
        """The nearest candidate (distance / gate) born after the last match that passes
        :meth:`_fit`, or None."""
        if self._box is None or self.last_seen is None:
            return None
        ground_pred = self._ground_prediction(max(0.0, now - self.last_seen)) if locate is not None else None
        frames = self._frames_unmatched + 1
        best, best_score = None, math.inf
        for t in tracked:
            if t.age > frames + self.config.age_margin or (self.detached and t.track_id == self.selected_id):
                continue   # existed while the target was still matched: a neighbour (or the switched id)
            score = self._fit(t, now, locate, ground_pred)
            if score is not None and score < best_score:
                best, best_score = t, score
        return best

    def _fit(self, t: Track, now: float, locate: Locate | None, ground_pred: np.ndarray | None,
             motion: bool = True) -> float | None:
        """distance / gate of a track to the target's prediction when its size and motion are
        compatible and it lies inside the gate (module docstring, "Re-acquisition"), else None."""
        c = self.config
        if self._box is None or self.last_seen is None:
            return None
        dt = max(0.0, now - self.last_seen)
        b = np.asarray(t.xyxy, float)
        if not _within(math.sqrt(max(b[2] - b[0], 0) * max(b[3] - b[1], 0)),
                       math.sqrt(self._size[0] * self._size[1]), c.size_ratio):
            return None
        if motion and t.age >= c.min_motion_age and t.velocity is not None:
            dv = float(np.hypot(*(np.asarray(t.velocity, float) - self._vel_px)))
            if dv > c.motion_tol_px + 0.5 * float(np.hypot(*self._vel_px)):
                return None
        fix = locate(b, _pixel_sigma(t)) if ground_pred is not None else None
        if fix is not None:
            gate = c.ground_gate_m + c.ground_gate_growth_m_s * dt
            d = float(np.hypot(*(np.asarray(fix.position_ned, float)[:2] - ground_pred[:2])))
        else:
            gate = c.image_gate * float(np.hypot(*self._size)) * (1.0 + dt)
            d = float(np.hypot(*((b[:2] + b[2:]) / 2 - (self._box[:2] + self._box[2:]) / 2)))
        return d / gate if d <= gate else None

    def _ground_prediction(self, dt: float) -> np.ndarray | None:
        if not self._fixes:
            return None
        p = self._fixes[-1][1]
        tau = self.config.prediction_tau_s
        return p + self._velocity * tau * (1 - math.exp(-dt / tau)) if np.all(np.isfinite(self._velocity)) else p

    # -- velocity -------------------------------------------------------------------------------
    def _add_fix(self, t: float, p: np.ndarray) -> None:
        c = self.config
        if self._fixes:
            t0, p0 = self._fixes[-1]
            if t <= t0:
                return
            if np.linalg.norm(p - p0) / (t - t0) > 2.0 * c.max_target_speed_m_s:
                self._fixes.clear()                  # an implausible jump: start again from here
        self._fixes.append((t, p))
        while self._fixes and t - self._fixes[0][0] > c.velocity_window_s:
            self._fixes.popleft()
        ts = np.array([f[0] for f in self._fixes])
        if len(ts) < 3 or ts[-1] - ts[0] < c.velocity_min_span_s:
            self._velocity = np.full(3, np.nan)
            return
        ps = np.array([f[1] for f in self._fixes])
        dt = ts - ts.mean()
        v = (dt[:, None] * (ps - ps.mean(axis=0))).sum(axis=0) / float(dt @ dt)
        speed = float(np.linalg.norm(v))
        self._velocity = v if speed <= c.max_target_speed_m_s else v * (c.max_target_speed_m_s / speed)


def _point_choice(boxes: np.ndarray, px: float, py: float, radius_px: float,
                  matched: np.ndarray | None = None) -> int | None:
    """The box containing the point (the smallest when several; a track matched in this frame
    before a coasting one, whose box is only the tracker's prediction), else the nearest box
    centre within ``radius_px``; None when there is none."""
    inside = (boxes[:, 0] <= px) & (px <= boxes[:, 2]) & (boxes[:, 1] <= py) & (py <= boxes[:, 3])
    if matched is not None and (inside & matched).any():
        inside = inside & matched
    if inside.any():
        area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
        return int(np.argmin(np.where(inside, area, np.inf)))
    centres = (boxes[:, :2] + boxes[:, 2:]) / 2
    dist = np.hypot(centres[:, 0] - px, centres[:, 1] - py)
    k = int(np.argmin(dist))
    return k if dist[k] <= radius_px else None


def _warp(b: np.ndarray, H: np.ndarray | None) -> np.ndarray:
    """A box (4,) moved by the camera motion H (its two corners; the axis-aligned hull)."""
    if H is None:
        return b
    pts = np.array([[b[0], b[1], 1.0], [b[2], b[3], 1.0]]) @ np.asarray(H, float).T
    pts = pts[:, :2] / pts[:, 2:3]
    return np.array([*np.minimum(pts[0], pts[1]), *np.maximum(pts[0], pts[1])])


def _within(a: float, b: float, ratio: float) -> bool:
    return a > 0 and b > 0 and 1.0 / ratio <= a / b <= ratio


def _pixel_sigma(track: Track) -> float:
    sigma = getattr(track, "sigma", None)
    return float(max(np.mean(sigma), 1.0)) if sigma is not None else 1.0
