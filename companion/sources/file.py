"""`FileSource`: a video file decoded with PyAV, exact per-frame time stamps.

Frame times, in order of preference:
  1. ``frame_times``: a frames.csv path (or an array (N,) of UNIX seconds for frames 1..N);
  2. the frame's PTS anchored at ``video_start`` (UNIX seconds of the stream's first PTS);
  3. the PTS anchored at the container's ``creation_time`` metadata (whole seconds in mp4);
  otherwise the constructor raises SourceError saying that neither exists.

Frame numbers follow presentation order and are exact even when packets are lost: a frame's
index is the rank of its PTS among the packets demuxed so far (B-frames arrive before the frames
they follow, so every earlier PTS has been seen by then), so a corrupt frame leaves a gap instead
of shifting every later frame against frames.csv / det.txt. Streams without PTS fall back to
counting.
"""
from __future__ import annotations

import heapq
import logging
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from companion.sources.base import Frame, SourceError, VideoSource, register_source
from companion.sources.frames_csv import read_frames_csv

log = logging.getLogger(__name__)

__all__ = ["FileSource", "find_frames_csv", "parse_creation_time"]

_MAX_LOGGED = 5  # corrupt-frame warnings per source before they go quiet (the count goes on)


def find_frames_csv(video_path: str | Path) -> Path | None:
    """``frames.csv`` beside the video (recordings layout), or None."""
    p = Path(video_path).with_name("frames.csv")
    return p if p.is_file() else None


def parse_creation_time(value: str) -> float:
    """ISO 8601 ``creation_time`` metadata (e.g. ``2024-05-01T12:00:00.000000Z``) -> UNIX seconds.

    A time without a zone is taken as UTC (what ffmpeg writes)."""
    text = value.strip()
    if text.endswith("Z"):
        text = text[:-1] + "+00:00"
    dt = datetime.fromisoformat(text)
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=timezone.utc)
    return dt.timestamp()


