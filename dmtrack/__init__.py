"""DMTrack: appearance-free multi-object tracking for UAV video.

Public API: Tracker, TrackerConfig, load_tracker_config, Detections, Track, TrackState.
"""
from dmtrack.config import ConfigError, TrackerConfig, load_tracker_config
from dmtrack.tracker import Tracker
from dmtrack.types import Detections, Track, TrackState

__all__ = ["Tracker", "TrackerConfig", "load_tracker_config", "ConfigError", "Detections", "Track", "TrackState"]
__version__ = "0.1.0"
