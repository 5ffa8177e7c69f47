"""Helpers the bridge tests import by name (a conftest is not importable reliably)."""

from __future__ import annotations

import datetime as dt

from harness.closedloop import free_udp_ports

RELEASE = dt.datetime(2025, 5, 1, 12, 0, 0, tzinfo=dt.UTC)


def free_port() -> int:
    """A UDP port on loopback that was free a moment ago, outside the ephemeral range."""
    return free_udp_ports(1)
