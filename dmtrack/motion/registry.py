"""Motion models by name: `make_motion_model(motion, fusion, weights, history_length)`.

motion  "kalman" (the Kalman prior alone, any fusion), "lstm", "mamba" (plain, all T tokens),
        "deform" (DeformMamba, K deformable keyframes)
fusion  "none" (learned state, Kalman σ), "average" (mean of both states and of the Kalman σ and
        the gate's σ head), "gate" (MotionGate)
weights a weights file (dmtrack.motion.weights_file) or None for the one shipped in dmtrack/weights/

Learned models import torch lazily, here, so `import dmtrack` and Kalman-only tracking never do.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from dmtrack.motion.base import KalmanMotion, MotionModel

MOTIONS = ("kalman", "lstm", "mamba", "deform")
FUSIONS = ("none", "average", "gate")


def make_motion_model(
    motion: str,
    fusion: str = "gate",
    weights: str | None = None,
    history_length: int = 8,
    *,
    backend: str = "auto",
    threads: int | None = 1,
) -> MotionModel:
    """One motion × fusion configuration. Raises ValueError (listing valid names) on a bad name and
    dmtrack.motion.weights_file.WeightsError (a ValueError) on a missing or mismatched file."""
    if motion not in MOTIONS:
        raise ValueError(f"unknown motion model {motion!r}; valid: {', '.join(MOTIONS)}")
    if fusion not in FUSIONS:
        raise ValueError(f"unknown fusion {fusion!r}; valid: {', '.join(FUSIONS)}")
    if motion == "kalman":
        return KalmanMotion(history_length)
    from dmtrack.motion.weights_file import shipped_weights

    path = weights if weights is not None else shipped_weights(motion)
    return _learned(motion, fusion, str(Path(path).resolve()), history_length, backend, threads)


@lru_cache(maxsize=8)
def _learned(motion: str, fusion: str, path: str, history_length: int, backend: str, threads: int | None) -> MotionModel:
    """Built once per process and configuration: loading and tracing cost about a second, and a
    LearnedMotion keeps no per-track state, so trackers in one thread can share it."""
    from dmtrack.motion.learned import LearnedMotion
    from dmtrack.motion.weights_file import load_weights

    net, _meta = load_weights(path, predictor=motion, history_length=history_length)
    return LearnedMotion(net, fusion, backend=backend, threads=threads)
