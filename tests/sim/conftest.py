"""Fixtures for the simulator tests."""

from __future__ import annotations

import pytest

from salvo.scenario import load_scenario
from sim.world import World
from sim_helpers import SCENARIO, Gcs, free_base_port


@pytest.fixture(scope="session")
def scenario():
    return load_scenario(SCENARIO)


@pytest.fixture
def rig(scenario, tmp_path):
    """(world, gcs): paper_strike at 5x with tlogs in tmp_path, a ground station on A1; the
    idealised autopilot, whose link and semantics the tests using it check."""
    base = free_base_port(3)
    world = World.from_scenario(scenario, seed=2, speedup=5.0, base_port=base,
                                tlog_dir=tmp_path, autopilot="ideal")
    gcs = Gcs(base, sysid=1)
    world.start()
    gcs.heartbeat()
    yield world, gcs
    world.stop()
    gcs.close()
