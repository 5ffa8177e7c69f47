"""Helpers the bridge tests import by name (a conftest is not importable reliably)."""

from __future__ import annotations

import datetime as dt
import socket

RELEASE = dt.datetime(2025, 5, 1, 12, 0, 0, tzinfo=dt.UTC)


def free_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
