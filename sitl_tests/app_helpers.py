"""Run the companion in-process on a recording folder, as `dmtrack-companion --recording` does."""
from __future__ import annotations

from pathlib import Path

from companion.app import AppConfig, Companion
from companion.app_cli import open_pipeline


def run_recording(rec: Path, out: Path, **overrides) -> dict:
    """Replay ``rec`` (video.mp4, frames.csv, flight.tlog, camera.yaml, det.txt) into ``out``, no
    annotated video; ``overrides`` are AppConfig fields. Returns the run summary."""
    fields = dict(video=str(rec / "video.mp4"), frame_times=str(rec / "frames.csv"), mav=str(rec / "flight.tlog"),
                  camera=str(rec / "camera.yaml"), detector=f"dets:{rec / 'det.txt'}", out=str(out), annotate=False)
    cfg = AppConfig(**{**fields, **overrides})
    camera, source, detector, link = open_pipeline(cfg)
    try:
        return Companion(cfg, camera, source, detector, link).run()
    finally:
        link.close()
        source.close()
