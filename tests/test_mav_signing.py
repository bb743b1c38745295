"""mav.signing: key files, and MAVLink 2 signing on a real UDP link — unsigned, wrong key and
replayed commands are dropped, counted and unanswered; a correctly signed one is accepted."""
from __future__ import annotations

import logging
import socket
import time

import pytest

from mav._pymavlink import mavlink
from mav.commands import CommandConfig, CommandHandler
from mav.connection import MavLink
from mav.signing import Signing, SigningConfig, SigningError, load_key, signing_timestamp
from net_helpers import free_port  # noqa: E402

KEY = bytes(range(1, 33))
WRONG = bytes(range(100, 132))
STOP = mavlink.MAV_CMD_CAMERA_STOP_TRACKING


# ---- keys ------------------------------------------------------------------------------------------
def test_load_key_raw_and_hex(tmp_path):
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    hexf = tmp_path / "hex.key"
    hexf.write_text(KEY.hex().upper() + "\n")
    assert load_key(raw) == KEY and load_key(hexf) == KEY


@pytest.mark.parametrize("content", [b"short", KEY + b"x", b"zz" * 32, b""])
def test_bad_key_files_name_the_path_never_the_content(tmp_path, content):
    p = tmp_path / "bad.key"
    p.write_bytes(content)
    with pytest.raises(SigningError) as err:
        load_key(p)
    assert str(p) in str(err.value) and (not content or content.hex() not in str(err.value))
    with pytest.raises(SigningError, match="cannot read"):
        load_key(tmp_path / "missing.key")


def test_key_never_in_repr_or_logs(tmp_path, caplog):
    p = tmp_path / "k.key"
    p.write_text(KEY.hex())
    caplog.set_level(logging.DEBUG)
    s = Signing(SigningConfig(key_path=str(p), link_id=3))
    s.ensure(mavlink.MAVLink(None, 1, 100))
    text = repr(s) + repr(s.config) + caplog.text
    assert KEY.hex() not in text.lower() and repr(KEY) not in text


def test_config_validation():
    with pytest.raises(ValueError, match="link_id"):
        SigningConfig(key_path="x", link_id=256)
    with pytest.raises(ValueError, match="initial_timestamp"):
        SigningConfig(key_path="x", initial_timestamp=-1)


def test_ensure_is_idempotent_and_reapplies_on_a_new_encoder():
    s = Signing(SigningConfig(link_id=7, initial_timestamp=1000), key=KEY)
    a = mavlink.MAVLink(None, 1, 100)
    assert s.ensure(a) is True and s.ensure(a) is False
    assert (a.signing.secret_key, a.signing.link_id, a.signing.sign_outgoing) == (KEY, 7, True)
    assert a.signing.timestamp == 1000
    b = mavlink.MAVLink(None, 1, 100)                       # what a reopened link looks like
    assert s.ensure(b) is True and s.stats()["applied"] == 2
    assert s.ensure(None) is False


def test_signing_timestamp_units():
    assert signing_timestamp(1420070400.0) == 0
    assert signing_timestamp(1420070401.5) == 150_000       # 10 µs units


def test_require_signed_drops_unsigned_commands_in_the_handler():
    gcs = mavlink.MAVLink(None, 255, 190)
    msg = mavlink.MAVLink(None).decode(bytearray(gcs.command_long_encode(1, 100, STOP, 0, 0, 0, 0, 0, 0, 0, 0).pack(gcs)))
    h = CommandHandler(CommandConfig(require_signed=True))
    assert h.handle(msg, 0.0) == [] and h.summary()["unsigned_dropped"] == 1


# ---- over a real link ------------------------------------------------------------------------------


def encoder(key: bytes | None, timestamp: int, link_id: int = 1):
    enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    if key is not None:
        enc.signing.secret_key = key
        enc.signing.sign_outgoing = True
        enc.signing.link_id = link_id
        enc.signing.timestamp = timestamp
    return enc


def stop_packet(enc) -> bytes:
    return bytes(enc.command_long_encode(1, 100, STOP, 0, 0, 0, 0, 0, 0, 0, 0).pack(enc))


