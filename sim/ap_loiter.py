"""Loiter circles of the autopilot (SI units: m, rad): the radius and direction of a loiter item
(param3, > 0 clockwise; 0 = WP_LOITER_RAD), the RTL circle (RTL_RADIUS, else WP_LOITER_RAD),
the circle tangent to the current pose (LOITER, GUIDED entry, mission end) and the completion
of NAV_LOITER_TURNS / NAV_LOITER_TIME: NAV_LOITER_TURNS (whole turns of param1, radius |param3|,
clockwise when param3 > 0) and NAV_LOITER_TIME (param1 seconds on WP_LOITER_RAD, direction the
sign of param3) count from reaching the circle, then wait until the course points at the next
waypoint (within 10°), as ArduPlane's verify_loiter_heading.
"""

from __future__ import annotations

import math

from salvo.missionitem import MissionItem
from sim.ap_mission import NAV_LOITER_TIME, NAV_LOITER_TURNS, _Active
from sim.ap_nav import TWO_PI, Circle, l1_loiter_accel
from sim.estimator import NavState


class LoiterControl:
    """Loiter circles and loiter completion (a mixin of `sim.autopilot.Autopilot`)."""

    def _rtl_radius(self) -> tuple[float, int]:
        """Radius [m] and direction (+1 CCW) of the RTL circle (RTL_RADIUS, else
        WP_LOITER_RAD)."""
        r = self.params["RTL_RADIUS"] or self.params["WP_LOITER_RAD"]
        return abs(r), (-1 if r > 0 else 1)

    def _resized(self, c: Circle, *, rtl: bool) -> Circle:
        r, lam = self._rtl_radius() if rtl else self._loiter_radius(0.0)
        return Circle(c.cx, c.cy, r, lam)

    def _item_radius(self, item: MissionItem) -> float:
        """A loiter item's signed radius [m] (> 0 clockwise; 0 = WP_LOITER_RAD): LOITER_TIME
        keeps only its direction (ArduPlane flies it on |WP_LOITER_RAD|)."""
        if item.command == NAV_LOITER_TIME:
            return math.copysign(abs(self.params["WP_LOITER_RAD"]), item.param3)
        return item.param3

    def _loiter_radius(self, p3: float) -> tuple[float, int]:
        """Radius [m] and direction (+1 CCW) for a loiter item's param3 (0 = WP_LOITER_RAD)."""
        r = p3 if math.isfinite(p3) and p3 != 0.0 else self.params["WP_LOITER_RAD"]
        return max(abs(r), 1.0), (-1 if r > 0 else 1)

    def _enter_loiter_here(self) -> None:
        """Loiter on the circle tangent to the current pose (default direction)."""
        nav = self._last_nav
        if nav is None:
            return
        r, lam = self._loiter_radius(0.0)
        chi = nav.course if nav.ground_speed > 0.5 else nav.heading
        self._loiter = Circle(nav.x - lam * r * math.sin(chi), nav.y + lam * r * math.cos(chi),
                              r, lam)
        self._loiter_rtl = False

    def _loiter_done(self, t: float, nav: NavState, a: _Active) -> bool:
        c = a.circle
        dx, dy = nav.x - c.cx, nav.y - c.cy
        phi = math.atan2(dy, dx)
        if not a.reached_circle:
            if math.hypot(dx, dy) <= c.radius + max(2.0, 0.05 * c.radius):
                a.reached_circle = True
                a.t_reached = t
                a.last_phi = phi
            return False
        a.swept += c.direction * math.remainder(phi - a.last_phi, TWO_PI)
        a.last_phi = phi
        item = self.mission.items[a.seq]
        if a.kind == NAV_LOITER_TIME:
            done = t - a.t_reached >= (item.param1 if math.isfinite(item.param1) else 0.0)
        else:
            turns = math.floor(item.param1) if math.isfinite(item.param1) else 0
            done = a.swept >= turns * TWO_PI - 1e-9
        if done:  # ArduPlane always leaves on heading to the next waypoint (it keeps no flag)
            nxt = self._next_position(a.seq)
            if nxt is not None:
                bearing = math.atan2(nxt[1] - nav.y, nxt[0] - nav.x)
                done = abs(math.remainder(bearing - nav.course, TWO_PI)) < math.radians(10)
        return done

    def _next_position(self, seq: int) -> tuple[float, float] | None:
        for x, y, _ in self.mission.local[seq + 1:]:
            if not math.isnan(x):
                return x, y
        return None

    def _enter_end_loiter(self) -> None:
        for x, y, _ in reversed(self.mission.local):
            if not math.isnan(x):
                r, lam = self._loiter_radius(0.0)
                self._loiter = Circle(x, y, r, lam)
                self._loiter_rtl = False
                return
        self._enter_loiter_here()



