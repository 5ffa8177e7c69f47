"""Transcription: Hermite–Simpson direct collocation of the OCPs into one CasADi NLP (IPOPT).

The only module that knows where each variable lives in the decision vector.

Scheme, per phase k: n_k intervals of equal length h = τ_k / n_k (τ_k the phase duration, a
variable); states (q0, q1, θ, θ̇, v) at interval ends and midpoints (separated Hermite–Simpson);
controls (γ, a) constant on each interval (zero-order hold, as an autopilot flies them). Then
θ̇ and v are linear and θ quadratic on each interval: Simpson's rule integrates them exactly
and their bounds at the nodes hold everywhere in between — only the position carries a
discretisation error (checked by planner.ocp.check). Position q is the barycentric pair
(α0, α1) of the phase's triangle (α2 = 1 − α0 − α1), or Cartesian (x, y) for the comparison
formulation (bench/ocp_compare.py). The orbit has its own small NLP (planner/ocp/orbit_nlp.py).

One solver is built per `Structure` (phase/node layout, position form) and cached: the
geometry, the objective weights and every boundary condition are parameters or bounds, so the
same compiled solver serves every aircraft, objective and continuation step of that layout.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from planner.ocp import solvercache
from planner.ocp.problem import (
    CartesianSpace,
    TransitProblem,
    to_barycentric,
    to_cartesian,
)
from salvo.history import StateHistory

NX, NU = 5, 2  # (q0, q1, θ, θ̇, v), (γ, a)
_PHASE_PARAMS = 10  # P2 (2), E (2×2, row-major), E⁻¹ (2×2, row-major)
_WEIGHTS = 5  # time weight, γ² weight, a² weight, cruise-speed weight, cruise speed [m/s]
_SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}
_STATUS = {
    "Infeasible_Problem_Detected": "infeasible",
    "Restoration_Failed": "infeasible",
    "Maximum_Iterations_Exceeded": "max_iterations",
    "Maximum_WallTime_Exceeded": "time_limit",
    "Maximum_CpuTime_Exceeded": "time_limit",
}
#: default phase interval length in seeded time [s]; keeps the position error ≪ 3 cm. The
#: minimum time still falls with finer meshes (corpus_07's lead: 42.41 s at 1 s, 41.52 at
#: 0.5, 41.33 at 0.25; paper_strike 46.014 / 46.010 / 46.007), but at 0.5 s bench city_07's
#: lead no longer solved from straight flight (held an orbit: arrival 4.4 s later) and
#: corpus_03's orbit under check conditions failed
INTERVAL_S = 1.0
#: weight of the cruise-speed term of a fixed-time transit, per (v_max − v_min)²: keeps the
#: speed near the mean the time asks for rather than, for the least effort, running it down
#: towards a limit (speed in hand both ways for tracking in wind)
CRUISE_WEIGHT = 1.0
#: Cartesian keep-out exclusion: log-sum-exp sharpness [1/m]
SHARPNESS_1_M = 2.0


@dataclass(frozen=True)
class Structure:
    """What fixes the NLP's sparsity: intervals per phase and the position form.

    position: "barycentric", "cartesian", or "orbit" (a record of solve_orbit's own NLP).
    obstacles (Cartesian only): convex keep-out pieces, each a tuple of half-planes
    (nx, ny, b) with the piece = {p : n·p ≤ b}. final_edge (Cartesian only): (x0, y0, x1, y1)
    of the arrival edge [m]. time_limit_s: IPOPT wall-time limit per solve. warm_start: the
    solver is for solves started from a converged solution (`WARM_IPOPT`).
    """

    intervals: tuple[int, ...]
    position: str = "barycentric"
    obstacles: tuple[tuple[tuple[float, float, float], ...], ...] = ()
    final_edge: tuple[float, float, float, float] | None = None
    time_limit_s: float | None = None
    warm_start: bool = False


@dataclass(frozen=True, eq=False)
class Layout:
    """Indices into the decision vector z and the constraint vector g.

    tau: (K,) phase durations; states[k]: (2n_k+1, NX) per collocation point; controls[k]:
    (n_k, NU) per interval. alpha2_rows[k]: (2n_k+1,) rows g = α2 (barycentric);
    total_time_row: the row Σ τ_k; obstacle_rows / edge_rows: the Cartesian exclusions and
    arrival-edge rows (offset from the edge line, position along it).
    """

    tau: np.ndarray
    states: tuple[np.ndarray, ...]
    controls: tuple[np.ndarray, ...]
    n_z: int
    alpha2_rows: tuple[np.ndarray, ...]
    total_time_row: int
    obstacle_rows: np.ndarray
    edge_rows: np.ndarray
    n_g: int
    defect_rows: np.ndarray


@dataclass(frozen=True, eq=False)
class Collocation(StateHistory):
    """A solved (or failed) transcription, in physical units: the state history over every
    collocation point (P,), phase after phase (a phase's last point and the next phase's first
    point are both present, at the same time), t_s from the start of this OCP, heading
    unwrapped; with heading_rate_rad_s, speed_m_s, gamma_rad_s2, accel_m_s2 (the control of
    the interval a point starts or is inside; the last point repeats the last) and phase
    (0-based). alpha: (P, 3) weights (barycentric form only). tau_s: (K,) phase durations;
    intervals: per phase. status: "ok", "infeasible", "max_iterations", "time_limit" or
    "failed"; ipopt_status: IPOPT's own word.
    """

    heading_rate_rad_s: np.ndarray
    speed_m_s: np.ndarray
    gamma_rad_s2: np.ndarray
    accel_m_s2: np.ndarray
    phase: np.ndarray
    alpha: np.ndarray | None
    z: np.ndarray
    structure: Structure
    status: str
    ipopt_status: str
    iterations: int
    solve_time_s: float
    objective: float
    tau_s: np.ndarray

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def duration_s(self) -> float:
        return float(self.tau_s.sum())

    @property
    def interval_starts(self) -> np.ndarray:
        """(M,) index of each interval's first point (it spans points i, i+1, i+2)."""
        starts, base = [], 0
        for n in self.structure.intervals:
            starts.append(base + 2 * np.arange(n))
            base += 2 * n + 1
        return np.concatenate(starts)


def intervals_for(problem: TransitProblem, *, interval_s: float = INTERVAL_S) -> tuple[int, ...]:
    """Intervals per phase from the guess: about one per `interval_s` of guessed flight."""
    tau = np.diff(problem.guess.breaks_s)
    return tuple(max(1, math.ceil(t / interval_s - 1e-9)) for t in tau)


def solve_transit(problem: TransitProblem, *, transit_time_s: float | None = None,
                  intervals: tuple[int, ...] | None = None, limits_scale: float = 1.0,
                  warm: Collocation | None = None, effort_weight: float = 1e-4,
                  space: CartesianSpace | None = None,
                  time_limit_s: float | None = None, warm_start: bool = False) -> Collocation:
    """Solve OCP 2. transit_time_s None: minimum time (plus `effort_weight` × normalised
    ∫ γ² + a² dt, which regularises the singular arcs); else that fixed total time [s] with the
    normalised control effort plus `CRUISE_WEIGHT` × normalised ∫ (v − v̄)² dt as the cost (v̄
    the guess path's length over that time). limits_scale ≥ 1 loosens θ̇, γ, a (continuation).
    warm: a previous solution to start from (any layout). space: solve the Cartesian
    comparison form with these keep-outs instead of the barycentric one. warm_start: `warm` is
    a converged solution (of a coarser mesh): start IPOPT's barrier small (`WARM_IPOPT`)."""
    if intervals is None:
        intervals = warm.structure.intervals if warm is not None else intervals_for(problem)
    if len(intervals) != problem.phases:
        raise ValueError(f"{len(intervals)} interval counts for {problem.phases} phases")
    if space is None:
        structure = Structure(tuple(intervals), time_limit_s=time_limit_s,
                              warm_start=warm_start)
    else:
        a, b = problem.triangles_m[-1][[(problem.arrival_vertex + 1) % 3,
                                        (problem.arrival_vertex + 2) % 3]]
        structure = Structure(tuple(intervals), "cartesian", obstacles=space.obstacles,
                              final_edge=(*a, *b), time_limit_s=time_limit_s)
    solver, layout = _solver(structure)
    lim = problem.limits
    gmax, amax = lim.gamma_max_rad_s2 * limits_scale, lim.accel_max_m_s2 * limits_scale
    if warm is not None:
        guess = _guess_from_solution(warm, structure)
    else:
        guess = _guess_from_path(problem, structure)
    if transit_time_s is None:
        weights = (1.0, effort_weight / gmax ** 2, effort_weight / amax ** 2, 0.0, 0.0)
    else:
        length = sum(float(np.hypot(*np.diff(st[:, :2], axis=0).T).sum()) for st in guess[1])
        weights = (0.0, 1.0 / gmax ** 2, 1.0 / amax ** 2,
                   CRUISE_WEIGHT / (lim.v_max_m_s - lim.v_min_m_s) ** 2,
                   length / transit_time_s)
        guess = (guess[0] * transit_time_s / guess[0].sum(), *guess[1:])
    p = np.concatenate([weights, _phase_params(problem, structure)])
    lbx, ubx = _state_bounds(layout, lim, limits_scale)
    lbg, ubg = np.zeros(layout.n_g), np.zeros(layout.n_g)
    _boundary_conditions(problem, structure, layout, lbx, ubx, lbg, ubg, space)
    if transit_time_s is not None:
        lbg[layout.total_time_row] = ubg[layout.total_time_row] = transit_time_s
    else:
        lbg[layout.total_time_row], ubg[layout.total_time_row] = -np.inf, np.inf
    z0 = _pack(problem, structure, layout, *guess)
    return _run(solver, structure, layout, problem.triangles_m, z0, p, lbx, ubx, lbg, ubg)


# --- building -----------------------------------------------------------------------------

#: every transit structure whose solver this process made ready (built or loaded), in order
BUILT: list[Structure] = []


def solver_for(structure: Structure) -> tuple[ca.Function, Layout]:
    """The (cached) IPOPT solver and layout of a transit structure."""
    return _solver(structure)


@functools.lru_cache(maxsize=64)
def _solver(structure: Structure) -> tuple[ca.Function, Layout]:
    """The NLP and its IPOPT solver, once per structure in a process: from the solver cache
    on disk (planner.ocp.solvercache) when a process built it before, else built here."""
    solver, layout = solvercache.cached(structure, lambda: _build(structure), Layout)
    BUILT.append(structure)
    return solver, layout


def _build(structure: Structure) -> tuple[ca.Function, Layout]:
    """Build the NLP and its IPOPT solver.

    The dynamics and defects of every interval of every phase are formed in one go, over
    (NX, M) matrices of all M intervals' points, and then cut into per-phase row blocks in the
    original order: the same scalar expressions as phase by phase (per-phase factors such as
    h/8 stay one node, gathered per interval), with a few hundred CasADi calls instead of
    thousands (a 100-phase city corridor's NLP took 0.3 s of Python to form)."""
    layout = _layout(structure)
    z = ca.SX.sym("z", layout.n_z)
    k_count = len(structure.intervals)
    bary = structure.position == "barycentric"
    n_p = _WEIGHTS + (_PHASE_PARAMS * k_count if bary else 0)
    p = ca.SX.sym("p", n_p)
    w_time, c_gamma, c_accel, c_speed, v_cruise = p[0], p[1], p[2], p[3], p[4]
    g: list = []
    rows: dict[str, list] = {"defect": [], "alpha2": [], "obstacle": [], "edge": []}
    cost = w_time * ca.sum1(z[layout.tau.tolist()])
    g_rows = 0

    def add(expr, key: str | None = None):
        nonlocal g_rows
        expr = ca.vec(expr)
        g.append(expr)
        idx = np.arange(g_rows, g_rows + expr.shape[0])
        g_rows += expr.shape[0]
        if key is not None:
            rows[key].append(idx)
        return idx

    counts = np.array(structure.intervals)
    phase_of = np.repeat(np.arange(k_count), counts)       # (M,) phase of each interval
    first = np.concatenate([[0], np.cumsum(counts)])       # interval columns of each phase
    local = np.arange(len(phase_of)) - first[phase_of]     # interval index inside its phase

    def points(j):  # (NX, M): point 2i + j of every interval i (j = 0, 1, 2)
        idx = np.concatenate([layout.states[k][2 * local[first[k]:first[k + 1]] + j]
                              for k in range(k_count)])
        return ca.reshape(z[idx.ravel().tolist()], NX, len(phase_of))

    x0, xm, x1 = points(0), points(1), points(2)
    u = ca.reshape(z[np.concatenate(layout.controls).ravel().tolist()], NU, len(phase_of))
    h = z[layout.tau.tolist()] / ca.DM(counts.astype(float))  # (K,) h_k = τ_k / n_k

    def per_interval(col):  # (K,) per-phase nodes → (NX, M), the same node down each column
        return ca.repmat(ca.reshape(col[phase_of.tolist()], 1, len(phase_of)), NX, 1)

    h8, h6 = per_interval(h / 8), per_interval(h / 6)
    if bary:
        base = _WEIGHTS + _PHASE_PARAMS * phase_of
        e_inv = [ca.reshape(p[(base + 6 + j).tolist()], 1, len(phase_of)) for j in range(4)]
    else:
        e_inv = None
    f0, fm, f1 = (_dynamics(xi, u, e_inv) for xi in (x0, xm, x1))
    d_mid = xm - (x0 + x1) / 2 - h8 * (f0 - f1)
    d_end = x1 - x0 - h6 * (f0 + 4 * fm + f1)

    ends = []
    for k, n in enumerate(structure.intervals):
        cols = slice(int(first[k]), int(first[k + 1]))
        x = ca.reshape(z[layout.states[k].ravel().tolist()], NX, 2 * n + 1)
        hk = h[k]
        if bary:
            b = _WEIGHTS + _PHASE_PARAMS * k
            p2 = p[b:b + 2]
            e = ca.reshape(p[b + 2:b + 6], 2, 2).T
        else:
            p2, e = ca.DM.zeros(2), ca.DM.eye(2)
        add(d_mid[:, cols], "defect")
        add(d_end[:, cols], "defect")
        uk = u[:, cols]
        cost += hk * (c_gamma * ca.sumsqr(uk[0, :]) + c_accel * ca.sumsqr(uk[1, :]))
        dv0, dvm, dv1 = (xi[4, cols] - v_cruise for xi in (x0, xm, x1))
        cost += hk / 6 * c_speed * (ca.sumsqr(dv0) + 4 * ca.sumsqr(dvm) + ca.sumsqr(dv1))
        if bary:
            add(1 - x[0, :] - x[1, :], "alpha2")
        if structure.obstacles:
            add(_exclusions(x[:2, 1:-1] if k == k_count - 1 else x[:2, 1:],
                            structure.obstacles), "obstacle")
        ends.append((x, p2, e))
    for (xa, pa, ea), (xb, pb, eb) in zip(ends[:-1], ends[1:], strict=True):
        add(pa + ea @ xa[:2, -1] - (pb + eb @ xb[:2, 0]))
        add(xa[2:, -1] - xb[2:, 0])
    if structure.final_edge is not None:
        xe0, ye0, xe1, ye1 = structure.final_edge
        xf = ends[-1][0][:2, -1]
        dx, dy = xe1 - xe0, ye1 - ye0
        add(((xf[0] - xe0) * dy - (xf[1] - ye0) * dx) / math.hypot(dx, dy), "edge")
        add(((xf[0] - xe0) * dx + (xf[1] - ye0) * dy) / (dx * dx + dy * dy), "edge")
    total = add(ca.sum1(z[layout.tau.tolist()]))
    layout = Layout(layout.tau, layout.states, layout.controls, layout.n_z,
                    tuple(rows["alpha2"]), int(total[0]),
                    np.concatenate(rows["obstacle"]) if rows["obstacle"] else np.zeros(0, int),
                    np.concatenate(rows["edge"]) if rows["edge"] else np.zeros(0, int),
                    g_rows, np.concatenate(rows["defect"]))
    solver = ca.nlpsol("ocp", "ipopt", {"x": z, "p": p, "f": cost, "g": ca.vertcat(*g)},
                       ipopt_options(structure.time_limit_s, structure.warm_start))
    return solver, layout


#: IPOPT options of a solve started from a converged solution of a coarser mesh (mesh
#: refinement): the barrier parameter starts near where that solve ended, not at 0.1. On the
#: city cases this saved 40 % of the refinement iterations (1e-5, 1e-6, with or without
#: smaller bound pushes: the same); the answers moved by about 1e-6 s of arrival time. Such
#: solves converged in 10–32 iterations on the ten bench city cases and helsinki_block; one
#: that has not by max_iter goes to the cold solve (planner.ocp.transit) instead of running
#: on (bench city_04: 612 iterations, 5.4 s, to "infeasible").
WARM_IPOPT = {"mu_init": 1e-4, "max_iter": 80}


def status_of(ipopt_word: str) -> str:
    """Our status word ("ok", "infeasible", ...) for IPOPT's return status."""
    return "ok" if ipopt_word in _SUCCESS else _STATUS.get(ipopt_word, "failed")


def ipopt_options(time_limit_s: float | None, warm_start: bool = False) -> dict:
    """IPOPT through nlpsol with SX expansion; quiet; wall-time limit per solve. The monotone
    barrier update converged in fewer iterations than the adaptive one on these problems
    (paper_strike: 0.48 s against 0.76 s for the whole plan). No multipliers and no
    re-evaluation of f and g after the solve (nothing here reads them; x is IPOPT's): so no
    "nlp_grad" function, which was 36 % of a stored solver and of its load time."""
    ipopt = {"print_level": 0, "sb": "yes", "max_iter": 1000, "tol": 1e-8,
             "mu_strategy": "monotone"}
    if warm_start:
        ipopt.update(WARM_IPOPT)
    if time_limit_s is not None:
        ipopt["max_wall_time"] = max(float(time_limit_s), 1e-3)
    return {"expand": True, "print_time": False, "ipopt": ipopt, "no_nlp_grad": True,
            "calc_lam_x": False, "calc_lam_p": False, "calc_f": False, "calc_g": False}


def _layout(structure: Structure) -> Layout:
    """Decision vector: per phase [τ_k, states (2n_k+1)×NX, controls n_k×NU]."""
    tau, states, controls = [], [], []
    base = 0
    for n in structure.intervals:
        tau.append(base)
        states.append(base + 1 + np.arange((2 * n + 1) * NX).reshape(2 * n + 1, NX))
        controls.append(states[-1][-1, -1] + 1 + np.arange(n * NU).reshape(n, NU))
        base = int(controls[-1][-1, -1]) + 1
    empty = np.zeros(0, int)
    return Layout(np.array(tau), tuple(states), tuple(controls), base, (), -1, empty, empty, 0,
                  empty)


def _dynamics(x, u, e_inv):
    """f(x, u) (NX × M), column by column: q̇ = E⁻¹ (v cos θ, v sin θ), θ̇, θ̈ = γ, v̇ = a.
    e_inv: the four entries of each column's E⁻¹ (row-major), each (1, M); None: q̇ is the
    velocity itself (Cartesian position)."""
    vx, vy = x[4, :] * ca.cos(x[2, :]), x[4, :] * ca.sin(x[2, :])
    if e_inv is None:
        q_dot = ca.vertcat(vx, vy)
    else:  # as SX mtimes forms each entry: E⁻¹[i, 0]·vx + E⁻¹[i, 1]·vy
        q_dot = ca.vertcat(e_inv[0] * vx + e_inv[1] * vy, e_inv[2] * vx + e_inv[3] * vy)
    return ca.vertcat(q_dot, x[3, :], u[0, :], u[1, :])


def _exclusions(xy, obstacles):
    """Per point and keep-out piece: smooth max of the half-plane distances minus its
    overestimate, ≥ 0 implies the point is outside the piece (log-sum-exp is ≥ max and ≤ max +
    log m / κ)."""
    out = []
    for piece in obstacles:
        n = np.array(piece)
        d = [SHARPNESS_1_M * (n[i, 0] * xy[0, :] + n[i, 1] * xy[1, :] - n[i, 2])
             for i in range(len(n))]
        lse = ca.log(sum(ca.exp(di) for di in d)) / SHARPNESS_1_M
        out.append(lse - math.log(len(n)) / SHARPNESS_1_M)
    return ca.vertcat(*out)


# --- bounds, parameters, guesses ----------------------------------------------------------

def _phase_params(problem: TransitProblem, structure: Structure) -> np.ndarray:
    if structure.position != "barycentric":
        return np.zeros(0)
    out = []
    for tri in problem.triangles_m:
        e = np.column_stack([tri[0] - tri[2], tri[1] - tri[2]])
        out.append(np.concatenate([tri[2], e.ravel(), np.linalg.inv(e).ravel()]))
    return np.concatenate(out)


def _state_bounds(layout: Layout, lim, scale: float) -> tuple[np.ndarray, np.ndarray]:
    lbx, ubx = np.full(layout.n_z, -np.inf), np.full(layout.n_z, np.inf)
    lbx[layout.tau], ubx[layout.tau] = 0.0, 1e4
    rate = lim.heading_rate_max_rad_s * scale
    for st, ct in zip(layout.states, layout.controls, strict=True):
        lbx[st[:, 3]], ubx[st[:, 3]] = -rate, rate
        lbx[st[:, 4]], ubx[st[:, 4]] = lim.v_min_m_s, lim.v_max_m_s
        lbx[ct[:, 0]], ubx[ct[:, 0]] = -lim.gamma_max_rad_s2 * scale, lim.gamma_max_rad_s2 * scale
        lbx[ct[:, 1]], ubx[ct[:, 1]] = -lim.accel_max_m_s2 * scale, lim.accel_max_m_s2 * scale
    return lbx, ubx


def _boundary_conditions(problem: TransitProblem, structure: Structure, layout: Layout,
                         lbx, ubx, lbg, ubg, space: CartesianSpace | None) -> None:
    """Weight bounds (barycentric) or the box and exclusions (Cartesian); start state, portal
    and arrival conditions, final heading."""
    k_count = problem.phases
    s = problem.start
    first, last = layout.states[0][0], layout.states[-1][-1]
    if structure.position == "barycentric":
        for k in range(k_count):
            st, lo, hi = layout.states[k], problem.alpha_lo[k], problem.alpha_hi[k]
            lbx[st[:, 0]], ubx[st[:, 0]] = lo[0], hi[0]
            lbx[st[:, 1]], ubx[st[:, 1]] = lo[1], hi[1]
            lbg[layout.alpha2_rows[k]], ubg[layout.alpha2_rows[k]] = lo[2], hi[2]
        for k, (o0, o1) in enumerate(problem.portal_opposite):
            _fix_weight(layout, k, -1, o0, lbx, ubx, lbg, ubg)
            _fix_weight(layout, k + 1, 0, o1, lbx, ubx, lbg, ubg)
        for vertex in range(3):
            _bound_weight(layout, k_count - 1, -1, vertex, problem.final_lo[vertex],
                          problem.final_hi[vertex], lbx, ubx, lbg, ubg)
        q0 = to_barycentric(problem.triangles_m[0], (s.x_m, s.y_m))[:2]
    else:
        xmin, ymin, xmax, ymax = space.box_m
        for st in layout.states:
            lbx[st[:, 0]], ubx[st[:, 0]] = xmin, xmax
            lbx[st[:, 1]], ubx[st[:, 1]] = ymin, ymax
        lbg[layout.obstacle_rows], ubg[layout.obstacle_rows] = 0.0, np.inf
        lbg[layout.edge_rows], ubg[layout.edge_rows] = (0.0, 0.0), (0.0, 1.0)
        q0 = (s.x_m, s.y_m)
    lbx[first] = ubx[first] = (*q0, s.heading_rad, s.heading_rate_rad_s, s.speed_m_s)
    lbx[last[2]] = ubx[last[2]] = problem.final_heading_rad
    if problem.straight_arrival:  # no turn at the gate for the tracking to lag
        lbx[last[3]] = ubx[last[3]] = 0.0


def _fix_weight(layout: Layout, k: int, point: int, vertex: int, lbx, ubx, lbg, ubg) -> None:
    """α_vertex = 0 at one collocation point of phase k (a portal)."""
    _bound_weight(layout, k, point, vertex, 0.0, 0.0, lbx, ubx, lbg, ubg)


def _bound_weight(layout: Layout, k: int, point: int, vertex: int, lo: float, hi: float,
                  lbx, ubx, lbg, ubg) -> None:
    """lo ≤ α_vertex ≤ hi at one collocation point of phase k."""
    if vertex < 2:
        idx = layout.states[k][point, vertex]
        lbx[idx], ubx[idx] = lo, hi
    else:
        row = layout.alpha2_rows[k][point]
        lbg[row], ubg[row] = lo, hi


def _guess_from_path(problem: TransitProblem, structure: Structure):
    """(τ (K,), per-phase point states (2n+1, NX) with Cartesian position, per-phase controls
    (n+1, NU)) interpolated from the problem's guess path."""
    g = problem.guess
    br = g.breaks_s
    tau = np.maximum(np.diff(br), 1e-3)
    cols = (g.x_m, g.y_m, g.heading_rad, g.heading_rate_rad_s, g.speed_m_s)
    states, controls = [], []
    for k, n in enumerate(structure.intervals):
        t = np.linspace(br[k], br[k + 1], 2 * n + 1)
        states.append(np.column_stack([np.interp(t, g.t_s, c) for c in cols]))
        controls.append(np.zeros((n, NU)))
    return tau, states, controls


def _guess_from_solution(sol: Collocation, structure: Structure):
    """The same triple from a previous solution, re-sampled onto `structure`'s points."""
    states, controls = [], []
    for k, n in enumerate(structure.intervals):
        m = sol.phase == k
        frac_old = np.linspace(0.0, 1.0, m.sum())
        frac = np.linspace(0.0, 1.0, 2 * n + 1)
        cols = (sol.x_m, sol.y_m, sol.heading_rad, sol.heading_rate_rad_s, sol.speed_m_s)
        states.append(np.column_stack([np.interp(frac, frac_old, c[m]) for c in cols]))
        controls.append(np.column_stack([np.interp(frac[1::2], frac_old, c[m])
                                         for c in (sol.gamma_rad_s2, sol.accel_m_s2)]))
    return sol.tau_s.copy(), states, controls


def _pack(problem: TransitProblem, structure: Structure, layout: Layout, tau, states,
          controls) -> np.ndarray:
    z = np.zeros(layout.n_z)
    z[layout.tau] = tau
    for k in range(len(structure.intervals)):
        st = states[k].copy()
        if structure.position == "barycentric":
            lam = to_barycentric(problem.triangles_m[k], st[:, :2])
            lo, hi = problem.alpha_lo[k], problem.alpha_hi[k]
            lam = np.clip(lam, lo, hi)
            st[:, :2] = (lam / lam.sum(axis=1, keepdims=True))[:, :2]
        z[layout.states[k]] = st
        z[layout.controls[k]] = controls[k]
    return z


# --- solving ------------------------------------------------------------------------------

def _run(solver, structure: Structure, layout: Layout, triangles, z0, p, lbx, ubx, lbg,
         ubg) -> Collocation:
    t0 = time.perf_counter()
    out = solver(x0=z0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    elapsed = time.perf_counter() - t0
    stats = solver.stats()
    word = stats.get("return_status", "unknown")
    z = np.asarray(out["x"]).ravel()
    status = status_of(word)
    return _unpack(structure, layout, triangles, z, status, word,
                   int(stats.get("iter_count", -1)), elapsed, float(out["f"]))


def _unpack(structure, layout, triangles, z, status, word, iters, elapsed,
            objective) -> Collocation:
    tau = z[layout.tau]
    cols = {k: [] for k in ("t", "x", "y", "th", "om", "v", "g", "a", "ph", "alpha")}
    t_base = 0.0
    for k, n in enumerate(structure.intervals):
        st = z[layout.states[k]]
        u = z[layout.controls[k]]
        if structure.position == "barycentric":
            lam = np.column_stack([st[:, :2], 1.0 - st[:, :2].sum(axis=1)])
            xy = to_cartesian(triangles[k], lam)
            cols["alpha"].append(lam)
        else:
            xy = st[:, :2]
        full_u = np.repeat(u, 2, axis=0)
        full_u = np.vstack([full_u, full_u[-1:]])
        cols["t"].append(t_base + np.linspace(0.0, tau[k], 2 * n + 1))
        t_base += tau[k]
        for key, c in zip(("x", "y", "th", "om", "v"), (xy[:, 0], xy[:, 1], *st[:, 2:].T),
                          strict=True):
            cols[key].append(c)
        cols["g"].append(full_u[:, 0])
        cols["a"].append(full_u[:, 1])
        cols["ph"].append(np.full(2 * n + 1, k))
    cat = {k: np.concatenate(v) if v else None for k, v in cols.items()}
    return Collocation(cat["t"], cat["x"], cat["y"], cat["th"], cat["om"], cat["v"], cat["g"],
                       cat["a"], cat["ph"].astype(np.int64),
                       cat["alpha"] if structure.position == "barycentric" else None, z,
                       structure=structure, status=status, ipopt_status=word, iterations=iters,
                       solve_time_s=elapsed, objective=objective, tau_s=tau)
