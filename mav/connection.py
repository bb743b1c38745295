"""MAVLink links as MAVProxy users write them, with replay of .tlog files and reconnection.

URL forms (``parse_url``) and what pymavlink is given:

==============================  ==============================  =========================================
user writes                     pymavlink device                meaning
==============================  ==============================  =========================================
``udp:14550``                   ``udpin:0.0.0.0:14550``         listen on a UDP port (MAVProxy's ``udp:``)
``udp:HOST:PORT``               ``udpin:HOST:PORT``             listen on HOST:PORT
``udpin:PORT`` / ``udpin:H:P``  ``udpin:0.0.0.0:PORT`` / as is  listen
``udpout:H:P`` / ``udpout:P``   ``udpout:H:P`` / 127.0.0.1      send to H:P (replies come back)
``udpbcast:H:P``                as is                           broadcast
``tcp:H:P`` / ``tcp:PORT``      ``tcp:H:P`` / 127.0.0.1         connect to a TCP server
``tcpin:H:P`` / ``tcpin:PORT``  ``tcpin:H:P`` / 0.0.0.0         accept one TCP client
``/dev/ttyACM0,57600``          ``/dev/ttyACM0`` baud 57600     serial (needs pyserial); ``COM3,115200``
``/dev/ttyUSB0``                baud ``LinkConfig.default_baud``
``flight.tlog`` / ``file:x``    tlog replay                     as fast as read, or paced (× speed)
==============================  ==============================  =========================================

pymavlink itself rejects ``udp:14550`` (it wants host:port) and would open ``/dev/ttyACM0,57600``
as a *file* called that; hence the translation.

Reconnection. A link whose transport fails (TCP reset/EOF, serial device gone, socket error on
send) is closed and reopened every ``LinkConfig.reconnect_interval_s`` from within ``recv`` — the
program keeps running and ``recv`` simply returns ``None`` until the link is back. A stream link
(TCP, serial) that stays silent longer than ``LinkConfig.silence_reopen_s`` is also reopened
(half-open TCP, re-plugged USB). UDP has no connection: silence only flips ``link_ok``.
"""
from __future__ import annotations

import logging
import re
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from mav._pymavlink import mavlink, mavutil

log = logging.getLogger(__name__)

__all__ = ["LinkURLError", "LinkSpec", "LinkConfig", "parse_url", "MavLink"]


class LinkURLError(ValueError):
    """A connection string that cannot be understood; the message names it and lists the forms."""


FORMS = (
    "udp:PORT, udp:HOST:PORT, udpin:[HOST:]PORT, udpout:HOST:PORT, udpbcast:HOST:PORT, "
    "tcp:HOST:PORT, tcpin:[HOST:]PORT, DEVICE[,BAUD] (e.g. /dev/ttyACM0,57600 or COM3,115200), "
    "PATH.tlog or file:PATH"
)


@dataclass(frozen=True)
class LinkSpec:
    """A parsed connection string.

    url     str           what the user wrote
    kind    str           'udpin' | 'udpout' | 'udpbcast' | 'tcp' | 'tcpin' | 'serial' | 'tlog'
    device  str           what pymavlink.mavlink_connection is given (file path for 'tlog')
    baud    int | None    serial baud rate
    """

    url: str
    kind: str
    device: str
    baud: int | None = None

    @property
    def is_replay(self) -> bool:
        return self.kind == "tlog"

    @property
    def is_stream(self) -> bool:
        """TCP and serial: a transport that can break and be reopened."""
        return self.kind in ("tcp", "tcpin", "serial")


