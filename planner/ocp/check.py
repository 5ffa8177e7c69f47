"""Accuracy check: re-integrate the controls finely between nodes and judge the solution.

Each collocation interval is re-integrated with RK4 from its first node under the solution's
piecewise-constant controls; the re-integrated position is compared with the collocated one at
the interval's midpoint and end. The dense re-integrated path must also stay inside the corridor
(when given) and out of every keep-out (shapely), and hold every bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from shapely.geometry import LineString, Point
from shapely.geometry.base import BaseGeometry

from planner.ocp.collocation import Collocation
from planner.trajectory import Trajectory
from salvo.scenario import Limits

#: the issue's accuracy requirement: 0.1 ft ≈ 0.03 m
POSITION_TOL_M = 0.03
#: fine integration step [s] (also the spacing of the dense trajectory)
STEP_S = 0.02
_BOUND_TOL = 1e-6



@dataclass(frozen=True)
class Report:
    """Outcome of the check. interval_error_m: (M,) worst position error per interval."""

    ok: bool
    position_error_m: float
    interval_error_m: np.ndarray
    inside_corridor: bool
    clear_of_keepouts: bool
    bounds_held: bool
    problems: tuple[str, ...]


def reintegrate(sol: Collocation, *, step_s: float = STEP_S) -> tuple[Trajectory, np.ndarray]:
    """Dense re-integration and the (M,) position error of each interval [m]."""
    s = sol.interval_starts
    h = sol.t_s[s + 2] - sol.t_s[s]
    n = max(2, 2 * math.ceil(float(h.max(initial=0.0)) / (2 * step_s)))
    dt = h / n
    x = np.stack([sol.x_m[s], sol.y_m[s], sol.heading_rad[s], sol.heading_rate_rad_s[s],
                  sol.speed_m_s[s]])
    gam, acc = sol.gamma_rad_s2[s + 1], sol.accel_m_s2[s + 1]  # constant per interval

    def f(state):
        return np.stack([state[4] * np.cos(state[2]), state[4] * np.sin(state[2]), state[3],
                         gam, acc])

    samples = [x]
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        samples.append(x)
    traj = np.stack(samples)  # (n+1, 5, M)
    err = np.maximum(
        np.hypot(traj[n // 2, 0] - sol.x_m[s + 1], traj[n // 2, 1] - sol.y_m[s + 1]),
        np.hypot(traj[n, 0] - sol.x_m[s + 2], traj[n, 1] - sol.y_m[s + 2]))
    frac = np.arange(n + 1) / n
    t = sol.t_s[s][None, :] + frac[:, None] * h[None, :]
    gam = np.broadcast_to(gam, (n + 1, len(s)))
    acc = np.broadcast_to(acc, (n + 1, len(s)))
    phase = np.broadcast_to(sol.phase[s], (n + 1, len(s)))

    def flat(arr):  # interval after interval, each without its last sample, plus the final
        body = arr[:-1].T.reshape(-1)
        return np.concatenate([body, arr[-1, -1:]]) if arr.shape[1] else body

    dense = Trajectory(flat(t), flat(traj[:, 0]), flat(traj[:, 1]), flat(traj[:, 2]),
                       flat(traj[:, 3]), flat(traj[:, 4]), flat(gam), flat(acc), flat(phase),
                       "reintegrated")
    return dense, err


def check(sol: Collocation, limits: Limits, *, keepouts: BaseGeometry | None = None,
          corridor: BaseGeometry | None = None, tol_m: float = POSITION_TOL_M,
          bound_scale: float = 1.0) -> tuple[Report, Trajectory]:
    """Judge a solved transcription; see the module docstring. bound_scale: the limits the
    solve was posed with (continuation steps are checked against their own loose limits)."""
    dense, err = reintegrate(sol)
    problems = []
    worst = float(err.max(initial=0.0))
    if worst > tol_m:
        problems.append(f"position error {worst:.3g} m > {tol_m:g} m")
    path = LineString(np.column_stack([dense.x_m, dense.y_m])) if len(dense.t_s) > 1 \
        else Point(dense.x_m[0], dense.y_m[0])
    inside = corridor is None or _inside(corridor, dense, worst)
    if not inside:
        problems.append("path leaves the corridor")
    clear = keepouts is None or keepouts.is_empty or not keepouts.intersects(path)
    if not clear:
        problems.append("path enters a keep-out")
    held = _bounds_held(dense, limits, bound_scale)
    if not held:
        problems.append("a bound is violated")
    return Report(not problems, worst, err, inside, clear, held, tuple(problems)), dense


def _inside(corridor: BaseGeometry, d: Trajectory, end_error_m: float) -> bool:
    """The dense path inside the corridor, its last sample within end_error_m of it: the
    collocated end lies on the gate edge, which is the corridor's boundary, and its
    re-integration lands within the interval error already judged (a re-integrated end 1 mm
    past the gate doubled every phase's intervals three times over)."""
    pad = corridor.buffer(1e-6)
    if len(d.t_s) < 2:
        return bool(pad.covers(Point(d.x_m[0], d.y_m[0])))
    body = LineString(np.column_stack([d.x_m[:-1], d.y_m[:-1]])) if len(d.t_s) > 2 \
        else Point(d.x_m[0], d.y_m[0])
    end = Point(d.x_m[-1], d.y_m[-1])
    return bool(pad.covers(body) and corridor.distance(end) <= end_error_m + 1e-6)


def _bounds_held(d: Trajectory, lim: Limits, scale: float) -> bool:
    def within(arr, lo, hi):
        pad = _BOUND_TOL * max(abs(lo), abs(hi), 1.0)
        return bool(np.all(arr >= lo - pad) and np.all(arr <= hi + pad))

    rate, gam, acc = (lim.heading_rate_max_rad_s * scale, lim.gamma_max_rad_s2 * scale,
                      lim.accel_max_m_s2 * scale)
    return (within(d.heading_rate_rad_s, -rate, rate) and within(d.speed_m_s, lim.v_min_m_s,
                                                                  lim.v_max_m_s)
            and within(d.gamma_rad_s2, -gam, gam) and within(d.accel_m_s2, -acc, acc))
