"""One state-history record: a planned trajectory crosses the plan-file seam as the same
samples, and code written for `StateHistory` reads any stage's path."""

from __future__ import annotations

import numpy as np

from salvo.history import StateHistory
from salvo.planfile import LENGTH_DECIMALS
from truth_check import plan_record


def _turned_rad(h: StateHistory) -> float:
    """Net heading change [rad] from its own positions (chord courses), a StateHistory reader."""
    d = np.diff(h.xy_m, axis=0)
    keep = np.hypot(d[:, 0], d[:, 1]) > 1e-6
    course = np.unwrap(np.arctan2(d[keep, 1], d[keep, 0]))
    return float(course[-1] - course[0])


def test_planned_trajectory_reads_back_sample_for_sample(paper_plan):
    record = plan_record(paper_plan)
    for ap in paper_plan.aircraft:
        planned, read = ap.trajectory, record.by_id(ap.aircraft.id).trajectory
        assert isinstance(planned, StateHistory) and isinstance(read, StateHistory)
        assert len(read) == len(planned)
        tol = 10.0 ** -LENGTH_DECIMALS
        assert np.abs(read.xy_m - planned.xy_m).max() <= tol
        assert np.abs(read.t_s - planned.t_s).max() <= 1e-6
        # the same reader gives the same turn on both sides of the seam
        assert abs(_turned_rad(read) - _turned_rad(planned)) < 1e-3
