"""Live H.264 video to the ground station: the frames the tracker saw, as RTP over UDP (``--stream``).

    stream = VideoStream(StreamConfig.parse("udp:192.168.1.10:5600"), image_size=(1280, 720), fps=30)
    stream.submit(frame.index, frame.image, tracks, lost, selected_id, text)   # never blocks
    stream.close()

Encoding (PyAV / FFmpeg, libx264): ``preset`` (ultrafast), ``tune=zerolatency`` (no lookahead, no
frame delay), ``bf=0`` (no B-frames: every picture can be shown as soon as it is decoded), a GOP of
``gop`` frames (a receiver that joins or loses packets shows a picture within that many frames),
``bitrate`` with a VBV buffer of one frame's worth of bits at the nominal rate, and SPS/PPS repeated
before every key frame (``repeat-headers``) since the SDP carries no ``sprop-parameter-sets``.
FFmpeg's ``rtp`` muxer packetises it (RFC 6184 packetization-mode 1: FU-A for NAL units larger than
``packet_size``), payload type 96, 90 kHz clock.

Frame index in the RTP timestamp: a picture's pts is ``frame_index × ticks`` in 1/90000 s with
``ticks = round(90000 / fps)``, so that the RTP timestamp (the muxer's random base + pts) carries
the source frame number, and a receiver recovers it from the timestamp difference to any known frame
(bench/bench_stream.py matches the two ends' wall times this way). Frames not streamed (dropped)
leave gaps: the RTP clock is the source's clock, not a count of the pictures sent.

Streaming never slows live tracking: :meth:`submit` puts (image, tracks) on a queue of
``queue_size`` and returns; the worker thread draws the overlay, resizes, encodes and sends. A full
queue drops that stream frame (``stats.dropped``, summary.json ``stream.dropped``); the tracking
and the other outputs see every frame. In a replay (``block=True``: every frame is processed,
on the recording's clock) a full queue waits instead, as the annotated video does, so that the
stream of a replay has every frame. A broken encoder or socket is logged once, counted, and the stream
stops while the companion goes on.

The SDP file (:func:`sdp_text`) is for players: ``ffplay -protocol_whitelist file,udp,rtp
stream.sdp``, VLC, or PyAV/FFmpeg ``av.open("stream.sdp", format="sdp")``. QGroundControl needs no SDP:
it listens on the port VIDEO_STREAM_INFORMATION gives (``mav.camera_protocol.VideoStreamInfo``).
"""
from __future__ import annotations

import csv
import ipaddress
import logging
import os
import queue
import threading
import time
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from companion.outputs.annotate import Overlay

log = logging.getLogger(__name__)

__all__ = ["StreamConfig", "StreamStats", "VideoStream", "sdp_text", "stream_size", "RTP_CLOCK_HZ", "PAYLOAD_TYPE"]

#: H.264 RTP clock rate (RFC 6184) and the dynamic payload type the SDP announces
RTP_CLOCK_HZ = 90000
PAYLOAD_TYPE = 96


