"""Stream mode on ArduPlane: a GUIDED target moved along the planned path (SI units, local
ENU metres, mathematical angles).

ArduPlane's GUIDED mode flies to a position target (MAV_CMD_DO_REPOSITION) and loiters there;
it takes only the altitude from SET_POSITION_TARGET_GLOBAL_INT. Outside its loiter circle it
steers with the L1 capture law (AP_L1_Control::update_loiter): lateral acceleration
4ζ²·v²/L1 · sin ν, ν the angle from its ground velocity to the bearing of the target,
L1 = ζ·NAVL1_PERIOD·v/π. The bearing of a target far enough away therefore sets the turn, and
`Carrot` places the target where that bearing makes ArduPlane fly the planned path:

- the lateral acceleration wanted is L1 path following (ν = the course error to the path plus
  asin(cross-track / L1), as AP_L1_Control::update_waypoint, at GROUND_L1_FACTOR times the
  vehicle's period: this loop runs through the link) with a bounded integral of the
  cross-track error near the path (an airframe that turns less than asked: SITL's plane turns
  at 0.75 of the coordinated rate for its bank), plus the path's curvature κ as feed-forward
  (v²κ), evaluated where the vehicle will be when the target takes effect (`lead_s` ahead: the
  link's latency and the age of the position);
- the target is held until the next one, and ArduPlane turns towards it meanwhile, so ν decays
  (dν/dt = −v·sin ν·(4ζ²/L1 − 1/D)); ν is raised so that the turn over the period is the
  one wanted;
- the target lies D = r + max(1.5·L1, 3 s of flight) away, further along the bearing when
  that point is inside a keep-out (a fence refuses a destination inside it). Its loiter radius
  r is small and its direction opposite to the turn, so ArduPlane stays in its capture mode:
  the circle mode takes over only within r + L1·cos ν of the target.

After the path's end the target is the point END_M beyond it on the final course, with the
vehicle's own loiter radius (WP_LOITER_RAD).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from shapely import Point, Polygon, union_all
from shapely.prepared import PreparedGeometry, prep

from mavlink_bridge.schedule_keeper import Match, Schedule, transit_schedule
from salvo.planfile import PlanAircraft

#: how often a vehicle's target is moved [s, vehicle clock]
CARROT_PERIOD_S = 0.2
#: the target's loiter radius [m] (DO_REPOSITION param3; ≤ 1 would mean WP_LOITER_RAD)
CARROT_RADIUS_M = 2.0
#: distance of the target beyond its loiter radius: at least CARROT_L1 L1 distances (so
#: ArduPlane stays in its capture mode) and CARROT_HOLD_S of flight [s] (so a vehicle whose
#: next target is late does not reach this one and circle it: on a loaded machine the
#: simulated vehicles, 10x faster than the wall clock, looped about such targets)
CARROT_L1 = 1.5
CARROT_HOLD_S = 3.0
#: the ground loop's L1 period in NAVL1_PERIODs: slower than ArduPlane's own for the link's
#: latency and the target held between moves (at the vehicle's own period the small
#: airframes of helsinki_block, NAVL1_PERIOD 4 s, oscillated ±10 m about their path; at 2 the
#: SITL plane flew its turns up to 5.7 m wide)
GROUND_L1_FACTOR = 1.5
#: the curvature is fed forward this much earlier [s]: ArduPlane's turn follows its demand
#: with the lag of its roll (0.3 s fitted to SITL's recorded AUTO starts,
#: sim.ap_arduplane.ROLL_TAU_S); without it helsinki_block's seed plan arrived 1.6 m off
#: its edge points, with it within 0.8 m
TURN_LEAD_S = 0.3
#: the cross-track integral's time constant, in the ground loop's L1 time (L1 / v), and its
#: bound (as sin ν of the ground loop); it integrates only within INTEGRAL_BAND ground-loop L1
#: of the path (a bias, not the join onto the path)
INTEGRAL_L1 = 2.0
INTEGRAL_MAX = 0.3
INTEGRAL_BAND = 0.15
#: how far ahead of the vehicle the projection searches [m]
WINDOW_M = 150.0
#: the target after the path's end lies this far beyond it on the final course [m]
END_M = 200.0


@dataclass(frozen=True)
class Target:
    """One DO_REPOSITION: position (x, y) [m], loiter radius [m] (0: WP_LOITER_RAD), ccw;
    `final` the one beyond the path's end."""

    x_m: float
    y_m: float
    radius_m: float
    ccw: bool
    final: bool = False


def keepout_area(keepouts_m: Sequence[Sequence[tuple[float, float]]]) -> PreparedGeometry | None:
    """The keep-outs' union [m], prepared for point tests (None without any): built once for
    a fleet, since it takes a sizeable fraction of a second over a city's footprints."""
    rings = [Polygon(ring) for ring in keepouts_m if len(ring) >= 3]
    return prep(union_all(rings)) if rings else None


