"""Schedule keeper: the ground-side controller that keeps an ArduPlane on its plan's schedule
by commanding airspeed (SI units inside; degE7 and NED only at the MAVLink boundary).

ArduPlane keeps no schedule: it flies its mission at the airspeed it is told. The keeper
closes the loop on the ground. Each tick (≥ 1 Hz, on the vehicle's clock) it projects the
vehicle's position (GLOBAL_POSITION_INT) onto the planned path — a monotone search forward
from the last match within `window_m`, so a path that passes a point twice (a holding circle
flown for several laps) is never matched a lap ahead or behind; the first search starts half a
window short of where the schedule has the vehicle then, which need not be the schedule's
start — and compares the along-track progress s [m] with the plan's s_plan(t). The
along-track error e = s_plan(t) − s [m] (> 0: late) sets the ground speed wanted along the
path

    g = v_plan(t + lead) + ê / tau_s + ki · ∫ ê dt,   ê = e + damp · (v_plan(t) − v_along)

(the integral, frozen while the command saturates, takes up what the feed-forward does not
know: the vehicle's true ÷ indicated airspeed, path shortening in turns). ê is the error
`damp` seconds on at its present rate, v_along the vehicle's ground velocity
(GLOBAL_POSITION_INT vx, vy: the EKF's) along the path: a catch-up eases off while the error
is still closing, and the integral takes up only the error the loop would be left with.
Acting on e itself, the airspeed's lag (below) and the integral of a large error carried
vehicles well early: released 3.5 m late to 4.1 m early, which in a tailwind at AIRSPEED_MIN
could not be taken back (city corpus_02, mission mode in wind), 9.6 m late to 5.9 m early
(corpus_04). Without a ground velocity, ê = e. With the wind w
(ArduPlane's WIND estimate) split along (w_t) and across (w_c) the path's tangent, the true
airspeed that makes g along it is sqrt((g − w_t)² + w_c²); divided by `eas2tas` it is the
airspeed command, clamped to [AIRSPEED_MIN, AIRSPEED_MAX] and sent as DO_CHANGE_SPEED
(param1 = 0, airspeed) — what ArduPlane executes. ArduPlane's airspeed follows its target
with a lag (TECS, about 4 s on SITL's plane), so the feed-forward is taken `lead_s` ahead:
the planned speed at t + lead and the wind split along the path where the plan is then.

`Schedule` and `ScheduleKeeper` are the pure core (deterministic given their inputs, no
sockets); `mavlink_bridge.keeper_link.FleetKeeper` drives them over MAVLink.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from salvo.planfile import PlanAircraft

#: default time constant of the along-track error [s]
TAU_S = 5.0
#: default integral gain [1/s²]
KI = 0.01
#: how far ahead of the last match the projection searches [m]
WINDOW_M = 150.0
#: the search reaches this [m] beyond twice the vehicle's displacement since its last
#: position (GPS noise: σ 1 m per position)
REACH_M = 10.0
#: feed-forward look-ahead [s]: the airspeed responds with a lag (ArduPlane's TECS)
LEAD_S = 4.0
#: the along-track error is acted on this far ahead at its present rate [s] (the same lag)
DAMP_S = 4.0


@dataclass(frozen=True, eq=False)
class Schedule:
    """A planned path with its timing: samples at times `t_s` [s, the vehicle's clock],
    positions `x_m`, `y_m` [m, local ENU], and their along-track distance `s_m` [m]."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    s_m: np.ndarray

    @classmethod
    def of(cls, t_s, x_m, y_m) -> Schedule:
        """From samples (times strictly increasing)."""
        t, x, y = (np.asarray(a, dtype=float) for a in (t_s, x_m, y_m))
        if len(t) < 2 or not np.all(np.diff(t) > 0):
            raise ValueError("a schedule needs at least two samples at increasing times")
        s = np.r_[0.0, np.cumsum(np.hypot(np.diff(x), np.diff(y)))]
        return cls(t, x, y, s)

    @property
    def end_s(self) -> float:
        """Time [s] of the last sample."""
        return float(self.t_s[-1])

    def s_at(self, t: float) -> float:
        """Planned along-track distance [m] at time t [s] (held beyond the ends)."""
        return float(np.interp(t, self.t_s, self.s_m))

    def segment_at(self, s_m: float, lo: int = 0) -> int:
        """Index of the segment holding along-track s_m [m] (no lower than `lo`)."""
        return int(np.clip(np.searchsorted(self.s_m, s_m, side="right") - 1, lo,
                           len(self.s_m) - 2))

    def v_at(self, t: float) -> float:
        """Planned ground speed along the path [m/s] at time t [s] (the ends' beyond them)."""
        k = int(np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.t_s) - 2))
        return float((self.s_m[k + 1] - self.s_m[k]) / (self.t_s[k + 1] - self.t_s[k]))

    def then(self, other: Schedule) -> Schedule:
        """This schedule followed by `other` (which starts where this one ends; a first
        sample of `other` at or before this one's last instant is dropped)."""
        drop = 1 if other.t_s[0] <= self.t_s[-1] + 1e-9 else 0
        if other.t_s[drop] <= self.t_s[-1]:
            raise ValueError("the next schedule starts before this one ends")
        return Schedule.of(np.r_[self.t_s, other.t_s[drop:]], np.r_[self.x_m, other.x_m[drop:]],
                           np.r_[self.y_m, other.y_m[drop:]])