@dataclass(frozen=True)
class StreamConfig:
    """What ``--stream`` sends and how (every field a dmtrack-companion flag, ``--stream-*``).

    host, port    where the ground station listens (``udp:HOST:PORT``; QGroundControl's default
                  port is 5600)
    overlay       draw the tracks (boxes, ids, trails, selection, status line) or send the raw frames
    width         largest stream width in pixels: wider cameras are scaled down to it (height follows
                  the aspect ratio; both rounded down to even, as H.264 4:2:0 needs); 0 = the camera's
                  width. 640 encodes a 1280x720 camera with a quarter of the CPU and bandwidth;
                  QGroundControl scales the picture to its view, and its click-to-track coordinates
                  are normalised (0..1), so any size selects the same target
    bitrate       target bits/s (x264 ABR with a one-frame VBV buffer: low delay, bounded bursts)
    gop           frames between key frames (and repeated SPS/PPS)
    preset        x264 speed preset (ultrafast: least CPU)
    queue_size    frames waiting for the encoder before new ones are dropped (1-2: low latency)
    packet_size   largest RTP packet in bytes (below a 1500-byte Ethernet / Wi-Fi MTU)
    nice          niceness added to the encoder thread (and the x264 threads it starts; Linux, where
                  a thread's priority is its own): on a busy companion computer the tracker keeps
                  the CPU and the stream drops frames instead (0 = same priority)
    """

    host: str
    port: int
    overlay: bool = True
    width: int = 640
    bitrate: int = 2_000_000
    gop: int = 15
    preset: str = "ultrafast"
    queue_size: int = 2
    packet_size: int = 1200
    nice: int = 10

    def __post_init__(self) -> None:
        try:
            ipaddress.ip_address(self.host)
        except ValueError:
            if not self.host or any(c.isspace() or c in "/?#:" for c in self.host):
                raise ValueError(f"stream host {self.host!r} is not an IP address or a host name") from None
        if not (isinstance(self.port, int) and 1 <= self.port <= 65534):   # port + 1 carries RTCP
            raise ValueError(f"stream port must be 1..65534, got {self.port!r}")
        if not (isinstance(self.width, int) and (self.width == 0 or 16 <= self.width <= 8192)):
            raise ValueError(f"stream width must be 0 (the camera's) or 16..8192 pixels, got {self.width!r}")
        if not (isinstance(self.bitrate, int) and 50_000 <= self.bitrate <= 100_000_000):
            raise ValueError(f"stream bitrate must be 50000..100000000 bits/s, got {self.bitrate!r}")
        if not (isinstance(self.gop, int) and 1 <= self.gop <= 600):
            raise ValueError(f"stream gop must be 1..600 frames, got {self.gop!r}")
        if not (isinstance(self.queue_size, int) and 1 <= self.queue_size <= 64):
            raise ValueError(f"stream queue_size must be 1..64, got {self.queue_size!r}")
        if not (isinstance(self.nice, int) and 0 <= self.nice <= 19):
            raise ValueError(f"stream nice must be 0..19, got {self.nice!r}")
        if not (isinstance(self.packet_size, int) and 200 <= self.packet_size <= 65000):
            raise ValueError(f"stream packet_size must be 200..65000 bytes, got {self.packet_size!r}")

    @classmethod
    def parse(cls, target: str, **options) -> "StreamConfig":
        """``"udp:HOST:PORT"`` (+ the other fields) -> StreamConfig; ValueError naming the text otherwise."""
        scheme, _, rest = str(target).partition(":")
        host, _, port = rest.rpartition(":")
        if scheme.lower() != "udp" or not host or not port.isdigit():
            raise ValueError(f"--stream {target!r}: expected udp:HOST:PORT (e.g. udp:192.168.1.10:5600)")
        return cls(host=host, port=int(port), **options)


def stream_size(image_size: tuple[int, int], width: int = 0) -> tuple[int, int]:
    """(w, h) of the stream for an image (w, h): ``width`` (0 = the image's) and the aspect ratio, even."""
    w, h = image_size
    if width and width < w:
        h = int(round(h * width / w))
        w = width
    return w - w % 2, h - h % 2


def sdp_text(host: str, port: int, name: str = "dmtrack-companion") -> str:
    """The SDP (RFC 4566) a player opens: one H.264 RTP stream, payload type 96, 90 kHz, on ``port``."""
    ip = ipaddress.ip_address(host) if _is_ip(host) else None
    family = "IP6" if ip is not None and ip.version == 6 else "IP4"
    return (f"v=0\r\no=- 0 0 IN {family} {host}\r\ns={name}\r\nc=IN {family} {host}\r\nt=0 0\r\n"
            f"m=video {port} RTP/AVP {PAYLOAD_TYPE}\r\na=rtpmap:{PAYLOAD_TYPE} H264/{RTP_CLOCK_HZ}\r\n"
            f"a=fmtp:{PAYLOAD_TYPE} packetization-mode=1\r\n")


