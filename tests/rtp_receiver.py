"""A ground-station side RTP/H.264 receiver for tests and benches: PyAV / FFmpeg opening an SDP of
its own (none of the project's code), logging every decoded picture with the wall time.

    rx = RtpReceiver(port).start()        # returns once FFmpeg's socket is bound on 127.0.0.1:port
    ... run the sender ...
    rx.stop(); rx.pictures                # [Picture(pts, width, height, t_decoded)]

FFmpeg's RTP demuxer (libavformat/rtpdec.c) gives pts in the 90 kHz RTP clock; fed by FFmpeg's RTP
muxer it is the sender's own pts (the muxer's random timestamp base is taken off through the RTCP
sender report: seen here as pts == frame_index × ticks exactly, except the very first picture,
which comes without pts). The sender puts frame_index × ticks there (companion/outputs/stream.py),
so ``index = pts / ticks``.

The receiver waits for the sender's first packets up to ``open_timeout_s`` (opening again each time
FFmpeg gives up after 10 s of silence); ``stop()`` does not wait for the decode to end (FFmpeg
notices the end of a UDP stream only by that timeout): the thread is a daemon, and ``pictures`` is
complete once the sender has ended and the last picture is a moment old.
"""
from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path

SDP = ("v=0\r\no=- 0 0 IN IP4 127.0.0.1\r\ns=receiver\r\nc=IN IP4 127.0.0.1\r\nt=0 0\r\n"
       "m=video {port} RTP/AVP 96\r\na=rtpmap:96 H264/90000\r\na=fmtp:96 packetization-mode=1\r\n")


@dataclass(frozen=True)
class Picture:
    pts: int | None        # 90 kHz, relative to the first RTP timestamp received
    width: int
    height: int
    t: float               # time.time() when decoded


def port_bound(port: int) -> bool:
    """True when something holds UDP 127.0.0.1:port (FFmpeg's udp.c sets no SO_REUSEADDR for unicast)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
        return False
    except OSError:
        return True
    finally:
        s.close()


class RtpReceiver:
    """Decodes the H.264 RTP stream arriving on 127.0.0.1:port in a thread (module docstring).

    open_timeout_s   how long to wait for the first packets; read_timeout_s is PyAV's limit on one read
                     (FFmpeg's own 10 s limit comes first)
    """

    def __init__(self, port: int, workdir: str | Path, open_timeout_s: float = 90.0, read_timeout_s: float = 90.0,
                 keep_last: bool = False):
        self.port = port
        self.sdp = Path(workdir) / f"receiver_{port}.sdp"
        self.sdp.write_text(SDP.format(port=port))
        self.open_timeout_s = open_timeout_s
        self.read_timeout_s = read_timeout_s
        self.pictures: list[Picture] = []
        self.keep_last = keep_last
        self.last_image = None     # (h, w, 3) BGR of the newest picture, with keep_last
        self.error: BaseException | None = None
        self.codec: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"rtp-rx-{port}", daemon=True)

    def start(self, timeout: float = 10.0) -> "RtpReceiver":
        self._thread.start()
        end = time.monotonic() + timeout
        while not port_bound(self.port):
            if time.monotonic() > end or not self._thread.is_alive():
                raise RuntimeError(f"the receiver did not bind UDP port {self.port}: {self.error}")
            time.sleep(0.02)
        return self

    def _run(self) -> None:
        import av

        # FFmpeg's RTP/SDP demuxer gives up after 10 s without a packet (libavformat/rtsp.c,
        # udp_read_packet: ETIMEDOUT after MAX_TIMEOUTS polls, READ_PACKET_TIMEOUT_S): until the first
        # picture the receiver opens again (the sender may take longer to start on a loaded machine)
        deadline = time.monotonic() + self.open_timeout_s
        while not self._stop.is_set():
            try:
                # low_delay + no reordering: pictures handed over as decoded (a GCS's low-latency mode);
                # not fflags=nobuffer, which drops the packets read while probing the stream
                c = av.open(str(self.sdp), format="sdp", timeout=(self.open_timeout_s, self.read_timeout_s),
                            options={"protocol_whitelist": "file,udp,rtp", "flags": "low_delay",
                                     "reorder_queue_size": "0", "probesize": "32", "analyzeduration": "0"})
            except Exception as exc:  # noqa: BLE001
                self.error = exc
                return
            try:
                stream = c.streams.video[0]
                self.codec = stream.codec_context.name
                for frame in c.decode(stream):
                    self.pictures.append(Picture(frame.pts, frame.width, frame.height, time.time()))
                    if self.keep_last:
                        self.last_image = frame.to_ndarray(format="bgr24")
                    if self._stop.is_set():
                        return
                return
            except (TimeoutError, av.error.ExitError) as exc:
                if self.pictures or time.monotonic() > deadline:
                    if not self.pictures:
                        self.error = exc
                    return                      # the sender has stopped (or never came)
            except Exception as exc:  # noqa: BLE001
                self.error = exc
                return
            finally:
                c.close()

    def stop(self, settle_s: float = 1.0, timeout: float = 10.0) -> list[Picture]:
        """Wait until no picture came for ``settle_s`` (at most ``timeout``), then return the pictures."""
        end = time.monotonic() + timeout
        while time.monotonic() < end and self._thread.is_alive():
            last = self.pictures[-1].t if self.pictures else 0.0
            if self.pictures and time.time() - last >= settle_s:
                break
            time.sleep(0.05)
        self._stop.set()
        return list(self.pictures)

    def indices(self, ticks: int) -> list[tuple[int, float]]:
        """[(source frame index, decode wall time)] of the pictures that carry a pts (module docstring)."""
        return [(int(round(p.pts / ticks)), p.t) for p in self.pictures if p.pts is not None]
