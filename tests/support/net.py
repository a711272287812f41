"""Loopback addresses for real zenoh peers and nodes."""

from __future__ import annotations

import socket


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint(port: int | None = None, scheme: str = "tcp") -> str:
    """A zenoh endpoint on loopback: `tcp/127.0.0.1:PORT` (a free port when none is given)."""
    return f"{scheme}/127.0.0.1:{free_port() if port is None else port}"
