"""Scenario configuration of the recording generator: frozen dataclasses, one per concern.

A :class:`ScenarioConfig` fully determines a recording together with its ``seed``: every random
draw comes from ``np.random.default_rng`` streams derived from the seed (see
:func:`companion.sim.generate.rng_streams`), and the only absolute time is ``unix_start``.

Units: metres, seconds, degrees for angles written by people (mounts, look-down angles), radians
inside the code. World frame: local NED around the home point ``home_lat/lon/alt``.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

__all__ = [
    "FlightSpec",
    "GimbalSpec",
    "TargetSpec",
    "DetectorNoise",
    "VisDroneDetector",
    "DETECTOR_MODELS",
    "detector_model",
    "TelemetryNoise",
    "RenderSpec",
    "GcsCommand",
    "ScenarioConfig",
]


@dataclass(frozen=True)
class FlightSpec:
    """The vehicle's path and attitude.

    kind            hover | drift | survey | highway | orbit | aggressive
                    (drift: constant course heading_deg at speed_mps, nose fixed on that
                    course, plus the hover wander: a slowly drifting camera over a city)
    altitude_m      height above the ground plane (down = -altitude_m)
    speed_mps       cruise ground speed (survey/highway/aggressive), tangential speed for orbit
    heading_deg     initial course (0 north, 90 east)
    orbit_radius_m  orbit radius (kind orbit)
    hover_drift_m   amplitude of the slow position wander of a hovering vehicle
    yaw_steps_deg   abrupt yaw steps (aggressive): amplitude of each step
    yaw_step_every_s  mean interval between yaw steps
    roll_steps_deg  abrupt roll/pitch disturbance amplitude (aggressive)
    vibration_deg   amplitude of the airframe vibration (sum of sinusoids 6–14 Hz + noise)
    accel_mps2      peak longitudinal acceleration of speed changes (aggressive)
    yaw_osc_deg     amplitude A of a sinusoidal yaw oscillation added to the commanded yaw (any
                    kind; 0 = none): ψ += A sin(2π τ / T + φ), peak yaw rate 2π A / T
    yaw_osc_period_s  its period T
    yaw_rate_dps    a constant extra yaw rate (slow rotation in place; any kind)
    """

    kind: str = "hover"
    altitude_m: float = 40.0
    speed_mps: float = 0.0
    heading_deg: float = 0.0
    orbit_radius_m: float = 60.0
    hover_drift_m: float = 0.3
    yaw_steps_deg: float = 0.0
    yaw_step_every_s: float = 2.0
    roll_steps_deg: float = 0.0
    vibration_deg: float = 0.05
    accel_mps2: float = 0.0
    yaw_osc_deg: float = 0.0
    yaw_osc_period_s: float = 6.0
    yaw_rate_dps: float = 0.0

    def __post_init__(self):
        if self.kind not in FLIGHT_KINDS:
            raise ValueError(f"flight kind {self.kind!r}; valid: {', '.join(FLIGHT_KINDS)}")
        if self.yaw_osc_period_s <= 0:
            raise ValueError(f"yaw_osc_period_s must be > 0, got {self.yaw_osc_period_s}")


FLIGHT_KINDS = ("hover", "drift", "survey", "highway", "orbit", "aggressive")


@dataclass(frozen=True)
class GimbalSpec:
    """A stabilised gimbal (component 154) reporting GIMBAL_DEVICE_ATTITUDE_STATUS.

    flags           64 = yaw in earth frame, 32 = yaw in vehicle frame (how q is reported)
    pitch_deg       commanded camera pitch relative to the horizon (-90 = nadir)
    yaw_mode        "follow" (camera yaw follows vehicle yaw through a 0.5 s low-pass),
                    "poi" (camera points at the orbit centre / point of interest)
    residual_deg    RMS of the stabilisation error (slow random wander)
    rate_hz         GIMBAL_DEVICE_ATTITUDE_STATUS rate
    """

    flags: int = 64
    pitch_deg: float = -60.0
    yaw_mode: str = "follow"
    residual_deg: float = 0.15
    rate_hz: float = 50.0


@dataclass(frozen=True)
class TargetSpec:
    """The population of ground targets (counts are those alive at the start; more enter later).

    n_car, n_van, n_truck, n_bus, n_pedestrian   initial counts around the view
    spawn_per_s       mean rate of new targets entering the area (Poisson)
    static_fraction   share of vehicles parked (never move)
    road_bias         share of vehicles that drive along the main road axis (highway lanes)
    vehicle_speed_mps mean cruise speed of vehicles; pedestrians walk at ~1.3 m/s
    """

    n_car: int = 12
    n_van: int = 3
    n_truck: int = 2
    n_bus: int = 1
    n_pedestrian: int = 10
    spawn_per_s: float = 0.5
    static_fraction: float = 0.15
    road_bias: float = 0.5
    vehicle_speed_mps: float = 9.0


@dataclass(frozen=True)
class DetectorNoise:
    """Detector-noise model turning ground truth into ``det.txt`` (see :mod:`companion.sim.detector`).

    enabled           False: det.txt = gt boxes with score 1 (noise off)
    p_max             detection probability of a large, fully visible object
    size_half_px      box size (sqrt(w h)) at which the probability is half of p_max
    occlusion_power   p *= visibility ** occlusion_power
    dropout_start     per-frame probability that a track enters a dropout (several frames missed)
    dropout_mean_frames  mean dropout length (geometric)
    jitter_centre     centre jitter σ as a fraction of the box size
    jitter_size       log-normal σ of width/height
    fp_per_frame      mean false positives per frame (Poisson); a third persist for several frames
    low_score_share   target share of true detections scored below 0.5 (small/occluded ones first)
    """

    enabled: bool = True
    p_max: float = 0.97
    size_half_px: float = 9.0
    occlusion_power: float = 1.5
    dropout_start: float = 0.01
    dropout_mean_frames: float = 6.0
    jitter_centre: float = 0.04
    jitter_size: float = 0.06
    fp_per_frame: float = 2.0
    low_score_share: float = 0.25

    model = "clean"   # class attribute: the name in DETECTOR_MODELS / meta.json


@dataclass(frozen=True)
class VisDroneDetector:
    """A VisDrone-like detector (a second model of different structure, see
    :mod:`companion.sim.detector`): per-object hardness, Markov-correlated misses instead of
    dropouts, scores of true and false boxes drawn from overlapping distributions, jitter with a
    constant pixel term (relatively larger on small objects) that is correlated over time, and
    false positives half of which fire on fixed ground clutter (so they move with the camera).

    enabled          False: det.txt = gt boxes with score 1 (noise off)
    p_max            detection probability of a large, fully visible, average object
    size_half_px     box size sqrt(w h) at which p_size = 1/2: p_size = 1 / (1 + (s_half / s)^size_power)
    size_power       steepness of that curve
    occlusion_power  p *= (1 - occlusion)^occlusion_power
    hardness_sigma   σ of a per-object log-odds offset drawn once (some objects are always hard)
    persistence      ρ of the two-state detect/miss Markov chain whose stationary share is p:
                     P(det | det before) = p + ρ(1 - p), P(det | missed before) = p(1 - ρ)
    jitter_rel, jitter_px  centre σ = jitter_rel · s + jitter_px (px)
    size_rel, size_px      width/height log-normal σ = size_rel + size_px / s
    jitter_corr      AR(1) correlation of an object's jitter from frame to frame
    score_true       mean log-odds of a true box's score at s = 20 px
    score_size_gain  log-odds gain per doubling of the box size (small boxes score lower)
    score_fp         mean log-odds of a false positive's score
    score_sigma      σ of both log-odds (the two distributions overlap)
    fp_per_frame     mean false positives per frame (Poisson, over both kinds)
    fp_ground_share  share of them on fixed ground clutter sites (trees, roof objects), persistent
    fp_size_px       median size of a random false positive
    """

    enabled: bool = True
    p_max: float = 0.95
    size_half_px: float = 9.0
    size_power: float = 2.5
    occlusion_power: float = 1.0
    hardness_sigma: float = 0.9
    persistence: float = 0.75
    jitter_rel: float = 0.05
    jitter_px: float = 1.2
    size_rel: float = 0.07
    size_px: float = 1.5
    jitter_corr: float = 0.6
    score_true: float = 0.3
    score_size_gain: float = 0.5
    score_fp: float = -0.7
    score_sigma: float = 1.0
    fp_per_frame: float = 6.5
    fp_ground_share: float = 0.5
    fp_size_px: float = 14.0

    model = "visdrone"


#: detector model name -> its spec class (defaults = the model)
DETECTOR_MODELS = {"clean": DetectorNoise, "visdrone": VisDroneDetector}


def detector_model(name: str):
    """The default spec of detector model ``name`` (ValueError lists the valid names)."""
    if name not in DETECTOR_MODELS:
        raise ValueError(f"unknown detector model {name!r}; valid: {', '.join(DETECTOR_MODELS)}")
    return DETECTOR_MODELS[name]()


@dataclass(frozen=True)
class TelemetryNoise:
    """Sensor noise on the logged telemetry and jitter on the tlog record times.

    enabled           False: messages carry the true values (record jitter is kept)
    attitude_deg      σ of roll/pitch noise (yaw: 2×)
    position_m        σ of LOCAL_POSITION_NED noise (horizontal; vertical: 1.5×)
    velocity_mps      σ of velocity noise
    gimbal_deg        σ of the reported gimbal attitude noise
    link_latency_s    mean transport delay from sample time to record time
    link_jitter_s     mean of the exponential extra delay on top
    """

    enabled: bool = True
    attitude_deg: float = 0.05
    position_m: float = 0.05
    velocity_mps: float = 0.05
    gimbal_deg: float = 0.05
    link_latency_s: float = 0.004
    link_jitter_s: float = 0.003


@dataclass(frozen=True)
class RenderSpec:
    """Video rendering.

    motion_blur       blur along the image motion during the exposure (exposure_s)
    exposure_s        exposure time for the blur length
    sensor_noise      σ of the additive sensor noise in grey levels (0 = off)
    crf               libx264 constant rate factor (higher = smaller file)
    x264_preset       libx264 speed preset
    texture_m_per_px  ground texture resolution (coarsened automatically for big areas)
    texture_contrast  scale of the ground texture's deviation from its mean colour (1: as drawn;
                      0.05: water / fog / a uniform field, where image registration finds little
                      but sensor noise and compression artefacts to lock on)
    """

    motion_blur: bool = False
    exposure_s: float = 0.008
    sensor_noise: float = 2.0
    crf: int = 28
    x264_preset: str = "superfast"
    texture_m_per_px: float = 0.08
    texture_contrast: float = 1.0

    def __post_init__(self):
        if not 0 <= self.texture_contrast <= 1:
            raise ValueError(f"render.texture_contrast must be in [0, 1], got {self.texture_contrast!r}")
        if not 0 <= self.crf <= 51:
            raise ValueError(f"render.crf must be in [0, 51] (libx264), got {self.crf!r}")
        if self.exposure_s < 0:
            raise ValueError(f"render.exposure_s must be >= 0, got {self.exposure_s!r}")


@dataclass(frozen=True)
class GcsCommand:
    """A ground-station command scripted into the tlog at a frame.

    kind      track_point | track_rect | stop | select
    frame     frame number (from 1) at whose stamp the command is sent
    target_id gt id the point / rectangle / selection refers to (None for stop)
    """

    frame: int
    kind: str
    target_id: int | None = None


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything a recording depends on (with ``seed``).

    ``mount_wobble_deg``: RMS per axis (roll, pitch, yaw) of a soft fixed camera mount's rotation
    against the airframe, band 2–5 Hz (companion.sim.flight). 0 (default): a rigid mount. The
    telemetry (ATTITUDE of the airframe) does not contain it, so telemetry-only camera-motion
    compensation misses ≈ f · 2π f_w · wobble / fps px RMS per axis and frame pair (≈ 12 px at 1°,
    3.5 Hz, 30 fps, f = 914 px; the image centre, moved by the two axes across the optical axis,
    by 16.6 px RMS, 26 px p90 in jerky_wobble, tests/test_sim_hard.py) while image registration
    sees it (motion blur, when on, includes it).

    ``detector`` is a :class:`DetectorNoise` ("clean", the default) or :class:`VisDroneDetector`
    spec; a model name ("clean" | "visdrone") is accepted and replaced by that model's defaults.
    """

    preset: str = "hover"
    seed: int = 0
    frames: int = 300
    fps: float = 30.0
    width: int = 1280
    height: int = 720
    hfov_deg: float = 70.0
    mount_roll_deg: float = 0.0
    mount_pitch_deg: float = -90.0
    mount_yaw_deg: float = 0.0
    mount_wobble_deg: float = 0.0
    capture_delay_s: float = 0.03
    frame_jitter_s: float = 0.0005
    flight: FlightSpec = field(default_factory=FlightSpec)
    gimbal: GimbalSpec | None = None
    targets: TargetSpec = field(default_factory=TargetSpec)
    detector: DetectorNoise | VisDroneDetector = field(default_factory=DetectorNoise)
    telemetry: TelemetryNoise = field(default_factory=TelemetryNoise)
    render: RenderSpec = field(default_factory=RenderSpec)
    attitude_rate_hz: float = 50.0
    position_rate_hz: float = 10.0
    telemetry_lead_s: float = 2.0
    telemetry_tail_s: float = 2.0
    boot_age_s: float = 97.3
    unix_start: float = 1_767_225_600.0  # 2026-01-01T00:00:00Z, the fixed epoch base
    home_lat: float = 47.397742
    home_lon: float = 8.545594
    home_alt: float = 488.0
    commands: tuple[GcsCommand, ...] = ()
    attitude_from: str | None = None
    attitude_offset_s: float = 0.0
    video: bool = True
    command_line: str | None = None

    def __post_init__(self):
        if isinstance(self.detector, str):
            object.__setattr__(self, "detector", detector_model(self.detector))
        if self.fps <= 0:
            raise ValueError(f"fps must be > 0, got {self.fps}")
        if self.mount_wobble_deg < 0:
            raise ValueError(f"mount_wobble_deg must be >= 0, got {self.mount_wobble_deg}")

    def with_(self, **kw) -> "ScenarioConfig":
        """A copy with fields replaced (nested specs are replaced whole)."""
        return replace(self, **kw)

    def noise_off(self) -> "ScenarioConfig":
        """Same scenario with telemetry noise, detector noise, frame jitter and sensor noise off."""
        return replace(
            self,
            frame_jitter_s=0.0,
            detector=replace(self.detector, enabled=False),
            telemetry=replace(self.telemetry, enabled=False),
            render=replace(self.render, sensor_noise=0.0, motion_blur=False),
            gimbal=None if self.gimbal is None else replace(self.gimbal, residual_deg=self.gimbal.residual_deg),
        )
