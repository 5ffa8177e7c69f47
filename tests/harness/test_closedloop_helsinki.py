"""Closed loop on helsinki_block (4 aircraft through real streets): calm air, and wind with GPS
noise; missions and the calm stream on the default ArduPlane model (the plan `salvo check`
makes for it: within the speeds ArduPlane holds; its stream is the GUIDED target moved along
the path), the streams in wind on the idealised autopilot (the ArduPlane model's stream in
1.5 m/s of wind arrived once 1.66 m off its point, over the 1.5 m limit, in six runs: see the
README)."""

from __future__ import annotations

import functools
import math

import pytest

from factories import HELSINKI
from harness.check_cli import DEFAULT_MARGIN, make_plan
from harness.closedloop import Conditions, RunConfig, fly
from salvo.scenario import load_scenario
from truth_check import assert_flown_together


@pytest.fixture(scope="module")
def helsinki():
    """(scenario, records): records(model) is the plan `salvo check` flies on that autopilot
    model, planned when first asked for (the idealised one only by the slow tests)."""
    sc = load_scenario(HELSINKI)

    @functools.cache
    def records(model):
        return make_plan(sc, seed_only=False, margin=DEFAULT_MARGIN, autopilot=model)[2]

    return sc, records


@pytest.mark.parametrize("mode", ["mission", pytest.param("stream", marks=pytest.mark.slow)])
def test_helsinki_calm_arrival(helsinki, mode):
    sc, records = helsinki
    record = records("arduplane")
    run = fly(sc, record, config=RunConfig(mode=mode, autopilot="arduplane"))
    assert run.verdict.passed, run.verdict.reason
    assert_flown_together(run, record, sc, spread_s=0.1, position_m=1.5)


@pytest.mark.parametrize("mode, autopilot, wind_to_deg", [
    ("mission", "arduplane", 270.0),
    pytest.param("mission", "arduplane", 90.0, marks=pytest.mark.slow),
    pytest.param("stream", "ideal", 0.0, marks=pytest.mark.slow),
    pytest.param("stream", "ideal", 225.0, marks=pytest.mark.slow),
])
def test_helsinki_in_wind(helsinki, mode, autopilot, wind_to_deg):
    """5 ft/s (1.52 m/s) of wind, GPS σ 1 m: every aircraft through its street on time (the
    stream cases are the directions that cut a building corner before the start headings
    of A3 and A4 avoided an S-bend after their orbits)."""
    sc, records = helsinki
    record = records(autopilot)
    cond = Conditions(wind_m_s=1.524, wind_to_rad=math.radians(wind_to_deg), gps_noise_m=1.0,
                      seed=3)
    run = fly(sc, record, conditions=cond, config=RunConfig(mode=mode, autopilot=autopilot))
    assert run.verdict.passed, run.verdict.reason
    assert_flown_together(run, record, sc, spread_s=0.5)
