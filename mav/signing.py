"""MAVLink 2 message signing on a link: key loading, pymavlink setup, and counting what is dropped.

pymavlink does the cryptography and the replay check (``MAVLink.check_signature``): a signed
packet is accepted when its SHA-256 signature matches the key *and* its 48-bit timestamp (10 µs
units since 2015-01-01) is newer than the last one seen on the same stream (link id, sysid,
compid) — a packet replayed byte for byte is rejected; a new stream is accepted when its
timestamp is at most one minute behind ours. A rejected packet surfaces as BAD_DATA
("Invalid signature"), which :class:`mav.connection.MavLink` counts in ``stats['bad_data']`` and
never returns, so the command handler never sees it: rejected packets are unanswered.

pymavlink calls ``allow_unsigned_callback(mav, msg_id)`` for every packet that is unsigned *or*
failed its signature check. :class:`Signing` installs one that accepts only the configured
message ids (``allow_unsigned_msg_ids``, e.g. RADIO_STATUS 109 from a SiK radio, as MAVProxy
does) and counts the rest: ``unsigned_dropped`` (no signature) and ``bad_signature_dropped``
(wrong key or old timestamp; told apart by pymavlink's ``badsig_count`` moving just before the
callback).

Stream lock-out fix. pymavlink 2.4.50's ``check_signature`` stores a packet's timestamp for its
stream *before* it verifies the signature, so a single forged packet with a far-future timestamp
would make every later genuine packet of that stream look "old" and lock the GCS out. ``ensure``
wraps the encoder's ``check_signature`` so that a failed check leaves the stream's timestamp as it
was (tested in ``tests/test_mav_signing.py``).

Keys: a file holding 32 raw bytes or 64 hex characters (surrounding whitespace allowed). The key
and its file contents are never logged or put in exception messages; errors name the path only.

Reconnection: signing state lives in the connection's ``MAVLink`` object, which ``MavLink``
replaces when it reopens a link. Call :meth:`Signing.ensure` with ``link.mav`` every tick (cheap,
idempotent) so that a reopened link is signed again before anything is sent on it.
"""
from __future__ import annotations

import logging
import math
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from mav._pymavlink import mavlink

log = logging.getLogger(__name__)

__all__ = ["SigningError", "SigningConfig", "Signing", "load_key", "signing_timestamp", "SIGNING_EPOCH_UNIX"]

#: MAVLink signing timestamps count 10 µs units since 2015-01-01 00:00:00 UTC
SIGNING_EPOCH_UNIX = 1420070400
KEY_LEN = 32


class SigningError(ValueError):
    """A key file that cannot be used (the message names the file, never its contents)."""


def load_key(path: str | Path) -> bytes:
    """Read a 32-byte signing key: 32 raw bytes, or 64 hex characters (whitespace stripped)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningError(f"signing key {p}: cannot read ({exc.strerror or type(exc).__name__})") from None
    if len(raw) == KEY_LEN:
        return raw
    text = raw.strip()
    if len(text) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningError(
        f"signing key {p}: expected {KEY_LEN} raw bytes or {2 * KEY_LEN} hex characters, got {len(raw)} bytes"
    )


def signing_timestamp(unix_s: float) -> int:
    """UNIX seconds → MAVLink signing timestamp (10 µs units since 2015-01-01)."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX) * 100_000))


@dataclass(frozen=True)
class SigningConfig:
    """MAVLink 2 signing settings.

    key_path               str|None   key file (32 raw bytes or 64 hex chars); None = signing off
    link_id                int        0..255, our link id in outgoing signatures
    initial_timestamp      int|None   10 µs units since 2015-01-01; None = from the UNIX clock at setup
    sign_outgoing          bool       sign what we send
    allow_unsigned_msg_ids tuple[int] message ids accepted unsigned (e.g. 109 RADIO_STATUS); default none
    """

    key_path: str | None = None
    link_id: int = 0
    initial_timestamp: int | None = None
    sign_outgoing: bool = True
    allow_unsigned_msg_ids: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if not (isinstance(self.link_id, int) and 0 <= self.link_id <= 255):
            raise ValueError(f"SigningConfig.link_id must be an integer 0..255, got {self.link_id!r}")
        if self.initial_timestamp is not None and not (
            isinstance(self.initial_timestamp, int) and 0 <= self.initial_timestamp < 2**48
        ):
            raise ValueError(f"SigningConfig.initial_timestamp must be a 48-bit non-negative integer, got {self.initial_timestamp!r}")
        for mid in self.allow_unsigned_msg_ids:
            if not (isinstance(mid, int) and 0 <= mid < 2**24):
                raise ValueError(f"SigningConfig.allow_unsigned_msg_ids: {mid!r} is not a MAVLink message id")

    @property
    def enabled(self) -> bool:
        return self.key_path is not None

    def __repr__(self) -> str:  # the path is fine to show; there is no key in the config
        return (
            f"SigningConfig(key_path={self.key_path!r}, link_id={self.link_id}, initial_timestamp={self.initial_timestamp}, "
            f"sign_outgoing={self.sign_outgoing}, allow_unsigned_msg_ids={self.allow_unsigned_msg_ids})"
        )


