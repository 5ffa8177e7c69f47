"""Schedule stage: a common arrival time, and orbits that burn each aircraft's slack.

The aircraft with the longest transit (aircraft 1 in the paper) sets the arrival time and flies
no orbit. Every other aircraft n has slack td_n = T − transit_n, consumed by k whole orbits of
fixed radius r (the minimum turn radius at v_max, so any orbit speed is flyable) through its
start pose: k is the smallest count with k·ct(v_max) ≤ td_n ≤ k·ct(v_min), ct(v) = 2πr/v, and
the orbit speed is k·2πr/td_n. Fallback where no k fits (td_n < ct(v_max), or a gap when
v_min > v_max/2): the largest k with k·ct(v_max) ≤ td_n flown at v_max, and the remainder
absorbed by flying the transit slower, v = L/(L/v_max + rest) ≥ v_min; if even that fails,
k orbits on a wider circle at mid speed where one is free (`_wide_slot`), else the k orbits at
v_min and the transit flown in the smaller rest (a narrow band, e.g. the speeds ArduPlane
holds, in a city where no wider circle fits), else k orbits and a transit faster than the
timing margin plans (`_margin_spent`), else the slot's status says so. Where the last two
would be needed (a narrow band's gaps: ArduPlane's held speeds), the common arrival is first
moved later, by up to MAX_DELAY_ORBITS orbits at v_min, to the first instant at which every
aircraft keeps its whole margin. An aircraft the optimal stage cannot start turning (its
orbit's exit would be a heading-rate step) flies its slack as a slower transit where it can
(`straight_start`). The orbit side
(left/ccw or right/cw) is the one whose circle lies in free space and the domain; where both
do, the side the transit first turns to (the aircraft leaves the orbit still turning that way,
so it need not reverse its turn at once).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Set
from dataclasses import dataclass

from shapely.geometry import Point

from salvo.planfile import Orbit  # the plan file's record: the planner writes what it reads
from salvo.scenario import Aircraft, Scenario, orbit_centers

#: the common arrival is delayed by up to this many orbits at v_min where that lets every
#: aircraft keep its whole timing margin (a narrow speed band has slacks no orbit count fits)
MAX_DELAY_ORBITS = 2.0
#: a delayed arrival gives one aircraft whole orbits this far into the band below v_max
DELAY_ORBIT_INSET = 0.25
#: slot statuses that spend the timing margin or fail
_SPENT = ("margin_spent", "infeasible")


@dataclass(frozen=True)
class Slot:
    """One aircraft's timing: orbit, then transit of `transit_length_m` at constant speed."""

    aircraft_id: str
    orbit: Orbit
    transit_length_m: float
    transit_time_s: float
    transit_speed_m_s: float
    arrival_time_s: float
    #: "ok", "slow_transit" (fallback used), "margin_spent" (transit faster than the timing
    #: margin plans) or "infeasible"
    status: str = "ok"


@dataclass(frozen=True)
class Schedule:
    """Common arrival time [s] and one slot per aircraft (scenario order)."""

    arrival_time_s: float
    lead_id: str
    slots: tuple[Slot, ...]
    margin: float = 0.0

    def slot(self, aircraft_id: str) -> Slot:
        return next(s for s in self.slots if s.aircraft_id == aircraft_id)


