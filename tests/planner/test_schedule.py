"""Schedule stage: one arrival instant; slack burnt by the smallest whole number of orbits."""

import math

import pytest

from planner.schedule import make_schedule


def test_reference_schedule(paper_scenario, paper_plan):
    sched = paper_plan.schedule
    lim = paper_scenario.limits
    ct = 2 * math.pi * lim.min_turn_radius_m
    assert sched.lead_id == "A1"
    for ap in paper_plan.aircraft:
        slot = ap.slot
        assert slot.orbit.time_s + slot.transit_time_s == pytest.approx(sched.arrival_time_s,
                                                                        abs=1e-9)
        if slot.aircraft_id == sched.lead_id:
            assert slot.orbit.count == 0
            continue
        k, slack = slot.orbit.count, slot.orbit.time_s
        assert k * ct / lim.v_max_m_s <= slack + 1e-9 <= k * ct / lim.v_min_m_s + 2e-9
        assert k == 1 or not ((k - 1) * ct / lim.v_max_m_s <= slack
                              <= (k - 1) * ct / lim.v_min_m_s)
        assert lim.v_min_m_s <= slot.orbit.speed_m_s <= lim.v_max_m_s
        assert slot.orbit.speed_m_s == pytest.approx(k * ct / slack)


def test_orbits_lie_in_free_space(paper_scenario, paper_plan):
    from shapely.geometry import Point

    for ap in paper_plan.aircraft:
        o = ap.slot.orbit
        if o.count:
            disk = Point(o.center_m).buffer(o.radius_m * (1 - 1e-9))
            assert paper_scenario.domain.contains(disk)
            assert not disk.intersects(paper_scenario.keepout_union)


def test_slack_below_one_fast_orbit_falls_back_to_a_slower_transit(paper_scenario):
    lim = paper_scenario.limits
    ct_fast = 2 * math.pi * lim.min_turn_radius_m / lim.v_max_m_s
    lengths = {"A1": 400.0, "A2": 400.0 - 0.5 * ct_fast * lim.v_max_m_s, "A3": 200.0}
    sched = make_schedule(paper_scenario, lengths)
    a2 = sched.slot("A2")
    assert a2.orbit.count == 0 and a2.status == "slow_transit"
    assert a2.transit_time_s == pytest.approx(sched.arrival_time_s)
    assert a2.transit_speed_m_s == pytest.approx(lengths["A2"] / sched.arrival_time_s)
    assert a2.transit_speed_m_s >= lim.v_min_m_s


def test_forced_later_arrival(paper_scenario):
    sched = make_schedule(paper_scenario, {"A1": 400.0, "A2": 300.0, "A3": 200.0},
                          arrival_time_s=80.0)
    assert sched.arrival_time_s == 80.0
    assert all(s.orbit.time_s + s.transit_time_s == pytest.approx(80.0) for s in sched.slots)
