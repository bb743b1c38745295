"""Recording generator: realistic UAV recordings (video + MAVLink tlog + ground truth).

Public API::

    from companion.sim import get_preset, generate
    rec = generate(get_preset("orbit", seed=3, frames=300), "out/orbit_3")   # -> Recording (paths)

See :mod:`companion.sim.generate` for the pipeline, :mod:`companion.sim.presets` for the presets
and ``dmtrack-sim --help`` (:mod:`companion.sim.cli`) for the command line.
"""
from companion.sim.config import (
    DetectorNoise,
    FlightSpec,
    GcsCommand,
    GimbalSpec,
    RenderSpec,
    ScenarioConfig,
    TargetSpec,
    TelemetryNoise,
)
from companion.sim.generate import Recording, generate, generate_trajectories, parse_command
from companion.sim.presets import PRESETS, get_preset, preset_names

__all__ = [
    "DetectorNoise", "FlightSpec", "GcsCommand", "GimbalSpec", "RenderSpec", "ScenarioConfig", "TargetSpec",
    "TelemetryNoise", "Recording", "generate", "generate_trajectories", "parse_command", "PRESETS", "get_preset",
    "preset_names",
]
