"""Video sources: files (PyAV, exact time stamps), cameras and streams (OpenCV), live reading.

    src = make_source("rec/video.mp4", frame_times="rec/frames.csv")   # or FileSource(...)
    for frame in src:                         # replay: every frame, Frame(index, time, image)
        ...
    live = LiveReader(make_source("rtsp://cam/stream"))                # live: newest frame wins
    frame = live.get(timeout=1.0)

Registry names for ``make_source("name:target")``: ``file``, ``opencv``.
"""
from companion.sources.base import (SOURCES, Frame, SourceError, SourceStats, VideoSource, make_source,
                                    register_source)
from companion.sources.file import FileSource, find_frames_csv, parse_creation_time
from companion.sources.frames_csv import read_frames_csv, write_frames_csv
from companion.sources.live import LiveReader
from companion.sources.opencv import OpenCVSource

__all__ = ["Frame", "SourceError", "SourceStats", "VideoSource", "SOURCES", "register_source", "make_source",
           "FileSource", "OpenCVSource", "LiveReader", "find_frames_csv", "parse_creation_time",
           "read_frames_csv", "write_frames_csv"]
