"""Offline tracking of saved detections with camera-motion compensation (``dmtrack track --tlog ...``).

Inputs (already loaded by the caller; :mod:`companion.cli.track` turns bad files into one-line errors):
a detection table, a tracker, the camera model, a pose provider over the tlog's TelemetryStore, the
frame stamps (frames.csv) and/or a video. Per frame::

    t_k            frame stamp (frames.csv, else the video's PTS anchored at --video-start / creation_time)
    result         companion.pipeline.FramePipeline.step(k, t_k, gray=gray_k, detections=dets_k): camera
                   motion (telemetry | image | none, counted), lens in, tracker.update, lens out —
                   the same steps as dmtrack-companion

The capture latency (exposure = t_k − latency_s, DESIGN.md §2 "Time"): a given value or camera.yaml's
``latency_s``; else (``latency='auto'``) estimated by :class:`dmtrack.geometry.latency.LatencyEstimator`
— from the video (image path) when one is given, else from the detections themselves — **online**,
as dmtrack-companion does it (:class:`OnlineLatency`): frame k feeds the estimator before it is
tracked, frames before the estimate is adopted use 0 s (the fused source registers the images
unguided meanwhile), nothing looks at a later frame. ``latency='lookahead'`` instead resolves it
once before the tracking pass over the whole recording (:func:`resolve_latency`; an unobservable
estimate falls back to camera.yaml's value, else 0, with a warning): a best case no live system has.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["LatencyChoice", "OfflineError", "OnlineLatency", "resolve_latency", "estimate_latency", "track_offline",
           "frame_rate_of"]

#: how often (in pairs added) the online estimate is looked at (companion/app.py: an estimate costs 1-3 ms)
ONLINE_CHECK_EVERY = 8


class OfflineError(RuntimeError):
    """An input problem found while running (the CLI turns it into CliError)."""


@dataclass
class LatencyChoice:
    """The latency used and where it came from.

    value_s   float                   exposure = stamp − value_s
    source    str                     '--latency', 'camera.yaml', 'estimated (video)', 'estimated (detections)',
                                      'assumed 0 (…)', 'camera.yaml (estimate unobservable)'
    estimate  LatencyEstimate | None  when an estimation ran
    seconds   float                   wall time of the estimation
    frames    int                     frames fed to the estimator
    """

    value_s: float
    source: str
    estimate: object | None = None
    seconds: float = 0.0
    frames: int = 0

    def describe(self) -> str:
        s = f"{1000 * self.value_s:.1f} ms ({self.source})"
        if self.estimate is not None:
            s += f"; estimate: {self.estimate.describe()}"
            if self.frames:
                s += f"; {1000 * self.seconds / self.frames:.2f} ms/frame over {self.frames} frames"
        return s


def frame_rate_of(times: np.ndarray) -> float | None:
    """Frames per second from stamps (N,): 1 / median interval (None when unknown)."""
    if times is None or len(times) < 2:
        return None
    dt = np.diff(np.asarray(times, dtype=np.float64))
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if len(dt) else None


def _video_source(video, frame_times, video_start):
    from companion.sources import FileSource

    return FileSource(video, frame_times=frame_times, video_start=video_start)


def estimate_latency(provider, camera, *, table=None, num_frames: int = 0, frame_times=None, video=None,
                     video_start=None, config=None, image_config=None):
    """Run a LatencyEstimator over a whole recording; returns (estimate, kind, seconds, frames).

    With ``video``: its frames (image path). Otherwise the detection ``table`` with ``frame_times``
    (N,) (detections path).
    """
    from dmtrack.geometry.latency import LatencyConfig, LatencyEstimator

    est = LatencyEstimator(provider, camera, config or LatencyConfig(), image_config=image_config)
    t0 = time.perf_counter()
    n = 0
    if video is not None:
        with _video_source(video, frame_times, video_start) as src:
            for fr in src:
                est.add_frame(fr.time, fr.gray)
                n += 1
        kind = "video"
    else:
        if table is None or frame_times is None:
            raise ValueError("estimate_latency: detections need frame_times")
        for f, d in table.by_frame(num_frames):
            if f > len(frame_times):
                break
            est.add_detections(float(frame_times[f - 1]), d.xyxy, d.scores)
            n += 1
        kind = "detections"
    seconds = time.perf_counter() - t0
    e = est.estimate
    log.info("capture latency estimated from the %s: %s (%d frames, %.2f s)", kind, e.describe(), n, seconds)
    return e, kind, seconds, n


def resolve_latency(latency, camera, provider, **estimate_kw) -> LatencyChoice:
    """``latency``: a number (seconds), 'auto' / 'lookahead' (estimated over the whole recording
    here), or None (camera.yaml's latency_s, else estimated)."""
    if latency is not None and latency not in ("auto", "lookahead"):
        return LatencyChoice(float(latency), "--latency")
    if latency is None and camera.latency_s is not None:
        return LatencyChoice(float(camera.latency_s), "camera.yaml")
    e, kind, seconds, n = estimate_latency(provider, camera, **estimate_kw)
    if e.observable:
        return LatencyChoice(float(e.value_s), f"estimated ({kind})", e, seconds, n)
    if e.provisional_s is not None and camera.latency_s is None:
        log.warning("capture latency: low-confidence estimate %.1f ms ± %.1f ms from the %s used (%s)",
                    1000 * e.provisional_s, 1000 * e.stderr_s, kind, e.reason)
        return LatencyChoice(float(e.provisional_s), f"provisional ({kind}, ± {1000 * e.stderr_s:.0f} ms)", e, seconds, n)
    if camera.latency_s is not None:
        log.warning("capture latency: the estimate is unobservable (%s); using camera.yaml latency_s = %.3f s",
                    e.reason, camera.latency_s)
        return LatencyChoice(float(camera.latency_s), "camera.yaml (estimate unobservable)", e, seconds, n)
    log.warning("capture latency: the estimate is unobservable (%s) and camera.yaml has no latency_s; assumed 0 s",
                e.reason)
    return LatencyChoice(0.0, "assumed 0 (estimate unobservable, no latency_s in camera.yaml)", e, seconds, n)


class OnlineLatency:
    """The capture latency estimated while tracking, as dmtrack-companion does it (companion/app.py
    ``_update_latency`` / ``_adopt_latency``; the same rule, applied to saved frames).

    Frame k goes to the LatencyEstimator (its grey image with ``use_images``, else its detections)
    before frame k is tracked: only frames 1..k are used. Every ``ONLINE_CHECK_EVERY`` pairs the
    estimate is offered to :func:`dmtrack.geometry.latency.online_value` (the app's rule: observable
    from 16 pairs, provisional from 60, changed by more than its standard error) and what it returns
    is adopted by the pipeline (``FramePipeline.set_latency``). Until then the pipeline runs with 0 s and the
    fused auto source without its telemetry prior (``latency_known`` False). The app hands a frame
    over once the telemetry is 20 ms newer than it; offline the whole tlog is loaded, which is the
    same for the poses at t − δ, δ ≥ 0, that the estimator reads.
    """

    def __init__(self, provider, camera, pipeline, *, use_images: bool, config=None, image_config=None) -> None:
        from dmtrack.geometry.latency import LatencyConfig, LatencyEstimator

        self.estimator = LatencyEstimator(provider, camera, config or LatencyConfig(), image_config=image_config)
        self.camera, self.pipeline, self.use_images = camera, pipeline, use_images
        self.adopted_at: int | None = None      # frame of the first adoption
        self.changes = 0                        # adoptions (the first and every change)
        self.frames = 0
        self.seconds = 0.0
        pipeline.set_latency(0.0)
        if hasattr(pipeline.cmc, "latency_known"):
            pipeline.cmc.latency_known = False

    def feed(self, frame: int, t: float | None, gray=None, dets=None) -> None:
        """Frame ``frame`` at stamp ``t`` (None: not measured, skipped) before it is tracked."""
        if t is None or (self.use_images and gray is None):
            return
        t0 = time.perf_counter()
        est = self.estimator
        added = est.add_frame(t, gray) if self.use_images else est.add_detections(t, dets.xyxy, dets.scores)
        self.frames += 1
        if added and est.pairs_added % ONLINE_CHECK_EVERY == 0:
            self._adopt(frame)
        self.seconds += time.perf_counter() - t0

    def _adopt(self, frame: int) -> None:
        from dmtrack.geometry.latency import online_value

        e = self.estimator.estimate
        value = online_value(e, self.pipeline.latency_s, self.adopted_at is not None, self.camera.latency_s)
        if value is None:
            return
        if self.adopted_at is None:
            self.adopted_at = frame
        self.changes += 1
        log.info("frame %d: capture latency %.1f ms (online, %s%s)", frame, 1000 * value,
                 "" if e.observable else "provisional, ", e.describe())
        self.pipeline.set_latency(float(value))

    def choice(self) -> LatencyChoice:
        """What was used by the end of the pass (the value in use at the last frame)."""
        kind = "video" if self.use_images else "detections"
        where = (f"online ({kind}), adopted at frame {self.adopted_at}, {self.changes} change(s); 0 s before"
                 if self.adopted_at is not None else f"online ({kind}), never adopted: 0 s throughout")
        return LatencyChoice(float(self.pipeline.latency_s), where, self.estimator.estimate, self.seconds, self.frames)


@dataclass
class OfflineSummary:
    """What one offline run did (the CLI prints it)."""

    frames: int = 0
    tracks: int = 0
    rows: int = 0
    cmc_name: str = "none"
    cmc_counts: dict = field(default_factory=dict)
    cmc_reasons: dict = field(default_factory=dict)
    cmc_ms_per_frame: float = 0.0
    tracker_ms_per_frame: float = 0.0
    decode_ms_per_frame: float = 0.0
    latency: LatencyChoice | None = None
    wall_s: float = 0.0
    time_source: str = ""


def track_offline(table, num_frames: int, tracker, writer, *, cmc_name: str = "none", camera=None, provider=None,
                  frame_times=None, video=None, video_start=None, latency=None, latency_config=None,
                  image_config=None, progress=None) -> OfflineSummary:
    """Track every frame 1..num_frames with camera-motion compensation (module docstring).

    table       FrameTable of detections (image pixels; undistorted here when the camera has ``dist``)
    tracker     dmtrack.Tracker; writer: MotResultWriter (boxes are distorted back for output)
    cmc_name    'auto' | 'telemetry' | 'image' | 'none'
    provider    pose provider (``provider(t) -> CameraPose | None``), needed by telemetry/auto
    frame_times (N,) UNIX s of frames 1..N, or None (then from the video's PTS)
    video       path of the video (image CMC, auto fallback, latency from the images)
    latency     seconds | 'auto' (estimated online, OnlineLatency) | 'lookahead' (estimated over the whole
                recording first, resolve_latency) | None (camera.yaml's latency_s, else 'auto');
                ignored when no telemetry is used
    progress    optional callable(frame) per frame
    """
    from dmtrack.geometry.cmc import make_cmc_source

    from companion.pipeline import FramePipeline, PoseOnce

    started = time.perf_counter()
    summary = OfflineSummary(cmc_name=cmc_name)
    uses_telemetry = cmc_name in ("telemetry", "auto") and provider is not None
    estimate_online = uses_telemetry and (latency == "auto" or (latency is None and camera.latency_s is None))
    if uses_telemetry and not estimate_online:
        summary.latency = resolve_latency(
            latency, camera, provider, table=table, num_frames=num_frames, frame_times=frame_times, video=video,
            video_start=video_start, config=latency_config, image_config=image_config)
    poses = PoseOnce(provider) if uses_telemetry else None
    value_s = summary.latency.value_s if summary.latency else (0.0 if estimate_online else None)
    cmc = make_cmc_source(cmc_name, pose_provider=poses, camera=camera, latency_s=value_s, image_config=image_config)
    pipeline = FramePipeline(tracker, camera, cmc, poses=poses, latency_s=value_s or 0.0)
    online = OnlineLatency(provider, camera, pipeline, use_images=video is not None, config=latency_config,
                           image_config=image_config) if estimate_online else None
    src = None
    need_gray = video is not None and (cmc_name in ("image", "auto") or online is not None)
    if video is not None:
        src = _video_source(video, frame_times, video_start)
        summary.time_source = src.time_source
    else:
        summary.time_source = "frames.csv"
    pending = None          # the next decoded video frame not yet used
    dec_s = 0.0
    try:
        for frame, dets in table.by_frame(num_frames):
            t, gray = None, None
            if src is not None:
                t0 = time.perf_counter()
                while pending is None or pending.index < frame:
                    pending = src.read()
                    if pending is None:
                        break
                if pending is not None and pending.index == frame:
                    t = pending.time
                    if need_gray:
                        gray = pending.gray
                dec_s += time.perf_counter() - t0
            if frame_times is not None:
                t = float(frame_times[frame - 1])
            if t is None and src is not None and pending is None and frame_times is None:
                raise OfflineError(f"{video}: the video ended at frame {src.stats.frames} but the detections go on "
                                   f"to frame {num_frames}; give --frame-times FRAMES.csv")
            if online is not None:
                online.feed(frame, t, gray=gray, dets=dets)
            # a frame the video lacks (corrupt) has no time: no compensation, the tracks coast
            result = pipeline.step(frame, t, gray=gray, detections=dets)
            writer.write_frame(frame, [result.displayed(tr) for tr in result.tracks])
            summary.frames += 1
            if progress is not None:
                progress(frame)
    finally:
        if src is not None:
            src.close()
    cmc_s, trk_s = pipeline.seconds["cmc"] + pipeline.seconds["detect"], pipeline.seconds["track"]
    n = max(summary.frames, 1)
    summary.tracks = tracker.tracks_created
    summary.rows = writer.rows_written
    summary.cmc_counts = dict(cmc.counts)
    summary.cmc_reasons = dict(cmc.reasons)
    summary.cmc_ms_per_frame = 1000 * cmc_s / n
    summary.tracker_ms_per_frame = 1000 * trk_s / n
    summary.decode_ms_per_frame = 1000 * dec_s / n
    summary.wall_s = time.perf_counter() - started
    if online is not None:
        summary.latency = online.choice()
    if summary.latency is not None:
        log.info("capture latency used: %s", summary.latency.describe())
    return summary
