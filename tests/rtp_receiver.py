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

PyAV's read timeout restarts at every read, so it must outlast the sender's start-up (seconds on a
loaded machine); ``stop()`` therefore does not wait for it: the thread is a daemon, and
``pictures`` is complete once the sender has ended and the last picture is a moment old.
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

    open_timeout_s   how long FFmpeg waits for the first packets; read_timeout_s ends the decode
                     after the stream has been silent that long
    """

    def __init__(self, port: int, workdir: str | Path, open_timeout_s: float = 90.0, read_timeout_s: float = 90.0):
        self.port = port
        self.sdp = Path(workdir) / f"receiver_{port}.sdp"
        self.sdp.write_text(SDP.format(port=port))
        self.open_timeout_s = open_timeout_s
        self.read_timeout_s = read_timeout_s
        self.pictures: list[Picture] = []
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

        try:
            # low_delay + no reordering: pictures are handed over as decoded (a GCS's low-latency mode);
            # not fflags=nobuffer, which drops the packets read while probing the stream
            c = av.open(str(self.sdp), format="sdp", timeout=(self.open_timeout_s, self.read_timeout_s),
                        options={"protocol_whitelist": "file,udp,rtp", "flags": "low_delay",
                                 "reorder_queue_size": "0", "probesize": "32", "analyzeduration": "0",
                                 "timeout": str(int(self.read_timeout_s * 1e6))})  # rtsp.c: else 10 s
        except Exception as exc:  # noqa: BLE001
            self.error = exc
            return
        try:
            stream = c.streams.video[0]
            self.codec = stream.codec_context.name
            for frame in c.decode(stream):
                self.pictures.append(Picture(frame.pts, frame.width, frame.height, time.time()))
                if self._stop.is_set():
                    break
        except av.error.ExitError:      # read timeout: the sender has stopped
            pass
        except Exception as exc:  # noqa: BLE001
            self.error = exc
        finally:
            c.close()

    def stop(self, settle_s: float = 1.0, timeout: float = 10.0) -> list[Picture]:
        """Wait until no picture came for ``settle_s`` (at most ``timeout``), then return the pictures."""
        end = time.monotonic() + timeout
        while time.monotonic() < end and self._thread.is_alive():
            last = self.pictures[-1].t if self.pictures else 0.0
            if time.time() - last >= settle_s:
                break
            time.sleep(0.05)
        self._stop.set()
        return list(self.pictures)

    def indices(self, ticks: int) -> list[tuple[int, float]]:
        """[(source frame index, decode wall time)] of the pictures that carry a pts (module docstring)."""
        return [(int(round(p.pts / ticks)), p.t) for p in self.pictures if p.pts is not None]
