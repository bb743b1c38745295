"""mav.connection: URL translation and real pymavlink sockets on 127.0.0.1."""
from __future__ import annotations

import socket
import time

import pytest

from mav.connection import LinkConfig, LinkURLError, MavLink, parse_url
from net_helpers import free_port  # noqa: E402


@pytest.mark.parametrize(
    "url, kind, device, baud",
    [
        ("udp:14550", "udpin", "udpin:0.0.0.0:14550", None),
        ("udp:127.0.0.1:14550", "udpin", "udpin:127.0.0.1:14550", None),
        ("udpin:0.0.0.0:14551", "udpin", "udpin:0.0.0.0:14551", None),
        ("udpin:14552", "udpin", "udpin:0.0.0.0:14552", None),
        ("udpout:10.0.0.2:14550", "udpout", "udpout:10.0.0.2:14550", None),
        ("tcp:127.0.0.1:5760", "tcp", "tcp:127.0.0.1:5760", None),
        ("tcp:5760", "tcp", "tcp:127.0.0.1:5760", None),
        ("tcpin:5761", "tcpin", "tcpin:0.0.0.0:5761", None),
        ("/dev/ttyACM0,57600", "serial", "/dev/ttyACM0", 57600),
        ("/dev/ttyUSB0,921600", "serial", "/dev/ttyUSB0", 921600),
        ("/dev/ttyUSB0", "serial", "/dev/ttyUSB0", 57600),
        ("COM3,115200", "serial", "COM3", 115200),
        ("logs/flight.tlog", "tlog", "logs/flight.tlog", None),
        ("file:logs/x.bin.log", "tlog", "logs/x.bin.log", None),
    ],
)
def test_parse_url_translates_mavproxy_forms(url, kind, device, baud):
    spec = parse_url(url)
    assert (spec.kind, spec.device, spec.baud) == (kind, device, baud)


@pytest.mark.parametrize("url", ["", "udp:", "udp:notaport", "udp:70000", "tcp:a:b:c", "/dev/ttyACM0,fast", "bogus"])
def test_parse_url_errors_name_the_string_and_forms(url):
    with pytest.raises(LinkURLError) as err:
        parse_url(url)
    assert repr(url) in str(err.value) and "udpin" in str(err.value)


def recv_type(link, type_, timeout=3.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = link.recv(0.05)
        if msg is not None and msg.get_type() == type_:
            return msg
    return None


def test_udpin_udpout_pair_exchanges_messages_both_ways():
    port = free_port()
    with MavLink(f"udp:127.0.0.1:{port}", 1, 1) as server, MavLink(f"udpout:127.0.0.1:{port}", 255, 191) as client:
        from mav._pymavlink import mavlink

        assert mavlink.WIRE_PROTOCOL_VERSION == "2.0"
        client.send(client.mav.heartbeat_encode(18, 8, 0, 0, 0))
        hb = recv_type(server, "HEARTBEAT")
        assert hb is not None and (hb.get_srcSystem(), hb.get_srcComponent()) == (255, 191)
        # udpin replies to the last sender
        server.send(server.mav.attitude_encode(1234, 0.1, 0.2, 0.3, 0, 0, 0))
        att = recv_type(client, "ATTITUDE")
        assert att is not None and att.time_boot_ms == 1234 and abs(att.yaw - 0.3) < 1e-6
        # a MAVLink 2-only message (camera tracking) goes through
        client.send(client.mav.camera_tracking_image_status_encode(1, 1, 0, 0.5, 0.5, 0.1, 0.4, 0.4, 0.6, 0.6))
        st = recv_type(server, "CAMERA_TRACKING_IMAGE_STATUS")
        assert st is not None and st.tracking_mode == 1


def test_tcp_link_reconnects_after_server_restart():
    port = free_port(socket.SOCK_STREAM)
    from mav._pymavlink import mavutil

    server = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", source_system=1, source_component=1)
    link = MavLink(f"tcp:127.0.0.1:{port}", 255, 191, config=LinkConfig(reconnect_interval_s=0.1, silence_reopen_s=0))
    try:
        def pump(srv, until):
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline:
                srv.recv_msg()  # tcpin accepts the client inside recv
                srv.mav.heartbeat_send(2, 3, 0, 0, 0)
                m = link.recv(0.05)
                if m is not None and m.get_type() == until:
                    return m
            return None

        assert pump(server, "HEARTBEAT") is not None
        server.close()
        # the link notices EOF, drops and keeps retrying (server down: recv returns None)
        t0 = time.monotonic()
        while link.connected and time.monotonic() - t0 < 3.0:
            link.recv(0.05)
        assert not link.connected
        assert link.recv(0.2) is None
        server = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", source_system=1, source_component=1)
        assert pump(server, "HEARTBEAT") is not None
        assert link.stats["reconnects"] >= 1
        link.send(link.mav.heartbeat_encode(18, 8, 0, 0, 0))
        deadline = time.monotonic() + 2.0
        got = None
        while time.monotonic() < deadline and got is None:
            got = server.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
        assert got is not None and got.get_srcComponent() == 191
    finally:
        link.close()
        server.close()


def test_tcp_link_waits_for_a_server_that_is_not_up_yet():
    port = free_port(socket.SOCK_STREAM)
    link = MavLink(f"tcp:{port}", config=LinkConfig(reconnect_interval_s=0.05))
    try:
        assert not link.connected and link.recv(0.1) is None
        from mav._pymavlink import mavutil

        server = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", source_system=1, source_component=1)
        deadline = time.monotonic() + 3.0
        got = None
        while got is None and time.monotonic() < deadline:
            server.recv_msg()  # tcpin accepts the client inside recv
            server.mav.heartbeat_send(2, 3, 0, 0, 0)
            got = link.recv(0.05)
        assert got is not None and got.get_type() == "HEARTBEAT"
        server.close()
    finally:
        link.close()


def test_serial_without_pyserial_says_what_to_install():
    try:
        import serial  # noqa: F401

        pytest.skip("pyserial is installed")
    except ImportError:
        pass
    with pytest.raises(RuntimeError, match="pyserial"):
        MavLink("/dev/ttyACM0,57600")


def test_replay_speed_only_for_tlog():
    with pytest.raises(ValueError, match="tlog"):
        MavLink(f"udp:{free_port()}", replay_speed=1.0)
    with pytest.raises(FileNotFoundError):
        MavLink("/nonexistent/x.tlog")
