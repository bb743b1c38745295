"""Helpers for tests that use real sockets on 127.0.0.1 (and the MAVProxy process on them)."""
import importlib.util
import os
import socket


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port on 127.0.0.1 (UDP, or TCP with kind=socket.SOCK_STREAM) that nothing is bound to now."""
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def mavproxy_env() -> dict | None:
    """Environment to run MAVProxy in: ``import MAVProxy`` works, or MAVPROXY_PYTHONPATH names a
    folder holding it; None when neither (the MAVProxy tests skip)."""
    extra = os.environ.get("MAVPROXY_PYTHONPATH")
    if extra and os.path.isdir(os.path.join(extra, "MAVProxy")):
        return dict(os.environ, PYTHONPATH=extra + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if importlib.util.find_spec("MAVProxy") is not None:
        return dict(os.environ)
    return None