def _guard_stream_timestamps(mav) -> None:
    """Make a failed signature check leave ``signing.stream_timestamps`` untouched (module doc)."""
    orig = mav.check_signature
    if getattr(orig, "_dmtrack_guarded", False):
        return

    def check_signature(msgbuf, srcSystem, srcComponent):
        stamps = mav.signing.stream_timestamps
        key = (msgbuf[-13], srcSystem, srcComponent)         # (link id, sysid, compid), as pymavlink keys it
        had, old = key in stamps, stamps.get(key)
        ok = orig(msgbuf, srcSystem, srcComponent)
        if not ok:
            if had:
                stamps[key] = old
            else:
                stamps.pop(key, None)
        return ok

    check_signature._dmtrack_guarded = True
    mav.check_signature = check_signature


class Signing:
    """Applies signing to MAVLink encoders (``link.mav`` or a ``mavfile``) and counts drops.

    ``Signing(config)`` reads the key file; ``Signing(config, key=b"...")`` takes the key directly.
    ``counters``: ``unsigned_dropped``, ``bad_signature_dropped``, ``unsigned_allowed``, ``applied``.
    """

    def __init__(self, config: SigningConfig, key: bytes | None = None, clock=time.time) -> None:
        self.config = config
        if key is None:
            if config.key_path is None:
                raise SigningError("signing: no key_path configured and no key given")
            key = load_key(config.key_path)
        if len(key) != KEY_LEN:
            raise SigningError(f"signing: the key must be {KEY_LEN} bytes, got {len(key)}")
        self._key = bytes(key)
        self._clock = clock
        self._allowed = frozenset(config.allow_unsigned_msg_ids)
        self.counters: Counter = Counter()
        self._applied: set[int] = set()           # id() of MAVLink objects set up (kept alive below)
        self._objects: list = []
        self._badsig_seen: dict[int, int] = {}

    def __repr__(self) -> str:
        return f"Signing(key=<{KEY_LEN} bytes hidden>, link_id={self.config.link_id})"

    def _initial_timestamp(self) -> int:
        if self.config.initial_timestamp is not None:
            return self.config.initial_timestamp
        t = self._clock()
        return signing_timestamp(t if math.isfinite(t) else SIGNING_EPOCH_UNIX)

    def _callback(self, mav, msg_id: int) -> bool:
        bad = mav.signing.badsig_count
        wrong = bad != self._badsig_seen.get(id(mav), 0)
        self._badsig_seen[id(mav)] = bad
        if msg_id in self._allowed and not wrong:
            self.counters["unsigned_allowed"] += 1
            return True
        key = "bad_signature_dropped" if wrong else "unsigned_dropped"
        self.counters[key] += 1
        n = self.counters[key]
        if n in (1, 10, 100) or n % 1000 == 0:
            log.warning("signing: dropped %d %s packet(s) so far (latest msg id %d from this link)",
                        n, "wrongly signed or replayed" if wrong else "unsigned", msg_id)
        return False

    def ensure(self, target) -> bool:
        """Set up signing on ``target`` (``mavlink.MAVLink`` or a pymavlink ``mavfile``) unless done.

        Returns True when it was (re)applied now. ``None`` (link down) is ignored.
        """
        if target is None:
            return False
        mav = getattr(target, "mav", target)
        # duck-typed: a MAVLink encoder of whichever dialect module pymavlink loaded for the link
        if not (hasattr(mav, "signing") and hasattr(mav, "send")):
            raise TypeError(f"Signing.ensure: expected a MAVLink encoder or mavfile, got {type(mav).__name__}")
        if id(mav) in self._applied and mav.signing.secret_key == self._key:
            return False
        s = mav.signing
        ts = max(int(s.timestamp), self._initial_timestamp())   # never step our own timestamp back
        if hasattr(target, "setup_signing"):                    # a mavfile: pymavlink's own setup
            target.setup_signing(self._key, sign_outgoing=self.config.sign_outgoing,
                                 allow_unsigned_callback=self._callback, initial_timestamp=ts,
                                 link_id=self.config.link_id)
        else:                                                   # link.mav: the same fields, as setup_signing sets them
            s.secret_key = self._key
            s.sign_outgoing = self.config.sign_outgoing
            s.allow_unsigned_callback = self._callback
            s.link_id = self.config.link_id
            s.timestamp = ts
        _guard_stream_timestamps(mav)
        self._applied.add(id(mav))
        self._objects.append(mav)
        del self._objects[:-8]                   # keep the last few alive so that id() stays unique
        self._applied = {id(o) for o in self._objects}
        self._badsig_seen[id(mav)] = s.badsig_count
        self.counters["applied"] += 1
        log.info("signing: enabled on a link (link id %d, outgoing %s)", s.link_id, "signed" if s.sign_outgoing else "unsigned")
        return True

    def stats(self) -> dict[str, int]:
        return {k: int(self.counters[k]) for k in ("unsigned_dropped", "bad_signature_dropped", "unsigned_allowed", "applied")}
