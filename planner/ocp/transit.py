"""Solving one aircraft's OCPs robustly: solve strategy, mesh refinement, accuracy check.

A `Leg` is a solution that passed planner.ocp.check, or the record of why none did.

Transit strategy (minimum time): minimum time directly from the guess. If that does not
converge: a fixed-time solve at the guess's own duration — feasible by construction when the
guess is the flyable (tracked) seed, so IPOPT starts from a consistent point — then minimum
time warm-started from it. If that does not converge either: continuation over the limits
(θ̇, γ, a loosened ×2, ×1.4, then the real ones, each step warm-started). Then refinement:
phases whose intervals exceed `interval_s` of solved time, or whose re-integration error
exceeds the tolerance, get more intervals and the problem is re-solved warm — from the last
solution, with IPOPT's barrier parameter starting small (`collocation.WARM_IPOPT`: 40 % fewer
iterations on city maps; from scratch if that fails) — until the check passes (at most
`REFINEMENTS` times).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
from shapely.geometry.base import BaseGeometry

from planner.ocp.check import POSITION_TOL_M, Report, check
from planner.ocp.collocation import INTERVAL_S, Collocation, solve_transit
from planner.ocp.orbit_nlp import solve_orbit
from planner.ocp.parallel import can_fork, fork_map
from planner.ocp.problem import OrbitProblem, TransitProblem
from planner.trajectory import Trajectory

REFINEMENTS = 3
CONTINUATION = (2.0, 1.4, 1.0)


@dataclass(frozen=True)
class Attempt:
    """One IPOPT call: what it was, its outcome, iterations and solve time [s]."""

    label: str
    status: str
    ipopt_status: str
    iterations: int
    solve_time_s: float


@dataclass(frozen=True, eq=False)
class Leg:
    """Orbit or transit of one aircraft. status "ok", an IPOPT failure kind, "check_failed"
    or "time_limit". solution/report/dense: the last solution tried and its check."""

    kind: str
    aircraft_id: str
    phases: int
    status: str
    solution: Collocation | None
    report: Report | None
    dense: Trajectory | None
    attempts: tuple[Attempt, ...]

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def iterations(self) -> int:
        return sum(a.iterations for a in self.attempts)

    @property
    def solve_time_s(self) -> float:
        return sum(a.solve_time_s for a in self.attempts)

    def message(self) -> str:
        """One line: aircraft, phase count, IPOPT status, iterations (and the check)."""
        last = self.attempts[-1] if self.attempts else None
        word = f"IPOPT {last.ipopt_status}" if last else "not solved"
        why = f"; {', '.join(self.report.problems)}" if self.report and self.report.problems \
            else ""
        return (f"{self.aircraft_id}: {self.kind} ({self.phases} phases) {self.status}: {word} "
                f"after {self.iterations} iterations in {len(self.attempts)} solves{why}")


def _past(deadline: float | None) -> bool:
    """Whether a deadline (time.perf_counter seconds; None: none) has passed."""
    return deadline is not None and time.perf_counter() >= deadline


class _Run:
    """Attempts of one leg against an optional deadline (time.perf_counter seconds)."""

    def __init__(self, deadline: float | None):
        self.deadline = deadline
        self.attempts: list[Attempt] = []

    def expired(self) -> bool:
        return _past(self.deadline)

    def note(self, label: str, sol: Collocation) -> Collocation:
        self.attempts.append(Attempt(label, sol.status, sol.ipopt_status, sol.iterations,
                                     sol.solve_time_s))
        return sol


def transit_leg(problem: TransitProblem, *, keepouts: BaseGeometry | None,
                transit_time_s: float | None = None, warm: Collocation | None = None,
                time_limit_s: float | None = None, deadline: float | None = None,
                interval_s: float = INTERVAL_S) -> Leg:
    """Minimum-time transit (transit_time_s None) or the fixed-time transit, checked; where
    no straight arrival solves, the same with the heading rate at the gate free. Where the
    straight arrival is `doubtful`, both are solved side by side (worker processes): the
    same leg, sooner when the first fails."""
    kwargs = {"keepouts": keepouts, "transit_time_s": transit_time_s, "warm": warm,
              "time_limit_s": time_limit_s, "deadline": deadline, "interval_s": interval_s}
    free = dataclasses.replace(problem, straight_arrival=False)
    if doubtful(problem, transit_time_s, warm) and can_fork():
        leg, free_leg = fork_map(lambda p: _transit_leg(p, **kwargs), [problem, free])
    else:
        leg, free_leg = _transit_leg(problem, **kwargs), None
    if leg.ok or not problem.straight_arrival or _past(deadline):
        return leg
    if free_leg is None:
        free_leg = _transit_leg(free, **kwargs)
    return dataclasses.replace(free_leg, attempts=leg.attempts + free_leg.attempts)


def doubtful(problem: TransitProblem, transit_time_s: float | None = None,
             warm: Collocation | None = None) -> bool:
    """A straight-arrival minimum-time solve from a guess the seed's tracking could not make
    (its flight under the limits left the free space): over the corpus, the city cases and
    the scenarios 12 of 16 such solves failed, against 7 of 114 from a tracked guess — and
    every gate-free retry after a failure failed too (14 of 14, 0.8-2.7 s each)."""
    return (problem.straight_arrival and transit_time_s is None and warm is None
            and problem.guess.source != "tracked")


def _transit_leg(problem: TransitProblem, *, keepouts, transit_time_s, warm, time_limit_s,
                 deadline, interval_s) -> Leg:
    run = _Run(deadline)
    opts = {"transit_time_s": transit_time_s, "time_limit_s": time_limit_s}
    label = "min_time" if transit_time_s is None else "fixed_time"
    sol = run.note(label, solve_transit(problem, warm=warm, **opts))
    if not sol.ok and not run.expired() and transit_time_s is None:
        feasible = run.note("feasible", solve_transit(
            problem, time_limit_s=time_limit_s, transit_time_s=float(problem.guess.t_s[-1])))
        if feasible.ok:
            warm = feasible
            sol = run.note(label, solve_transit(problem, warm=warm, **opts))
    if not sol.ok and not run.expired():
        step = warm
        for scale in CONTINUATION:
            step = run.note(f"{label}@{scale:g}",
                            solve_transit(problem, warm=step, limits_scale=scale, **opts))
            if not step.ok or run.expired():
                break
        sol = step
    return _refine(run, "transit", problem.aircraft_id, problem.phases, sol,
                   lambda s, iv, ws: solve_transit(problem, warm=s, intervals=iv,
                                                   warm_start=ws, **opts),
                   keepouts, problem.corridor.polygon, problem.limits, interval_s)


def orbit_leg(problem: OrbitProblem, *, keepouts: BaseGeometry | None,
              time_limit_s: float | None = None, deadline: float | None = None) -> Leg:
    """The orbit OCP, checked (no corridor: the orbit circle is in free space)."""
    run = _Run(deadline)
    sol = run.note("orbit", solve_orbit(problem, time_limit_s=time_limit_s))
    report, dense = check(sol, problem.limits, keepouts=keepouts)
    status = sol.status if not sol.ok else ("ok" if report.ok else "check_failed")
    return Leg("orbit", problem.aircraft_id, 1, status, sol, report, dense,
               tuple(run.attempts))


def _refine(run: _Run, kind, aircraft_id, phases, sol, resolve, keepouts, corridor, limits,
            interval_s) -> Leg:
    report = dense = None
    for _ in range(REFINEMENTS + 1):
        if not sol.ok:
            break
        report, dense = check(sol, limits, keepouts=keepouts, corridor=corridor)
        if report.ok:
            return Leg(kind, aircraft_id, phases, "ok", sol, report, dense, tuple(run.attempts))
        intervals = _refined(sol, report, interval_s)
        if intervals == sol.structure.intervals or run.expired():
            break
        previous = sol
        sol = run.note("refine", resolve(previous, intervals, True))
        if not sol.ok and not run.expired():  # the warm start did not work: from scratch
            sol = run.note("refine_cold", resolve(previous, intervals, False))
    status = sol.status if not sol.ok else "check_failed"
    if run.expired() and not sol.ok:
        status = "time_limit"
    return Leg(kind, aircraft_id, phases, status, sol, report, dense, tuple(run.attempts))


def _refined(sol: Collocation, report: Report, interval_s: float) -> tuple[int, ...]:
    """Intervals per phase: at least one per interval_s of solved time; doubled where the
    re-integration error is above half the tolerance or the path misbehaves."""
    bad = np.zeros(len(sol.structure.intervals), dtype=bool)
    starts = sol.interval_starts
    bad[sol.phase[starts[report.interval_error_m > POSITION_TOL_M / 2]]] = True
    if not (report.inside_corridor and report.clear_of_keepouts and report.bounds_held):
        bad[:] = True
    return tuple(max(math.ceil(t / interval_s - 1e-9), 2 * n if b else n, 1)
                 for t, n, b in zip(sol.tau_s, sol.structure.intervals, bad, strict=True))
