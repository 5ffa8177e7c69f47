"""The orbit NLP (OCP 1): k circles through the start pose in a fixed time, back to the start
state, minimising ∫ a² dt (plus the transit's cruise-speed term). Its own small transcription:
the position is the angle travelled along the circle, so the path constraint holds by
construction and Hermite–Simpson integrates the orbit exactly (see solve_orbit)."""

from __future__ import annotations

import functools
import math
import time

import casadi as ca
import numpy as np

from planner.ocp.collocation import (
    CRUISE_WEIGHT,
    Collocation,
    Structure,
    ipopt_options,
    status_of,
)
from planner.ocp.problem import OrbitProblem


def solve_orbit(problem: OrbitProblem, *, intervals_per_circle: int = 12,
                time_limit_s: float | None = None) -> Collocation:
    """Solve OCP 1: fixed time, back to the start pose, on the circle; min ∫ a² dt plus the
    cruise-speed term of the fixed-time transit (`CRUISE_WEIGHT`, about the orbit's mean speed).

    The path constraint (x − xc)² + (y − yc)² = r² holds by construction: the position is the
    angle φ travelled along the circle, φ̇ = v / r, so the states are (φ, v) and the control a;
    then θ = θ0 ± φ, θ̇ = ±v / r, γ = ±a / r. With a constant per interval, v is linear and φ
    quadratic: Hermite–Simpson integrates the orbit exactly."""
    n = intervals_per_circle * problem.count
    solver = _orbit_solver(n, time_limit_s)
    lim, s, r = problem.limits, problem.start, problem.radius_m
    m = 2 * n + 1
    v_hi, a_hi = _speed_bounds(problem)
    lbx = np.concatenate([np.full(m, -np.inf), np.full(m, lim.v_min_m_s), np.full(n, -a_hi)])
    ubx = np.concatenate([np.full(m, np.inf), np.full(m, v_hi), np.full(n, a_hi)])
    lbx[0] = ubx[0] = 0.0
    lbx[m - 1] = ubx[m - 1] = 2 * math.pi * problem.count
    lbx[m] = ubx[m] = s.speed_m_s
    lbx[2 * m - 1] = ubx[2 * m - 1] = (s.speed_m_s if problem.exit_speed_m_s is None
                                       else problem.exit_speed_m_s)
    v_avg = 2 * math.pi * r * problem.count / problem.time_s
    z0 = np.concatenate([np.linspace(0.0, 2 * math.pi * problem.count, m), np.full(m, v_avg),
                         np.zeros(n)])
    t0 = time.perf_counter()
    c_speed = CRUISE_WEIGHT * (lim.accel_max_m_s2 / (lim.v_max_m_s - lim.v_min_m_s)) ** 2
    out = solver(x0=z0, p=[problem.time_s, r, c_speed, v_avg], lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
    elapsed = time.perf_counter() - t0
    stats = solver.stats()
    word = stats.get("return_status", "unknown")
    z = np.asarray(out["x"]).ravel()
    phi, v, acc = z[:m], z[m:2 * m], z[2 * m:]
    ang = math.atan2(s.y_m - problem.center_m[1], s.x_m - problem.center_m[0]) \
        + problem.sign * phi
    accel = np.append(np.repeat(acc, 2), acc[-1])
    return Collocation(
        np.linspace(0.0, problem.time_s, m), problem.center_m[0] + r * np.cos(ang),
        problem.center_m[1] + r * np.sin(ang), s.heading_rad + problem.sign * phi,
        problem.sign * v / r, v, problem.sign * accel / r, accel, np.zeros(m, np.int64), None, z,
        structure=Structure((n,), "orbit", time_limit_s=time_limit_s),
        status=status_of(word), ipopt_status=word,
        iterations=int(stats.get("iter_count", -1)), solve_time_s=elapsed,
        objective=float(out["f"]), tau_s=np.array([problem.time_s]))


def _speed_bounds(problem: OrbitProblem) -> tuple[float, float]:
    """The NLP's speed and acceleration limits on the circle [m/s, m/s²]: θ̇ = v/r and
    γ = a/r bound them too."""
    lim, r = problem.limits, problem.radius_m
    return (min(lim.v_max_m_s, lim.heading_rate_max_rad_s * r),
            min(lim.accel_max_m_s2, lim.gamma_max_rad_s2 * r))


def shortest_flight_m(problem: OrbitProblem) -> float | None:
    """The least distance any flight under the orbit NLP's bounds covers in its time [m]:
    brake at the most to v_min, hold it, speed up to the exit speed at the end (a V where the
    time is too short to reach v_min). None when the start or exit speed is outside the
    bounds or the time too short to change from one to the other (the NLP says why). A
    discretised flight is one of these flights, so an orbit whose circles are shorter than
    this cannot be flown: its solve is infeasible."""
    lim = problem.limits
    v_hi, a = _speed_bounds(problem)
    v0 = problem.start.speed_m_s
    v1 = v0 if problem.exit_speed_m_s is None else problem.exit_speed_m_s
    lo, t = lim.v_min_m_s, problem.time_s
    if not (lo <= v0 <= v_hi and lo <= v1 <= v_hi) or abs(v0 - v1) > a * t:
        return None
    if (v0 - lo) / a + (v1 - lo) / a > t:  # no time to reach v_min: the V's bottom speed
        lo = (v0 + v1 - a * t) / 2
    return ((v0 ** 2 - lo ** 2) + (v1 ** 2 - lo ** 2)) / (2 * a) \
        + lo * (t - (v0 - lo) / a - (v1 - lo) / a)


#: every (n, time_limit_s) whose orbit solver this process built, in order
BUILT: list[tuple[int, float | None]] = []


def solver_for(n: int, time_limit_s: float | None) -> ca.Function:
    """The IPOPT solver of the n-interval orbit NLP, built once per process."""
    return _orbit_solver(n, time_limit_s)


@functools.lru_cache(maxsize=16)
def _orbit_solver(n: int, time_limit_s: float | None) -> ca.Function:
    """Orbit NLP: z = [φ (2n+1), v (2n+1), a (n)], p = [T, r, cruise weight, cruise speed];
    HS defects; cost h Σ a² + the cruise term (Simpson)."""
    BUILT.append((n, time_limit_s))
    m = 2 * n + 1
    z = ca.SX.sym("z", 2 * m + n)
    p = ca.SX.sym("p", 4)
    h = p[0] / n
    phi, v, a = z[:m], z[m:2 * m], z[2 * m:]
    i0, im, i1 = (list(range(j, 2 * n + j, 2)) for j in (0, 1, 2))
    dphi = v / p[1]
    g = ca.vertcat(
        phi[im] - (phi[i0] + phi[i1]) / 2 - h / 8 * (dphi[i0] - dphi[i1]),
        phi[i1] - phi[i0] - h / 6 * (dphi[i0] + 4 * dphi[im] + dphi[i1]),
        v[im] - (v[i0] + v[i1]) / 2,
        v[i1] - v[i0] - h * a)
    dv = v - p[3]
    cruise = ca.sumsqr(dv[i0]) + 4 * ca.sumsqr(dv[im]) + ca.sumsqr(dv[i1])
    cost = h * ca.sumsqr(a) + h / 6 * p[2] * cruise
    return ca.nlpsol("orbit", "ipopt", {"x": z, "p": p, "f": cost, "g": g},
                     ipopt_options(time_limit_s))
