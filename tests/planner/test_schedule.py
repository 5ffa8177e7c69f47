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


def test_a_slack_in_the_gap_of_a_narrow_speed_band_is_burnt_on_a_wider_circle(paper_scenario):
    """v in [6, 9] m/s (v_min > v_max / 2): one minimum-radius orbit lasts 8.1–12.2 s, two
    16.2–24.3 s, so a 14 s slack fits neither, and a 40 m transit slowed by what one fast
    orbit leaves is below v_min. One orbit on a wider circle, free of the keep-outs, at mid
    speed burns it exactly."""
    import dataclasses

    from shapely.geometry import Point

    lim = dataclasses.replace(paper_scenario.limits, v_min_m_s=6.0)
    sc = dataclasses.replace(paper_scenario, limits=lim)
    r = lim.min_turn_radius_m
    ct_fast, ct_slow = 2 * math.pi * r / lim.v_max_m_s, 2 * math.pi * r / lim.v_min_m_s
    slack = 14.0
    assert ct_slow < slack < 2 * ct_fast  # the gap between one and two orbits
    lead = 40.0 + slack * lim.v_max_m_s
    lengths = {"A1": lead, "A2": 40.0, "A3": lead}
    rest = slack - ct_fast  # after one fast orbit, for a transit of 40 m at >= v_min
    assert 40.0 / (40.0 / lim.v_max_m_s + rest) < lim.v_min_m_s
    a2 = make_schedule(sc, lengths).slot("A2")
    o = a2.orbit
    assert a2.status == "ok" and o.count == 1 and o.radius_m > r
    assert o.time_s == pytest.approx(slack)
    assert 2 * math.pi * o.radius_m / o.speed_m_s == pytest.approx(slack)  # flown at its speed
    assert lim.v_min_m_s <= o.speed_m_s <= lim.v_max_m_s
    disk = Point(o.center_m).buffer(o.radius_m * (1 - 1e-9))
    assert sc.domain.contains(disk) and not disk.intersects(sc.keepout_union)
    start = next(a for a in sc.aircraft if a.id == "A2").start_m
    assert math.dist(o.center_m, start) == pytest.approx(o.radius_m)  # through the start


def test_a_gap_no_wider_circle_fits_is_burnt_by_slow_orbits_and_a_slower_transit():
    """The speeds ArduPlane holds in a city: v in [6, 9] m/s, a 14 s slack in the gap between
    one and two minimum-radius orbits (8.0–12.0 s, 16.0–24.0 s), a 40 m transit too short to
    take what one fast orbit leaves, and no room for a wider circle (the domain's west edge
    on one side, a building on the other). One orbit at v_min leaves 2 s: the transit flies
    them."""
    from factories import craft, open_scenario
    from salvo.scenario import parse_scenario

    building = [[-59, -50], [-45, -50], [-45, 50], [-59, 50]]
    sc = parse_scenario(open_scenario(
        target=[[90, 90], [110, 90], [100, 110]], keepouts=[building], v=(6.0, 9.0),
        aircraft=[craft("A1", (200, -50), 90, 0, speed=9.0),
                  craft("A2", (-85, 0), 90, 1, speed=9.0)]), path="gap.toml")
    lim = sc.limits
    r = lim.min_turn_radius_m
    ct_fast, ct_slow = 2 * math.pi * r / lim.v_max_m_s, 2 * math.pi * r / lim.v_min_m_s
    slack = 14.0
    assert ct_slow < slack < 2 * ct_fast
    assert 40.0 / (40.0 / lim.v_max_m_s + slack - ct_fast) < lim.v_min_m_s
    a2 = make_schedule(sc, {"A1": 40.0 + slack * lim.v_max_m_s, "A2": 40.0}).slot("A2")
    o = a2.orbit
    assert a2.status == "slow_transit" and o.count == 1 and o.radius_m == pytest.approx(r)
    assert o.speed_m_s == pytest.approx(lim.v_min_m_s)
    assert o.time_s == pytest.approx(ct_slow)
    assert o.time_s + a2.transit_time_s == pytest.approx(a2.arrival_time_s)
    assert a2.transit_speed_m_s == pytest.approx(40.0 / a2.transit_time_s)
    assert lim.v_min_m_s <= a2.transit_speed_m_s <= lim.v_max_m_s


def test_a_margin_wider_than_the_band_is_capped_at_v_min(paper_scenario):
    """ArduPlane's held band, v in [7.25, 9] m/s, and the check's 30 % margin: a transit at
    1.3 × its minimum time would be flown at 6.9 m/s, below v_min. Each transit is planned no
    slower than v_min; the arrival still holds for all."""
    import dataclasses

    lim = dataclasses.replace(paper_scenario.limits, v_min_m_s=7.25, v_max_m_s=9.0)
    sc = dataclasses.replace(paper_scenario, limits=lim)
    lengths = {"A1": 500.0, "A2": 300.0, "A3": 200.0}
    sched = make_schedule(sc, lengths, margin=0.3)
    assert sched.lead_id == "A1"
    assert sched.arrival_time_s == pytest.approx(500.0 / 7.25)
    for s in sched.slots:
        assert s.status != "infeasible", s
        assert lim.v_min_m_s - 1e-9 <= s.transit_length_m / s.transit_time_s <= lim.v_max_m_s
        assert s.orbit.time_s + s.transit_time_s == pytest.approx(sched.arrival_time_s)
    # a wide band keeps the whole margin
    wide = make_schedule(paper_scenario, lengths, margin=0.3)
    assert wide.arrival_time_s == pytest.approx(1.3 * 500.0 / paper_scenario.limits.v_max_m_s)


