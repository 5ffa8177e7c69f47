"""Holding and release on ArduPlane as it is (SI units; degE7 only at the MAVLink boundary).

A fixed-wing cannot wait at its start pose, and ArduPlane's NAV_DELAY does not hold an armed
plane. So before its release each aircraft holds in GUIDED on a circle whose exit is its start
pose: MAV_CMD_DO_REPOSITION to the centre of the circle through the start pose tangent to the
start heading, with its radius and direction (WP_LOITER_RAD's, > 0 clockwise, unless that
circle crosses a keep-out: then the other side, then a smaller radius down to the plan's
tightest turn: `holding_circle`). ArduPlane flies that loiter on the commanded radius scaled
by its EAS2TAS², which the ground does not know: after a lap
the ground fits the circle the vehicle flies (`fit_circle`) and moves the target so that the
circle of the flown radius passes through the start pose.

The ground then picks the common release epoch T0 (plan t = 0; `choose_epoch`): the earliest
instant at which every aircraft can pass its start pose at its own release T0 + (its planned
orbit time: the orbit is replaced by the holding) after whole extra laps at a mean holding
speed inside the band. Its schedule is then the holding arc to the start pose at that instant
(`arc_schedule`) followed by the plan's transit; `mavlink_bridge.keeper_link.FleetKeeper`
keeps it on that schedule with airspeed commands — which phases the holding aircraft — and
switches it to AUTO (a mission of the transit only, `mission.build_transit_mission`) at its
release, sent early by the measured link latency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavlink_bridge.schedule_keeper import Schedule

#: how much wider than commanded ArduPlane flies a loiter, for the choice of side: SITL's plane
#: flew 118–122 m for 105 m (its EAS2TAS² and the L1 loiter's outward bias)
LOITER_WIDENING = 1.15
#: step [m] of the holding radii tried below WP_LOITER_RAD where its circle is not clear
RADIUS_STEP_M = 0.5
#: holding arc sample spacing [rad]
ARC_STEP_RAD = math.radians(2.0)


def holding_centre(start_m: tuple[float, float], heading_rad: float, radius_m: float,
                   clockwise: bool) -> tuple[float, float]:
    """Centre [m] of the circle of `radius_m` through `start_m` tangent to `heading_rad`
    (math convention), flown clockwise (centre on the right) or anticlockwise."""
    side = 1.0 if clockwise else -1.0
    return (start_m[0] + side * radius_m * math.sin(heading_rad),
            start_m[1] - side * radius_m * math.cos(heading_rad))


def holding_circle(start_m: tuple[float, float], heading_rad: float, radius_m: float,
                   prefer_clockwise: bool, keepouts_m, *,
                   min_radius_m: float | None = None) -> tuple[float, bool]:
    """(commanded radius [m], clockwise) of the holding circle through the start pose:
    `radius_m` (WP_LOITER_RAD's) on the preferred side unless its circle crosses a keep-out
    (polygons, local metres); then the other side; then, down to `min_radius_m` (the plan's
    tightest turn), the widest radius with a clear side — in a city a circle of 1.5 R through
    a start pose often runs through a building on both sides while one of R fits. Where none
    is clear, the side and radius whose circle crosses least. ArduPlane flies loiters wider
    than commanded, so the circles compared are the radius × LOITER_WIDENING."""
    if not keepouts_m:
        return radius_m, prefer_clockwise
    import shapely
    from shapely.geometry import Point, Polygon

    blocked = shapely.union_all([Polygon(k) for k in keepouts_m])
    lo = min(radius_m, min_radius_m or radius_m)
    steps = max(0, math.ceil((radius_m - lo) / RADIUS_STEP_M))
    radii = [radius_m - (radius_m - lo) * i / steps for i in range(steps + 1)] if steps \
        else [radius_m]

    def badness(r: float, clockwise: bool) -> tuple[float, float]:
        flown = r * LOITER_WIDENING
        ring = Point(holding_centre(start_m, heading_rad, flown, clockwise)).buffer(
            flown, quad_segs=32).exterior
        return ring.intersection(blocked).length, -ring.distance(blocked)

    tried = []
    for r in radii:
        for clockwise in (prefer_clockwise, not prefer_clockwise):
            bad = badness(r, clockwise)
            if bad[0] == 0.0:
                return r, clockwise
            tried.append((bad, -r, clockwise))
    bad, neg_r, clockwise = min(tried)
    return -neg_r, clockwise


def fit_circle(x, y) -> tuple[float, float, float]:
    """Least-squares circle (Kåsa) through points [m]: (centre x, centre y, radius) [m]."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    mx, my = x.mean(), y.mean()
    u, v = x - mx, y - my
    a = np.array([[np.sum(u * u), np.sum(u * v)], [np.sum(u * v), np.sum(v * v)]])
    b = 0.5 * np.array([np.sum(u ** 3 + u * v * v), np.sum(v ** 3 + v * u * u)])
    uc, vc = np.linalg.solve(a, b)
    r = math.sqrt(uc * uc + vc * vc + (np.sum(u * u) + np.sum(v * v)) / len(x))
    return float(mx + uc), float(my + vc), r


@dataclass(frozen=True)
class Holding:
    """One aircraft's holding circle: centre [m], radius [m], direction, and its exit (the
    start pose) [m]."""

    centre_m: tuple[float, float]
    radius_m: float
    clockwise: bool
    exit_m: tuple[float, float]

    @property
    def circumference_m(self) -> float:
        return 2.0 * math.pi * self.radius_m

    def angle(self, x: float, y: float) -> float:
        """Polar angle [rad] of a point about the centre."""
        return math.atan2(y - self.centre_m[1], x - self.centre_m[0])

    def to_exit_m(self, x: float, y: float) -> float:
        """Arc length [m] in the direction of flight from the point's angle to the exit's,
        in [0, circumference)."""
        sweep = self.angle(*self.exit_m) - self.angle(x, y)
        if self.clockwise:
            sweep = -sweep
        return (sweep % (2.0 * math.pi)) * self.radius_m


def choose_epoch(now_s: float, to_exit_m: list[float], circumference_m: list[float],
                 offsets_s: list[float], *, v_lo_m_s: float, v_hi_m_s: float,
                 v_pref_m_s: list[float], lead_min_s: float, step_s: float = 0.1,
                 horizon_s: float = 900.0) -> tuple[float, list[int]]:
    """Earliest release epoch T0 [s] ≥ now + lead_min on a `step_s` grid such that every
    aircraft i can fly its `to_exit_m[i]` plus whole laps to its exit by T0 + offsets_s[i]
    at a mean speed within [v_lo, v_hi] [m/s]; per aircraft the lap count whose speed is
    nearest v_pref_m_s[i]. ValueError when none exists within `horizon_s`."""
    n = int(math.ceil(horizon_s / step_s))
    t_first = math.ceil((now_s + lead_min_s) / step_s) * step_s
    for j in range(n):
        t0 = t_first + j * step_s
        laps = []
        for d, c, off, pref in zip(to_exit_m, circumference_m, offsets_s, v_pref_m_s,
                                   strict=True):
            span = t0 + off - now_s
            k_lo = max(0, math.ceil((v_lo_m_s * span - d) / c - 1e-9))
            k_hi = math.floor((v_hi_m_s * span - d) / c + 1e-9)
            if k_hi < k_lo:
                break
            best = min(range(k_lo, k_hi + 1), key=lambda k: abs((d + k * c) / span - pref))
            laps.append(best)
        else:
            return round(t0, 9), laps
    raise ValueError(f"no release epoch within {horizon_s:.0f} s keeps the holding speeds "
                     f"within [{v_lo_m_s:.1f}, {v_hi_m_s:.1f}] m/s")


def arc_schedule(h: Holding, x: float, y: float, t_now_s: float, t_exit_s: float,
                 laps: int) -> Schedule:
    """Holding schedule from the point's angle at t_now to the exit at t_exit [s] after
    `laps` extra laps, at constant speed along the circle."""
    arc = h.to_exit_m(x, y) + laps * h.circumference_m
    sweep = arc / h.radius_m
    steps = max(2, int(math.ceil(sweep / ARC_STEP_RAD)) + 1)
    frac = np.linspace(0.0, 1.0, steps)
    a0 = h.angle(x, y)
    ang = a0 - sweep * frac if h.clockwise else a0 + sweep * frac
    px = h.centre_m[0] + h.radius_m * np.cos(ang)
    py = h.centre_m[1] + h.radius_m * np.sin(ang)
    px[-1], py[-1] = h.exit_m
    return Schedule.of(t_now_s + frac * (t_exit_s - t_now_s), px, py)
