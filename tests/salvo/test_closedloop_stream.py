"""Closed loop in stream mode (GUIDED setpoint streams) on paper_strike, calm air.

Stream mode runs the player on the simulator's clock in this process, so its timing depends on
wall-clock jitter and is not bit-reproducible; measured calm spreads are 0.004-0.10 s. Wind with
GPS noise is not yet within the 0.5 s target in stream mode (see the project's notes); it is not
tested here.
"""

from __future__ import annotations

import pytest

from factories import PAPER
from salvo.check_cli import DEFAULT_MARGIN
from salvo.closedloop import RunConfig, fly
from salvo.scenario import load_scenario

STREAM_SPEEDUP = 10.0


@pytest.fixture(scope="module")
def strike():
    from planner.plan import plan
    from planner.planjson import plan_to_dict

    sc = load_scenario(PAPER)
    return sc, plan_to_dict(plan(sc, margin=DEFAULT_MARGIN))


@pytest.mark.parametrize("kind", ["position", "velocity"])
def test_stream_mode_calm_arrives_together(strike, kind):
    sc, doc = strike
    v = fly(sc, doc, config=RunConfig(mode="stream", stream_kind=kind,
                                      speedup=STREAM_SPEEDUP)).verdict
    assert v.passed, v.reason
    assert v.building_entries == 0
    assert v.arrival_spread_s <= 0.25, v.reason
    assert all(a.position_error_m <= 1.5 and a.heading_error_deg <= 10.0 for a in v.aircraft)
