"""The scenario presets: a table of frozen :class:`~companion.sim.config.ScenarioConfig` values.

| preset             | flight                                   | camera                      | delay |
| ------------------ | ---------------------------------------- | --------------------------- | ----- |
| hover              | hovering at 35 m, slow drift             | fixed, 55° below horizon    | 20 ms |
| nadir              | lawn-mower survey at 90 m, 7 m/s         | fixed nadir (pitch -90)     | 40 ms |
| oblique            | along a highway at 45 m, 10 m/s          | fixed, 38° below horizon    | 50 ms |
| orbit              | 70 m circle at 55 m, nose to the centre  | fixed, 40° below horizon    | 30 ms |
| aggressive         | 40 m, yaw/roll steps, vibration, accel.  | fixed, 65° below horizon    | 60 ms |
| orbit_gimbal       | 70 m circle, nose along the track        | gimbal flag 64, looks at POI| 35 ms |
| aggressive_gimbal  | as aggressive                            | gimbal flag 32, -60° follow | 80 ms |
| city_drift         | drift 2 m/s at 70 m, yaw ±8° @ 5 s       | fixed nadir (pitch -90)     | 40 ms |
|                    | (peak yaw rate 10°/s), 60–80 objects     |                             |       |
| dense              | drift 1.5 m/s at 150 m, yaw ±3° @ 8 s,   | fixed, 60° below horizon    | 40 ms |
|                    | 90–120 objects, most under 20 px         |                             |       |
| highway_fast       | along a highway at 40 m, 6 m/s; traffic  | fixed, 28° below horizon    | 50 ms |
|                    | at 32 m/s mean (19–42), seen obliquely   |                             |       |
| jerky              | drift 3 m/s at 45 m, yaw steps 10° every | fixed, 50° below horizon    | 60 ms |
|                    | 2.5 s, roll/pitch pulses 5°, vibration   |                             |       |
|                    | 0.3°, yaw ±6° @ 4 s (9.4°/s)             |                             |       |
| jerky_water        | as jerky, ground texture contrast 0.04   | as jerky                    | 60 ms |
|                    | (water, fog: hard image registration)    |                             |       |
| jerky_blur         | as jerky, 33 ms exposure (motion blur)   | as jerky                    | 60 ms |
| jerky_lowbitrate   | as jerky, libx264 crf 44 (blocky video)  | as jerky                    | 60 ms |
| jerky_featureless  | as jerky, texture contrast 0 (uniform    | as jerky                    | 60 ms |
|                    | ground), no parked vehicles: only movers |                             |       |
|                    | and noise for the image to lock on       |                             |       |
| jerky_sea          | as jerky_featureless with 7 movers (open | as jerky                    | 60 ms |
|                    | water, a few boats): too few corners     |                             |       |
| jerky_spin         | as jerky, yaw ±30° @ 3 s (63°/s peak),   | as jerky                    | 60 ms |
|                    | 20 ms exposure (blur along the rotation) |                             |       |
| jerky_wobble       | as jerky, soft camera mount wobbling 1°  | as jerky + wobble the       | 60 ms |
|                    | RMS at 2–5 Hz against the airframe       | telemetry does not see      |       |
| large_movers       | along a road at 14 m, 3 m/s, jerky       | fixed, 55° below horizon    | 60 ms |
|                    | attitude; buses and trucks fill the view |                             |       |

Hard-registration presets (issue 14; ``bench/make_suite.py --hard``): *image-hard* — jerky_water,
jerky_featureless, jerky_sea (too little ground texture: the image fit locks on movers or, with
few of them, fails),
jerky_blur, jerky_spin (blur, large inter-frame rotation), jerky_lowbitrate (compression blocks),
large_movers (movers cover much of the frame, so RANSAC's dominant motion may be theirs);
*telemetry-hard* — jerky_wobble (the camera rotates in ways the autopilot's attitude does not
report; the image centre moves 16.6 px RMS per frame pair more than the telemetry homography says).

Every preset is 30 fps, 1280×720, 70° horizontal field of view and the "clean" detector
(:class:`~companion.sim.config.DetectorNoise`) unless overridden: ``fps=10 | 15 | 30 | 60``,
``width=``/``height=``, ``detector="visdrone"`` (:class:`~companion.sim.config.VisDroneDetector`:
25–35 % misses, 5–8 false positives per frame, overlapping scores, jitter growing on small
objects) are keyword overrides of :func:`get_preset` (CLI: ``--fps``, ``--detector``).
Flight options usable with any preset through ``flight=``: yaw oscillation (``yaw_osc_deg``,
``yaw_osc_period_s``), constant yaw rate (``yaw_rate_dps``), attitude steps (``yaw_steps_deg``,
``roll_steps_deg``, ``yaw_step_every_s``), vibration (``vibration_deg``).

Seeds are not part of a preset; pass one to :func:`get_preset`. Which seeds may be used for
what is :mod:`dmtrack.splits` (train 0–999, tune 1000–1999, test 2000–2999).
"""
from __future__ import annotations

