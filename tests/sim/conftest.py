"""Fixtures for the simulator tests."""

from __future__ import annotations

import pytest
from sim_helpers import SCENARIO

from salvo.scenario import load_scenario


@pytest.fixture(scope="session")
def scenario():
    return load_scenario(SCENARIO)
