"""Helpers for tests that use real sockets on 127.0.0.1."""
import socket


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port on 127.0.0.1 (UDP, or TCP with kind=socket.SOCK_STREAM) that nothing is bound to now."""
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port
