"""Plan stage: the whole pipeline for a scenario, and the versioned plan.json it writes.

scenario → mesh → corridor → funnel → Dubins seed (or the curvature-constrained search) →
schedule → trajectory → plan.

Seed choice per aircraft: the corridor + funnel seed (the paper's); the search of
planner.search replaces it when there is none, or when the search's path is shorter than the
corridor seed / SEARCH_GAIN (the search runs only when a lower bound on any flyable path —
Dubins length and the mesh's bottleneck bound, then the grid distance around obstacles —
leaves room for such a gain). Either way the seed's polyline becomes the triangle chain the
optimal stage solves over.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from contextlib import contextmanager
from dataclasses import replace

import numpy as np

from planner.corridor import Corridor, corridor_along_path, find_corridor
from planner.dubins import Seed, build_seed
from planner.funnel import string_pull
from planner.mesh import Mesh, triangulate
from planner.planrecord import AircraftPlan, Plan
from planner.schedule import first_turn_of, make_schedule, orbit_side
from planner.search import (
    CLEARANCE_M,
    PASSES,
    FreeGrid,
    find_path,
    free_grid,
    lower_bound_m,
)
from planner.trajectory import seed_trajectory
from salvo.errors import ScenarioError
from salvo.scenario import Aircraft, Scenario, assign_edge, auto_edges

#: A* portal-width penalties in turn radii (0 = the paper's plain length metric), in tiers: a
#: tier is searched only when the ones before it gave no flyable seed.
WIDTH_WEIGHTS = ((0.0, 1.0), (2.0,))
#: the search's path replaces a corridor seed longer than this factor times it (and one that
#: keeps the tracking margin's clearance replaces a path that does not, up to this factor)
SEARCH_GAIN = 1.15
#: the search for a path keeping the tracking margin's clearance, after one that does not:
#: one coarse pass on a small budget (state cell [m], expansions)
MARGIN_PASSES = ((3.0, 20_000),)
#: the recovery's last seeds: the search's path with turns this many turn radii wide, in this
#: order (a seed's curvature jumps; where the γ limit cannot follow its S-turns in a narrow
#: street at the speeds ArduPlane holds, wider arcs leave the optimal stage room to blend them)
WIDE_RADIUS_SCALES = {"wide": 1.25, "wider": 1.5}


class _Stopwatch:
    """Accumulates wall time per stage name [s]."""

    def __init__(self):
        self.totals: dict[str, float] = {}

    @contextmanager
    def __call__(self, stage: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.totals[stage] = self.totals.get(stage, 0.0) + time.perf_counter() - t0


def plan_heuristic(scenario: Scenario, *, margin: float = 0.0,
                   prefer: Mapping[str, str] | None = None,
                   on_mesh: Callable[[Scenario, Mesh], None] | None = None) -> Plan:
    """The paper's heuristic stage for every aircraft: a flyable seed, orbits, one arrival.

    margin: timing margin (see planner.schedule.make_schedule), kept by the optimal stage.
    prefer: aircraft id → "search" (take the search's path whenever it finds one), "ccw" or
    "cw" (the search's path starting with a turn that way), "corridor" (the corridor seed
    whenever there is one) or "wide" / "wider" (the search's path with turns
    WIDE_RADIUS_SCALES turn radii wide, where it finds one): the optimal stage's recovery
    (see `plan`). Aircraft with target_edge = "auto" get their edges first (`_assign_edges`);
    the plan's scenario has them. on_mesh: called with the scenario and its mesh as soon as
    the mesh is made (`salvo plan` draws plan.png's map from them while the rest is planned).

    Raises one ScenarioError naming every aircraft that has no flyable path, and where each
    is stuck.
    """
    lap = _Stopwatch()
    with lap("mesh"):
        mesh = triangulate(scenario)
    if on_mesh is not None:
        on_mesh(scenario, mesh)
    grid: list[FreeGrid] = []  # built on first need, shared by the aircraft
    if any(a.edge_auto for a in scenario.aircraft):
        with lap("edges"):
            scenario = _assign_edges(scenario, mesh, grid, lap)
    goals = {a.id: mesh.locate(a.arrival_point_m, a.final_heading_rad + math.pi)
             for a in scenario.aircraft}
    seeds, corridors, entries, stuck = {}, {}, {}, []
    for i, a in enumerate(scenario.aircraft):
        found = _flyable_seed(scenario, mesh, a, goals, lap)
        choice = (prefer or {}).get(a.id)
        if goals[a.id] >= 0 and not (choice == "corridor" and isinstance(found, Seed)):
            with lap("search"):
                wide = _searched_seed(scenario, mesh, a, found, grid, force=True,
                                      radius_scale=WIDE_RADIUS_SCALES[choice]) \
                    if choice in WIDE_RADIUS_SCALES else None
                found = wide if isinstance(wide, Seed) and wide.source == "search" else \
                    _searched_seed(scenario, mesh, a, found, grid,
                                   force=choice in ("search", "ccw", "cw"),
                                   first_turn={"ccw": 1, "cw": -1}.get(choice, 0))
        if isinstance(found, str):
            stuck.append((i, a, found))
            continue
        seeds[a.id] = found
        with lap("corridor"):
            corridors[a.id], entries[a.id] = _crossed_corridor(mesh, a, found)
    if stuck:
        raise ScenarioError(scenario.path, ", ".join(f"aircraft[{i}]" for i, _, _ in stuck),
                            "; ".join(f"{a.id}: {why}" for _, a, why in stuck))
    with lap("schedule"):
        schedule = make_schedule(scenario, {k: s.length_m for k, s in seeds.items()},
                                 first_turn={k: first_turn_of(s) for k, s in seeds.items()},
                                 margin=margin)
    with lap("trajectory"):
        plans = tuple(
            AircraftPlan(a, corridors[a.id], seeds[a.id], schedule.slot(a.id),
                         seed_trajectory(a, seeds[a.id], schedule.slot(a.id), entries[a.id]))
            for a in scenario.aircraft)
    return Plan(scenario, mesh, "seed", schedule, plans, "ok", lap.totals)


def _assign_edges(scenario: Scenario, mesh: Mesh, grid: list, lap) -> Scenario:
    """The scenario with an edge for every aircraft with target_edge = "auto": each tries
    every free edge (its seed, corridor or search, with only the fixed aircraft's gates
    barred); the assignment minimises the longest seed time (bottleneck: the common arrival
    waits for it), then the sum (scipy linear_sum_assignment). No seed: cost never chosen
    while another assignment exists."""
    free = auto_edges(scenario)
    auto = [a for a in scenario.aircraft if a.edge_auto]
    fixed = {a.id: mesh.locate(a.arrival_point_m, a.final_heading_rad + math.pi)
             for a in scenario.aircraft if not a.edge_auto}
    cost = np.full((len(auto), len(free)), math.inf)
    for r, a in enumerate(auto):
        for c, k in enumerate(free):
            b = assign_edge(a, scenario.target, k)
            goals = {**fixed, b.id: mesh.locate(b.arrival_point_m, b.final_heading_rad + math.pi)}
            found = _flyable_seed(scenario, mesh, b, goals, lap)
            if goals[b.id] >= 0:
                found = _searched_seed(scenario, mesh, b, found, grid)
            if isinstance(found, Seed):
                cost[r, c] = found.time_s
    pick = _bottleneck_assignment(cost)
    chosen = {a.id: assign_edge(a, scenario.target, free[pick[r]]) for r, a in enumerate(auto)}
    return replace(scenario, aircraft=tuple(chosen.get(a.id, a) for a in scenario.aircraft))


def _bottleneck_assignment(cost: np.ndarray) -> list[int]:
    """Column per row of cost (R, C), R ≤ C, inf = not allowed: the smallest largest cost,
    then the smallest sum under it."""
    from scipy.optimize import linear_sum_assignment

    big = 1e9
    finite = np.where(np.isfinite(cost), cost, big)
    for limit in sorted(set(cost[np.isfinite(cost)].ravel().tolist())):
        masked = np.where(finite <= limit, finite, big)
        rows, cols = linear_sum_assignment(masked)
        if (masked[rows, cols] < big).all():
            return cols.tolist()
    return linear_sum_assignment(finite)[1].tolist()


def _searched_seed(scenario: Scenario, mesh: Mesh, a: Aircraft, found: Seed | str,
                   grid: list, *, force: bool = False, first_turn: int = 0,
                   radius_scale: float = 1.0) -> Seed | str:
    """The search's seed where it is needed and wins (module docstring; force: wherever it
    finds one, with turns radius_scale turn radii wide), else `found`; a string says why
    neither exists."""
    radius = scenario.limits.min_turn_radius_m * radius_scale
    start, arrival = (*a.start_m, a.start_heading_rad), (*a.arrival_point_m, a.final_heading_rad)
    corridor = found if isinstance(found, Seed) else None
    gain = 0.0 if force else SEARCH_GAIN
    if corridor is not None and corridor.length_m <= gain * lower_bound_m(
            start, arrival, radius, mesh=mesh):
        return found
    if not grid:
        grid.append(free_grid(mesh.free_space, scenario.keepout_union))
    if corridor is not None and corridor.length_m <= gain * lower_bound_m(
            start, arrival, radius, grid=grid[0]):
        return found
    def search(clearance_m: float, passes=PASSES):
        return find_path(grid[0], a.id, start, arrival, radius_m=radius,
                         v_max_m_s=scenario.limits.v_max_m_s, clearance_m=clearance_m,
                         passes=passes, edge_name=f"target edge {a.target_edge}",
                         first_turn=first_turn, approach_m=scenario.limits.min_turn_radius_m)

    result = search(CLEARANCE_M)
    wanted = scenario.extra_clearance_m  # the tracking margin's share
    if result.seed is not None and result.seed.min_clearance_m < wanted - 1e-6:
        wide = search(wanted, MARGIN_PASSES)
        if wide.seed is not None and wide.seed.length_m <= SEARCH_GAIN * result.seed.length_m:
            result = wide
    if result.seed is None:
        return found if corridor is not None else result.why
    if corridor is None or force or result.seed.length_m < corridor.length_m / SEARCH_GAIN:
        return result.seed
    return found


def _crossed_corridor(mesh: Mesh, a: Aircraft, seed: Seed) -> tuple[Corridor, np.ndarray]:
    """The chain of triangles the seed crosses (lines walked exactly, arcs as 0.5 m chords)
    and the seed arc length [m] at which it enters each."""
    pts, arc = seed.polyline()
    pts[-1] = a.arrival_point_m  # on the target edge exactly
    return corridor_along_path(mesh, a.id, pts, a.start_heading_rad, arc_s_m=arc)


def _flyable_seed(scenario: Scenario, mesh: Mesh, a: Aircraft, goals: dict, lap) -> Seed | str:
    """The shortest flyable seed over the corridors A* finds with each width penalty, or why
    there is none. Corridors are tried in order of their funnel (shortest-path) length, a
    lower bound on any seed through them, until that bound cannot beat the best seed; the
    wider penalty tiers are searched only when the narrower ones gave no flyable seed."""
    radius = scenario.limits.min_turn_radius_m
    barred = frozenset(g for k, g in goals.items() if k != a.id)
    seen: set[tuple] = set()
    best = None
    for tier in WIDTH_WEIGHTS:
        candidates = []
        with lap("corridor"):
            for weight in tier:
                corridor = find_corridor(mesh, a.id, a.start_m, a.start_heading_rad,
                                         goals[a.id], a.arrival_point_m, barred=barred,
                                         min_width_m=scenario.min_portal_width_m,
                                         width_weight_m=weight * radius)
                if corridor is None:
                    return f"no corridor from its start to target edge {a.target_edge}"
                key = tuple(corridor.triangles.tolist())
                if key not in seen:
                    seen.add(key)
                    bound = string_pull(corridor, a.start_m, a.arrival_point_m).length_m
                    candidates.append((bound, len(seen), corridor))
        for bound, _, corridor in sorted(candidates, key=lambda c: c[:2]):
            if best is not None and bound >= best.length_m:
                break
            with lap("seed"):
                seed = build_seed(a.id, (*a.start_m, a.start_heading_rad),
                                  (*a.arrival_point_m, a.final_heading_rad), corridor,
                                  mesh.free_tolerant, scenario.keepout_union, radius_m=radius,
                                  v_max_m_s=scenario.limits.v_max_m_s)
            if seed is not None and (best is None or seed.length_m < best.length_m):
                best = seed
        if best is not None:
            return best
    return (f"no flyable corridor to target edge {a.target_edge}: every corridor found is "
            f"too tight for turn radius {radius:.2f} m")


def plan(scenario: Scenario, *, optimal: bool = True, time_limit_s: float | None = None,
         fallback: str = "none", margin: float = 0.0,
         on_mesh: Callable[[Scenario, Mesh], None] | None = None) -> Plan:
    """Heuristic stage, then (optimal=True) the optimal-control stage of planner.ocp.

    margin: timing margin as a fraction of the longest transit (0 = the paper's minimum
    time for the lead; a closed-loop check wants a few per cent so the lead can hold its
    schedule against wind). time_limit_s: wall-time bound [s] on the optimal stage and its
    recovery together (re-seeding included).

    Recovery (planner.ocp also lets an aircraft hold an orbit where its straight start does
    not solve): the aircraft the optimal stage failed on are re-seeded and the stage runs
    again (where a seed changed) until it solves or they have no choice left; each failed
    aircraft takes the next of its choices each time — first, where the side the aircraft can
    orbit on is not the side its seed first turns to, the search's path starting on the
    orbit's side (it leaves the orbit still turning that way); then its other seed (the
    search's path for a corridor seed, the corridor seed for a search path), another triangle
    chain; last the search's path with wider turns ("wide", then "wider").
    fallback="seed" returns the heuristic plan, with the failure in `status`, when optimal
    control still fails; otherwise the failure raises PlanningError. on_mesh: see
    `plan_heuristic` (called once).
    """
    heuristic = plan_heuristic(scenario, margin=margin, on_mesh=on_mesh)
    if not optimal:
        return heuristic
    try:
        from planner import ocp
    except ModuleNotFoundError as exc:
        if exc.name != "planner.ocp":
            raise
        return _fallback(heuristic, "optimal stage not available", fallback)
    end = None if time_limit_s is None else time.perf_counter() + time_limit_s
    result = ocp.optimize(heuristic, time_limit_s=time_limit_s)
    if result.status == "ok":
        return result.plan
    tried: dict[str, list[str]] = {}  # aircraft → its choices so far, the last one in use
    seen = {ap.aircraft.id: {_seed_key(ap.seed)} for ap in heuristic.aircraft}
    while True:
        failed = {line.split(":")[0] for line in result.failures}
        changed = False
        for i, choices in _reseeding(scenario, heuristic, failed).items():
            untried = [c for c in choices if c not in tried.get(i, [])]
            if untried:
                tried.setdefault(i, []).append(untried[0])
                changed = True
        if not changed or (end is not None and time.perf_counter() >= end):
            break
        current = plan_heuristic(scenario, margin=margin,
                                 prefer={i: t[-1] for i, t in tried.items()})
        if any(_seed_key(ap.seed) not in seen.setdefault(ap.aircraft.id, set())
               for ap in current.aircraft if ap.aircraft.id in failed):
            for ap in current.aircraft:
                seen[ap.aircraft.id].add(_seed_key(ap.seed))
            left = None if end is None else max(end - time.perf_counter(), 1e-3)
            result = ocp.optimize(current, time_limit_s=left)
            if result.status == "ok":
                return result.plan
    return _fallback(heuristic, "; ".join(result.failures) or result.status, fallback)


def _seed_key(seed: Seed) -> tuple:
    """What makes two seeds the same path (its segments)."""
    return tuple(seed.segments)


def _reseeding(scenario: Scenario, heuristic: Plan, failed: set) -> dict[str, list[str]]:
    """Each failed aircraft's seed choices (plan_heuristic's `prefer`) in the order the
    recovery tries them (see plan), from its seed in the first heuristic plan."""
    out = {}
    for ap in heuristic.aircraft:
        i = ap.aircraft.id
        if i not in failed:
            continue
        side, _ = orbit_side(scenario, ap.aircraft, scenario.limits.min_turn_radius_m,
                             first_turn_of(ap.seed))
        choices = [side] if side != "none" and side != first_turn_of(ap.seed) else []
        out[i] = [*choices, "corridor" if ap.seed.source == "search" else "search",
                  *WIDE_RADIUS_SCALES]
    return out


class PlanningError(ScenarioError):
    """The optimal stage failed and no fallback was requested."""


def _fallback(heuristic: Plan, why: str, fallback: str) -> Plan:
    if fallback == "seed":
        return replace(heuristic, status=f"optimal stage failed, seed plan kept: {why}")
    raise PlanningError(heuristic.scenario.path, "optimal stage", why)
