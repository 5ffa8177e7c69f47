"""Leaving its orbit an aircraft is still turning: the transit starts from that state."""

import numpy as np
from helpers import strip

from planner.ocp.problem import _walk
from planner.plan import plan


def test_heading_rate_is_continuous_at_the_orbit_exit(paper_scenario):
    p = plan(paper_scenario)
    lim = paper_scenario.limits
    orbiting = [ap for ap in p.aircraft if ap.slot.orbit.count]
    assert orbiting
    for ap in orbiting:
        tr = ap.trajectory
        assert tr.stats["orbit_exit_rate_step_rad_s"] < 1e-6
        # γ bound between consecutive samples across the whole trajectory
        rate_change = np.abs(np.diff(tr.heading_rate_rad_s)) / np.diff(tr.t_s)
        assert rate_change.max() <= lim.gamma_max_rad_s2 * (1 + 1e-3) + 1e-6


def test_with_a_margin_the_orbit_is_left_at_its_mean_speed(paper_scenario):
    """A plan meant to be flown in wind leaves the minimum-radius orbit below v_max (turn rate
    in hand), speed and heading rate continuous at the hand-over."""
    p = plan(paper_scenario, margin=0.3)
    orbiting = [ap for ap in p.aircraft if ap.slot.orbit.count]
    assert orbiting
    for ap in orbiting:
        tr, lim = ap.trajectory, paper_scenario.limits
        exit_at = int(np.searchsorted(tr.t_s, tr.stats["orbit_time_s"]))
        assert tr.stats["orbit_exit_rate_step_rad_s"] < 1e-6
        middle = 0.5 * (lim.v_min_m_s + lim.v_max_m_s)
        assert middle - 0.05 <= tr.speed_m_s[exit_at] < ap.aircraft.start_speed_m_s - 1.0
        assert np.abs(np.diff(tr.speed_m_s)).max() <= paper_scenario.limits.accel_max_m_s2 \
            * np.diff(tr.t_s).max() * (1 + 1e-3) + 1e-6


def test_walk_lists_every_triangle_crossed():
    """One integration step may cross several triangles: the chain keeps all, each adjacent to
    the one before (a corridor of them must be connected)."""
    mesh, _ = strip(100.0)
    crossed = _walk(mesh, 0, (90.0, 10.0))
    chain = [0, *crossed]
    assert len(chain) > 2
    assert all(b in mesh.neighbors[a] for a, b in zip(chain[:-1], chain[1:], strict=True))
    assert mesh.locate((90.0, 10.0), 0.0) == chain[-1]
    assert _walk(mesh, chain[-1], (90.0, 10.0)) == []
