"""Closed loop in stream mode (GUIDED setpoint streams) on paper_strike: calm air, and wind
with GPS noise, on the idealised autopilot (`--autopilot ideal`: its GUIDED mode tracks a
setpoint stream; ArduPlane's takes only the altitude from it, and a stream for the ArduPlane
model is not built).

Stream mode runs the player on the simulator's clock in this process, so its timing depends on
wall-clock jitter and is not bit-reproducible (measured: calm 0.009-0.016 s, wind 5 ft/s from
eight directions with GPS σ 1 m 0.012-0.08 s); the bounds are the issue's targets.
"""

from __future__ import annotations

import math

import pytest

from factories import PAPER
from harness.check_cli import DEFAULT_MARGIN
from harness.closedloop import Conditions, RunConfig, fly
from salvo.scenario import load_scenario
from truth_check import assert_flown_together, plan_record

STREAM_SPEEDUP = 10.0


@pytest.fixture(scope="module")
def strike():
    from planner.plan import plan

    sc = load_scenario(PAPER)
    return sc, plan_record(plan(sc, margin=DEFAULT_MARGIN))


@pytest.mark.parametrize("kind", ["position", "velocity"])
def test_stream_mode_calm_arrives_together(strike, kind):
    sc, record = strike
    run = fly(sc, record, config=RunConfig(mode="stream", stream_kind=kind,
                                           speedup=STREAM_SPEEDUP, autopilot="ideal"))
    assert run.verdict.passed, run.verdict.reason
    assert_flown_together(run, record, sc, spread_s=0.1, position_m=1.5)


@pytest.mark.parametrize("wind_to_deg, seed", [(180.0, 1), (0.0, 2)])
def test_stream_mode_wind_and_gps_noise_within_half_a_second(strike, wind_to_deg, seed):
    """5 ft/s of wind (towards the west: a tailwind on A1's final leg, where it flies
    slowest; towards the east: a headwind on its first) and GPS σ 1 m."""
    sc, record = strike
    cond = Conditions(wind_m_s=1.524, wind_to_rad=math.radians(wind_to_deg), gps_noise_m=1.0,
                      seed=seed)
    run = fly(sc, record, conditions=cond,
              config=RunConfig(mode="stream", speedup=STREAM_SPEEDUP, autopilot="ideal"))
    assert run.verdict.passed, run.verdict.reason
    assert_flown_together(run, record, sc, spread_s=0.5)
