"""Motion models: the MotionModel interface, the Kalman-only model and the registry of learned ones
(torch is imported only when a learned model is made)."""
from dmtrack.motion.base import KalmanMotion, MotionModel
from dmtrack.motion.registry import FUSIONS, MOTIONS, make_motion_model

__all__ = ["MotionModel", "KalmanMotion", "make_motion_model", "MOTIONS", "FUSIONS"]
