"""Replay of saved MOT detections (``dets:PATH/det.txt``): rows matched to frames by number.

The file is read once with :func:`dmtrack.formats.mot.read_mot_detections` (strict: a bad line is
a FormatError naming file, line and field). ``detect(frame)`` returns the rows whose frame column
equals ``frame.index`` (empty Detections for frames without rows).
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from companion.detectors.base import Detector, FrameLike, register_detector
from companion.detectors.config import DetectorConfig, DetsConfig
from dmtrack.formats.mot import read_mot_detections
from dmtrack.geometry.camera import CameraModel
from dmtrack.types import Detections

log = logging.getLogger(__name__)

__all__ = ["DetsReplay"]


class DetsReplay(Detector):
    """Saved detections by frame number.

    path     MOT det file (frame,-1,x,y,w,h,score,cls_or_-1,-1,-1)
    config   DetsConfig (min_score)
    num_frames  the largest frame in the file
    """

    name = "dets"

    def __init__(self, path: str | Path, config: DetsConfig | None = None) -> None:
        self.path = Path(path)
        self.config = config or DetsConfig()
        table = read_mot_detections(self.path, skip_bad_lines=False)
        if self.config.min_score > 0:
            table = table.select(table.score >= self.config.min_score)
        self.num_frames = table.num_frames
        self._by_frame: dict[int, Detections] = dict(table.by_frame(include_empty=False))
        classes = np.unique(table.cls) if len(table) else np.zeros(0, np.int64)
        self.class_names = {int(c): str(int(c)) for c in classes}
        log.info("dets replay: %d detections over %d frames from %s", len(table), len(self._by_frame), self.path)

    def detect(self, frame: FrameLike, camera_motion: np.ndarray | None = None) -> Detections:
        index = getattr(frame, "index", None)
        if index is None:
            raise TypeError("the dets detector matches rows by frame number: pass a Frame (with .index), "
                            f"not {type(frame).__name__}")
        return self._by_frame.get(int(index), Detections.empty())


def _factory(arg: str | None, config: DetectorConfig, camera: CameraModel | None) -> DetsReplay:
    return DetsReplay(arg, config.dets)


register_detector("dets", _factory, needs_arg=True, usage="dets:PATH/det.txt")