class FileSource(VideoSource):
    """Frames of a video file (PyAV), see the module docstring.

    path         the video (mp4, mkv, ...)
    frame_times  frames.csv path, or (N,) UNIX seconds of frames 1..N, or None
    video_start  UNIX seconds of the first PTS (used when frame_times is None)
    threads      decoder threads (0 = FFmpeg's choice)

    A video with more frames than frame_times rows raises SourceError (at open when the header
    gives the count, else at the first frame without a row); fewer frames logs a warning at the end.
    Corrupt frames are skipped, logged and counted in ``stats.corrupt``; a truncated file ends
    cleanly with a warning (``stats.truncated``).
    """

    def __init__(self, path: str | Path, frame_times=None, video_start: float | None = None,
                 threads: int = 0) -> None:
        super().__init__()
        import av  # a hard dependency, imported here to keep `import companion.sources` light

        self._av = av
        self.path = Path(path)
        if not self.path.is_file():
            raise SourceError(f"{self.path}: video file not found")
        try:
            # metadata bytes that are not UTF-8 (a corrupt header) are replaced, not fatal
            self._container = av.open(str(self.path), metadata_errors="replace")
        except av.FFmpegError as exc:
            raise SourceError(f"{self.path}: cannot open video ({exc}); an mp4 cut short before its "
                              f"index (moov) was written cannot be read") from exc
        if not self._container.streams.video:
            self._container.close()
            raise SourceError(f"{self.path}: no video stream")
        self._stream = self._container.streams.video[0]
        if self._stream.codec_context is None:  # a stream of a codec this FFmpeg cannot decode
            self._container.close()
            raise SourceError(f"{self.path}: the video stream has no decoder (unknown or corrupt codec)")
        self._stream.thread_type = "AUTO"
        if threads:
            self._stream.codec_context.thread_count = int(threads)
        self._time_base = float(self._stream.time_base) if self._stream.time_base else None
        self.num_frames: int | None = int(self._stream.frames) or None  # from the header, if known
        rate = self._stream.average_rate or self._stream.guessed_rate
        self._fps = float(rate) if rate else 0.0
        self._size = (int(self._stream.codec_context.width), int(self._stream.codec_context.height))

        self._times: np.ndarray | None = None
        self._times_file = None
        self.video_start: float | None = None
        self.time_source: str
        if frame_times is not None:
            if isinstance(frame_times, (str, Path)):
                self._times_file = Path(frame_times)
                self._times = read_frames_csv(frame_times)
            else:
                self._times = np.asarray(frame_times, dtype=np.float64).reshape(-1)
            self.time_source = "frames.csv"
            if self.num_frames is not None and self.num_frames > len(self._times):
                self._container.close()
                raise SourceError(f"{self.path}: the video has {self.num_frames} frames but "
                                  f"{self._times_name()} has only {len(self._times)} rows")
        elif video_start is not None:
            self.video_start = float(video_start)
            self.time_source = "video_start"
        else:
            created = self._container.metadata.get("creation_time") or self._stream.metadata.get("creation_time")
            if not created:
                self._container.close()
                raise SourceError(f"{self.path}: no frame times: neither a frames.csv (frame_times=) nor a "
                                  f"video start time (video_start=) was given, and the file has no "
                                  f"creation_time metadata")
            try:
                self.video_start = parse_creation_time(created)
            except ValueError as exc:
                self._container.close()
                raise SourceError(f"{self.path}: creation_time metadata {created!r} is not ISO 8601 ({exc})") from exc
            self.time_source = "creation_time"
            log.info("%s: frame times from PTS + creation_time %s (whole-second resolution in mp4)",
                     self.path, created)
        if self._time_base is None and self._times is None:
            self._container.close()
            raise SourceError(f"{self.path}: the stream has no time base; give frame_times=")
        self._start_pts: int | None = self._stream.start_time
        self._frames = self._decode()
        self._closed = False
        self._last_index = 0

    def _times_name(self) -> str:
        return str(self._times_file) if self._times_file else "frame_times"

    # -- properties -------------------------------------------------------------------------------
    @property
    def width(self) -> int:
        return self._size[0]

    @property
    def height(self) -> int:
        return self._size[1]

    @property
    def fps(self) -> float:
        return self._fps

    # -- decoding ---------------------------------------------------------------------------------
    def _corrupt(self, what: str, exc: Exception) -> None:
        self.stats.corrupt += 1
        if self.stats.corrupt <= _MAX_LOGGED:
            log.warning("%s: skipped an undecodable frame after frame %d (%s: %s)%s", self.path,
                        self._last_index, what, exc,
                        "; further ones are only counted" if self.stats.corrupt == _MAX_LOGGED else "")

    def _decode(self):
        """Yield (index, pts, av.VideoFrame) in presentation order."""
        av = self._av
        pending: list[int] = []  # min-heap of demuxed packet PTS not yet passed
        rank = 0                 # packets with PTS below the current frame's
        counted = 0              # fallback index for streams without PTS
        demux = self._container.demux(self._stream)
        while True:
            try:
                packet = next(demux)
            except StopIteration:
                break
            except (av.FFmpegError, OSError) as exc:
                self.stats.truncated = True
                log.warning("%s: stream ended early after frame %d (%s); file truncated?", self.path,
                            self._last_index, exc)
                break
            if packet.pts is not None and packet.size:
                heapq.heappush(pending, packet.pts)
            try:
                frames = packet.decode()  # a flush packet (size 0) at the end drains the decoder
            except av.FFmpegError as exc:
                self._corrupt("packet", exc)
                continue
            for frame in frames:
                if frame.pts is None:
                    counted += 1
                    yield counted, None, frame
                    continue
                while pending and pending[0] < frame.pts:
                    heapq.heappop(pending)
                    rank += 1
                if pending and pending[0] == frame.pts:
                    heapq.heappop(pending)
                rank += 1
                yield rank, frame.pts, frame

    def _time_of(self, index: int, pts: int | None) -> float:
        if self._times is not None:
            if index > len(self._times):
                raise SourceError(f"{self.path}: the video has more frames than {self._times_name()} "
                                  f"has rows ({len(self._times)}); frame {index} has no time")
            return float(self._times[index - 1])
        if pts is None:
            raise SourceError(f"{self.path}: frame {index} has no PTS; give frame_times=")
        if self._start_pts is None:
            self._start_pts = pts
        return self.video_start + (pts - self._start_pts) * self._time_base

    def read(self) -> Frame | None:
        """The next decodable frame (corrupt ones skipped), or None at the end."""
        if self._closed:
            return None
        while True:
            try:
                index, pts, vframe = next(self._frames)
            except StopIteration:
                self._finish()
                return None
            try:
                image = vframe.to_ndarray(format="bgr24")
            except (self._av.FFmpegError, ValueError) as exc:
                self._corrupt("conversion", exc)
                continue
            break
        self._last_index = index
        t = self._time_of(index, pts)
        self._note_shape(image, str(self.path))
        self.stats.frames += 1
        return Frame(index=index, time=t, image=image)

    def _finish(self) -> None:
        if self._closed:
            return
        last = self._last_index
        if self.num_frames is not None and last < self.num_frames and not self.stats.truncated:
            self.stats.truncated = True
            log.warning("%s: ended after frame %d of the %d its header announces; file truncated?",
                        self.path, last, self.num_frames)
        if self._times is not None and last < len(self._times):
            log.warning("%s: the video ended after frame %d but %s has %d rows", self.path, last,
                        self._times_name(), len(self._times))
        self.close()

    def close(self) -> None:
        if not getattr(self, "_closed", True):
            self._closed = True
            self._frames.close()
            self._container.close()

    def __repr__(self) -> str:
        return f"FileSource({str(self.path)!r}, {self.width}x{self.height}, times from {self.time_source})"


register_source("file", FileSource)
