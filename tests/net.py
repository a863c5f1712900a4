"""Loopback helpers shared by the tests that open real sockets."""

from __future__ import annotations

import socket


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def endpoint(port: int) -> str:
    """The Zenoh endpoint for a loopback TCP port."""
    return f"tcp/127.0.0.1:{port}"
