"""Shared fixtures: the reference scenario and small synthetic scenarios (metres)."""

from __future__ import annotations

import copy
import os
import shutil
import tempfile
import tomllib

import pytest

from factories import PAPER


@pytest.fixture(scope="session")
def paper_scenario():
    from salvo.scenario import load_scenario

    return load_scenario(PAPER)


@pytest.fixture(scope="session")
def paper_plan(paper_scenario):
    from planner.plan import plan_heuristic

    return plan_heuristic(paper_scenario)


@pytest.fixture()
def paper_dict():
    """The reference scenario as a mutable TOML table."""
    return copy.deepcopy(tomllib.loads(PAPER.read_text()))


def pytest_configure(config):
    """The solvers the tests build go to a folder of this run (its subprocesses too), not to
    the user's cache."""
    config._salvo_solver_cache = tempfile.mkdtemp(prefix="salvo-test-solvers-")
    os.environ["SALVO_SOLVER_CACHE"] = config._salvo_solver_cache


def pytest_unconfigure(config):
    shutil.rmtree(getattr(config, "_salvo_solver_cache", ""), ignore_errors=True)


def pytest_collection_modifyitems(config, items):
    """Tests marked slow (the long variants) run only when selected: `pytest -m slow`."""
    if "slow" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="slow: run with -m slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
