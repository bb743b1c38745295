"""Tracker configuration: every threshold and weight, documented, validated on load.

The defaults (= `configs/tracker.yaml`) are what won on the tune split (bench/RESULTS_core.md,
bench/bench_core_ablation.py): Kalman motion, IoU scoring with 0.3 gates lowered for small and
fast boxes (gate_pixel_error 6 px, gate_speed_gain 2), Roboflow trackers' stage and score rules
(births from 0.6, no duplicate removal), ByteTrack's height-relative Kalman noise, the Kalman
posterior reported where the detection agrees with the prior, else the detection. Named profiles keep the published methods: `configs/profiles/paper.yaml` (DMTrack as
DESIGN.md states it: DeformMamba + MotionGate, uam 0.7 / 0.2 / 0.1, gate 0.3, ByteTrack lifecycle)
and `configs/profiles/bytetrack.yaml` (ByteTrack's own settings); `--config` takes either.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml


class ConfigError(ValueError):
    """A configuration file or value is wrong; the message names the file and the field."""


@dataclass(frozen=True)
class TrackerConfig:
    """DMTrack tracker settings.

    Detection scores split the frame's detections into two stages (ByteTrack):
      high_score        detections >= this enter the first association (and may start tracks)
      low_score         detections in [low_score, high_score) only continue tracks (second stage);
                        lower ones are discarded. Lowering it recovers occluded objects at the
                        price of more false continuations.
      new_track_score   an unmatched high detection starts a track only at >= this score. Lower
                        starts objects a frame earlier and recovers more after a track died, at the
                        price of tracks on clutter (tune: 0.6 +0.3 HOTA over Roboflow's 0.7, 0.8 −0.8)
    IoU gates (pairs below are never matched, whatever their score):
      match_iou         first stage (paper: 0.3; the default 0.3 is lowered per track by
                        gate_pixel_error / gate_speed_gain. Tune HOTA / IDF1: one 0.1 gate for
                        every box 44.8 / 57.8, one 0.3 first gate 42.3 / 53.2, the lowered 0.3
                        gates with report "consistent" 46.1 / 59.2)
      match_iou_low     second stage, low-score detections (ByteTrack: 0.5; stricter, since
                        low scores are often false positives)
      match_iou_new     unconfirmed tracks against the remaining high detections (ByteTrack: 0.3);
                        only with unconfirmed_stage="after" (with "first" they take match_iou)
      gate_pixel_error  p (px): the gates above are for boxes much larger than p; a smaller box's
                        gate is lowered to the IoU its own box keeps when shifted by the gate's
                        share of its size plus p px (Tracker._gate): detector jitter and
                        prediction error have a part that does not shrink with the object, so a
                        gate that suits a 200 px pedestrian (0.3) rejects the true match of an
                        18 px car. 0 keeps one gate for every size
                        (tune: 6 px with κ 2, the best of a plateau p 4–8 px, κ 1–2 within 0.2 HOTA)
      gate_speed_gain   κ: the slack per axis also grows by κ·|v| (the filter's velocity, px per
                        frame): a constant-velocity prediction misses a fast, turning or
                        camera-shaken object by a share of its speed; a slow pedestrian keeps the
                        full gate, so a neighbour it overlaps cannot take its identity. 0: off
      gate_floor        no lowered gate goes below this (nor below the stage's own gate)
      gate_pad_px       q (px): the gates compare both boxes grown by q px a side (the score keeps
                        the plain IoU); an alternative to gate_pixel_error that also widens the
                        gate of large boxes a little (off: 0)
    Stages (which tracks each stage may take):
      unconfirmed_stage "after": newborn tracks get the high detections left after the confirmed
                        tracks took theirs (ByteTrack); "first": they compete with the confirmed
                        tracks in the first stage (Roboflow trackers), so a newborn is not robbed
                        of its own detection by a coasting track, at the price of a newborn
                        false positive sometimes taking a confirmed track's detection
      second_stage      "tracked": low-score detections continue only tracks matched in the
                        previous frame (ByteTrack); "all": lost and newborn tracks too (Roboflow
                        trackers): recovers objects after a miss whose detection comes back weak,
                        at the price of more continuations by clutter
      confirm_first_frame  tracks born in the first frame are confirmed at once (ByteTrack); off,
                        every track needs a second matched frame (Roboflow trackers)
    Scoring (see dmtrack.association):
      assoc             "uam" (0.7 IoU + 0.2 TrendSim + 0.1 Penalty), "iou", or "sigma" (Penalty only)
      w_iou, w_trend, w_penalty  the uam weights
      uam_sigma         the σ̄ of TrendSim's fade-out and of the Penalty: "prediction" (the paper:
                        the predicted centre's σ), or "innovation": σ̄² = σ_pred² + σ_R² + (κ·|v|)²,
                        the spread of where the detection can really be: the prediction's own
                        uncertainty, the detector's (R), and a constant-velocity error that grows
                        with the pixel speed |v| (fast apparent motion: a yawing camera, fast
                        traffic). With "prediction", a fast track's true detection lies many σ away
                        and its Penalty is ~0, like a wrong one's: the term only rewards slow tracks
      uam_speed_gain    κ above: the share of the per-frame pixel velocity that the next frame's
                        position may differ by (0 drops the term)
      fuse_score        the score of a pair is multiplied by the detection's confidence (ByteTrack's
                        and BoT-SORT's "fuse score"): where two detections overlap a track alike,
                        the confident one wins; a low-score true box loses to a confident neighbour
                        (tune: −0.1 HOTA / −0.2 IDF1; off)
    Output:
      report            "posterior": a matched track's box is the Kalman posterior (smoothed,
                        lags a turning object by the filter's gain); "detection": the matched
                        detection's own box (Roboflow trackers; exact where the detector is
                        exact, jitters with it); "consistent": the posterior where the detection
                        agrees with the filter's prior (innovation d² = yᵀS⁻¹y <= report_chi2),
                        else the detection: smoothed while the constant-velocity model holds, the
                        detection itself where the object turns or the camera jumps and the
                        posterior would lag. Coasting tracks report the prediction either way.
                        (tune, on the second pass's default: detection 44.8, posterior 44.6,
                        consistent 45.5 HOTA; the default)
      report_chi2       d² bound of "consistent" (9.49: 95 % of a chi-square with 4 degrees of
                        freedom; 4 and 16 within 0.2 HOTA on tune)
    Coasting (tracks unmatched for k >= 1 frames):
      lost_box_buffer   b: for the gates and the IoU score a coasting track's predicted box is
                        widened to (1 + b·k)·(w, h) around its centre (the buffered IoU of C-BIoU,
                        Yang et al. 2023): a constant-velocity prediction drifts off a small fast
                        object within a few frames and IoU falls under the gate although the object
                        is there. 0 (off) keeps plain IoU; larger values let a coasting track take a
                        neighbour's detection in a crowd. Self-limiting: a detection of the
                        track's size has IoU <= 1 / (1 + b·k)² with the widened box
      lost_velocity_decay  γ: a coasting track's velocity is multiplied by γ per frame (1: constant
                        velocity, ByteTrack). Below 1 the prediction stops where the object most
                        likely stopped or turned (a camera that yawed, an occluded car braking), at
                        the price of trailing a target that truly keeps its speed through a miss
    Lifecycle:
      track_buffer      frames a lost track is kept at 30 fps; scaled by frame_rate / 30 (ByteTrack's 30;
                        with the recovery stage, tune: 60 -0.1 HOTA, +1.4 points re-acquired, +7 %
                        IDSW; and a selected target is re-acquired by companion.target only once the
                        tracker dropped its id, so a longer buffer delays that)
      frame_rate        video frame rate (frames per second)
      class_aware       match detections only to tracks of the same class
      duplicate_iou     a tracked and a lost track overlapping more than this are duplicates;
                        the younger is removed (ByteTrack, 0.85); 1.0 turns it off (Roboflow
                        trackers, the default). Where one object passes in front of another (an
                        oblique or ground-level view) the occluded one's coasting track overlaps the
                        occluder's, and the rule deletes whichever identity is younger — sometimes
                        the visible one (tune: off +1.1 HOTA on orbit_gimbal, equal on the other 17)
      max_detections    at most this many detections per frame are used (the highest scores; the
                        rest are counted as dropped): a detector gone wild must not make the
                        (tracks × detections) matrices explode
    Motion model (dmtrack.motion):
      motion            "kalman" | "lstm" | "mamba" | "deform"
      fusion            "none" | "average" | "gate"
      weights           path to learned weights (None: the shipped ones)
      history_length    T, states kept per track for the learned model
      model_max_since   the motion model predicts the tracks last matched at most this many frames
                        ago (k = 1: matched in the previous frame), in one forward pass conditioned
                        on k (a horizon-conditioned weights file; others only ever get k = 1);
                        older lost tracks keep the Kalman prediction. bench/bench_coast.py prints,
                        per lost age, which of the two predicts better on the tune split
    Recovery of lost tracks (dmtrack.tracker._scores):
      lost_gate         "iou": a lost track may take a detection only at IoU >= the stage's gate,
                        like any track; "sigma": also when the detection's centre lies within
                        lost_gate_chi2 of the predicted centre in the prediction's σ (the model's
                        σ, trained against the detection it gates; for a Kalman prediction σ² + R)
                        and its height within a factor 2; such a pair scores
                        max(IoU, lost_gate_weight · exp(-d²/2))
      lost_gate_chi2    d² bound of the σ gate (4: 86 % of a 2-D Gaussian; chosen on tune over
                        9.21, which doubled identity switches: bench/RESULTS_coast.md)
      lost_gate_weight  weight of the σ likelihood in a lost pair's score (0, chosen on tune: IoU
                        alone; 0.5 let lost tracks take the tracked tracks' detections)
      lost_recovery     "none" | "sigma": after the main stages, the confirmed tracks still
                        unmatched take the high-score detections left over when the detection's
                        centre is within recovery_chi2 of the predicted centre in σ units (the
                        model's σ, or the Kalman σ² + R) and its height within recovery_size_ratio;
                        nearest in σ units first. Unlike lost_gate it never competes with a
                        tracked track's IoU match; it takes detections that would start new tracks.
                        "sigma" with recovery_tracks "confirmed" and recovery_newborn is the default
                        (tune, on the size-aware gates, track_buffer 30: +0.3 HOTA, +0.6 IDF1, +4.4
                        points of vanished objects re-acquired under their id: bench/RESULTS_coast.md)
      recovery_chi2     d² bound of the recovery gate: wider recovers more lost tracks and
                        absorbs more newcomers into old identities (tune: 16 equal to 9.21 in HOTA,
                        +0.2 points re-acquired, more identity switches; 9.21 kept)
      recovery_size_ratio  largest height ratio (either way) a recovered detection may have
                        (tune: 2 with chi2 16 lost 0.3 HOTA against 1.5)
      recovery_tracks   "lost": only tracks already lost; "confirmed": also tracked tracks that
                        missed this frame's IoU gate (fast or turning objects); "confirmed" by
                        default (tune: IDSW -9 %, HOTA +0.1)
      recovery_newborn  the recovery may take a newborn's (unconfirmed, one frame old) detection:
                        an object that reappears away from its prediction is born as a new track
                        on its first frame and takes the detection by IoU from then on, so a lost
                        identity must win it then; the cost is a newcomer near a lost track
                        inheriting its identity (tune: IDSW -7 %, HOTA +0.1; on by default)
      recovery_low      the recovery may also take low-score detections no track took (a
                        reappearing object is often half-occluded and scored low; tune: -0.3 HOTA,
                        +21 % identity switches, so off)
      recovery_unique   a detection inside the gates of two or more candidate tracks is not
                        recovered (it may start a new track): fewer swaps between neighbours that
                        vanished together, fewer recoveries (tune, coast profile: -2.4 points
                        re-acquired, IDSW -2.5 %, HOTA equal; off)
    Kalman noise (dmtrack.kalman):
      kalman_noise      "height": standard deviations relative to box height (ByteTrack), with
                        std_weight_position, std_weight_velocity; "pixel": fixed pixel noise
                        (Roboflow trackers' values), which trusts small boxes as much as big ones
      noise_fps_exponent  e: the process noise Q (not R) is scaled by (30 / frame_rate)^e, so that
                        the noise weights, set for 30 fps, fit a per-frame step of another length
                        (a random acceleration moves a per-frame velocity by ∝ dt²: e = 2; 0: off;
                        tune: e = 1 and 2 −0.2 / −0.1 HOTA)
    """

    high_score: float = 0.6
    low_score: float = 0.0
    new_track_score: float = 0.6
    match_iou: float = 0.3
    match_iou_low: float = 0.3
    match_iou_new: float = 0.3
    assoc: str = "iou"
    w_iou: float = 0.7
    w_trend: float = 0.2
    w_penalty: float = 0.1
    uam_sigma: str = "prediction"
    uam_speed_gain: float = 0.5
    track_buffer: int = 30
    frame_rate: float = 30.0
    class_aware: bool = True
    duplicate_iou: float = 1.0
    max_detections: int = 2000
    motion: str = "kalman"
    fusion: str = "none"
    weights: str | None = None
    history_length: int = 8
    model_max_since: int = 1
    lost_gate: str = "iou"
    lost_gate_chi2: float = 4.0
    lost_gate_weight: float = 0.0
    lost_recovery: str = "sigma"
    recovery_chi2: float = 9.21
    recovery_size_ratio: float = 1.5
    recovery_tracks: str = "confirmed"
    recovery_newborn: bool = True
    recovery_low: bool = False
    recovery_unique: bool = False
    std_weight_position: float = 1.0 / 20
    std_weight_velocity: float = 1.0 / 160
    kalman_noise: str = "height"
    unconfirmed_stage: str = "first"
    second_stage: str = "all"
    confirm_first_frame: bool = True
    report: str = "consistent"
    lost_box_buffer: float = 0.0
    lost_velocity_decay: float = 1.0
    gate_pad_px: float = 0.0
    fuse_score: bool = False
    report_chi2: float = 9.49
    noise_fps_exponent: float = 0.0
    gate_pixel_error: float = 6.0
    gate_floor: float = 0.05
    gate_speed_gain: float = 2.0

    def __post_init__(self) -> None:
        _validate(self, source="TrackerConfig")

    @property
    def max_time_lost(self) -> int:
        """Frames a lost track survives: track_buffer scaled from 30 fps to the actual rate."""
        return max(1, int(round(self.frame_rate / 30.0 * self.track_buffer)))

    def replace(self, **changes: Any) -> "TrackerConfig":
        return dataclasses.replace(self, **changes)


_CHOICES = {
    "assoc": ("iou", "sigma", "uam"),
    "motion": ("kalman", "lstm", "mamba", "deform"),
    "fusion": ("none", "average", "gate"),
    "kalman_noise": ("height", "pixel"),
    "unconfirmed_stage": ("after", "first"),
    "second_stage": ("tracked", "all"),
    "report": ("posterior", "detection", "consistent"),
    "uam_sigma": ("prediction", "innovation"),
    "lost_gate": ("iou", "sigma"),
    "lost_recovery": ("none", "sigma"),
    "recovery_tracks": ("lost", "confirmed"),
}
_UNIT_INTERVAL = ("high_score", "low_score", "new_track_score", "match_iou", "match_iou_low",
                  "match_iou_new", "duplicate_iou", "lost_gate_weight", "gate_floor")


def _validate(cfg: TrackerConfig, source: str) -> None:
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        if f.name == "weights":
            if value is not None and not isinstance(value, (str, Path)):
                raise ConfigError(f"{source}: field 'weights' must be a path or null, got {value!r}")
            continue
        expected = {"float": (int, float), "int": (int,), "str": (str,), "bool": (bool,)}[f.type]
        if isinstance(value, bool) and f.type != "bool" or not isinstance(value, expected):
            raise ConfigError(f"{source}: field '{f.name}' must be {f.type}, got {value!r}")
        if f.type == "float" and not math.isfinite(value):  # NaN weights reach the assignment solver
            raise ConfigError(f"{source}: field '{f.name}' must be a finite number, got {value!r}")
    for name in ("w_iou", "w_trend", "w_penalty", "std_weight_position", "std_weight_velocity"):
        if getattr(cfg, name) < 0 or name.startswith("std") and getattr(cfg, name) == 0:
            raise ConfigError(f"{source}: field '{name}' must be {'> 0' if name.startswith('std') else '>= 0'}, "
                              f"got {getattr(cfg, name)}")
    for name in _UNIT_INTERVAL:
        if not 0.0 <= getattr(cfg, name) <= 1.0:
            raise ConfigError(f"{source}: field '{name}' must be in [0, 1], got {getattr(cfg, name)}")
    for name, valid in _CHOICES.items():
        if getattr(cfg, name) not in valid:
            raise ConfigError(f"{source}: field '{name}' must be one of {', '.join(valid)}; got {getattr(cfg, name)!r}")
    if cfg.low_score > cfg.high_score:
        raise ConfigError(f"{source}: low_score ({cfg.low_score}) must not exceed high_score ({cfg.high_score})")
    if cfg.recovery_chi2 <= 0 or cfg.recovery_size_ratio < 1:
        raise ConfigError(f"{source}: recovery_chi2 > 0 and recovery_size_ratio >= 1 are required, got "
                          f"{cfg.recovery_chi2} and {cfg.recovery_size_ratio}")
    if cfg.model_max_since < 1 or cfg.lost_gate_chi2 <= 0:
        raise ConfigError(f"{source}: model_max_since >= 1 and lost_gate_chi2 > 0 are required, got "
                          f"{cfg.model_max_since} and {cfg.lost_gate_chi2}")
    if cfg.uam_speed_gain < 0:
        raise ConfigError(f"{source}: field 'uam_speed_gain' must be >= 0, got {cfg.uam_speed_gain}")
    if not 0.0 <= cfg.noise_fps_exponent <= 3.0:
        raise ConfigError(f"{source}: field 'noise_fps_exponent' must be in [0, 3], got {cfg.noise_fps_exponent}")
    if cfg.report_chi2 <= 0:
        raise ConfigError(f"{source}: field 'report_chi2' must be > 0, got {cfg.report_chi2}")
    if cfg.gate_speed_gain < 0:
        raise ConfigError(f"{source}: field 'gate_speed_gain' must be >= 0, got {cfg.gate_speed_gain}")
    if cfg.gate_pixel_error < 0:
        raise ConfigError(f"{source}: field 'gate_pixel_error' must be >= 0, got {cfg.gate_pixel_error}")
    if cfg.gate_pad_px < 0:
        raise ConfigError(f"{source}: field 'gate_pad_px' must be >= 0, got {cfg.gate_pad_px}")
    if cfg.lost_box_buffer < 0:
        raise ConfigError(f"{source}: field 'lost_box_buffer' must be >= 0, got {cfg.lost_box_buffer}")
    if not 0.0 <= cfg.lost_velocity_decay <= 1.0:
        raise ConfigError(f"{source}: field 'lost_velocity_decay' must be in [0, 1], got {cfg.lost_velocity_decay}")
    if cfg.frame_rate <= 0 or cfg.track_buffer < 1 or cfg.history_length < 2 or cfg.max_detections < 1:
        raise ConfigError(f"{source}: frame_rate > 0, track_buffer >= 1, history_length >= 2 and "
                          "max_detections >= 1 are required")


def check_field_types(obj: Any, where: str, minimum: float | None = None, skip: tuple[str, ...] = ()) -> None:
    """ValueError unless each number / bool / str field of dataclass `obj` holds its default's kind
    (int: an integer, float: a finite number, bool, str), and numbers are >= `minimum` when given:
    a config value read from YAML ("1.5", 1.5 for an int, NaN) fails here, not deep inside."""
    for f in fields(obj):
        v, default = getattr(obj, f.name), f.default
        if f.name in skip or isinstance(default, dataclasses._MISSING_TYPE) or default is None:
            continue
        kind = type(default)
        ok = {bool: lambda: isinstance(v, bool),
              int: lambda: isinstance(v, int) and not isinstance(v, bool),
              float: lambda: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
              str: lambda: isinstance(v, str)}.get(kind, lambda: True)()
        if not ok:
            raise ValueError(f"{where}.{f.name} must be {'a finite number' if kind is float else kind.__name__}, got {v!r}")
        if minimum is not None and kind in (int, float) and v < minimum:
            raise ValueError(f"{where}.{f.name} must be >= {minimum:g}, got {v!r}")


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file; every way it can fail is a ConfigError naming the file (not found or
    unreadable, not UTF-8 text, not YAML). An empty file is an empty mapping."""
    try:
        return yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a UTF-8 text file") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None


def load_tracker_config(path: str | Path | None = None, **overrides: Any) -> TrackerConfig:
    """Read a tracker YAML (a mapping of TrackerConfig fields, or one under a `tracker:` key).

    Unknown keys, wrong types and out-of-range values raise ConfigError naming the file and field.
    `overrides` (e.g. from the command line; None values are ignored) win over the file.
    """
    values: dict[str, Any] = {}
    source = "TrackerConfig"
    if path is not None:
        source = str(path)
        data = read_yaml(path)
        if isinstance(data, dict) and "tracker" in data:
            data = data["tracker"]
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a mapping of tracker settings")
        known = {f.name for f in fields(TrackerConfig)}
        unknown = sorted((str(k) for k in data if k not in known))  # YAML keys may be null or numbers
        if unknown:
            raise ConfigError(f"{path}: unknown field(s) {', '.join(unknown)}; valid: {', '.join(sorted(known))}")
        values.update(data)
    values.update({k: v for k, v in overrides.items() if v is not None})
    cfg = TrackerConfig.__new__(TrackerConfig)
    for f in fields(TrackerConfig):
        object.__setattr__(cfg, f.name, values.get(f.name, f.default))
    if isinstance(cfg.frame_rate, int) and not isinstance(cfg.frame_rate, bool):
        object.__setattr__(cfg, "frame_rate", float(cfg.frame_rate))
    _validate(cfg, source)
    return cfg


def section_from_dict(cls, data, section: str, file=None):
    """A frozen-dataclass config from one ``--config`` section (a YAML mapping), validated.

    The one scheme for nested sections (``telemetry:``, ``follow:``, ``safety:`` …): keys are
    the dataclass's fields; a field whose default is itself a dataclass is a nested mapping
    (``telemetry.time:``, ``follow.gimbal:``); lists become tuples; numbers, booleans and strings
    are type-checked against the default (a field whose default is None takes any of them or
    null). Unknown keys, wrong types and values the dataclass refuses raise :class:`ConfigError`
    naming the file and the dotted field, e.g. ``companion.yaml: follow.gimbal.kp: expected a
    number, got 'fast'``.
    """
    where = f"{file}: " if file else ""
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(f"{where}{section}: expected a mapping, got {type(data).__name__}")
    names = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(f"{where}{section}.{unknown[0]}: unknown key (valid: {', '.join(sorted(names))})")
    defaults = cls()
    kw: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{section}.{k}"
        default = getattr(defaults, k)
        if dataclasses.is_dataclass(default):
            v = section_from_dict(type(default), v, key, file)
        elif v is None or default is None:
            pass
        elif isinstance(default, tuple):
            if not isinstance(v, (list, tuple)):
                raise ConfigError(f"{where}{key}: expected a list, got {v!r}")
            v = tuple(v)
        elif isinstance(default, bool) or isinstance(v, bool):
            if not (isinstance(v, bool) and isinstance(default, bool)):
                raise ConfigError(f"{where}{key}: expected {type(default).__name__}, got {v!r}")
        elif isinstance(default, (int, float)):
            if not isinstance(v, (int, float)):
                raise ConfigError(f"{where}{key}: expected a number, got {v!r}")
            if isinstance(default, int) and not float(v).is_integer():
                raise ConfigError(f"{where}{key}: expected an integer, got {v!r}")
            v = type(default)(v)
        elif isinstance(default, str) and not isinstance(v, str):
            if not (isinstance(v, (list, tuple)) or v is None):   # "profile" | [names] | null fields
                raise ConfigError(f"{where}{key}: expected a string, got {v!r}")
            v = tuple(v) if isinstance(v, list) else v
        kw[k] = v
    try:
        return cls(**kw)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}{section}: {exc}") from exc