def transit_schedule(a: PlanAircraft, release_s: float) -> Schedule:
    """The plan aircraft's transit (its trajectory from the end of its orbit, or from t = 0
    without one) on the vehicle's clock, t = 0 of the plan at `release_s` [s]."""
    tr = a.trajectory
    t0 = a.orbit.time_s if a.orbit.count > 0 else 0.0
    k = int(np.searchsorted(tr.t_s, t0 - 1e-9))
    t, x, y = tr.t_s[k:], tr.x_m[k:], tr.y_m[k:]
    keep = np.r_[True, np.diff(t) > 1e-9]
    return Schedule.of(t[keep] + release_s, x[keep], y[keep])


def nearest(sch: Schedule, x: float, y: float, k0: int, s0: float,
            window_m: float) -> tuple[float, float, int]:
    """(along-track s [m], cross-track [m, > 0 left of the path], segment) of the point
    (x, y) [m] on `sch`: the nearest point of the segments from segment k0 (progress s0 [m])
    to `window_m` beyond s0, and never behind s0 — a monotone search, so a path that passes a
    point twice (a holding circle flown for several laps) is never matched a lap off."""
    k1 = int(np.searchsorted(sch.s_m, s0 + window_m, side="right"))
    k1 = min(max(k1, k0 + 1), len(sch.s_m) - 1)
    ax, ay = sch.x_m[k0:k1], sch.y_m[k0:k1]
    dx, dy = sch.x_m[k0 + 1:k1 + 1] - ax, sch.y_m[k0 + 1:k1 + 1] - ay
    seg2 = np.maximum(dx * dx + dy * dy, 1e-12)
    u = np.clip(((x - ax) * dx + (y - ay) * dy) / seg2, 0.0, 1.0)
    px, py = ax + u * dx, ay + u * dy
    d2 = (x - px) ** 2 + (y - py) ** 2
    i = int(np.argmin(d2))
    k = k0 + i
    s = float(sch.s_m[k] + u[i] * math.sqrt(seg2[i]))
    cross = float((dx[i] * (y - ay[i]) - dy[i] * (x - ax[i])) / math.sqrt(seg2[i]))
    return max(s, s0), cross, k


class Match:
    """A vehicle's monotone match on a path (`nearest` from its last match), the search
    reaching no further than the vehicle can have flown since its last position: REACH_M
    plus twice its displacement [m] (at most `window_m`; the first match searches the whole
    window from `s_m`). A path that comes back close to itself — a hook turn's loop onto
    the target edge — is so never matched on its later pass while the vehicle still flies
    the earlier one: city corpus_10's A3, matched 63 m on across its loop in a wind, was
    steered straight to its end and arrived 9.9 s early."""

    def __init__(self, path: Schedule, window_m: float, s_m: float = 0.0):
        self.path, self.window_m = path, window_m
        self.s_m = s_m
        self.k = path.segment_at(s_m)
        self._xy: tuple[float, float] | None = None

    def __call__(self, x: float, y: float) -> tuple[float, float, int]:
        """(along-track s [m], cross-track [m, > 0 left], segment) of the vehicle at
        (x, y) [m]."""
        window = self.window_m
        if self._xy is not None:
            flown = math.hypot(x - self._xy[0], y - self._xy[1])
            window = min(window, REACH_M + 2.0 * flown)
        s, cross, self.k = nearest(self.path, x, y, self.k, self.s_m, window)
        self.s_m, self._xy = s, (x, y)
        return s, cross, self.k


