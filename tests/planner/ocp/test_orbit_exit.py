"""Leaving its orbit an aircraft is still turning: the transit starts from that state."""

import numpy as np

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
