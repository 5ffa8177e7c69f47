"""Closed loop in stream mode (GUIDED setpoint streams) on paper_strike: calm air, and wind
with GPS noise.

Stream mode runs the player on the simulator's clock in this process, so its timing depends on
wall-clock jitter and is not bit-reproducible (measured: calm 0.009-0.016 s, wind 5 ft/s from
eight directions with GPS σ 1 m 0.012-0.08 s); the bounds are the issue's targets.
"""

from __future__ import annotations

import math

import pytest

from factories import PAPER
from salvo.check_cli import DEFAULT_MARGIN
from salvo.closedloop import Conditions, RunConfig, fly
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
    assert v.arrival_spread_s <= 0.1, v.reason
    assert all(a.position_error_m <= 1.5 and a.heading_error_deg <= 10.0 for a in v.aircraft)


@pytest.mark.parametrize("wind_to_deg, seed", [(180.0, 1), (0.0, 2)])
def test_stream_mode_wind_and_gps_noise_within_half_a_second(strike, wind_to_deg, seed):
    """5 ft/s of wind (towards the west: a tailwind on A1's final leg, where it flies
    slowest; towards the east: a headwind on its first) and GPS σ 1 m."""
    sc, doc = strike
    cond = Conditions(wind_m_s=1.524, wind_to_rad=math.radians(wind_to_deg), gps_noise_m=1.0,
                      seed=seed)
    v = fly(sc, doc, conditions=cond,
            config=RunConfig(mode="stream", speedup=STREAM_SPEEDUP)).verdict
    assert v.passed, v.reason
    assert v.building_entries == 0
    assert v.arrival_spread_s <= 0.5
