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

Seeds are not part of a preset; pass one to :func:`get_preset`.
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
}


def preset_names() -> list[str]:
    return list(PRESETS)


def get_preset(name: str, seed: int = 0, **overrides) -> ScenarioConfig:
    """The preset ``name`` with ``seed`` and any field overrides; ValueError lists valid names."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; valid presets: {', '.join(PRESETS)}")
    return replace(PRESETS[name], seed=int(seed), **overrides)
