"""Closed loop on the ArduPlane model (`--autopilot arduplane`): sitl_strike's `salvo check`
plan flown as ArduPlane flies it — held on circles through the start poses, released into AUTO
there by the ground, kept on time by the ground's schedule keeper — arrives together. The
spread, the start poses at release and the building clearance are computed here from the
simulator's truth, not taken from the verdict."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from harness.check_cli import ARDUPLANE_POSITION_ERROR_M, DEFAULT_MARGIN
from harness.closedloop import Conditions, RunConfig, fly
from harness.verdict import Limits
from planner.plan import plan
from salvo.scenario import load_scenario
from truth_check import assert_flown_together, plan_record

SITL_STRIKE = Path(__file__).resolve().parents[2] / "scenarios" / "sitl_strike.toml"
CONFIG = RunConfig(mode="mission", speedup=10.0, autopilot="arduplane",
                   limits=Limits(spread_s=0.2, position_error_m=ARDUPLANE_POSITION_ERROR_M))
#: what the truth must show (calm): the brief's target
SPREAD_S = 0.2


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(SITL_STRIKE)


@pytest.fixture(scope="module")
def record(scenario):
    return plan_record(plan(scenario, margin=DEFAULT_MARGIN))


@pytest.fixture(scope="module")
def run(scenario, record):
    return fly(scenario, record, config=CONFIG)


def test_scenario_is_flyable_by_the_sitl_plane(scenario, record):
    lim = scenario.limits
    assert 10.0 < lim.v_min_m_s < lim.v_max_m_s < 30.0  # inside AIRSPEED_MIN..MAX
    assert lim.v_max_m_s / lim.heading_rate_max_rad_s == pytest.approx(105.0, rel=0.01)
    assert any(a.orbit.count > 0 for a in record.aircraft)  # orbits replaced by the holding


def test_calm_arrivals_together_from_the_truth(run, scenario, record):
    assert run.verdict.passed, run.verdict.reason
    times = assert_flown_together(run, record, scenario, spread_s=SPREAD_S,
                                  position_m=ARDUPLANE_POSITION_ERROR_M)
    for a in record.aircraft:  # and on time, not merely together
        assert abs(times[a.id] - a.arrival_time_s) <= SPREAD_S, (a.id, times[a.id])


def test_each_aircraft_passes_its_start_pose_at_its_release(run, record):
    g = run.ground
    for a in record.aircraft:
        truth = run.tracks[a.id].truth
        t_rel = g.releases_s[a.id] - g.epoch_s  # seconds from the common release
        x = float(np.interp(t_rel, truth.t_s, truth.x_m))
        y = float(np.interp(t_rel, truth.t_s, truth.y_m))
        head = float(np.interp(t_rel, truth.t_s, np.unwrap(truth.heading_rad)))
        h0 = a.start_heading_rad
        along = (x - a.start_m[0]) * math.cos(h0) + (y - a.start_m[1]) * math.sin(h0)
        across = -(x - a.start_m[0]) * math.sin(h0) + (y - a.start_m[1]) * math.cos(h0)
        course = math.degrees(math.remainder(head - h0, 2 * math.pi))
        v = float(np.interp(t_rel, truth.t_s, np.hypot(np.gradient(truth.x_m, truth.t_s),
                                                        np.gradient(truth.y_m, truth.t_s))))
        assert abs(along / v) < 1.0, (a.id, along / v)
        assert abs(across) < 10.0, (a.id, across)
        assert abs(course) < 15.0, (a.id, course)


def test_the_keeper_commanded_within_limits_and_was_heard(run):
    keeper = run.ground.keeper
    assert not [e for e in keeper.events if "silent" in e or "refused" in e], keeper.events
    for aid, v in keeper.vehicles.items():
        assert v.accepted >= 0.95 * v.sent, (aid, v.sent, v.accepted)
        speeds = [row[2] for row in v.log]
        assert min(speeds) >= 10.0 and max(speeds) <= 30.0
        gaps = np.diff([row[0] for row in v.log])
        assert gaps.max() <= 1.0 + 1e-6  # at least 1 Hz
        assert v.release_acked_s is not None


def test_steady_wind_arrivals_together_from_the_truth(scenario, record):
    """5 m/s blowing towards the east: the holding circles drift and the transit's airspeed
    varies with the course; the keeper's wind-corrected commands still bring them together."""
    windy = fly(scenario, record, config=CONFIG,
                conditions=Conditions(wind_m_s=5.0, wind_to_rad=0.0, seed=1))
    assert windy.verdict.passed, windy.verdict.reason
    assert_flown_together(windy, record, scenario, spread_s=SPREAD_S,
                          position_m=ARDUPLANE_POSITION_ERROR_M)


@pytest.mark.slow
def test_lossy_links_arrivals_together_from_the_truth(scenario, record):
    """20 % of the datagrams lost on every link, each way: parameter reads retried, a lost
    speed command replaced by the next tick, the release re-sent until acknowledged."""
    lossy = fly(scenario, record, config=dataclasses.replace(CONFIG, link_loss=0.2))
    assert lossy.verdict.passed, lossy.verdict.reason
    assert_flown_together(lossy, record, scenario, spread_s=SPREAD_S,
                          position_m=ARDUPLANE_POSITION_ERROR_M)
    for v in lossy.ground.keeper.vehicles.values():
        assert v.missing > 0 and v.release_acked_s is not None
