"""The optimal stage for all aircraft: common arrival time, re-derived orbits, assembly.

1. Every aircraft's minimum-time transit (OCP 2). The seed times are only estimates (the
   seed turns instantly), so the common arrival T is the largest *optimal* minimum time.
2. planner.schedule.make_schedule re-derives the orbit counts from these times: each orbit
   burns the aircraft's whole slack whenever some k fits, so that aircraft's transit is its
   minimum-time solution as is — no aircraft is ever handed a transit shorter than it can fly.
3. Where no orbit count fits (the schedule's "slow_transit" fallback), the transit is re-solved
   with orbit time + transit time = T as an *equality constraint* and a small normalised
   control-effort cost. The paper minimises |t_f1 − t_fn| instead; that objective is
   non-smooth at its optimum and leaves a whole manifold of minimisers (singular Hessian),
   whereas the equality plus a strictly convex effort term is smooth and has a regular, unique
   optimum, so IPOPT converges fast and deterministically.
4. OCP 1 for every scheduled orbit, then each trajectory is assembled (orbit, then transit,
   t = 0 at the common release) from the re-integrated solutions.

CasADi solver calls do not run in parallel under the GIL (measured: two threads are slower
than one), so the aircraft's first minimum-time transits, which are independent, are solved
in forked worker processes (planner.ocp.parallel); results never depend on order or place.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from planner.ocp import collocation, orbit_nlp
from planner.ocp.parallel import fork_map, workers
from planner.ocp.problem import WALL_MARGIN_M, orbit_problem, transit_problem
from planner.ocp.transit import Leg, orbit_leg, transit_leg
from planner.planrecord import Plan
from planner.schedule import (
    Orbit,
    Slot,
    first_turn_of,
    make_schedule,
    orbit_side,
    planned_transit_s,
)
from planner.trajectory import Trajectory

#: output sampling of the optimal trajectories [Hz]
RATE_HZ = 10.0
#: an orbit's exit speed may differ this much from the one its transit was solved with [m/s]
EXIT_SPEED_TOL_M_S = 0.3
#: planned arrivals must agree to this [s]
ARRIVAL_TOL_S = 1e-3
#: circles this much shorter than the least flyable distance are not solved [m]: far above
#: what IPOPT's constraint tolerance (1e-4 per defect) could let a solve make up
SHORT_MARGIN_M = 0.5
#: solvers built in worker processes but not in this one, as (build function, its
#: arguments): transit structures and orbit sizes (see `optimize`)
_PENDING: list = []


@dataclass(frozen=True, eq=False)
class OptimalResult:
    """status: "ok" or the failure kind; plan: the optimal Plan (None on failure);
    failures: one line per failed OCP; stats: solve times and iterations per aircraft."""

    status: str
    plan: Plan | None
    failures: list[str] = field(default_factory=list)
    stats: dict = field(default_factory=dict)


def optimize(heuristic: Plan, *, time_limit_s: float | None = None) -> OptimalResult:
    """The optimal stage on top of a heuristic plan (stage "seed")."""
    # A worker's solvers die with it: build here what the last optimisation's workers built,
    # so that a process that plans again (a re-planning loop) forks workers with warm solvers.
    for build, args in _PENDING:
        build(*args)
    _PENDING.clear()
    t_start = time.perf_counter()
    deadline = None if time_limit_s is None else t_start + time_limit_s
    sc = heuristic.scenario
    keepouts = sc.keepout_union
    opts = {"keepouts": keepouts, "time_limit_s": time_limit_s, "deadline": deadline}
    problems, fastest, turning, schedule, failures = _min_time_legs(heuristic, opts)
    if failures:
        return _failed([*fastest.values(), *(leg for _, leg in turning.values())], failures,
                       t_start)
    transits, orbits, slots, todo = {}, {}, {}, []
    for slot in schedule.slots:
        i = slot.aircraft_id
        if slot.status == "infeasible":
            failures.append(f"{i}: schedule infeasible (slack not absorbable by orbits or a "
                            "slower transit)")
            continue
        straight = (problems[i], fastest[i]) if i in fastest else turning[i]
        problem, quickest = turning.get(i, straight) if slot.orbit.count else straight
        fastest[i] = quickest
        problems[i] = problem
        todo.append(slot)

    def slower(slot):
        return slot.transit_time_s - fastest[slot.aircraft_id].solution.duration_s > 1e-9

    def finish(slot):  # an aircraft's fixed-time transit (None: its quickest) and orbit
        i = slot.aircraft_id
        transit = orbit = None
        if slower(slot):
            transit = transit_leg(problems[i], transit_time_s=slot.transit_time_s,
                                  warm=fastest[i].solution, **opts)
        if slot.orbit.count:
            ac = next(ap.aircraft for ap in heuristic.aircraft if ap.aircraft.id == i)
            orbit, slot = _orbit(ac, slot, problems[i].start.speed_m_s, sc.limits, keepouts,
                                 time_limit_s, deadline)
        return transit, orbit, slot

    work = [slot for slot in todo if slower(slot) or slot.orbit.count]
    done = dict(zip([slot.aircraft_id for slot in work], _in_workers(finish, work),
                    strict=True))
    for slot in todo:
        i = slot.aircraft_id
        transit, orbit, slot = done.get(i, (None, None, slot))
        transits[i] = fastest[i] if transit is None else transit
        if orbit is not None:
            orbits[i], slots[i] = orbit, slot
    legs = [*transits.values(), *orbits.values()]
    failures += [leg.message() for leg in legs if not leg.ok]
    if failures:
        return _failed([*fastest.values(), *legs], failures, t_start)
    schedule = dataclasses.replace(schedule, slots=tuple(slots.get(s.aircraft_id, s)
                                                         for s in schedule.slots))
    aircraft, arrivals = [], {}
    for ap in heuristic.aircraft:
        i = ap.aircraft.id
        slot = schedule.slot(i)
        traj = _trajectory(orbits.get(i), transits[i], fastest[i], slot.orbit.count,
                           1 if slot.orbit.direction == "ccw" else -1)
        arrivals[i] = traj.stats["arrival_time_s"]
        aircraft.append(dataclasses.replace(ap, corridor=problems[i].corridor, slot=slot,
                                            trajectory=traj))
    spread = max(arrivals.values()) - min(arrivals.values())
    if spread > ARRIVAL_TOL_S:
        return OptimalResult("arrival_mismatch", None,
                             [f"planned arrivals differ by {spread:.3g} s"], {})
    elapsed = time.perf_counter() - t_start
    timings = {**heuristic.timings_s, "optimal": elapsed}
    plan = dataclasses.replace(heuristic, stage="optimal", schedule=schedule,
                               aircraft=tuple(aircraft), status="ok", timings_s=timings)
    return OptimalResult("ok", plan, [], _stats([*fastest.values(), *legs], elapsed))


def _min_time_legs(heuristic: Plan, opts: dict):
    """Minimum-time transits and the schedule they give: (straight problems, straight legs,
    turning (problem, leg) by aircraft, schedule, failures).

    Leaving an orbit an aircraft still turns at ±v/r (θ̇ is continuous, γ is bounded), so an
    aircraft that orbits flies its transit from that state, and one that does not from
    straight flight. Who orbits follows from the minimum times, so: solve each aircraft in the
    state the heuristic schedule predicts, re-derive the schedule, and solve what it asks for
    that is still missing, until nothing is (at most 3 rounds). An aircraft whose straight
    start leaves time for an orbit but whose turning start is too slow to leave any stays on
    its straight start (`dropped`) and burns its slack by a slower transit; it would otherwise
    flip between the two each round. Where the turning start does
    not solve (a narrow street leaves no room to unwind the turn under the γ limit), the
    aircraft keeps the straight start: its trajectory then has a heading-rate step at the orbit
    exit, reported as `orbit_exit_rate_step_rad_s`.

    Recovery: where the straight start does not solve (from θ̇ = 0 the first turn of the
    seed is too wide under the γ limit for a wall near the start) and the aircraft has no
    orbit, it holds one orbit at v_max on the side it first turns to, if that circle fits
    (`held`): its transit starts turning, and the common arrival moves late enough for it.
    """
    sc = heuristic.scenario
    by_id = {ap.aircraft.id: ap for ap in heuristic.aircraft}
    problems, fastest, turning, tried, held = {}, {}, {}, {}, {}
    dropped: set = set()  # orbit dropped: its turning start leaves no time for one
    margin = heuristic.schedule.margin
    wall = max(WALL_MARGIN_M, sc.extra_clearance_m)  # the tracking margin's share

    def exit_of(i, orbit):
        return exit_speed(by_id[i].aircraft, orbit, margin, sc.limits)

    def solve_straight(i):
        problems[i] = transit_problem(by_id[i].aircraft, by_id[i].corridor, by_id[i].seed,
                                      sc.limits, mesh=heuristic.mesh, wall_margin_m=wall)
        fastest[i] = transit_leg(problems[i], **opts)
        if not fastest[i].ok and i not in wanted and i not in held:
            orbit = _holding_orbit(sc, by_id[i])
            if orbit is not None:
                solve_turning(i, orbit)
                if i in turning:
                    held[i] = orbit

    def solve_turning(i, orbit):
        ap = by_id[i]
        sign = 1.0 if orbit.direction == "ccw" else -1.0
        v = exit_of(i, orbit)
        problem = transit_problem(ap.aircraft, ap.corridor, ap.seed, sc.limits,
                                  mesh=heuristic.mesh, wall_margin_m=wall,
                                  start_heading_rate_rad_s=sign * v / orbit.radius_m,
                                  start_speed_m_s=v)
        # a held aircraft's straight leg is dropped (`fastest`), its problem kept: no warm
        same = i in fastest and np.array_equal(problem.triangles_m, problems[i].triangles_m)
        leg = transit_leg(problem, warm=fastest[i].solution if same else None, **opts)
        tried[i] = v
        if leg.ok:
            turning[i] = (problem, leg)
        elif i not in fastest:
            solve_straight(i)

    wanted = {s.aircraft_id: s.orbit for s in heuristic.schedule.slots
              if s.orbit.count and s.orbit.direction != "none"}
    def stale(i):  # not tried yet, or with an exit speed the schedule no longer gives
        return i not in tried or abs(tried[i] - exit_of(i, wanted[i])) > EXIT_SPEED_TOL_M_S

    def first_round(i):  # what the first round below does for aircraft i
        if i in wanted:
            solve_turning(i, wanted[i])
        else:
            solve_straight(i)
        return problems.get(i), fastest.get(i), turning.get(i), tried.get(i), held.get(i)

    ids = [ap.aircraft.id for ap in heuristic.aircraft]
    phases = [len(by_id[i].corridor.triangles) for i in ids]  # the solves' costs, roughly
    for i, found in zip(ids, _in_workers(first_round, ids, phases), strict=True):
        for table, value in zip((problems, fastest, turning, tried, held), found,
                                strict=True):
            if value is not None:
                table[i] = value
    for _ in range(3):
        for ap in heuristic.aircraft:
            i = ap.aircraft.id
            if i in wanted and stale(i):
                solve_turning(i, wanted[i])
            elif i not in wanted and i not in fastest:
                solve_straight(i)
        failures = [leg.message() for i, leg in fastest.items() if not leg.ok and i not in held]
        if failures:
            return problems, fastest, turning, None, failures
        for i in held:
            fastest.pop(i, None)  # its straight start does not solve: it holds an orbit
        # an orbit whose exit no turning start solves from ends in a heading-rate step: such
        # an aircraft burns its slack by a slower transit instead where that is flyable
        unturnable = {i for i in tried if i not in turning and i not in held} | dropped
        schedule = _schedule(heuristic, fastest, turning, set(wanted) | set(held), held,
                             unturnable)
        now = {s.aircraft_id: s.orbit for s in schedule.slots if s.orbit.count}
        # sent to orbit by its straight-start time, but its turning start is so much slower
        # that no orbit fits: it would flip between the two each round; it flies straight
        dropped |= {i for i in wanted if i in turning and i not in held and i not in now}
        same = set(now) == set(wanted)
        wanted = now
        if same and not any(stale(i) for i in now):
            break
    return problems, fastest, turning, schedule, []


def _in_workers(fn, items, costs=None) -> list:
    """[fn(item) for item in items] in worker processes (planner.ocp.parallel; costs: each
    item's, estimated); the solvers they built are noted in _PENDING."""

    def job(item):
        transits, orbits = len(collocation.BUILT), len(orbit_nlp.BUILT)
        result = fn(item)
        return result, [*((collocation.solver_for, (s,)) for s in collocation.BUILT[transits:]),
                        *((orbit_nlp.solver_for, key) for key in orbit_nlp.BUILT[orbits:])]

    out = []
    for result, built in fork_map(job, items, costs=costs):
        if workers() > 1 and len(items) > 1:
            _PENDING.extend(b for b in built if b not in _PENDING)
        out.append(result)
    return out


def _schedule(heuristic: Plan, fastest: dict, turning: dict, orbiting: set,
              held: dict | None = None, unturnable: set = frozenset()):
    """The schedule from the minimum times: the turning-start time for an aircraft expected
    to orbit, the straight-start time otherwise (whichever exists). Aircraft that must hold
    (`held`: id → Orbit) get at least one orbit: the arrival is no earlier than their
    transit plus one circle at v_max."""
    sc = heuristic.scenario
    legs = {i: (turning[i][1] if i in turning and (i in orbiting or i not in fastest)
                else fastest[i]) for i in {*fastest, *turning}}
    margin = heuristic.schedule.margin
    arrival = max((planned_transit_s(legs[i].solution.duration_s, _length(legs[i]), margin,
                                     sc.limits) + o.time_s + 1e-6
                   for i, o in (held or {}).items()), default=None)
    return make_schedule(sc, {i: _length(leg) for i, leg in legs.items()},
                         min_transit_time_s={i: leg.solution.duration_s
                                             for i, leg in legs.items()},
                         arrival_time_s=arrival,
                         first_turn={ap.aircraft.id: first_turn_of(ap.seed)
                                     for ap in heuristic.aircraft},
                         margin=heuristic.schedule.margin, straight_start=unturnable)


def table(plan: Plan) -> str:
    """The paper's second table: aircraft, orbit time, transit time, arrival [s]."""
    rows = [f"{'aircraft':<10}{'orbit [s]':>12}{'transit [s]':>14}{'arrival [s]':>14}"]
    for ap in plan.aircraft:
        st = ap.trajectory.stats
        orbit = st.get("orbit_time_s", ap.slot.orbit.time_s)
        transit = st.get("transit_time_s", ap.slot.transit_time_s)
        rows.append(f"{ap.aircraft.id:<10}{orbit:>12.2f}{transit:>14.2f}"
                    f"{orbit + transit:>14.2f}")
    return "\n".join(rows)


def exit_speed(aircraft, orbit, margin: float, limits) -> float:
    """Speed [m/s] an aircraft leaves its orbit at. Without a timing margin the paper's: the
    start speed (the orbit returns to the start state). With one (a plan meant to be flown in
    wind), the orbit's mean speed, at least the middle of the speed range (a slow orbit may
    get another, faster circle from the optimal stage) and at most the start speed: the start
    speed v_max on the minimum-radius circle leaves no turn rate in hand, and unwinding that
    full-rate turn under the γ limit (θ̇max/γmax = 4.5 s with the paper's limits) swings the
    aircraft wide of its street before it can follow it."""
    v0 = aircraft.start_speed_m_s
    if margin <= 0:
        return v0
    return min(max(orbit.speed_m_s, 0.5 * (limits.v_min_m_s + limits.v_max_m_s)), v0)


def _orbit(aircraft, slot: Slot, exit_speed_m_s: float, limits, keepouts, time_limit_s,
           deadline) -> tuple[Leg, Slot]:
    """OCP 1 for the slot's orbit, left at `exit_speed_m_s` [m/s]. The schedule's count
    ignores the deceleration from the start speed (and back to the exit speed), so k slow
    circles can be unflyable (k·2πr too short to burn the time at v_min after slowing down);
    then one more, faster circle, while (k+1)·ct(v_max) fits. Circles shorter than the least
    distance flyable in the time (by `SHORT_MARGIN_M`) are not solved: IPOPT took 24-42
    iterations to call them infeasible (paper_strike: 7-8 for the circles that follow)."""
    orbit = slot.orbit
    while True:
        problem = orbit_problem(aircraft, orbit, limits, exit_speed_m_s=exit_speed_m_s)
        more = dataclasses.replace(orbit, count=orbit.count + 1,
                                   speed_m_s=(orbit.count + 1) * 2 * math.pi * orbit.radius_m
                                   / orbit.time_s)
        least = orbit_nlp.shortest_flight_m(problem)
        if (more.speed_m_s <= limits.v_max_m_s and least is not None
                and 2 * math.pi * orbit.radius_m * orbit.count < least - SHORT_MARGIN_M):
            orbit = more
            continue
        leg = orbit_leg(problem, keepouts=keepouts, time_limit_s=time_limit_s,
                        deadline=deadline)
        if leg.ok or more.speed_m_s > limits.v_max_m_s:
            return leg, dataclasses.replace(slot, orbit=orbit)
        orbit = more


def _holding_orbit(scenario, ap) -> Orbit | None:
    """One circle at v_max through the start pose on the side the seed first turns to (the
    other if only that fits); None when neither fits."""
    radius = scenario.limits.min_turn_radius_m
    direction, centre = orbit_side(scenario, ap.aircraft, radius, first_turn_of(ap.seed))
    if direction == "none":
        return None
    v = scenario.limits.v_max_m_s
    return Orbit(1, 2 * math.pi * radius / v, centre, radius, direction, v)


def _length(leg: Leg) -> float:
    d = leg.dense
    return float(np.hypot(np.diff(d.x_m), np.diff(d.y_m)).sum())


def _trajectory(orbit: Leg | None, transit: Leg, fastest: Leg, turns: int,
                sign: int) -> Trajectory:
    """Orbit (phase 0) then transit (phase k+1), re-integrated, resampled at RATE_HZ; the
    transit heading is shifted by the orbit's 2πk so the heading stays continuous."""
    parts = []
    t0 = 0.0
    if orbit is not None:
        d = orbit.dense
        parts.append((d.t_s, d.x_m, d.y_m, d.heading_rad, d.heading_rate_rad_s, d.speed_m_s,
                      d.gamma_rad_s2, d.accel_m_s2, np.zeros(len(d.t_s), np.int64)))
        t0 = float(orbit.solution.duration_s)
    d = transit.dense
    parts.append((t0 + d.t_s, d.x_m, d.y_m, d.heading_rad + sign * 2 * math.pi * turns,
                  d.heading_rate_rad_s, d.speed_m_s, d.gamma_rad_s2, d.accel_m_s2,
                  d.phase + 1))
    cols = [np.concatenate(c) for c in zip(*parts, strict=True)]
    t_end = t0 + transit.solution.duration_s
    n = max(2, math.ceil(t_end * RATE_HZ) + 1)
    t = np.linspace(0.0, t_end, n)
    # np.interp keeps the later sample at a repeated time: the transit's start at release
    samples = [np.interp(t, cols[0], c) for c in cols[1:8]]
    idx = np.clip(np.searchsorted(cols[0], t, side="right") - 1, 0, len(cols[0]) - 1)
    stats = {
        "orbit_time_s": t0, "transit_time_s": float(transit.solution.duration_s),
        "arrival_time_s": t_end, "min_transit_time_s": float(fastest.solution.duration_s),
        "phases": transit.phases, "intervals": int(sum(transit.solution.structure.intervals)),
        "iterations": transit.iterations + (orbit.iterations if orbit else 0),
        "solve_time_s": transit.solve_time_s + (orbit.solve_time_s if orbit else 0.0),
        "position_error_m": max(transit.report.position_error_m,
                                orbit.report.position_error_m if orbit else 0.0),
    }
    if orbit is not None:
        stats["orbit_exit_rate_step_rad_s"] = abs(
            float(transit.dense.heading_rate_rad_s[0] - orbit.dense.heading_rate_rad_s[-1]))
    return Trajectory(t, *samples, cols[8][idx].astype(np.int64), "optimal", stats)


def _stats(legs, elapsed: float) -> dict:
    per = {}
    for leg in {id(leg): leg for leg in legs}.values():
        key = f"{leg.aircraft_id}.{leg.kind}"
        entry = per.setdefault(key, {"iterations": 0, "solve_time_s": 0.0, "solves": 0})
        entry["iterations"] += leg.iterations
        entry["solve_time_s"] += leg.solve_time_s
        entry["solves"] += len(leg.attempts)
        entry["status"] = leg.status
    return {"total_s": elapsed, "legs": per}


def _failed(legs, failures, t_start) -> OptimalResult:
    kinds = {leg.status for leg in legs if not leg.ok}
    status = "time_limit" if "time_limit" in kinds else (sorted(kinds)[0] if kinds else "failed")
    return OptimalResult(status, None, failures, _stats(legs, time.perf_counter() - t_start))