def make_schedule(scenario: Scenario, transit_length_m: Mapping[str, float], *,
                  min_transit_time_s: Mapping[str, float] | None = None,
                  arrival_time_s: float | None = None,
                  first_turn: Mapping[str, str] | None = None,
                  margin: float = 0.0, straight_start: Set[str] = frozenset()) -> Schedule:
    """Orbit counts and speeds so that every aircraft arrives at one instant.

    transit_length_m: per aircraft id, the transit path length [m]. min_transit_time_s: the
    shortest transit each aircraft can fly [s] (default length / v_max; the optimal stage
    passes its minimum-time solutions). arrival_time_s: force a later common arrival [s].
    first_turn: per aircraft, "ccw" or "cw", the way its transit turns first (orbit side
    preferred where both fit; default "ccw"). margin: timing margin: every aircraft's transit
    is planned (1 + margin) times its minimum time (orbits burn the rest of the slack), so
    every aircraft flies below its limits and can speed up against disturbances (0 = the
    paper's: transits at minimum time) — but never slower than v_min on average (its length
    / v_min): in a narrow band (ArduPlane's held speeds, v_max / v_min = 1.24) the margin is
    what the band holds. straight_start: aircraft whose transit cannot start from an orbit's
    turn (the optimal stage found none): they burn their slack by a slower transit, no
    orbit, wherever that is no slower than v_min.
    """
    lim = scenario.limits
    if min_transit_time_s is None:
        min_transit_time_s = {k: v / lim.v_max_m_s for k, v in transit_length_m.items()}
    if margin < 0:
        raise ValueError(f"timing margin {margin:g} must be >= 0")
    # every transit is planned (1 + margin) times its minimum, so every aircraft — not only
    # the lead — flies below its limits and has speed in hand (a headwind on a final straight)
    planned = {k: planned_transit_s(v, transit_length_m[k], margin, lim)
               for k, v in min_transit_time_s.items()}
    lead = max(scenario.aircraft, key=lambda a: planned[a.id])
    radius = lim.min_turn_radius_m
    first_turn = first_turn or {}

    def slots_at(T):
        return tuple(_slot(scenario, a, transit_length_m[a.id], planned[a.id], T, radius,
                           first_turn.get(a.id, "ccw"), min_transit_time_s[a.id],
                           a.id in straight_start)
                     for a in scenario.aircraft)

    earliest = max(planned[lead.id], arrival_time_s or 0.0)
    T, slots = earliest, slots_at(earliest)
    if any(s.status in _SPENT for s in slots):
        # a later arrival at which every slack is burnt with the whole margin kept: the
        # first where some aircraft's slack is a whole number of orbits DELAY_ORBIT_INSET
        # into the band below v_max (not at its edge: an orbit flown at v_max throughout,
        # from a slower start, is not flyable)
        v = lim.v_max_m_s - DELAY_ORBIT_INSET * (lim.v_max_m_s - lim.v_min_m_s)
        circle = 2 * math.pi * radius / v
        latest = earliest + MAX_DELAY_ORBITS * 2 * math.pi * radius / lim.v_min_m_s
        later = sorted({p + k * circle for p in planned.values()
                        for k in range(1, math.ceil((latest - p) / circle) + 1)
                        if earliest < p + k * circle <= latest})
        for t in later:
            found = slots_at(t)
            if not any(s.status in _SPENT for s in found):
                T, slots = t, found
                break
    return Schedule(T, lead.id, slots, margin)


def planned_transit_s(min_time_s: float, length_m: float, margin: float, limits) -> float:
    """The transit time [s] planned for a minimum time with a timing margin: (1 + margin) ×
    the minimum, but no slower than the transit's length at v_min."""
    return min(min_time_s * (1.0 + margin), max(min_time_s, length_m / limits.v_min_m_s))


def orbit_side(scenario: Scenario, aircraft: Aircraft, radius_m: float,
               prefer: str = "ccw") -> tuple[str, tuple]:
    """(direction, centre) of the orbit circle through the start pose that fits in free space,
    `prefer` first; ("none", ccw centre) when neither fits."""
    centers = orbit_centers(aircraft.start_m, aircraft.start_heading_rad, radius_m)
    for direction in (prefer, "cw" if prefer == "ccw" else "ccw"):
        disk = Point(centers[direction]).buffer(radius_m * (1 - 1e-9), quad_segs=32)
        if scenario.domain.contains(disk) and not disk.intersects(scenario.keepout_union) \
                and not disk.intersects(scenario.target):
            return direction, centers[direction]
    return "none", centers["ccw"]


def first_turn_of(seed) -> str:
    """"ccw" or "cw": the way a seed (planner.dubins.Seed) turns first ("ccw" if straight)."""
    arcs = [g.curvature_1_m for g in seed.segments if g.curvature_1_m != 0]
    return "cw" if arcs and arcs[0] < 0 else "ccw"


