"""paper_strike end to end: common arrival, accuracy check of every trajectory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely

from planner.ocp import optimize, table
from planner.ocp.check import POSITION_TOL_M
from planner.plan import plan_heuristic
from salvo.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[3] / "scenarios" / "paper_strike.toml"


@pytest.fixture(scope="module")
def result():
    return optimize(plan_heuristic(load_scenario(SCENARIO)))


def test_optimal_plan_is_ok_and_arrivals_equal(result):
    assert result.status == "ok", result.failures
    plan = result.plan
    assert plan.stage == "optimal"
    arrivals = [ap.trajectory.t_s[-1] for ap in plan.aircraft]
    assert max(arrivals) - min(arrivals) <= 1e-3
    assert plan.schedule.arrival_time_s == pytest.approx(arrivals[0], abs=1e-3)
    times = {ap.aircraft.id: ap.trajectory.stats["min_transit_time_s"] for ap in plan.aircraft}
    assert times["A1"] > times["A2"] > times["A3"]  # the paper's ranking
    assert "A3" in table(plan)


def test_every_trajectory_passes_the_check(result):
    sc = result.plan.scenario
    lim = sc.limits
    for ap in result.plan.aircraft:
        tr = ap.trajectory
        assert tr.source == "optimal"
        assert np.diff(tr.t_s).max() <= 0.1 + 1e-9
        assert tr.stats["position_error_m"] <= POSITION_TOL_M
        assert not sc.keepout_union.intersects(shapely.LineString(np.column_stack(
            [tr.x_m, tr.y_m])))
        assert np.all(np.abs(tr.heading_rate_rad_s) <= lim.heading_rate_max_rad_s * (1 + 1e-6))
        assert np.all(tr.speed_m_s <= lim.v_max_m_s * (1 + 1e-6))
        assert np.all(tr.speed_m_s >= lim.v_min_m_s * (1 - 1e-6))
        assert np.all(np.abs(tr.gamma_rad_s2) <= lim.gamma_max_rad_s2 * (1 + 1e-6))
        assert np.all(np.abs(tr.accel_m_s2) <= lim.accel_max_m_s2 * (1 + 1e-6))
        assert np.all(np.abs(np.diff(tr.heading_rad)) < 0.2)  # unwrapped, continuous
        end = shapely.Point(tr.x_m[-1], tr.y_m[-1])
        assert shapely.LineString(ap.aircraft.edge_m).distance(end) < 0.05


def test_every_aircraft_crosses_its_gate_straight(result):
    """θ̇ = 0 at the gate: over the last second each heading turns no more than a turn begun
    at the γ limit from straight flight does (γ·τ²/2 = 0.087 rad), a ninth of a full-rate
    turn's 0.785 rad."""
    lim = result.plan.scenario.limits
    for ap in result.plan.aircraft:
        tr = ap.trajectory
        last = tr.heading_rad[tr.t_s >= tr.t_s[-1] - 1.0]  # unwrapped
        assert abs(last[-1] - last[0]) <= lim.gamma_max_rad_s2 / 2 + 0.01, ap.aircraft.id


def test_deterministic(result):
    again = optimize(plan_heuristic(load_scenario(SCENARIO)))
    for a, b in zip(result.plan.aircraft, again.plan.aircraft, strict=True):
        np.testing.assert_array_equal(a.trajectory.x_m, b.trajectory.x_m)