@dataclass(frozen=True)
class LinkConfig:
    """Link behaviour.

    default_baud          int    serial baud when the URL has none (MAVProxy's default 57600)
    reconnect_interval_s  float  seconds between reopen attempts of a failed link
    silence_reopen_s      float  a TCP/serial link silent this long is reopened (0 = never)
    link_timeout_s        float  no message for this long -> ``link_ok`` False, logged once
    """

    default_baud: int = 57600
    reconnect_interval_s: float = 1.0
    silence_reopen_s: float = 5.0
    link_timeout_s: float = 3.0

    def __post_init__(self) -> None:
        if self.default_baud <= 0:
            raise ValueError(f"LinkConfig.default_baud must be > 0, got {self.default_baud}")
        for name in ("reconnect_interval_s", "silence_reopen_s", "link_timeout_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"LinkConfig.{name} must be >= 0, got {getattr(self, name)}")


def _port(url: str, text: str) -> int:
    if not text.isdigit() or not 0 < int(text) < 65536:
        raise LinkURLError(f"connection {url!r}: port {text!r} is not a number in 1..65535 (forms: {FORMS})")
    return int(text)


def _host_port(url: str, rest: str, default_host: str) -> str:
    parts = rest.split(":")
    if len(parts) == 1:
        return f"{default_host}:{_port(url, parts[0])}"
    if len(parts) == 2 and parts[0]:
        return f"{parts[0]}:{_port(url, parts[1])}"
    raise LinkURLError(f"connection {url!r}: expected [HOST:]PORT after the scheme (forms: {FORMS})")


_SERIAL = re.compile(r"^(?P<dev>(/dev/|COM\d|\\\\\.\\)[^,]*)(,(?P<baud>[^,]*))?$", re.IGNORECASE)


def parse_url(url: str, default_baud: int = 57600) -> LinkSpec:
    """MAVProxy-style connection string → :class:`LinkSpec` (see the module table).

    Raises :class:`LinkURLError` naming the string and listing the accepted forms.
    """
    if not isinstance(url, str) or not url.strip():
        raise LinkURLError(f"connection {url!r}: empty (forms: {FORMS})")
    u = url.strip()
    low = u.lower()
    if low.startswith("file:"):
        return LinkSpec(url, "tlog", u[5:])
    if low.endswith(".tlog"):
        return LinkSpec(url, "tlog", u)
    scheme, _, rest = u.partition(":")
    scheme = scheme.lower()
    if scheme in ("udp", "udpin"):
        return LinkSpec(url, "udpin", "udpin:" + _host_port(url, rest, "0.0.0.0"))
    if scheme == "udpout":
        return LinkSpec(url, "udpout", "udpout:" + _host_port(url, rest, "127.0.0.1"))
    if scheme == "udpbcast":
        return LinkSpec(url, "udpbcast", "udpbcast:" + _host_port(url, rest, "255.255.255.255"))
    if scheme == "tcp":
        return LinkSpec(url, "tcp", "tcp:" + _host_port(url, rest, "127.0.0.1"))
    if scheme == "tcpin":
        return LinkSpec(url, "tcpin", "tcpin:" + _host_port(url, rest, "0.0.0.0"))
    m = _SERIAL.match(u)
    if m:
        baud_text = m.group("baud")
        if baud_text is None or baud_text == "":
            baud = int(default_baud)
        elif baud_text.isdigit() and int(baud_text) > 0:
            baud = int(baud_text)
        else:
            raise LinkURLError(f"connection {url!r}: baud {baud_text!r} is not a positive integer (forms: {FORMS})")
        return LinkSpec(url, "serial", m.group("dev"), baud)
    raise LinkURLError(f"connection {url!r}: not understood (forms: {FORMS})")


class _LinkBroken(ConnectionError):
    """Raised from inside pymavlink's EOF/disconnect hooks so that we, not pymavlink, reconnect."""


class MavLink:
    """One MAVLink 2 link: live (UDP/TCP/serial) or a .tlog replay.

    Parameters
    ----------
    url : str
        MAVProxy-style connection string (module table).
    source_system, source_component : int
        Our own ids in what we send (default 255/191: a GCS-side onboard computer; the companion
        uses its configured ids, e.g. MAV_COMP_ID_CAMERA 100).
    replay_speed : float | None
        tlog only: ``None`` = as fast as it is read; ``s > 0`` = paced in real time × s using the
        records' timestamps (``msg._timestamp``).
    config : LinkConfig

    Attributes
    ----------
    spec : LinkSpec
    stats : Counter    'messages', 'bad_data', 'reconnects', 'open_failures', 'send_failures',
                       'lost' (transport failures), 'silences' (times ``link_ok`` went False)
    eof : bool         replay reached the end of the file

    ``mav`` is the current connection's MAVLink encoder (``link.mav.heartbeat_send(...)``); it is
    replaced when the link reopens, so fetch it each time rather than keeping it.
    """

    def __init__(
        self,
        url: str,
        source_system: int = 255,
        source_component: int = 191,
        *,
        replay_speed: float | None = None,
        config: LinkConfig = LinkConfig(),
    ) -> None:
        self.config = config
        self.spec = parse_url(url, config.default_baud)
        if not (0 < int(source_system) < 256 and 0 <= int(source_component) < 256):
            raise ValueError(f"source ids must be system 1..255, component 0..255; got {source_system}/{source_component}")
        self.source_system = int(source_system)
        self.source_component = int(source_component)
        if replay_speed is not None and not replay_speed > 0:
            raise ValueError(f"replay_speed must be > 0 or None, got {replay_speed!r}")
        if replay_speed is not None and not self.spec.is_replay:
            raise ValueError(f"replay_speed applies to .tlog replay only, not {url!r}")
        self.replay_speed = replay_speed
        self.stats: Counter = Counter()
        self.eof = False
        self._conn = None
        self._closed = False
        self._next_open = 0.0           # monotonic time of the next open attempt
        self._last_rx = None            # monotonic time of the last message
        self._opened_at = time.monotonic()
        self._link_ok = False
        self._pending = None            # paced replay: message read but not yet due
        self._pace0 = None              # (first record time, monotonic at first record)
        if self.spec.is_replay:
            path = Path(self.spec.device)
            if not path.is_file():
                raise FileNotFoundError(f"tlog {path}: no such file")
            self._filesize = path.stat().st_size
        self._open(first=True)

    # -- opening ----------------------------------------------------------------------------------
    def _open(self, first: bool = False) -> bool:
        spec = self.spec
        kw = dict(source_system=self.source_system, source_component=self.source_component, autoreconnect=False)
        try:
            if spec.kind == "serial":
                try:
                    import serial  # noqa: F401  (pymavlink's serial backend)
                except ImportError as exc:
                    raise RuntimeError(
                        f"connection {spec.url!r} is a serial port; serial links need pyserial (pip install pyserial)"
                    ) from exc
                conn = mavutil.mavlink_connection(spec.device, baud=spec.baud, **kw)
            elif spec.kind == "tcp":
                conn = mavutil.mavlink_connection(spec.device, retries=0, reconnect_delay=0, **kw)
            elif spec.kind == "tlog":
                # the streaming reader, not mavlink_connection: that one picks pymavlink's mmap
                # reader, whose up-front index of the file crashes on random bytes (AttributeError
                # in mavmmaplog.init_arrays), and by the path alone DFReader (.bin/.log) or
                # mavchildexec, which *executes* a file under a folder called bin/
                conn = mavutil.mavlogfile(spec.device, robust_parsing=True, source_system=self.source_system,
                                          source_component=self.source_component)
            else:
                conn = mavutil.mavlink_connection(spec.device, **kw)
        except RuntimeError:
            raise
        except (OSError, ValueError) as exc:
            if spec.is_replay:
                raise
            self.stats["open_failures"] += 1
            self._next_open = time.monotonic() + self.config.reconnect_interval_s
            level = logging.WARNING if first or self.stats["open_failures"] in (1, 10) or self.stats["open_failures"] % 60 == 0 else logging.DEBUG
            log.log(level, "link %s: cannot open (%s); retrying every %.1f s", spec.url, exc, self.config.reconnect_interval_s)
            return False
        if spec.kind in ("tcp", "tcpin"):
            # pymavlink prints and (without autoreconnect) spins on a closed socket; raise instead
            def _broken(*_a, **_k):
                raise _LinkBroken("TCP connection closed by peer")

            conn.handle_eof = _broken
            conn.handle_disconnect = _broken
        self._conn = conn
        self._opened_at = time.monotonic()
        if not first:
            self.stats["reconnects"] += 1
            log.info("link %s: reopened", spec.url)
        return True

    def _drop(self, why: str) -> None:
        if self._conn is not None:
            self.stats["lost"] += 1
            log.warning("link %s: lost (%s); reconnecting every %.1f s", self.spec.url, why, self.config.reconnect_interval_s)
            try:
                self._conn.close()
            except Exception:  # noqa: BLE001 - closing a broken transport may fail in many ways
                pass
        self._conn = None
        self._link_ok = False
        self._next_open = time.monotonic() + self.config.reconnect_interval_s

    # -- public interface -------------------------------------------------------------------------
    @property
    def mav(self):
        """The MAVLink encoder of the current connection (``None`` while the link is down)."""
        return None if self._conn is None else self._conn.mav

    @property
    def connected(self) -> bool:
        return self._conn is not None

    @property
    def link_ok(self) -> bool:
        """A message arrived within ``link_timeout_s``."""
        return self._link_ok and self._last_rx is not None and time.monotonic() - self._last_rx <= self.config.link_timeout_s

    def recv(self, timeout: float = 0.0):
        """Next MAVLink message, or ``None`` when none arrives within ``timeout`` seconds.

        BAD_DATA (corrupt bytes) is counted in ``stats['bad_data']`` and skipped, never returned.
        Replay: ``None`` at end of file (``eof`` becomes True) or, when paced, while the next
        record is not yet due.
        """
        if self._closed:
            raise RuntimeError(f"link {self.spec.url}: recv on a closed link")
        deadline = time.monotonic() + max(0.0, float(timeout))
        while True:
            msg = self._recv_once(deadline)
            if msg is not None:
                return msg
            now = time.monotonic()
            if now >= deadline or self.eof:
                self._check_silence(now)
                return None

    def _recv_once(self, deadline: float):
        now = time.monotonic()
        if self._conn is None:
            if self.spec.is_replay:
                return None
            if now >= self._next_open:
                self._open()
            if self._conn is None:
                time.sleep(max(0.0, min(deadline, self._next_open) - now) if deadline > now else 0.0)
                return None
        if self.spec.is_replay:
            return self._recv_replay(deadline)
        try:
            msg = self._conn.recv_msg()
        except (_LinkBroken, OSError) as exc:
            self._drop(str(exc))
            return None
        if msg is None:
            self._check_silence(now)
            rem = deadline - time.monotonic()
            if rem > 0 and self._conn is not None:
                try:
                    self._conn.select(min(rem, 0.05))
                except (OSError, ValueError) as exc:
                    self._drop(str(exc))
            return None
        return self._accept(msg)

    def _accept(self, msg):
        if msg.get_type() == "BAD_DATA":
            self.stats["bad_data"] += 1
            if self.stats["bad_data"] in (1, 10, 100) or self.stats["bad_data"] % 1000 == 0:
                log.warning("link %s: %d corrupt packet(s) skipped so far (latest: %s)", self.spec.url, self.stats["bad_data"], getattr(msg, "reason", "bad data"))
            return None
        self.stats["messages"] += 1
        self._last_rx = time.monotonic()
        if not self._link_ok:
            self._link_ok = True
            log.info("link %s: receiving", self.spec.url)
        return msg

    def _check_silence(self, now: float) -> None:
        if self.spec.is_replay or self._conn is None:
            return
        last = self._last_rx if self._last_rx is not None else self._opened_at
        if self._link_ok and now - last > self.config.link_timeout_s:
            self._link_ok = False
            self.stats["silences"] += 1
            log.warning("link %s: no message for %.1f s", self.spec.url, now - last)
        if self.spec.is_stream and self.config.silence_reopen_s > 0 and now - last > self.config.silence_reopen_s:
            self._drop(f"silent for {now - last:.1f} s")
            self._last_rx = None

    def _recv_replay(self, deadline: float):
        msg = self._pending
        self._pending = None
        while msg is None:
            msg = self._conn.recv_msg()
            if msg is None:
                if self._conn.f.tell() >= self._filesize:
                    if not self.eof:
                        left = self._conn.mav.buf_len()
                        if left:
                            log.warning("tlog %s: truncated: the last %d byte(s) are an incomplete record", self.spec.device, left)
                            self.stats["truncated_bytes"] = left
                        self.eof = True
                    return None
                continue
            if msg.get_type() == "BAD_DATA":
                self._accept(msg)
                msg = None
        if self.replay_speed is not None:
            ts = float(getattr(msg, "_timestamp", 0.0))
            now = time.monotonic()
            if self._pace0 is None:
                self._pace0 = (ts, now)
            due = self._pace0[1] + (ts - self._pace0[0]) / self.replay_speed
            if due > now:
                if due > deadline:
                    time.sleep(max(0.0, deadline - now))
                    self._pending = msg
                    return None
                time.sleep(due - now)
        return self._accept(msg)

    def send(self, msg) -> bool:
        """Send a MAVLink message object (``link.mav.heartbeat_encode(...)``); False if not sent.

        Replay links send nothing. A socket error drops the link, which then reconnects.
        """
        if self._closed:
            raise RuntimeError(f"link {self.spec.url}: send on a closed link")
        if self.spec.is_replay:
            log.debug("link %s: replay, %s not sent", self.spec.url, msg.get_type())
            return False
        if self._conn is None:
            self.stats["send_failures"] += 1
            return False
        try:
            self._conn.mav.send(msg)
        except (_LinkBroken, OSError) as exc:
            self.stats["send_failures"] += 1
            self._drop(str(exc))
            return False
        return True

    def close(self) -> None:
        """Close the transport; further recv/send raise."""
        self._closed = True
        if self._conn is not None:
            try:
                self._conn.close()
            except Exception:  # noqa: BLE001
                pass
        self._conn = None

    def __enter__(self) -> "MavLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"MavLink({self.spec.url!r}, kind={self.spec.kind}, connected={self.connected})"


#: the MAVLink 2 dialect module, for building messages without a link (tests, encoders)
DIALECT = mavlink