def _slot(scenario: Scenario, a: Aircraft, length: float, t_min: float, T: float,
          radius: float, prefer: str, t_fastest: float, straight: bool = False) -> Slot:
    lim = scenario.limits
    slack = max(T - t_min, 0.0)
    circle = 2 * math.pi * radius
    ct_fast, ct_slow = circle / lim.v_max_m_s, circle / lim.v_min_m_s
    direction, center = orbit_side(scenario, a, radius, prefer)
    if slack <= 1e-9:
        orbit = Orbit(0, 0.0, center, radius, direction, lim.v_max_m_s)
        return Slot(a.id, orbit, length, t_min, length / t_min, T)
    if straight and length / T >= lim.v_min_m_s - 1e-9:  # no orbit: the transit takes it all
        return _slow_transit(a, length, T, 0, ct_fast, lim.v_max_m_s, center, radius,
                             direction)
    k_lo = max(1, math.ceil(slack / ct_slow - 1e-12))
    if k_lo * ct_fast <= slack + 1e-12 and direction != "none":
        orbit = Orbit(k_lo, slack, center, radius, direction, k_lo * circle / slack)
        return Slot(a.id, orbit, length, t_min, length / t_min, T)
    k = math.floor(slack / ct_fast + 1e-12) if direction != "none" else 0
    slow = _slow_transit(a, length, T, k, ct_fast, lim.v_max_m_s, center, radius, direction)
    if slow.transit_speed_m_s >= lim.v_min_m_s - 1e-9:
        return slow
    # a narrow speed band: k orbits on a wider circle, else the k orbits as slow as v_min so
    # that the transit is left less of the slack (in a city a wider circle seldom fits)
    slowest = _slow_transit(a, length, T, k, ct_slow, lim.v_min_m_s, center, radius, direction)
    return _wide_slot(scenario, a, length, t_min, T, max(k, 1), prefer) or (
        slowest if k and slowest.transit_speed_m_s >= lim.v_min_m_s - 1e-9
        else _margin_spent(a, length, T, t_min, t_fastest, ct_fast, ct_slow, center, radius,
                           direction) or dataclasses.replace(slow, status="infeasible"))


def _margin_spent(a: Aircraft, length: float, T: float, t_planned: float, t_fastest: float,
                  ct_fast: float, ct_slow: float, center, radius: float,
                  direction: str) -> Slot | None:
    """The slack burnt by k orbits (k·ct_fast ≤ orbit time ≤ k·ct_slow) and a transit faster
    than its timing margin plans, no faster than its minimum time: the k that spends the
    least of the margin (status "margin_spent"); None where no k fits either."""
    if direction == "none":
        return None
    best = None
    for k in range(1, int(T // ct_fast) + 1):
        transit = min(T - k * ct_fast, t_planned)
        if transit >= max(T - k * ct_slow, t_fastest) - 1e-9 and transit > 0 \
                and (best is None or transit > best[1]):
            best = (k, transit)
    if best is None:
        return None
    k, transit = best
    orbit = Orbit(k, T - transit, center, radius, direction,
                  k * 2 * math.pi * radius / (T - transit))
    return Slot(a.id, orbit, length, transit, length / transit, T, "margin_spent")


def _slow_transit(a: Aircraft, length: float, T: float, k: int, circle_time_s: float,
                  orbit_speed_m_s: float, center, radius: float, direction: str) -> Slot:
    """k orbits of circle_time_s each at orbit_speed_m_s, the transit flown in the rest."""
    transit_time = T - k * circle_time_s
    orbit = Orbit(k, k * circle_time_s, center, radius, direction, orbit_speed_m_s)
    return Slot(a.id, orbit, length, transit_time, length / transit_time, T, "slow_transit")


def _wide_slot(scenario: Scenario, a: Aircraft, length: float, t_min: float, T: float,
               k: int, prefer: str) -> Slot | None:
    """A slack no count of minimum-radius orbits nor a slower transit absorbs (a narrow speed
    band, v_min > v_max / 2): k orbits on a wider circle flown at mid speed, r' = td·v/(2πk)
    (wider than r wherever k orbits at v_min are too short), where such a circle is free;
    None where it is not or the slack is shorter than one orbit at v_max."""
    lim = scenario.limits
    slack = T - t_min
    v = 0.5 * (lim.v_min_m_s + lim.v_max_m_s)
    radius = slack * v / (2 * math.pi * k)
    if radius < lim.min_turn_radius_m:
        return None
    direction, center = orbit_side(scenario, a, radius, prefer)
    if direction == "none":
        return None
    return Slot(a.id, Orbit(k, slack, center, radius, direction, v), length, t_min,
                length / t_min, T)
