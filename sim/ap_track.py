"""Timed track — an idealised autopilot behaviour no real autopilot has (SI units, sim clock).

Timed track (AUTO after a NAV_DELAY release): when a NAV_DELAY releases, the items after it
(DO_CHANGE_SPEED, NAV_WAYPOINT, NAV_LOITER_TURNS, up to the first item it cannot time) become one
`TimedTrack`: the mission's own path, sampled every TRACK_STEP_M. Through the waypoints it
is a C¹ chain of cubic Hermite pieces whose vertex tangent and curvature are those of the
circle through each waypoint and its neighbours (exact wherever the waypoints sample an arc;
for optimal plans the waypoints are dense samples of a γ-feasible path, which is followed as
it is), curvature linear between the vertices; loiters are exact circles at the commanded
radius (joined where they pass within ON_CIRCLE_M of the entry point, else radially) and
are left where they were joined. A first waypoint within its acceptance radius of the
release position is reached at once. The schedule is the mission's own timing: each leg takes
its chord (loiter: its arc) ÷ the ground speed of the last DO_CHANGE_SPEED, from the release
instant, the path between two waypoints flown at the speed that keeps that time. Curvature
is spread only where it changes faster than PLAN_SHARE·γmax/v² allows (seed plans; each turn's
heading change kept). Lateral guidance: curvature feed-forward TRACK_LEAD_S ahead (the rate
loop's lag) plus a course loop onto the track (K_TRACK_COURSE, cross-track convergence
TRACK_XTRACK_S) whose correction is no faster than TRACK_FEEDBACK_GAMMA_SHARE·γmax can take
out again (stable when the path itself uses the γ limit), the course rate converted to a
heading rate through the wind triangle. Speed: ground speed = schedule speed +
K_SCHEDULE·(scheduled − flown arc length) within the airspeed range, wind-corrected, so
along-track lag does not accumulate into arrival error; every speed step of the schedule is
ramped time-symmetrically (the box average of its kink) within PLAN_SHARE·accel_max and, on
curved track, slowly enough that a·κ stays within STEP_GAMMA_SHARE·γmax. Items on the track
complete when the flown arc length passes their end. Other missions keep the L1/vector-field
guidance of `sim.ap_nav`.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, replace

import numpy as np

from salvo.scenario import Limits
from sim.ap_mission import DO_CHANGE_SPEED, NAV_LOITER_TURNS, NAV_WAYPOINT, Mission, _Active
from sim.ap_nav import TWO_PI
from sim.estimator import NavState

#: (tuned on paper_strike: 0.4 s leaves metres of cross-track error in full-γ S-turns).
TRACK_LEAD_S = 0.7
#: Track course loop: gain [1/s] and cross-track convergence time T [s] (course demand
#: tangent − atan(e / (T·v))).
K_TRACK_COURSE = 0.9
TRACK_XTRACK_S = 3.0
#: Schedule loop gain [1/s]: ground speed = reference speed + K·(reference − progress) [m].
K_SCHEDULE = 0.5
#: Share of the heading-acceleration and acceleration limits the reference plans with.
PLAN_SHARE = 0.97
#: Longest track segment [m] (legs are split so curvature stays local) and loiter arc step.
TRACK_STEP_M = 1.0
#: How far ahead of the current segment the projection searches [segments].
TRACK_SEARCH = 40
#: Iteration cap of the curvature smoothing.
SMOOTH_ITERATIONS = 20000
#: A loiter circle passing this close [m] to where it is entered from is joined there.
ON_CIRCLE_M = 0.5
#: Speed steps on a curved track ramp so slowly that a·κ stays within this share of γmax,
#: κ the largest curvature within STEP_KAPPA_WINDOW_S [s] of the step.
STEP_GAMMA_SHARE = 0.3
#: Share of γmax the track's course feedback may plan to take out its correction with.
TRACK_FEEDBACK_GAMMA_SHARE = 0.3
STEP_KAPPA_WINDOW_S = 2.0
#: Re-timing for the wind (`retime_track`): period [s], how far ahead of now the schedule is
#: re-timed [s] (the nearer part is kept, so the reference is continuous), speed headroom
#: [m/s] left to the schedule loop, and share of the turn-rate limit a re-timed curve may use.
RETIME_PERIOD_S = 1.0
RETIME_LEAD_S = 1.0
RETIME_HEADROOM_M_S = 0.25
RETIME_RATE_SHARE = 0.95
#: Estimated wind [m/s] below which the schedule is re-timed for calm (the mission's own
#: timing wherever it is flyable).
RETIME_MIN_WIND_M_S = 0.5


@dataclass(frozen=True, eq=False)
class TimedTrack:
    """The mission after a NAV_DELAY release as one path with its schedule (see module
    docstring). Vertices (N+1): x, y [m], arc length s [m], tangent [rad], feed-forward
    curvature kappa [1/m] and scheduled time t [s from release]; segments (N): ground speed
    [m/s] and mission seq. `end_s` maps each mission item on the track to the arc length at
    which it completes. `v_before` [m/s] extrapolates the schedule before the release, `h` [s]
    is the half window of the schedule's box average (so speed steps ramp within the
    acceleration limit), `area` the running integral of s(t) at the vertex times [m·s]."""

    t0: float
    x: list
    y: list
    s: list
    tangent: list
    kappa: list
    t: list
    area: list
    speed: list
    seq: list
    end_s: dict
    v_before: float
    h: float
    at_hold: bool = False
    step_t: tuple = ()
    step_dv: tuple = ()
    step_h: tuple = ()
    plan_speed: tuple = ()
    t_end: float = math.nan

    @property
    def length(self) -> float:
        return self.s[-1]

    def scheduled(self, tau: float) -> float:
        """Planned arc length [m] at tau [s from release] (extrapolated outside the track)."""
        t = self.t
        if tau <= 0.0:
            return self.v_before * tau
        if tau >= t[-1]:
            return self.s[-1] + self.speed[-1] * (tau - t[-1])
        k = bisect.bisect_right(t, tau) - 1
        return self.s[k] + self.speed[k] * (tau - t[k])

    def _integral(self, tau: float) -> float:
        """∫₀^tau scheduled(u) du [m·s]."""
        t = self.t
        if tau <= 0.0:
            return 0.5 * self.v_before * tau * tau
        if tau >= t[-1]:
            d = tau - t[-1]
            return self.area[-1] + self.s[-1] * d + 0.5 * self.speed[-1] * d * d
        k = bisect.bisect_right(t, tau) - 1
        d = tau - t[k]
        return self.area[k] + self.s[k] * d + 0.5 * self.speed[k] * d * d

    def reference(self, tau: float) -> tuple[float, float]:
        """(arc length [m], ground speed [m/s]) of the schedule at tau with every speed step
        ramped over its own window: the box average of that kink over ±step_h (so the ramp
        is time-symmetric and keeps the schedule's timing outside the window)."""
        if not self.step_t:
            h = self.h
            s_ref = (self._integral(tau + h) - self._integral(tau - h)) / (2.0 * h)
            v_ref = (self.scheduled(tau + h) - self.scheduled(tau - h)) / (2.0 * h)
            return s_ref, v_ref
        s_ref = self.scheduled(tau)
        t = self.t
        if tau <= 0.0:
            v_ref = self.v_before
        elif tau >= t[-1]:
            v_ref = self.speed[-1]
        else:
            v_ref = self.speed[bisect.bisect_right(t, tau) - 1]
        lo = bisect.bisect_left(self.step_t, tau - self.h)
        hi = bisect.bisect_right(self.step_t, tau + self.h)
        for j in range(lo, hi):
            tj, dv, h = self.step_t[j], self.step_dv[j], self.step_h[j]
            u = tau - tj
            if -h < u < h:
                s_ref += dv * ((u + h) ** 2 / (4.0 * h) - max(u, 0.0))
                v_ref += dv * ((u + h) / (2.0 * h) - (1.0 if u > 0.0 else 0.0))
        return s_ref, v_ref

    def curvature(self, k: int, along: float) -> float:
        """Feed-forward curvature [1/m] at `along` metres into segment k (beyond: clamped)."""
        s = self.s
        while k + 1 < len(s) - 1 and along > s[k + 1] - s[k]:
            along -= s[k + 1] - s[k]
            k += 1
        seg = s[k + 1] - s[k]
        f = min(max(along / seg, 0.0), 1.0) if seg > 0 else 0.0
        return self.kappa[k] + f * (self.kappa[k + 1] - self.kappa[k])

    def locate(self, k: int, x: float, y: float) -> tuple[int, float, float]:
        """Nearest segment at or after k (within TRACK_SEARCH): (index, along [m], cross-track
        [m, left of the track positive])."""
        best = None
        xs, ys = self.x, self.y
        for j in range(k, min(k + TRACK_SEARCH, len(xs) - 1)):
            ax, ay = xs[j], ys[j]
            dx, dy = xs[j + 1] - ax, ys[j + 1] - ay
            seg = math.hypot(dx, dy)
            ux, uy = dx / seg, dy / seg
            along = (x - ax) * ux + (y - ay) * uy
            cross = ux * (y - ay) - uy * (x - ax)
            clamped = min(max(along, 0.0), seg)
            d2 = (along - clamped) ** 2 + cross * cross
            if best is None or d2 < best[0] - 1e-12:
                best = (d2, j, along, cross)
        _, j, along, cross = best
        return j, along, cross


def build_track(mission: Mission, first: int, *, x: float, y: float, course: float | None,
                t0: float, speed: float, rate: float | None, ground_speed: float,
                limits: Limits, wp_radius: float = 5.0) -> TimedTrack | None:
    """The timed track of mission items from `first` on, flown from (x, y) at release t0 [s],
    or None when no flyable leg follows. It stops before any item it cannot time (another
    NAV_DELAY, DO_JUMP, RTL, unlimited loiter). `speed` [m/s] is the ground speed before the
    first DO_CHANGE_SPEED; `course` [rad], `rate` [rad/s] and `ground_speed` [m/s] the state
    at release (course = rate = None: the path's own tangent and curvature at (x, y), the
    hold preview). A first NAV_WAYPOINT within its acceptance radius (param2, else
    `wp_radius`) of (x, y) is reached at once, and a loiter whose circle passes within
    ON_CIRCLE_M of the point it is entered from is joined where it passes (no radial leg):
    then the track starts at the hold point (`at_hold`)."""
    px, py = [x], [y]
    fixed = [(math.nan, math.nan)]  # per vertex: exact (tangent, curvature), NaN = from waypoints
    pieces = []  # per leg: (speed, seq, nominal length [m]: chord, or exact arc on a circle)
    at_once: list[int] = []
    at_hold = False
    v = speed
    for seq in range(first, len(mission.items)):
        item = mission.items[seq]
        cmd = item.command
        if cmd == DO_CHANGE_SPEED:
            if math.isfinite(item.param2) and item.param2 > 0 and int(item.param1) in (0, 1):
                v = item.param2
            continue
        if cmd not in (NAV_WAYPOINT, NAV_LOITER_TURNS):
            break
        wx, wy, _ = mission.local[seq]
        if math.isnan(wx):
            wx, wy = px[-1], py[-1]
        if cmd == NAV_WAYPOINT:
            accept = item.param2 if math.isfinite(item.param2) and item.param2 > 0 else wp_radius
            if not pieces and math.hypot(wx - x, wy - y) <= accept:
                at_once.append(seq)
                at_hold = True
                continue
            _append_line(px, py, fixed, pieces, wx, wy, v, seq)
            continue
        p3 = item.param3
        r = abs(p3) if math.isfinite(p3) and p3 != 0.0 else None
        if r is None or not math.isfinite(item.param1) or item.param1 < 1:
            break
        lam = -1 if p3 > 0 else 1
        phi = math.atan2(py[-1] - wy, px[-1] - wx)
        if abs(math.hypot(px[-1] - wx, py[-1] - wy) - r) > ON_CIRCLE_M:
            _append_line(px, py, fixed, pieces, wx + r * math.cos(phi), wy + r * math.sin(phi),
                         v, seq)
        elif not pieces:
            at_hold = True
        fixed[-1] = (phi + lam * 0.5 * math.pi, lam / r)
        sweep = math.floor(item.param1) * TWO_PI
        n = max(8, math.ceil(sweep * r / TRACK_STEP_M))
        for i in range(1, n + 1):
            a = phi + lam * sweep * i / n
            px.append(wx + r * math.cos(a))
            py.append(wy + r * math.sin(a))
            fixed.append((a + lam * 0.5 * math.pi, lam / r))
            pieces.append((v, seq, r * sweep / n))
    if not pieces:
        return None
    v0 = max(ground_speed, 0.5)
    pin = None if course is None else (course, (rate or 0.0) / v0)
    x, y, tangent, kappa, seg_piece = _fine_path(np.asarray(px), np.asarray(py), fixed, pin)
    seg_len = np.hypot(np.diff(x), np.diff(y))
    # each leg takes its nominal length ÷ its commanded speed (the mission's own timing);
    # the path between the waypoints is flown at the speed that keeps that
    piece_len = np.bincount(seg_piece, weights=seg_len, minlength=len(pieces))
    piece_v = np.array([p[0] for p in pieces], dtype=float)
    piece_t = np.array([p[2] for p in pieces], dtype=float) / piece_v
    seg_v = (piece_len / piece_t)[seg_piece]
    seg_seq = np.array([p[1] for p in pieces], dtype=int)[seg_piece]
    weight = 0.5 * (np.r_[0.0, seg_len] + np.r_[seg_len, 0.0])
    kappa = smooth_curvature(kappa, weight, seg_len,
                             PLAN_SHARE * limits.gamma_max_rad_s2 / np.maximum(seg_v, v0) ** 2)
    s = np.r_[0.0, np.cumsum(seg_len)]
    sched = _schedule(s, seg_v, kappa, ground_speed, limits)
    end_s = {int(q): 0.0 for q in at_once}
    end_s.update({int(q): float(s[k + 1]) for k, q in enumerate(seg_seq)})
    return TimedTrack(t0=t0, x=x.tolist(), y=y.tolist(), s=s.tolist(), tangent=tangent.tolist(),
                      kappa=kappa.tolist(), seq=seg_seq.tolist(), end_s=end_s,
                      v_before=ground_speed, at_hold=at_hold, plan_speed=tuple(seg_v.tolist()),
                      t_end=sched["t"][-1], **sched)


def _schedule(s: np.ndarray, seg_v: np.ndarray, kappa: np.ndarray, ground_speed: float,
              limits: Limits) -> dict:
    """The schedule of a track flown at segment ground speeds `seg_v` from the release at
    `ground_speed`: vertex times, running integral of s(t), and every speed step with its ramp
    half window (the TimedTrack fields t, area, speed, h, step_t, step_dv, step_h)."""
    seg_len = np.diff(s)
    dt = seg_len / seg_v
    t = np.r_[0.0, np.cumsum(dt)]
    area = np.r_[0.0, np.cumsum(s[:-1] * dt + 0.5 * seg_v * dt ** 2)]
    # speed steps of the schedule (the release included), each ramped at most at the
    # acceleration limit and, where the track is curved, slowly enough that the heading
    # acceleration a·κ of speeding up on the curve leaves STEP_GAMMA_SHARE of γmax
    dv = np.diff(np.r_[ground_speed, seg_v])
    at = np.flatnonzero(np.abs(dv) > 1e-9)
    amax = PLAN_SHARE * limits.accel_max_m_s2
    lo = np.searchsorted(t, t[at] - STEP_KAPPA_WINDOW_S, side="left")
    hi = np.searchsorted(t, t[at] + STEP_KAPPA_WINDOW_S, side="right")
    akap = np.abs(kappa)
    step_h = []
    for i, a, b in zip(at, lo, hi, strict=True):
        kap = float(np.max(akap[a:b])) if b > a else 0.0
        accel = min(amax, STEP_GAMMA_SHARE * limits.gamma_max_rad_s2 / max(kap, 1e-9))
        step_h.append(max(0.05, abs(float(dv[i])) / (2.0 * accel)))
    return {"t": t.tolist(), "area": area.tolist(), "speed": seg_v.tolist(),
            "h": max(step_h, default=0.05), "step_t": tuple(float(t[i]) for i in at),
            "step_dv": tuple(float(dv[i]) for i in at), "step_h": tuple(step_h)}


def retime_track(tr: TimedTrack, tau: float, wind_e: float, wind_n: float, *,
                 v_lo: float, v_hi: float, limits: Limits) -> TimedTrack:
    """The track with its schedule beyond tau + RETIME_LEAD_S [s from release] re-timed for
    the wind (wind_e, wind_n) [m/s] so that it stays flyable and still ends at the planned
    arrival: segment j is flown at u_j = clip(c·v_j, lo_j, hi_j), v_j its planned speed and c
    the one factor that keeps the planned end time; hi_j is the ground speed airspeed v_hi
    gives along the segment (less RETIME_HEADROOM_M_S for the schedule loop where c raises
    the speed above the plan, and no faster than RETIME_RATE_SHARE of the turn-rate limit
    allows on curves), lo_j likewise from v_lo. Calm and feasible: unchanged (c = 1). The
    schedule before the re-timed part is kept, so the reference does not jump."""
    t = np.asarray(tr.t)
    n = len(t) - 1
    k1 = int(np.searchsorted(t, tau + RETIME_LEAD_S, side="left"))
    if k1 >= n or not tr.plan_speed:
        return tr
    v = np.asarray(tr.plan_speed[k1:])
    s = np.asarray(tr.s)
    seg_len = np.diff(s)[k1:]
    tang = np.asarray(tr.tangent)
    mid = 0.5 * (tang[k1:-1] + tang[k1 + 1:])
    kap = np.asarray(tr.kappa)
    kmax = np.maximum(np.abs(kap[k1:-1]), np.abs(kap[k1 + 1:]))
    # ground speed along the tangent at airspeed va: w∥ + sqrt(va² − w⊥²)
    w_par = wind_e * np.cos(mid) + wind_n * np.sin(mid)
    w_perp2 = (wind_e * wind_e + wind_n * wind_n) - w_par * w_par
    cap = w_par + np.sqrt(np.maximum(v_hi * v_hi - w_perp2, 0.0))
    floor = np.maximum(w_par + np.sqrt(np.maximum(v_lo * v_lo - w_perp2, 0.0)), 0.5)
    turn = RETIME_RATE_SHARE * limits.heading_rate_max_rad_s / np.maximum(kmax, 1e-9)
    hi = np.minimum(cap, np.maximum(v, np.minimum(cap - RETIME_HEADROOM_M_S, turn)))
    lo = np.minimum(np.maximum(floor, np.minimum(v, floor + RETIME_HEADROOM_M_S)), hi)
    budget = tr.t_end - t[k1]
    if not budget > 0.0:
        return tr
    a, b = 0.1, 10.0
    for _ in range(60):
        c = 0.5 * (a + b)
        if float(np.sum(seg_len / np.clip(c * v, lo, hi))) > budget:
            a = c
        else:
            b = c
    u = np.clip(0.5 * (a + b) * v, lo, hi)
    seg_v = np.r_[np.asarray(tr.speed[:k1]), u]
    return replace(tr, **_schedule(s, seg_v, kap, tr.v_before, limits))


def _three_point_circle(ax, ay, bx, by, cx, cy) -> float:
    """Signed curvature [1/m, CCW positive] of the circle through a, b, c (0 if collinear)."""
    cross = (bx - ax) * (cy - by) - (by - ay) * (cx - bx)
    d = math.hypot(bx - ax, by - ay) * math.hypot(cx - bx, cy - by) * math.hypot(cx - ax,
                                                                                  cy - ay)
    return 2.0 * cross / d if d > 1e-12 else 0.0


def _vertex_geometry(px: np.ndarray, py: np.ndarray, fixed: list, pin) -> tuple:
    """Tangent [rad, unwrapped along the chords] and curvature [1/m] at every vertex: exact
    where given (loiter circles, `pin` at the first vertex), else those of the circle through
    the vertex and its neighbours (the first and last vertex: through the nearest three),
    which is exact wherever the waypoints sample a circle."""
    dx, dy = np.diff(px), np.diff(py)
    chord = np.hypot(dx, dy)
    direction = np.unwrap(np.arctan2(dy, dx))
    n = len(px)
    tangent, kappa = np.empty(n), np.empty(n)
    for i in range(n):
        ref = direction[min(i, n - 2)] if i == 0 else direction[i - 1]
        given = pin if (i == 0 and pin is not None) else fixed[i]
        if not math.isnan(given[0]):
            tangent[i] = ref + math.remainder(given[0] - ref, TWO_PI)
            kappa[i] = given[1]
            continue
        if n < 3:
            tangent[i], kappa[i] = ref, 0.0
            continue
        j = min(max(i - 1, 0), n - 3)  # circle through vertices j, j+1, j+2
        k = _three_point_circle(px[j], py[j], px[j + 1], py[j + 1], px[j + 2], py[j + 2])
        kappa[i] = k
        if i == 0:
            tangent[i] = direction[0] - math.asin(max(-1.0, min(1.0, 0.5 * k * chord[0])))
        else:
            tangent[i] = direction[i - 1] + math.asin(max(-1.0, min(1.0,
                                                                    0.5 * k * chord[i - 1])))
    return tangent, kappa


def _fine_path(px: np.ndarray, py: np.ndarray, fixed: list, pin):
    """Waypoint polyline → a C¹ path through the waypoints sampled at most TRACK_STEP_M apart:
    cubic Hermite pieces between the vertex tangents of `_vertex_geometry` (tangent length
    as for a circular arc, so arcs are reproduced), with curvature interpolated linearly
    between the vertex curvatures. Returns x, y, tangent, curvature (vertices) and the leg
    index of every fine segment."""
    dx, dy = np.diff(px), np.diff(py)
    chord = np.hypot(dx, dy)
    tangent, kappa = _vertex_geometry(px, py, fixed, pin)
    xs, ys, ts, ks, qs = [px[:1]], [py[:1]], [tangent[:1]], [kappa[:1]], []
    for i in range(len(chord)):
        n = max(1, math.ceil(chord[i] / TRACK_STEP_M))
        u = np.arange(1, n + 1) / n
        delta = max(-3.0, min(3.0, tangent[i + 1] - tangent[i]))
        mag = chord[i] * (2.0 * math.tan(0.25 * delta) / math.sin(0.5 * delta)
                          if abs(delta) > 1e-6 else 1.0)
        h00, h10 = 2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u
        h01, h11 = -2 * u ** 3 + 3 * u ** 2, u ** 3 - u ** 2
        c0, s0 = mag * math.cos(tangent[i]), mag * math.sin(tangent[i])
        c1, s1 = mag * math.cos(tangent[i + 1]), mag * math.sin(tangent[i + 1])
        xs.append(h00 * px[i] + h10 * c0 + h01 * px[i + 1] + h11 * c1)
        ys.append(h00 * py[i] + h10 * s0 + h01 * py[i + 1] + h11 * s1)
        d00, d10 = 6 * u ** 2 - 6 * u, 3 * u ** 2 - 4 * u + 1
        d01, d11 = -6 * u ** 2 + 6 * u, 3 * u ** 2 - 2 * u
        ddx = d00 * px[i] + d10 * c0 + d01 * px[i + 1] + d11 * c1
        ddy = d00 * py[i] + d10 * s0 + d01 * py[i + 1] + d11 * s1
        ts.append(tangent[i] + np.remainder(np.arctan2(ddy, ddx) - tangent[i] + math.pi,
                                            TWO_PI) - math.pi)
        ks.append(kappa[i] + u * (kappa[i + 1] - kappa[i]))
        qs.append(np.full(n, i))
    return (np.concatenate(xs), np.concatenate(ys), np.concatenate(ts), np.concatenate(ks),
            np.concatenate(qs))


def _append_line(px: list, py: list, fixed: list, pieces: list, x: float, y: float, v: float,
                 seq: int) -> None:
    """Append a leg to (x, y) unless it is degenerate (shorter than 1 mm)."""
    length = math.hypot(x - px[-1], y - py[-1])
    if length < 1e-3:
        return
    px.append(x)
    py.append(y)
    fixed.append((math.nan, math.nan))
    pieces.append((v, seq, length))


def smooth_curvature(kappa: np.ndarray, weight: np.ndarray, seg_len: np.ndarray,
                     slope_max: np.ndarray) -> np.ndarray:
    """Vertex curvatures [1/m] whose change per metre stays within `slope_max` [1/m²]:
    violations are spread to the neighbours, conserving each vertex's turn κ·weight (so the
    heading change of every turn is kept); the first vertex is pinned (the state at release).
    Already feasible profiles come back unchanged."""
    k = kappa.astype(float).copy()
    w = weight.astype(float).copy()
    w[0] = np.inf
    w[-1] = max(w[-1], 1e-6)
    lim = slope_max * seg_len
    inv = 1.0 / w
    for _ in range(SMOOTH_ITERATIONS):
        d = np.diff(k)
        excess = np.abs(d) - lim
        if excess.max() <= 1e-3 * lim.max():
            break
        bad = excess > 0
        m = np.where(bad, 0.5 * np.sign(d) * excess / (inv[:-1] + inv[1:]), 0.0)
        k[:-1] += m * inv[:-1]
        k[1:] -= m * inv[1:]
    return k


class TimedTrackControl:
    """Timed-track guidance after a NAV_DELAY release (a mixin of `sim.autopilot.Autopilot`)."""

    def _start_track(self, a: _Active, nav: NavState) -> None:
        """Build the timed track of the items after a NAV_DELAY that just released."""
        speed = self.speed_target if self.speed_is_ground else nav.ground_speed
        self._track = build_track(self.mission, a.seq + 1, x=nav.x, y=nav.y,
                                  course=nav.course, t0=a.release_s,
                                  speed=speed, rate=self._rate, ground_speed=nav.ground_speed,
                                  limits=self.limits, wp_radius=self.params["WP_RADIUS"])
        self._track_k = 0
        self._track_s = 0.0
        # first re-timing one period after release: at the release step the navigation
        # estimate is still the held one (the world resets it just after), and what is flown
        # after release must not depend on how long the vehicle was held
        self._retime_at = a.release_s + RETIME_PERIOD_S

    def _hold_preview(self, seq: int, nav: NavState) -> tuple[float, float, float] | None:
        """(heading [rad], heading rate [rad/s], speed [m/s]) a vehicle held at NAV_DELAY
        `seq` is held in: the state of its first timed track at the hold point (tangent,
        the first leg's speed within the airspeed range, speed × curvature), as if it had
        arrived there on its holding circle; None when the track does not start at the hold
        point."""
        speed = self.speed_target if self.speed_is_ground else nav.ground_speed
        tr = build_track(self.mission, seq + 1, x=nav.x, y=nav.y, course=None, t0=0.0,
                         speed=speed, rate=None, ground_speed=nav.ground_speed,
                         limits=self.limits, wp_radius=self.params["WP_RADIUS"])
        if tr is None or not tr.at_hold:
            return None
        lo, hi = self.params["AIRSPEED_MIN"], self.params["AIRSPEED_MAX"]
        v = max(lo, min(hi, tr.speed[0]))
        rmax = self.limits.heading_rate_max_rad_s
        rate = max(-rmax, min(rmax, v * tr.kappa[0]))
        return math.remainder(tr.tangent[0], TWO_PI), rate, v

    def _track_guidance(self, nav: NavState, airspeed: float) -> tuple[float, float]:
        """(heading-rate demand [rad/s], ground-speed demand [m/s]) on the timed track."""
        tr = self._track
        k, along, cross = tr.locate(self._track_k, nav.x, nav.y)
        self._track_k = k
        seg = tr.s[k + 1] - tr.s[k]
        f = min(max(along / seg, 0.0), 1.0)
        self._track_s = max(self._track_s, tr.s[k] + f * seg)
        vg = max(nav.ground_speed, 1.0)
        tangent = tr.tangent[k] + f * (tr.tangent[k + 1] - tr.tangent[k])
        kappa = tr.curvature(k, along + vg * TRACK_LEAD_S)
        chi_d = tangent - math.atan(cross / (TRACK_XTRACK_S * vg))
        # course feedback no faster than the heading acceleration left beside the
        # feed-forward can take out again without overshoot (stable when γ saturates)
        e = math.remainder(chi_d - nav.course, TWO_PI)
        g_fb = TRACK_FEEDBACK_GAMMA_SHARE * self.limits.gamma_max_rad_s2
        chi_rate = vg * kappa + math.copysign(
            min(K_TRACK_COURSE * abs(e), math.sqrt(2.0 * g_fb * abs(e))), e)
        # course rate → heading rate for the wind triangle (constant wind and airspeed)
        proj = nav.vx * math.cos(nav.heading) + nav.vy * math.sin(nav.heading)
        omega = chi_rate * vg * vg / (max(airspeed, 1.0) * max(proj, 0.5 * vg))
        if self._t >= self._retime_at:
            lo, hi = self.params["AIRSPEED_MIN"], self.params["AIRSPEED_MAX"]
            windy = math.hypot(nav.wind_e, nav.wind_n) >= RETIME_MIN_WIND_M_S
            tr = self._track = retime_track(tr, self._t - tr.t0, nav.wind_e * windy,
                                            nav.wind_n * windy, v_lo=lo, v_hi=hi,
                                            limits=self.limits)
        while self._retime_at <= self._t:
            self._retime_at += RETIME_PERIOD_S
        s_ref, v_ref = tr.reference(self._t - tr.t0)
        ground = max(0.5, v_ref + K_SCHEDULE * (s_ref - self._track_s))
        return omega, ground

