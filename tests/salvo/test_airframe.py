"""The ArduPlane parameters of a scenario's aircraft: the `[arduplane]` table, the rest derived
from the limits as a user tunes an ArduPlane for the airframe, and the speeds it holds."""

from __future__ import annotations

import dataclasses
import math

import pytest

from salvo.airframe import HELD_SPEED_FACTOR
from salvo.errors import ScenarioError
from salvo.scenario import load_scenario


def test_derived_l1_period_puts_the_l1_distance_at_three_quarters_of_the_turn_radius():
    """SITL's plane.parm has NAVL1_PERIOD 15 for sitl_strike's R = 105 m at 22 m/s: the rule
    that derives it (L1 distance = period · damping · v / π = 0.75 R) gives that value back."""
    sc = load_scenario("sitl_strike")
    assert sc.arduplane["NAVL1_PERIOD"] == 15.0  # the table: the recorded vehicles' value
    derived = dataclasses.replace(sc, arduplane={}).arduplane_params(sc.aircraft[0])
    assert derived.NAVL1_PERIOD == 15.0
    for name in ("paper_strike", "helsinki_block", "sitl_strike"):
        s = load_scenario(name)
        p = dataclasses.replace(s, arduplane={}).arduplane_params(s.aircraft[0])
        l1 = p.NAVL1_PERIOD * p.NAVL1_DAMPING * s.limits.v_max_m_s / math.pi
        assert l1 == pytest.approx(0.75 * s.limits.min_turn_radius_m, rel=0.02)


@pytest.mark.parametrize("name", ["paper_strike", "helsinki_block", "sitl_strike"])
def test_derived_airspeeds_are_whole_and_inside_the_limits(name):
    s = load_scenario(name)
    p = dataclasses.replace(s, arduplane={}).arduplane_params(s.aircraft[0])
    for v in (p.AIRSPEED_MIN, p.AIRSPEED_MAX, p.WP_RADIUS, p.WP_LOITER_RAD):
        assert v == int(v)
    assert max(5.0, s.limits.v_min_m_s) <= p.AIRSPEED_MIN  # ArduPlane's own floor
    assert s.limits.v_max_m_s >= p.AIRSPEED_MAX
    assert p.AIRSPEED_MIN <= p.AIRSPEED_CRUISE <= p.AIRSPEED_MAX
    assert 1.5 * s.limits.min_turn_radius_m <= p.WP_LOITER_RAD


def test_held_speeds_raise_v_min_above_airspeed_min_only_where_needed():
    paper = load_scenario("paper_strike")  # v_min 10 ft/s = 3.05 m/s, AIRSPEED_MIN 5
    held = paper.held_by_arduplane()
    assert held.limits.v_min_m_s == pytest.approx(HELD_SPEED_FACTOR * 5.0)
    assert held.limits.v_max_m_s == paper.limits.v_max_m_s
    assert all(a.start_speed_m_s >= held.limits.v_min_m_s for a in held.aircraft)
    for a, b in zip(paper.aircraft, held.aircraft, strict=True):  # the same ArduPlanes
        p, q = paper.arduplane_params(a), held.arduplane_params(b)
        assert dataclasses.replace(p, AIRSPEED_CRUISE=0) == dataclasses.replace(
            q, AIRSPEED_CRUISE=0)
    sitl = load_scenario("sitl_strike")  # v_min 14, AIRSPEED_MIN 10
    assert sitl.held_by_arduplane().limits.v_min_m_s == pytest.approx(
        max(14.0, HELD_SPEED_FACTOR * 10.0))
    slower = dataclasses.replace(sitl, arduplane={**sitl.arduplane, "AIRSPEED_MIN": 9.0})
    assert HELD_SPEED_FACTOR * 9.0 < 14.0 and slower.held_by_arduplane() is slower
    slow = dataclasses.replace(paper, limits=dataclasses.replace(paper.limits, v_max_m_s=6.0))
    with pytest.raises(ScenarioError, match="ArduPlane holds no speed below v_max"):
        slow.held_by_arduplane()