# ----------------------------------------------------------------- ArduPlane loiter
def heading_lined_up(nav: NavState, circle: Circle, radius: float, target: tuple[float, float],
                     swept_rad: float) -> bool:
    """ArduPlane's exit test of a loiter (ModeLoiter::isHeadingLinedUp): the tangent of the
    circle (radius [m], the flown one) where the vehicle is projected onto it points at the
    next waypoint `target` (x, y [m]) — from that point when the target is outside the circle,
    at the tangent angle that meets it first when inside — within 10° plus 10° for every
    full turn in `swept_rad` [rad] since the turns were complete."""
    rx, ry = nav.x - circle.cx, nav.y - circle.cy
    d = math.hypot(rx, ry)
    if radius <= 0.0 or d < 1e-6:
        return True
    px, py = circle.cx + radius * rx / d, circle.cy + radius * ry / d
    tx, ty = target[0] - circle.cx, target[1] - circle.cy
    td = math.hypot(tx, ty)
    if td <= 0.0:
        return True
    lam = circle.direction
    if td >= radius:
        bearing = math.atan2(target[1] - py, target[0] - px)
    else:
        seg = 2.0 * math.asin((radius - td) / (2.0 * radius))
        bearing = math.atan2(ty, tx) + lam * (0.5 * math.pi - seg)
    tangent = math.atan2(ry, rx) + lam * 0.5 * math.pi
    tolerance = math.radians(10.0) * (1 + math.floor(abs(swept_rad) / TWO_PI))
    return abs(math.remainder(bearing - tangent, TWO_PI)) <= tolerance


class ArduPlaneLoiter:
    """Loiter completion as ArduPlane's (a mixin of `sim.autopilot.Autopilot`): the turns or
    the time count from circle capture (AP_L1_Control's reached_loiter_target, see
    `sim.ap_nav.l1_loiter_accel`) on the flown circle, the commanded radius × EAS2TAS² (ArduPlane
    scales it to true airspeed; NAVL1_LIM_BANK 0), by the change of the bearing to the centre
    (Plane::loiter_angle_update); then the vehicle leaves when `heading_lined_up` at the next
    waypoint."""

    def _ap_loiter_done(self, t: float, nav: NavState, a: _Active) -> bool:
        c = a.circle
        radius = c.radius * self.radius_scale
        if not a.reached_circle:
            p = self.params.values
            _, on, _ = l1_loiter_accel(nav, c, period=p["NAVL1_PERIOD"],
                                       damping=p["NAVL1_DAMPING"],
                                       radius_scale=self.radius_scale, last_nu=self._l1_nu)
            if not on:
                return False
            a.reached_circle = True
            a.t_reached = t
            a.last_phi = math.atan2(nav.y - c.cy, nav.x - c.cx)
            a.swept = 1e-4  # ArduPlane counts one centidegree at capture
            return False
        phi = math.atan2(nav.y - c.cy, nav.x - c.cx)
        a.swept += c.direction * math.remainder(phi - a.last_phi, TWO_PI)
        a.last_phi = phi
        if not a.lining_up:  # primary goal: the turns, or the time
            item = self.mission.items[a.seq]
            if a.kind == NAV_LOITER_TIME:
                done = t - a.t_reached > (item.param1 if math.isfinite(item.param1) else 0.0)
            else:
                turns = math.floor(item.param1) if math.isfinite(item.param1) else 0
                done = a.swept > turns * TWO_PI
            if not done:
                return False
            a.lining_up = True  # secondary goal from now: heading lined up
            a.swept = 0.0
        nxt = self._next_position(a.seq)
        if nxt is not None and not heading_lined_up(nav, c, radius, nxt, a.swept):
            return False
        self._text(6, "Loiter orbits complete" if a.kind == NAV_LOITER_TURNS
                   else "Loiter time complete")
        return True