@dataclass(frozen=True)
class KeeperOutput:
    """One tick: airspeed command [m/s, as ArduPlane's airspeed: indicated], whether it was
    clamped, along-track progress `s_m` and plan `s_plan_m` [m], error `error_m` [m, > 0
    late] and in time `error_s` [s], cross-track distance [m, > 0 left of the path]."""

    airspeed_m_s: float
    saturated: bool
    s_m: float
    s_plan_m: float
    error_m: float
    error_s: float
    crosstrack_m: float


class ScheduleKeeper:
    """The controller of one vehicle (see the module docstring); `update` once per tick."""

    def __init__(self, schedule: Schedule, *, airspeed_min_m_s: float,
                 airspeed_max_m_s: float, eas2tas: float = 1.0, tau_s: float = TAU_S,
                 ki: float = KI, window_m: float = WINDOW_M, lead_s: float = LEAD_S,
                 damp_s: float = DAMP_S):
        if not 0 < airspeed_min_m_s <= airspeed_max_m_s:
            raise ValueError("airspeed limits must satisfy 0 < min <= max")
        self.schedule = schedule
        self.v_min, self.v_max = airspeed_min_m_s, airspeed_max_m_s
        self.eas2tas, self.tau_s, self.ki = eas2tas, tau_s, ki
        self.window_m, self.lead_s, self.damp_s = window_m, lead_s, damp_s
        self._match: Match | None = None
        self._integral = 0.0  # ∫ ê dt [m·s]
        self._t: float | None = None

    def tangent(self, k: int) -> tuple[float, float]:
        """Unit tangent of segment k of the path."""
        sch = self.schedule
        dx, dy = sch.x_m[k + 1] - sch.x_m[k], sch.y_m[k + 1] - sch.y_m[k]
        n = math.hypot(dx, dy) or 1.0
        return dx / n, dy / n

    def update(self, t: float, x: float, y: float, *,
               wind_e_m_s: float = 0.0, wind_n_m_s: float = 0.0,
               ground_m_s: tuple[float, float] | None = None) -> KeeperOutput:
        """The command for the vehicle at (x, y) [m] at time t [s, the vehicle's clock] with
        the wind (blowing towards east/north) [m/s] and its ground velocity (east, north)
        [m/s] (None: not known, no damping)."""
        sch = self.schedule
        s_plan = sch.s_at(t)
        if self._match is None:  # the first: searched about where the schedule has it now
            self._match = Match(sch, self.window_m, max(0.0, s_plan - 0.5 * self.window_m))
        s, cross, k = self._match(x, y)
        error = s_plan - s
        t_ff = min(t + self.lead_s, sch.end_s - 1e-6)
        v_plan = sch.v_at(t_ff)
        dt = 0.0 if self._t is None else max(0.0, t - self._t)
        self._t = t
        k_ff = sch.segment_at(sch.s_at(t_ff), lo=k)
        ux, uy = self.tangent(k_ff)
        w_t = wind_e_m_s * ux + wind_n_m_s * uy
        w_c = -wind_e_m_s * uy + wind_n_m_s * ux
        ahead = error
        if ground_m_s is not None:
            tx, ty = self.tangent(k)
            ahead += self.damp_s * (sch.v_at(t) - (ground_m_s[0] * tx + ground_m_s[1] * ty))

        def command(integral: float) -> float:
            g = v_plan + ahead / self.tau_s + self.ki * integral
            return math.sqrt((g - w_t) ** 2 + w_c ** 2) * (1.0 if g >= w_t else -1.0) \
                / self.eas2tas

        trial = self._integral + ahead * dt
        raw = command(trial)
        saturated = not self.v_min <= raw <= self.v_max
        if not saturated or (raw > self.v_max) != (ahead > 0):  # anti-windup
            self._integral = trial
        else:
            raw = command(self._integral)
        airspeed = min(max(raw, self.v_min), self.v_max)
        v_err = max(v_plan, 1.0)
        return KeeperOutput(airspeed, saturated, s, s_plan, error, error / v_err, cross)