from dataclasses import replace

from companion.sim.config import FlightSpec, GimbalSpec, RenderSpec, ScenarioConfig, TargetSpec

__all__ = ["PRESETS", "get_preset", "preset_names"]

PRESETS: dict[str, ScenarioConfig] = {
    "hover": ScenarioConfig(
        preset="hover",
        mount_pitch_deg=-55.0,
        capture_delay_s=0.020,
        flight=FlightSpec(kind="hover", altitude_m=35.0, hover_drift_m=0.4, vibration_deg=0.04),
        targets=TargetSpec(n_car=10, n_van=2, n_truck=1, n_bus=1, n_pedestrian=14, spawn_per_s=0.6),
    ),
    "nadir": ScenarioConfig(
        preset="nadir",
        mount_pitch_deg=-90.0,
        capture_delay_s=0.040,
        flight=FlightSpec(kind="survey", altitude_m=90.0, speed_mps=7.0, heading_deg=20.0, vibration_deg=0.05),
        targets=TargetSpec(n_car=22, n_van=4, n_truck=3, n_bus=1, n_pedestrian=16, spawn_per_s=0.8),
    ),
    "oblique": ScenarioConfig(
        preset="oblique",
        mount_pitch_deg=-38.0,
        capture_delay_s=0.050,
        flight=FlightSpec(kind="highway", altitude_m=45.0, speed_mps=10.0, heading_deg=60.0, vibration_deg=0.06),
        targets=TargetSpec(
            n_car=30, n_van=6, n_truck=5, n_bus=2, n_pedestrian=6, spawn_per_s=1.5, road_bias=0.9,
            static_fraction=0.05, vehicle_speed_mps=14.0,
        ),
    ),
    "orbit": ScenarioConfig(
        preset="orbit",
        mount_pitch_deg=-40.0,
        capture_delay_s=0.030,
        flight=FlightSpec(kind="orbit", altitude_m=55.0, speed_mps=7.0, orbit_radius_m=70.0, vibration_deg=0.05),
        targets=TargetSpec(n_car=18, n_van=3, n_truck=2, n_bus=1, n_pedestrian=14, spawn_per_s=0.7),
    ),
    "aggressive": ScenarioConfig(
        preset="aggressive",
        mount_pitch_deg=-65.0,
        capture_delay_s=0.060,
        attitude_rate_hz=100.0,
        flight=FlightSpec(
            kind="aggressive", altitude_m=40.0, speed_mps=8.0, heading_deg=-30.0, yaw_steps_deg=25.0,
            yaw_step_every_s=1.6, roll_steps_deg=8.0, vibration_deg=0.35, accel_mps2=4.0,
        ),
        targets=TargetSpec(n_car=16, n_van=3, n_truck=2, n_bus=1, n_pedestrian=12, spawn_per_s=0.8),
        render=RenderSpec(motion_blur=True, sensor_noise=3.0),
    ),
    "orbit_gimbal": ScenarioConfig(
        preset="orbit_gimbal",
        mount_pitch_deg=0.0,
        capture_delay_s=0.035,
        flight=FlightSpec(kind="orbit", altitude_m=55.0, speed_mps=8.0, orbit_radius_m=70.0, vibration_deg=0.08),
        gimbal=GimbalSpec(flags=64, pitch_deg=-38.0, yaw_mode="poi", residual_deg=0.1),
        targets=TargetSpec(n_car=18, n_van=3, n_truck=2, n_bus=1, n_pedestrian=14, spawn_per_s=0.7),
    ),
    "aggressive_gimbal": ScenarioConfig(
        preset="aggressive_gimbal",
        mount_pitch_deg=0.0,
        capture_delay_s=0.080,
        attitude_rate_hz=100.0,
        flight=FlightSpec(
            kind="aggressive", altitude_m=40.0, speed_mps=8.0, heading_deg=-30.0, yaw_steps_deg=25.0,
            yaw_step_every_s=1.6, roll_steps_deg=8.0, vibration_deg=0.35, accel_mps2=4.0,
        ),
        gimbal=GimbalSpec(flags=32, pitch_deg=-60.0, yaw_mode="follow", residual_deg=0.2),
        targets=TargetSpec(n_car=16, n_van=3, n_truck=2, n_bus=1, n_pedestrian=12, spawn_per_s=0.8),
        render=RenderSpec(motion_blur=True, sensor_noise=3.0),
    ),
    "city_drift": ScenarioConfig(
        preset="city_drift",
        mount_pitch_deg=-90.0,
        capture_delay_s=0.040,
        flight=FlightSpec(kind="drift", altitude_m=70.0, speed_mps=2.0, heading_deg=35.0, hover_drift_m=0.6,
                          vibration_deg=0.08, yaw_osc_deg=8.0, yaw_osc_period_s=5.0),
        targets=TargetSpec(n_car=52, n_van=8, n_truck=4, n_bus=2, n_pedestrian=34, spawn_per_s=2.0,
                           static_fraction=0.3),
    ),
    "dense": ScenarioConfig(
        preset="dense",
        mount_pitch_deg=-60.0,
        capture_delay_s=0.040,
        flight=FlightSpec(kind="drift", altitude_m=150.0, speed_mps=1.5, heading_deg=-70.0, hover_drift_m=0.5,
                          vibration_deg=0.06, yaw_osc_deg=3.0, yaw_osc_period_s=8.0),
        targets=TargetSpec(n_car=62, n_van=10, n_truck=5, n_bus=3, n_pedestrian=45, spawn_per_s=3.0,
                           static_fraction=0.3),
    ),
    "highway_fast": ScenarioConfig(
        preset="highway_fast",
        mount_pitch_deg=-28.0,
        capture_delay_s=0.050,
        flight=FlightSpec(kind="highway", altitude_m=40.0, speed_mps=6.0, heading_deg=110.0, vibration_deg=0.06),
        targets=TargetSpec(
            n_car=28, n_van=6, n_truck=6, n_bus=2, n_pedestrian=2, spawn_per_s=3.0, road_bias=0.95,
            static_fraction=0.03, vehicle_speed_mps=32.0,
        ),
    ),
    "jerky": ScenarioConfig(
        preset="jerky",
        mount_pitch_deg=-50.0,
        capture_delay_s=0.060,
        attitude_rate_hz=100.0,
        flight=FlightSpec(
            kind="drift", altitude_m=45.0, speed_mps=3.0, heading_deg=160.0, yaw_steps_deg=10.0,
            yaw_step_every_s=2.5, roll_steps_deg=5.0, vibration_deg=0.3, yaw_osc_deg=6.0, yaw_osc_period_s=4.0,
        ),
        targets=TargetSpec(n_car=24, n_van=4, n_truck=2, n_bus=1, n_pedestrian=18, spawn_per_s=1.0),
        render=RenderSpec(motion_blur=True, sensor_noise=3.0),
    ),
}
# Hard registration (issue 14): jerky's flight over ground where images are hard to register
PRESETS["jerky_water"] = replace(PRESETS["jerky"], preset="jerky_water",
                                 render=replace(PRESETS["jerky"].render, texture_contrast=0.04))