class Carrot:
    """The target of one vehicle along its transit at `alt_m` [m above home], for its
    NAVL1_PERIOD [s] and NAVL1_DAMPING, kept off `keepouts` (`keepout_area`; see the module
    docstring)."""

    def __init__(self, path: Schedule, heading_rad: np.ndarray, curvature_per_m: np.ndarray,
                 *, alt_m: float, period_s: float, damping: float,
                 keepouts: PreparedGeometry | None = None,
                 carrot_period_s: float = CARROT_PERIOD_S):
        self.path = path
        self.heading = np.unwrap(np.asarray(heading_rad, dtype=float))
        self.kappa = np.asarray(curvature_per_m, dtype=float)
        self.alt_m, self.l1_period, self.damping = alt_m, period_s, damping
        self.carrot_period_s = carrot_period_s
        self._keepouts = keepouts
        self._match = Match(path, WINDOW_M)
        self._integral = 0.0

    @classmethod
    def of(cls, a: PlanAircraft, release_s: float, **kwargs) -> Carrot:
        """The carrot of a plan aircraft's transit (`transit_schedule` samples)."""
        path = transit_schedule(a, release_s)
        tr = a.trajectory
        k = np.searchsorted(tr.t_s, path.t_s - release_s - 1e-9)
        k = np.clip(k, 0, len(tr.t_s) - 1)
        kappa = tr.heading_rate_rad_s[k] / np.maximum(tr.speed_m_s[k], 1.0)
        return cls(path, tr.heading_rad[k], kappa, alt_m=a.altitude_m, **kwargs)

    def _at(self, s: float) -> tuple[float, float, float, float]:
        """(x, y [m], course [rad], curvature [1/m]) of the path at along-track s [m]
        (beyond its end: straight on along the final course)."""
        p = self.path
        if s >= p.s_m[-1]:
            chi = float(self.heading[-1])
            d = s - float(p.s_m[-1])
            return (float(p.x_m[-1]) + d * math.cos(chi), float(p.y_m[-1]) + d * math.sin(chi),
                    chi, 0.0)
        x, y = float(np.interp(s, p.s_m, p.x_m)), float(np.interp(s, p.s_m, p.y_m))
        chi = float(np.interp(s, p.s_m, self.heading))
        return x, y, chi, float(np.interp(s, p.s_m, self.kappa))

    def target(self, x: float, y: float, ve: float, vn: float, lead_s: float) -> Target:
        """Where to put the target of the vehicle at (x, y) [m] flying (ve, vn) [m/s] over
        the ground, for the target to take effect `lead_s` [s] from the position's time."""
        v = max(math.hypot(ve, vn), 1.0)
        chi_v = math.atan2(vn, ve)
        s, cross, k = self._match(x, y)
        if s >= float(self.path.s_m[-1]) - 1e-6:
            ex, ey, _, _ = self._at(s + END_M)
            return Target(ex, ey, 0.0, False, final=True)
        # where the vehicle will be: along the path by v·τ, turning with it
        _, _, chi_p0, kappa0 = self._at(s)
        w = v * kappa0
        chi_f = chi_v + w * lead_s
        px = x + v * lead_s * math.cos(chi_v + 0.5 * w * lead_s)
        py = y + v * lead_s * math.sin(chi_v + 0.5 * w * lead_s)
        cross_f = cross + v * lead_s * math.sin(chi_v - chi_p0)
        _, _, chi_p, _ = self._at(s + v * lead_s)
        kappa = self._at(s + v * (lead_s + TURN_LEAD_S))[3]
        l1 = self.damping * self.l1_period * v / math.pi
        l1_fb = GROUND_L1_FACTOR * l1
        k_l1 = 4.0 * self.damping ** 2
        nu = math.remainder(chi_p - chi_f, 2.0 * math.pi) \
            - math.asin(max(-1.0, min(1.0, cross_f / l1_fb)))
        nu = max(-0.5 * math.pi, min(0.5 * math.pi, nu))
        # a cross-track bias (a turn ArduPlane flies wider than asked) integrated away, only
        # near the path and bounded
        if abs(cross_f) < INTEGRAL_BAND * l1_fb:
            step = self.carrot_period_s / (INTEGRAL_L1 * l1_fb / v)
            self._integral = max(-INTEGRAL_MAX, min(INTEGRAL_MAX,
                                                    self._integral - cross_f / l1_fb * step))
        # the turn wanted, as ArduPlane's sin ν: path following + curvature feed-forward
        sin_wanted = l1 / l1_fb * (math.sin(nu) + self._integral) + kappa * l1 / k_l1
        dist = CARROT_RADIUS_M + max(CARROT_L1 * l1, v * CARROT_HOLD_S)
        g = v * (k_l1 / l1 - 1.0 / dist) * self.carrot_period_s
        sin_nu = max(-1.0, min(1.0, sin_wanted * g / -math.expm1(-g)))
        bearing = chi_f + math.asin(sin_nu)
        cx, cy = self._outside(px, py, bearing, dist)
        return Target(cx, cy, CARROT_RADIUS_M, sin_nu < 0.0)

    def _outside(self, px: float, py: float, bearing: float, dist: float) -> tuple[float, float]:
        """The first point from `dist` on along the bearing from (px, py) outside every
        keep-out (the bearing is what steers)."""
        c, s = math.cos(bearing), math.sin(bearing)
        for f in (1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 6.0, 8.0):
            qx, qy = px + f * dist * c, py + f * dist * s
            if self._keepouts is None or not self._keepouts.contains(Point(qx, qy)):
                return qx, qy
        return px + dist * c, py + dist * s
