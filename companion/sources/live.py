"""`LiveReader`: a capture thread in front of a source, newest frame wins.

The thread calls ``source.read()`` as fast as the source delivers and puts each frame in a
one-slot buffer; a frame still in the slot when the next one arrives is overwritten and counted
in ``stats.dropped`` (and ``source.stats.dropped``). The consumer takes the newest frame with
``get(timeout)``. So a slow consumer never falls behind a live camera, it skips frames instead.

``paced=True`` is for files in live mode: the thread releases frame k at
``t0 + (time_k - time_1)`` on the monotonic clock, i.e. at the rate the file's stamps say, as a
camera would. Cameras pace themselves (paced=False).

``stamp`` (e.g. ``time.time``) re-stamps every frame when it is released: a file played like a
camera gets the wall-clock time at which it was "captured", like a camera frame read on arrival
(the file's own times then only pace it). ``reopen`` (a callable returning a fresh source) plays
the file again at its end (``--loop``): frame numbers go on counting and pacing continues one
frame interval after the last frame.
"""
from __future__ import annotations

import logging
import threading
import time
from typing import Callable

from companion.sources.base import Frame, SourceStats, VideoSource

log = logging.getLogger(__name__)

__all__ = ["LiveReader"]


class LiveReader:
    """Capture thread + 1-slot buffer over a VideoSource (see the module docstring).

    source     the VideoSource (closed by close())
    paced      release frames at the pace of their time stamps (files in live mode)
    speed      pacing speed factor (2.0 = twice real time); only with paced
    monotonic, sleep   injectable clocks for tests

    stamp      re-stamp frames on release with this clock (files played live), or None
    reopen     a fresh source at the end of the current one (loop), or None

    stats      SourceStats of the reader: frames (taken by get), dropped (overwritten)
    ended      True once the source has ended and the last frame was taken
    error      the exception that stopped the capture thread, if any (re-raised by get())
    """

    def __init__(self, source: VideoSource, paced: bool = False, speed: float = 1.0,
                 monotonic: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, start: bool = True,
                 stamp: Callable[[], float] | None = None,
                 reopen: Callable[[], VideoSource] | None = None) -> None:
        if speed <= 0:
            raise ValueError(f"LiveReader: speed must be > 0, got {speed}")
        self.source = source
        self.paced = paced
        self.speed = float(speed)
        self._monotonic = monotonic
        self._sleep = sleep
        self._stamp = stamp
        self._reopen = reopen
        self.stats = SourceStats()
        self.error: BaseException | None = None
        self._slot: Frame | None = None
        self._source_done = False
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._run, name=f"LiveReader({source!r})", daemon=True)
        if start:
            self.start()

    def start(self) -> None:
        self._thread.start()

    @property
    def started(self) -> bool:
        """The capture thread has been started (``start=False`` defers it to ``start()``)."""
        return self._thread.ident is not None

    # -- capture thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        t0_wall = t0_frame = None
        index_offset, last_index, last_due, interval = 0, 0, None, 0.0
        try:
            while not self._stop.is_set():
                frame = self.source.read()
                if frame is None and self._reopen is not None and last_index > 0:
                    self.source.close()
                    self.source = self._reopen()
                    index_offset = last_index
                    frame = self.source.read()
                    if frame is not None and last_due is not None:   # one frame interval after the last
                        t0_wall, t0_frame = last_due + interval / self.speed, frame.time
                if frame is None:
                    break
                if index_offset:
                    frame = Frame(frame.index + index_offset, frame.time, frame.image)
                last_index = frame.index
                if self.paced:
                    if t0_wall is None:
                        t0_wall, t0_frame = self._monotonic(), frame.time
                    due = t0_wall + (frame.time - t0_frame) / self.speed
                    if last_due is not None and due > last_due:
                        interval = (due - last_due) * self.speed
                    last_due = due
                    while not self._stop.is_set():
                        wait = due - self._monotonic()
                        if wait <= 0:
                            break
                        self._sleep(min(wait, 0.05))
                if self._stamp is not None:
                    frame = Frame(frame.index, float(self._stamp()), frame.image)
                with self._cond:
                    if self._slot is not None:
                        self.stats.dropped += 1
                        self.source.stats.dropped += 1
                    self._slot = frame
                    self._cond.notify_all()
        except BaseException as exc:  # reported to the consumer by get()
            log.exception("LiveReader: the capture thread stopped on an error")
            self.error = exc
        finally:
            with self._cond:
                self._source_done = True
                self._cond.notify_all()

    # -- consumer ---------------------------------------------------------------------------------
    def get(self, timeout: float | None = None) -> Frame | None:
        """The newest frame not yet taken; waits up to ``timeout`` s (None = until one comes).

        Returns None on timeout or when the source has ended (then ``ended`` is True)."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._slot is not None or self._source_done, timeout):
                return None
            frame, self._slot = self._slot, None
            if frame is None:
                if self.error is not None:
                    raise RuntimeError("LiveReader: the capture thread failed") from self.error
                return None
            self.stats.frames += 1
            return frame

    @property
    def ended(self) -> bool:
        with self._cond:
            return self._source_done and self._slot is None

    @property
    def dropped(self) -> int:
        return self.stats.dropped

    def close(self) -> None:
        """Stop the thread (waits for the current read to return) and close the source."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=5.0)
        self.source.close()

    def __enter__(self) -> "LiveReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