class Rig:
    """Companion (MavLink udpin + Signing + CommandHandler) and a raw UDP 'GCS' socket."""

    def __init__(self):
        self.port = free_port()
        self.now_ts = signing_timestamp(time.time())
        self.signing = Signing(SigningConfig(link_id=0), key=KEY)
        self.link = MavLink(f"udpin:127.0.0.1:{self.port}", source_system=1, source_component=100)
        self.signing.ensure(self.link.mav)
        self.handler = CommandHandler(CommandConfig(require_signed=True), signing=self.signing)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.parser = mavlink.MAVLink(None)
        self.parser.signing.secret_key = KEY                 # the GCS checks the ACK's signature

    def send(self, packet: bytes) -> list:
        """Send one packet, run the companion for a moment, return the ACKs the GCS got."""
        self.sock.sendto(packet, ("127.0.0.1", self.port))
        acks = []
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            self.signing.ensure(self.link.mav)
            msg = self.link.recv(0.01)
            if msg is not None:
                for out in self.handler.handle(msg, time.monotonic()):
                    self.link.send(out)
            try:
                data = self.sock.recv(4096)
            except BlockingIOError:
                continue
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_ACK":
                    acks.append(m)
            if acks:
                break
        return acks

    def close(self):
        self.sock.close()
        self.link.close()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def test_correctly_signed_command_accepted_and_ack_signed(rig):
    acks = rig.send(stop_packet(encoder(KEY, rig.now_ts)))
    assert [(a.command, a.result) for a in acks] == [(STOP, mavlink.MAV_RESULT_ACCEPTED)]
    assert acks[0].get_signed() and acks[0].get_link_id() == 0
    assert rig.handler.summary()["accepted"] == 1


def test_unsigned_command_dropped_and_counted(rig):
    assert rig.send(stop_packet(encoder(None, 0))) == []
    s = rig.handler.summary()
    assert s["unsigned_dropped"] == 1 and s["received"] == 0 and s["accepted"] == 0
    assert rig.link.stats["bad_data"] == 1


def test_wrongly_signed_command_dropped_and_counted(rig):
    assert rig.send(stop_packet(encoder(WRONG, rig.now_ts))) == []
    s = rig.handler.summary()
    assert s["bad_signature_dropped"] == 1 and s["unsigned_dropped"] == 0 and s["received"] == 0


def test_replayed_command_rejected_by_pymavlink(rig):
    packet = stop_packet(encoder(KEY, rig.now_ts))
    assert len(rig.send(packet)) == 1                        # first time: accepted
    assert rig.send(packet) == []                            # byte-identical replay: same timestamp, rejected
    older = stop_packet(encoder(KEY, rig.now_ts - 10))       # same stream, older timestamp
    assert rig.send(older) == []
    newer = stop_packet(encoder(KEY, rig.now_ts + 10))
    assert len(rig.send(newer)) == 1
    s = rig.handler.summary()
    assert s["bad_signature_dropped"] == 2 and s["accepted"] == 2


def test_new_stream_far_in_the_past_rejected(rig):
    stale = stop_packet(encoder(KEY, rig.now_ts - 100 * 60 * 100_000, link_id=9))   # 100 min behind our clock
    assert rig.send(stale) == []
    assert rig.handler.summary()["bad_signature_dropped"] == 1


def test_allowed_unsigned_ids_pass():
    s = Signing(SigningConfig(allow_unsigned_msg_ids=(mavlink.MAVLINK_MSG_ID_RADIO_STATUS,)), key=KEY)
    rx = mavlink.MAVLink(None)
    s.ensure(rx)
    radio = mavlink.MAVLink(None, 51, 68)
    buf = radio.radio_status_encode(100, 90, 50, 10, 5, 0, 0).pack(radio)
    assert rx.decode(bytearray(buf)).get_type() == "RADIO_STATUS"
    with pytest.raises(mavlink.MAVError):
        rx.decode(bytearray(stop_packet(encoder(None, 0))))
    assert s.stats()["unsigned_allowed"] == 1 and s.stats()["unsigned_dropped"] == 1


def test_forged_future_timestamp_does_not_lock_out_the_genuine_stream(rig):
    forged = stop_packet(encoder(WRONG, rig.now_ts + 10**9))  # wrong key, far-future timestamp, same stream
    assert rig.send(forged) == []
    genuine = stop_packet(encoder(KEY, rig.now_ts))
    assert [a.result for a in rig.send(genuine)] == [mavlink.MAV_RESULT_ACCEPTED]
    assert rig.handler.summary()["bad_signature_dropped"] == 1