def _is_ip(text: str) -> bool:
    try:
        ipaddress.ip_address(text)
        return True
    except ValueError:
        return False


@dataclass
class StreamStats:
    """summary.json ``stream``: submitted = frames offered, sent = encoded and handed to the socket,
    dropped = not streamed because the encoder queue was full, errors = encoder/socket failures."""

    submitted: int = 0
    sent: int = 0
    dropped: int = 0
    errors: int = 0
    bytes: int = 0


class VideoStream:
    """RTP/H.264 sender with its own encoder thread (module docstring).

    config      StreamConfig
    image_size  (w, h) of the camera frames; the stream is ``stream_size(image_size, config.width)``
    fps         the source's nominal rate (the RTP ticks per frame; VIDEO_STREAM_INFORMATION framerate)
    sdp_path    where to write the SDP (None: none)
    log_path    a CSV ``frame,rtp_pts,t_frame,t_sent`` (UNIX s: the frame's arrival, its packets
                sent) for latency measurements (None: none)
    block       a full queue makes submit wait (replay) instead of dropping the frame (live)
    """

    def __init__(self, config: StreamConfig, image_size: tuple[int, int], fps: float,
                 sdp_path: str | Path | None = None, log_path: str | Path | None = None, block: bool = False) -> None:
        import av

        self.config = c = config
        self.size = stream_size(image_size, c.width)
        self.fps = float(fps) if fps and fps > 0 else 30.0
        self.ticks = int(round(RTP_CLOCK_HZ / self.fps))                 # 90 kHz ticks per source frame
        self.stats = StreamStats()
        self.url = f"rtp://{'[' + c.host + ']' if ':' in c.host else c.host}:{c.port}?pkt_size={c.packet_size}"
        try:
            self._container = av.open(self.url, mode="w", format="rtp")
            # codec time base = one frame's ticks / 90 kHz: pts = index × ticks stays exact through it
            st = self._container.add_stream("libx264", rate=Fraction(RTP_CLOCK_HZ, self.ticks))
        except Exception as exc:  # noqa: BLE001 - FFmpeg errors (no libx264, bad address) -> one clear error
            raise OSError(f"--stream udp:{c.host}:{c.port}: cannot open the RTP/H.264 output: {exc}") from None
        st.width, st.height = self.size
        st.pix_fmt = "yuv420p"
        st.time_base = Fraction(1, RTP_CLOCK_HZ)
        st.bit_rate = c.bitrate
        vbv_kbit = max(1, int(c.bitrate / self.fps / 1000))            # one frame of bits: low delay
        st.options = {"preset": c.preset, "tune": "zerolatency", "bf": "0", "g": str(c.gop),
                      "keyint_min": str(c.gop), "sc_threshold": "0",
                      "x264-params": f"repeat-headers=1:vbv-maxrate={c.bitrate // 1000}:vbv-bufsize={vbv_kbit}"}
        self._stream = st
        self._overlay = Overlay() if c.overlay else None
        self.sdp_path = Path(sdp_path) if sdp_path else None
        if self.sdp_path is not None:
            self.sdp_path.parent.mkdir(parents=True, exist_ok=True)
            self.sdp_path.write_text(sdp_text(c.host, c.port))
        self._log = None
        if log_path:
            self._log_file = open(log_path, "w", newline="")
            self._log = csv.writer(self._log_file)
            self._log.writerow(["frame", "rtp_pts", "t_frame", "t_sent"])
        self._queue: queue.Queue = queue.Queue(maxsize=c.queue_size)
        self.block = bool(block)
        self._failed = False
        self._closed = False
        self._worker = threading.Thread(target=self._encode_loop, name="video-stream", daemon=True)
        self._worker.start()
        log.info("streaming %dx%d H.264 RTP to udp:%s:%d (payload %d, %d kbit/s, GOP %d)%s", *self.size, c.host,
                 c.port, PAYLOAD_TYPE, c.bitrate // 1000, c.gop, f"; SDP {self.sdp_path}" if self.sdp_path else "")

    @property
    def running(self) -> bool:
        return not self._failed

    def submit(self, frame_index: int, image: np.ndarray, tracks=(), lost=(), selected_id: int | None = None,
               status_text: str = "", t_frame: float | None = None) -> bool:
        """Offer one frame (never blocks unless ``block``): False when it was dropped (queue full, or the
        stream failed).

        ``t_frame`` is the frame's arrival (UNIX s) for the latency log; default now.
        """
        self.stats.submitted += 1
        if self._failed:
            self.stats.dropped += 1
            return False
        try:
            self._queue.put((int(frame_index), image, list(tracks), list(lost), selected_id, status_text,
                             time.time() if t_frame is None else float(t_frame)), block=self.block)
            return True
        except queue.Full:
            self.stats.dropped += 1
            n = self.stats.dropped
            if n in (1, 10, 100) or n % 1000 == 0:
                log.warning("stream: %d frame(s) dropped so far (the encoder is behind; lower --stream-width or "
                            "--stream-bitrate)", n)
            return False

    def _encode_loop(self) -> None:
        import av

        if self.config.nice and hasattr(os, "setpriority") and hasattr(threading, "get_native_id"):
            try:  # this thread only (Linux); x264's threads, started from it at the first encode, inherit it
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(),
                               os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) + self.config.nice)
            except OSError as exc:
                log.debug("stream: could not lower the encoder thread's priority: %s", exc)
        while True:
            item = self._queue.get()
            if item is None:
                return
            index, image, tracks, lost, selected, text, t_frame = item
            if self._failed:
                continue
            try:
                if self._overlay is not None:
                    canvas = self._overlay.draw(image, tracks, lost, selected, text, self.size)
                else:
                    canvas = _resized(image, self.size)
                # BGR -> I420 with OpenCV: 1.5 ms per 640x360 frame here, against 6-11 ms for PyAV's reformat
                frame = av.VideoFrame.from_ndarray(cv2.cvtColor(canvas, cv2.COLOR_BGR2YUV_I420), format="yuv420p")
                frame.pts = index * self.ticks                           # the frame index in the RTP timestamp
                frame.time_base = self._stream.time_base
                for packet in self._stream.encode(frame):
                    self.stats.bytes += packet.size
                    self._container.mux(packet)
                self.stats.sent += 1
                if self._log is not None:
                    self._log.writerow([index, index * self.ticks, f"{t_frame:.6f}", f"{time.time():.6f}"])
            except Exception as exc:  # noqa: BLE001 - a broken encoder or socket must not stop the companion
                self.stats.errors += 1
                self._failed = True
                log.error("stream udp:%s:%d stopped: %s: %s", self.config.host, self.config.port, type(exc).__name__, exc)

    def summary(self) -> dict:
        c = self.config
        return {"target": f"udp:{c.host}:{c.port}", "size": list(self.size), "fps": self.fps, "bitrate": c.bitrate,
                "overlay": c.overlay, "submitted": self.stats.submitted, "sent": self.stats.sent,
                "dropped": self.stats.dropped, "errors": self.stats.errors, "bytes": self.stats.bytes,
                "sdp": str(self.sdp_path) if self.sdp_path else None}

    def close(self) -> None:
        """Encode what is queued, flush the encoder, close the socket (once; later calls do nothing)."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(None)
        self._worker.join(timeout=10)
        try:
            if not self._failed:
                for packet in self._stream.encode():
                    self._container.mux(packet)
            self._container.close()
        except Exception as exc:  # noqa: BLE001
            log.warning("stream: closing failed: %s", exc)
        if self._log is not None:
            self._log_file.close()


def _resized(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    img = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image
    if (img.shape[1], img.shape[0]) != tuple(size):
        img = cv2.resize(img, tuple(size), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img)