def test_a_slack_no_orbit_count_fits_delays_the_arrival_and_keeps_every_margin(
        paper_scenario):
    """v in [7.25, 9] m/s, margin 0.3 (capped at the band): at the earliest arrival A2 is
    left 5.5 s of slack, less than one orbit (8.0 s at v_max), and its transit is planned at
    v_min already. The arrival moves later — by less than two orbits at v_min — to where every
    aircraft burns its slack with orbits and flies its transit no faster than planned."""
    import dataclasses

    lim = dataclasses.replace(paper_scenario.limits, v_min_m_s=7.25, v_max_m_s=9.0)
    sc = dataclasses.replace(paper_scenario, limits=lim)
    circle = 2 * math.pi * lim.min_turn_radius_m
    lengths = {"A1": 500.0, "A2": 460.0, "A3": 200.0}
    planned = {k: min(1.3 * v / lim.v_max_m_s, v / lim.v_min_m_s) for k, v in lengths.items()}
    earliest = max(planned.values())
    assert 0 < earliest - planned["A2"] < circle / lim.v_max_m_s  # no orbit fits A2's slack
    sched = make_schedule(sc, lengths, margin=0.3)
    T = sched.arrival_time_s
    assert earliest < T <= earliest + 2 * circle / lim.v_min_m_s
    for s in sched.slots:
        assert s.status in ("ok", "slow_transit"), s
        assert s.transit_time_s >= planned[s.aircraft_id] - 1e-9  # the whole margin kept
        assert lim.v_min_m_s - 1e-9 <= s.transit_length_m / s.transit_time_s <= lim.v_max_m_s
        o = s.orbit
        assert o.time_s + s.transit_time_s == pytest.approx(T)
        if o.count:
            assert lim.v_min_m_s - 1e-9 <= o.speed_m_s <= lim.v_max_m_s + 1e-9
            assert o.speed_m_s * o.time_s == pytest.approx(o.count * 2 * math.pi * o.radius_m)


def test_a_slack_only_a_faster_transit_burns_spends_the_margin(paper_scenario, monkeypatch):
    """As above with no delay allowed: one orbit and a transit faster than the margin plans
    (but no faster than v_max) burn A2's 5.5 s."""
    import dataclasses

    import planner.schedule

    monkeypatch.setattr(planner.schedule, "MAX_DELAY_ORBITS", 0.0)
    lim = dataclasses.replace(paper_scenario.limits, v_min_m_s=7.25, v_max_m_s=9.0)
    sc = dataclasses.replace(paper_scenario, limits=lim)
    ct_fast = 2 * math.pi * lim.min_turn_radius_m / lim.v_max_m_s
    ct_slow = 2 * math.pi * lim.min_turn_radius_m / lim.v_min_m_s
    lengths = {"A1": 500.0, "A2": 460.0, "A3": 200.0}
    sched = make_schedule(sc, lengths, margin=0.3)
    T = sched.arrival_time_s
    assert T - 460.0 / lim.v_min_m_s < ct_fast  # no whole orbit in the planned slack
    a2 = sched.slot("A2")
    assert a2.status == "margin_spent" and a2.orbit.count >= 1
    assert a2.orbit.time_s + a2.transit_time_s == pytest.approx(T)
    k = a2.orbit.count
    assert k * ct_fast - 1e-9 <= a2.orbit.time_s <= k * ct_slow + 1e-9
    assert a2.orbit.speed_m_s == pytest.approx(k * 2 * math.pi * lim.min_turn_radius_m
                                               / a2.orbit.time_s)
    assert lim.v_min_m_s <= a2.transit_speed_m_s <= lim.v_max_m_s
    assert a2.transit_speed_m_s == pytest.approx(460.0 / a2.transit_time_s)


def test_an_aircraft_that_cannot_leave_an_orbit_turning_flies_its_slack_as_a_slower_transit(
        paper_scenario):
    """A2 has a slack of a whole orbit, but the optimal stage found no transit that starts
    from the orbit's turn (straight_start): it flies no orbit, its transit takes all the time
    to the common arrival — never below v_min. An aircraft whose slack a slower transit
    cannot take keeps its orbits."""
    lim = paper_scenario.limits
    ct_slow = 2 * math.pi * lim.min_turn_radius_m / lim.v_min_m_s
    lengths = {"A1": 400.0, "A2": 300.0, "A3": 100.0}
    plain = make_schedule(paper_scenario, lengths)
    assert plain.slot("A2").orbit.count >= 1
    sched = make_schedule(paper_scenario, lengths, straight_start={"A2", "A3"})
    T = sched.arrival_time_s
    assert pytest.approx(plain.arrival_time_s) == T
    a2 = sched.slot("A2")
    assert a2.orbit.count == 0 and a2.orbit.time_s == 0.0
    assert a2.transit_time_s == pytest.approx(T)
    assert lim.v_min_m_s <= 300.0 / a2.transit_time_s <= lim.v_max_m_s
    a3 = sched.slot("A3")  # 100 m in T would be below v_min: it orbits
    assert lim.v_min_m_s > 100.0 / T and a3.orbit.count >= 1
    assert a3.orbit.time_s + a3.transit_time_s == pytest.approx(T)
    assert T - 100.0 / lim.v_max_m_s > ct_slow  # more than one slow orbit of slack