PRESETS["jerky_blur"] = replace(PRESETS["jerky"], preset="jerky_blur",
                                render=replace(PRESETS["jerky"].render, exposure_s=0.033))
PRESETS["jerky_lowbitrate"] = replace(PRESETS["jerky"], preset="jerky_lowbitrate",
                                      render=replace(PRESETS["jerky"].render, crf=44))
PRESETS["jerky_featureless"] = replace(PRESETS["jerky"], preset="jerky_featureless",
                                       targets=replace(PRESETS["jerky"].targets, static_fraction=0.0),
                                       render=replace(PRESETS["jerky"].render, texture_contrast=0.0))
PRESETS["jerky_sea"] = replace(PRESETS["jerky_featureless"], preset="jerky_sea",
                               targets=replace(PRESETS["jerky"].targets, n_car=5, n_van=1, n_truck=1, n_bus=0,
                                               n_pedestrian=0, spawn_per_s=0.2, static_fraction=0.0))
PRESETS["jerky_spin"] = replace(PRESETS["jerky"], preset="jerky_spin",
                                flight=replace(PRESETS["jerky"].flight, yaw_osc_deg=30.0, yaw_osc_period_s=3.0),
                                render=replace(PRESETS["jerky"].render, exposure_s=0.020))
PRESETS["jerky_wobble"] = replace(PRESETS["jerky"], preset="jerky_wobble", mount_wobble_deg=1.0)
PRESETS["large_movers"] = ScenarioConfig(
    preset="large_movers",
    mount_pitch_deg=-55.0,
    capture_delay_s=0.060,
    attitude_rate_hz=100.0,
    flight=FlightSpec(kind="highway", altitude_m=14.0, speed_mps=3.0, heading_deg=40.0, roll_steps_deg=3.0,
                      yaw_steps_deg=5.0, yaw_step_every_s=2.5, vibration_deg=0.2),
    targets=TargetSpec(n_car=6, n_van=4, n_truck=8, n_bus=6, n_pedestrian=4, spawn_per_s=1.5, road_bias=0.95,
                       static_fraction=0.1, vehicle_speed_mps=8.0),
    render=RenderSpec(motion_blur=True, sensor_noise=3.0),
)


def preset_names() -> list[str]:
    return list(PRESETS)


def get_preset(name: str, seed: int = 0, **overrides) -> ScenarioConfig:
    """The preset ``name`` with ``seed`` and any field overrides; ValueError lists valid names."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; valid presets: {', '.join(PRESETS)}")
    return replace(PRESETS[name], seed=int(seed), **overrides)
