"""Fixtures: synthetic plans, a ground-station link on a free loopback port, scripted peers."""

from __future__ import annotations

import pytest

from mavlink_bridge.link import Link
from planmaker import synthetic_plan
from salvo.planfile import parse_plan


@pytest.fixture(scope="session")
def plan_doc():
    return synthetic_plan()


@pytest.fixture(scope="session")
def plan(plan_doc):
    return parse_plan(plan_doc)


@pytest.fixture
def gcs():
    """A ground-station link bound to an OS-chosen UDP port on 127.0.0.1."""
    link = Link("udpin:127.0.0.1:0")
    yield link
    link.close()


@pytest.fixture
def peers():
    """Factory of scripted vehicles, all closed at teardown."""
    from peer import ScriptedVehicle

    made = []

    def make(port, **kw):
        v = ScriptedVehicle(port, **kw)
        made.append(v)
        return v

    yield make
    for v in made:
        v.close()
