"""Closed loop in stream mode on paper_strike, calm and in wind with GPS noise:

- on the ArduPlane model (the default): held on circles through the start poses, then each
  vehicle follows a GUIDED target (DO_REPOSITION) the ground moves along its path, with the
  schedule keeper's airspeed commands (`mavlink_bridge.carrot`); the cross-track error is
  computed here from the simulator's truth against the planned path;
- on the idealised autopilot (`--autopilot ideal`): its GUIDED mode tracks a setpoint stream
  (ArduPlane's takes only the altitude from one).

Both run on the simulator's clock in this process, so their timing depends on wall-clock jitter
and is not bit-reproducible (measured, ideal: calm 0.009-0.016 s, wind 5 ft/s from eight
directions with GPS σ 1 m 0.012-0.08 s); the bounds are the issue's targets.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely import LineString, Point

from factories import PAPER
from harness.check_cli import DEFAULT_MARGIN
from harness.closedloop import Conditions, RunConfig, fly
from planner.plan import plan
from salvo.scenario import load_scenario
from truth_check import assert_flown_together, plan_record

STREAM_SPEEDUP = 10.0


@pytest.fixture(scope="module")
def strike():
    sc = load_scenario(PAPER)
    return sc, plan_record(plan(sc, margin=DEFAULT_MARGIN))


def test_stream_mode_calm_arrives_together(strike):
    """The default (position) stream; velocity streams are played in
    tests/mavlink_bridge/test_stream.py."""
    sc, record = strike
    run = fly(sc, record, config=RunConfig(mode="stream", stream_kind="position",
                                           speedup=STREAM_SPEEDUP, autopilot="ideal"))
    assert run.verdict.passed, run.verdict.reason
    assert_flown_together(run, record, sc, spread_s=0.1, position_m=1.5)


@pytest.mark.parametrize("wind_to_deg, seed", [(180.0, 1)])
def test_stream_mode_wind_and_gps_noise_within_half_a_second(strike, wind_to_deg, seed):
    """5 ft/s of wind (towards the west: a tailwind on A1's final leg, where it flies
    slowest) and GPS σ 1 m."""
    sc, record = strike
    cond = Conditions(wind_m_s=1.524, wind_to_rad=math.radians(wind_to_deg), gps_noise_m=1.0,
                      seed=seed)
    run = fly(sc, record, conditions=cond,
              config=RunConfig(mode="stream", speedup=STREAM_SPEEDUP, autopilot="ideal"))
    assert run.verdict.passed, run.verdict.reason
    assert_flown_together(run, record, sc, spread_s=0.5)


def crosstrack_m(run, record) -> dict[str, float]:
    """Per aircraft the largest distance [m] of its true path from its planned transit, from
    5 s after it leaves its hold (the join from the holding circle, which drifts in wind) to
    its arrival."""
    g = run.ground
    out = {}
    for a in record.aircraft:
        tr = a.trajectory
        t0 = a.orbit.time_s if a.orbit.count > 0 else 0.0
        keep = tr.t_s >= t0 - 1e-9
        path = LineString(np.c_[tr.x_m[keep], tr.y_m[keep]])
        truth = run.tracks[a.id].truth
        t_rel = g.releases_s[a.id] - g.epoch_s
        sel = (truth.t_s >= t_rel + 5.0) & (truth.t_s <= a.arrival_time_s)
        out[a.id] = max(path.distance(Point(x, y))
                        for x, y in zip(truth.x_m[sel], truth.y_m[sel], strict=True))
    return out


@pytest.mark.parametrize("wind_m_s, wind_to_deg, spread_s, off_m", [
    (0.0, 0.0, 0.1, 1.0), (1.524, 180.0, 0.5, 2.0)])
def test_arduplane_stream_follows_the_path_and_arrives_together(strike, wind_m_s, wind_to_deg,
                                                                 spread_s, off_m):
    """Calm, and 5 ft/s towards the west with GPS σ 1 m: together, on the path (measured
    from 5 s after the release calm ≤ 0.4 m, in wind ≤ 1.2 m; 2 Hz airspeed and 5 Hz targets
    all accepted)."""
    sc, _ = strike
    record = plan_record(plan(sc.held_by_arduplane(), margin=DEFAULT_MARGIN))
    cond = Conditions(wind_m_s=wind_m_s, wind_to_rad=math.radians(wind_to_deg),
                      gps_noise_m=1.0 if wind_m_s else 0.0, seed=3)
    run = fly(sc, record, conditions=cond,
              config=RunConfig(mode="stream", speedup=STREAM_SPEEDUP))
    assert run.verdict.passed, run.verdict.reason
    assert_flown_together(run, record, sc, spread_s=spread_s, position_m=1.5)
    off = crosstrack_m(run, record)
    assert max(off.values()) <= off_m, off
    keeper = run.ground.keeper
    assert not [e for e in keeper.events if "refused" in e or "silent" in e], keeper.events
    for aid, v in keeper.vehicles.items():
        assert v.carrot is not None and v.release_acked_s is not None
        assert v.targets_accepted >= 0.95 * v.targets_sent, aid
        flown = (a := next(x for x in record.aircraft if x.id == aid)).arrival_time_s \
            - (a.orbit.time_s if a.orbit.count > 0 else 0.0)
        assert v.targets_sent >= 4.0 * flown, (aid, v.targets_sent, flown)  # ≥ 4 Hz
