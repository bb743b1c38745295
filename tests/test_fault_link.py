"""Faults on the MAVLink link itself (mav.connection, mav.commands): a UDP peer killed and
restarted, a serial device unplugged and plugged back (a pty that closes), a flood of 1,000
commands per second from a stranger and from the operator. Every wait has a deadline."""
from __future__ import annotations

import os
import pty
import socket
import time

import pytest

from mav._pymavlink import mavlink
from mav.commands import CommandConfig, CommandHandler, Reason
from mav.connection import LinkConfig, MavLink
from net_helpers import free_port  # noqa: E402

ACC, TMP, DEN = 0, 1, 2
STOP, POINT = 2010, 2004
FAST = LinkConfig(reconnect_interval_s=0.05, silence_reopen_s=0.0, link_timeout_s=0.3)


def heartbeat(src=(1, 1)) -> bytes:
    enc = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    return bytes(enc.heartbeat_encode(2, 3, 128, 4, 4, 3).pack(enc))


def recv_until(link: MavLink, pred, timeout: float):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = link.recv(0.02)
        if m is not None and pred(m):
            return m
    return None


def test_udp_peer_killed_and_restarted_link_recovers_and_replies_reach_the_new_peer():
    port = free_port()
    link = MavLink(f"udp:127.0.0.1:{port}", 1, 100, config=FAST)
    try:
        peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        peer.bind(("127.0.0.1", 0))
        peer.sendto(heartbeat(), ("127.0.0.1", port))
        assert recv_until(link, lambda m: m.get_type() == "HEARTBEAT", 3.0) is not None
        assert link.link_ok
        peer.close()                                   # the autopilot side dies
        end = time.monotonic() + 3.0
        while link.link_ok and time.monotonic() < end:
            link.recv(0.05)
        assert not link.link_ok and link.stats["silences"] == 1
        assert link.send(link.mav.heartbeat_encode(30, 8, 0, 0, 4, 3)) in (True, False)  # never raises
        peer2 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # restarted, on another port
        peer2.bind(("127.0.0.1", 0))
        peer2.settimeout(2.0)
        peer2.sendto(heartbeat(), ("127.0.0.1", port))
        assert recv_until(link, lambda m: m.get_type() == "HEARTBEAT", 3.0) is not None
        assert link.link_ok
        assert link.send(link.mav.heartbeat_encode(30, 8, 0, 0, 4, 3))
        data, _ = peer2.recvfrom(4096)                 # our reply goes to the peer that came back
        assert mavlink.MAVLink(None).parse_buffer(data)[0].get_type() == "HEARTBEAT"
        peer2.close()
    finally:
        link.close()


class FakeSerial:
    """A pty standing for a USB serial adapter: unplugged by closing the master side (the slave
    /dev/pts/N disappears), plugged back as a new pty under the same /dev/pts/N (devpts hands out
    the lowest free number; other numbers taken meanwhile are retried)."""

    def __init__(self) -> None:
        self.master, slave = pty.openpty()
        self.path = os.ttyname(slave)
        os.close(slave)

    def plug(self) -> bool:
        spare = []
        try:
            for _ in range(32):
                m, s = pty.openpty()
                name = os.ttyname(s)
                os.close(s)
                if name == self.path:
                    self.master = m
                    return True
                spare.append(m)
            return False
        finally:
            for m in spare:
                os.close(m)

    def unplug(self) -> None:
        os.close(self.master)
        self.master = None

    def write(self, data: bytes) -> None:
        os.write(self.master, data)


def test_serial_unplug_and_replug_reconnects_and_counts():
    pytest.importorskip("serial")
    dev = FakeSerial()
    link = MavLink(f"{dev.path},57600", 1, 100, config=LinkConfig(reconnect_interval_s=0.05, silence_reopen_s=0.5,
                                                                  link_timeout_s=0.3))
    try:
        dev.write(heartbeat())
        assert recv_until(link, lambda m: m.get_type() == "HEARTBEAT", 3.0) is not None
        dev.unplug()
        end = time.monotonic() + 4.0
        while link.stats["lost"] == 0 and time.monotonic() < end:   # EIO / silence: the link is dropped
            assert link.recv(0.05) is None
        assert link.stats["lost"] >= 1 and not link.link_ok
        for _ in range(5):                                           # reopen attempts fail while unplugged
            assert link.recv(0.05) is None
        if not dev.plug():
            pytest.skip(f"could not get {dev.path} back from devpts")
        got = None
        end = time.monotonic() + 5.0
        while got is None and time.monotonic() < end:
            if link.connected:
                try:
                    dev.write(heartbeat())
                except OSError:
                    pass
            got = recv_until(link, lambda m: m.get_type() == "HEARTBEAT", 0.2)
        assert got is not None, f"no message after the device came back ({dict(link.stats)})"
        assert link.stats["reconnects"] >= 1 and link.link_ok
    finally:
        link.close()
        if dev.master is not None:
            os.close(dev.master)


# -- command floods (handler level; the app-level flood is in sitl_tests/test_fault_replay.py) ------
def cmd(command, *params, src=(255, 190), target=(1, 100)):
    p = list(params) + [0.0] * (7 - len(params))
    enc = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    msg = enc.command_long_encode(target[0], target[1], command, 0, *p)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(enc)))


def test_stranger_flood_of_1000_per_second_never_rate_limits_the_operator():
    """Found by this suite: the rate limiter was one bucket for everyone, so anybody in radio range
    sending 1,000 commands/s made the operator's STOP come back TEMPORARILY_REJECTED or vanish."""
    h = CommandHandler(CommandConfig())
    flood = cmd(POINT, 0.5, 0.5, 0.1, 0, src=(66, 190))
    results = []
    for k in range(3000):                               # 3 s at 1,000/s
        now = k / 1000.0
        out = h.handle(flood, now)
        assert len(out) <= 1 and all(a.result in (DEN, TMP) for a in out)
        if k % 250 == 0:                                # the operator, 4 times a second
            (ack,) = h.handle(cmd(STOP, 0), now)
            results.append(ack.result)
    assert results == [ACC] * 12
    s = h.summary()
    assert s["accepted"] == 12 and s["dropped"] > 1300 and s["denied"] <= 10 + 50 * 3 + 2 and s["denied"] + s["rate_limited"] + s["dropped"] == 3000


def test_operator_flood_is_limited_and_answered_within_bounds():
    h = CommandHandler(CommandConfig())
    acks = []
    for k in range(1000):                               # 1 s at 1,000/s from the allowed GCS
        acks += h.handle(cmd(STOP, 0), k / 1000.0)
    res = [a.result for a in acks]
    assert res.count(ACC) == pytest.approx(10 + 50, abs=2)
    assert set(res) <= {ACC, TMP} and all(a.result_param2 == Reason.RATE_LIMITED for a in acks if a.result == TMP)
    assert h.summary()["dropped"] == 1000 - len(acks) > 0
    assert h.handle(cmd(STOP, 0), 2.0)[0].result == ACC   # and it recovers once the flood stops


def test_buckets_stay_bounded_when_anyone_is_allowed():
    h = CommandHandler(CommandConfig(allowed_senders=None))
    for sysid in range(1, 255):
        for comp in (1, 2, 3):
            h.handle(cmd(STOP, 0, src=(sysid, comp)), 0.0)
    assert len(h._buckets) <= CommandHandler._MAX_BUCKETS + 1
