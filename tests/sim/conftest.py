"""Fixtures for the simulator tests."""

from __future__ import annotations

import pytest

from salvo.scenario import load_scenario
from sim_helpers import SCENARIO


@pytest.fixture(scope="session")
def scenario():
    return load_scenario(SCENARIO)
