"""Lateral guidance primitives of the autopilot (SI units): legs (`Line`) and orbits (`Circle`)
in local ENU metres, the L1 course onto a leg (Park/Deyst/How, as ArduPilot's NAVL1_PERIOD /
NAVL1_DAMPING), a vector field with curvature feed-forward onto an orbit, and the course loop
that turns a course demand [rad] into a heading-rate demand [rad/s] within the heading
acceleration limit. A rate loop (K_RATE) turns the heading-rate demand into γ = θ̈ [rad/s²].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.estimator import NavState

TWO_PI = 2.0 * math.pi
#: Heading-rate loop gain: γ = K_RATE·(θ̇_demand − θ̇) [1/s].
K_RATE = 2.5
#: Course loop gain [1/s], and the share of γmax it plans to brake with.
K_COURSE = 1.0
BRAKE_FRACTION = 0.6


@dataclass(frozen=True)
class Line:
    """Track from (ax, ay) to (bx, by) [m]."""

    ax: float
    ay: float
    bx: float
    by: float


@dataclass(frozen=True)
class Circle:
    """Orbit about (cx, cy) [m], radius [m], direction +1 counter-clockwise, -1 clockwise."""

    cx: float
    cy: float
    radius: float
    direction: int



def l1_course(nav: NavState, line: Line, l1: float) -> float:
    """Course demand [rad] towards the L1 reference point on a leg (capturing the leg first
    from far behind its start, or flying to its end when far past it)."""
    abx, aby = line.bx - line.ax, line.by - line.ay
    ab_len = math.hypot(abx, aby)
    px, py = nav.x - line.ax, nav.y - line.ay
    if ab_len < 0.1:
        return math.atan2(line.by - nav.y, line.bx - nav.x)
    ux, uy = abx / ab_len, aby / ab_len
    along = px * ux + py * uy
    dist_a = math.hypot(px, py)
    if dist_a > l1 and along / max(dist_a, 1.0) < -0.7071:
        return math.atan2(-py, -px)
    if along > ab_len + l1:
        return math.atan2(line.by - nav.y, line.bx - nav.x)
    xtrack = ux * py - uy * px
    return math.atan2(uy, ux) - math.asin(max(-0.7071, min(0.7071, xtrack / l1)))


def circle_course(nav: NavState, circle: Circle, l1: float) -> tuple[float, float]:
    """Course demand [rad] and curvature feed-forward rate [rad/s] onto an orbit: a vector
    field whose radial convergence length is the L1 distance."""
    dx, dy = nav.x - circle.cx, nav.y - circle.cy
    d = math.hypot(dx, dy)
    r, lam = circle.radius, circle.direction
    chi_d = math.atan2(dy, dx) + lam * (0.5 * math.pi + math.atan((d - r) / l1))
    ff = lam * nav.ground_speed / r if d < 2.0 * r else 0.0
    return chi_d, ff


def course_rate(nav: NavState, chi_d: float, ff: float, gamma_max: float) -> float:
    """Heading-rate demand [rad/s] turning the course onto chi_d [rad]: proportional near
    it, and never faster than the heading acceleration limit can stop without overshoot."""
    e = math.remainder(chi_d - nav.course, TWO_PI)
    prop, brake = K_COURSE * abs(e), math.sqrt(2.0 * BRAKE_FRACTION * gamma_max * abs(e))
    return ff + math.copysign(prop if prop < brake else brake, e)


def _angle_to(vx: float, vy: float, tx: float, ty: float) -> float:
    """Signed angle from vector v to vector t [rad, CCW positive]."""
    return math.atan2(vx * ty - vy * tx, vx * tx + vy * ty)



# ----------------------------------------------------------------- ArduPlane L1 (AP_L1_Control)
#: Standard gravity [m/s²] (the coordinated turn: θ̇ = g·tan φ / v).
G = 9.80665
#: Largest |sin Nu1| of the cross-track term (ArduPilot: 45°).
L1_XTRACK_SIN_MAX = 0.7071
#: Beyond the leg's end by this many seconds of ground speed [s], fly straight at its end.
L1_PAST_END_S = 3.0


def l1_distance(ground_speed: float, period: float, damping: float) -> float:
    """L1 look-ahead distance ζ·T·|v_g|/π [m] (NAVL1_DAMPING ζ, NAVL1_PERIOD T [s])."""
    return damping * period * ground_speed / math.pi


#: ν beyond this [rad] pointing away from the target keeps the previous turn direction.
L1_INDECISION_NU = 0.9 * math.pi


def _decided(nu: float, last_nu: float, nav: NavState, tx: float, ty: float) -> float:
    """ν, or the previous ν when the target (tx, ty) is behind (more than 120° off the
    heading) and ν flipped sign at nearly ±π (ArduPilot's _prevent_indecision)."""
    if abs(nu) > L1_INDECISION_NU and abs(last_nu) > L1_INDECISION_NU and nu * last_nu < 0.0:
        off = math.remainder(math.atan2(ty - nav.y, tx - nav.x) - nav.heading, TWO_PI)
        if abs(off) > math.radians(120.0):
            return last_nu
    return nu


def _angle_from(vx: float, vy: float, dx: float, dy: float) -> float:
    """Signed angle from vector v to vector d [rad, CCW positive]."""
    return math.atan2(vx * dy - vy * dx, vx * dx + vy * dy)


def l1_leg_accel(nav: NavState, line: Line, *, period: float, damping: float,
                 last_nu: float = 0.0) -> tuple[float, float]:
    """ArduPlane's L1 lateral acceleration demand [m/s², > 0 to the left] on the leg
    line.a → line.b: K·v²/L1·sin ν, K = 4ζ², ν the angle from the ground velocity to the L1
    point (the leg's direction plus the cross-track term asin(e/L1) within ±45°); captured
    first from far behind the leg's start (towards the start), flown straight at the end when
    more than L1_PAST_END_S of ground speed past it. Returns (demand, ν [rad]); `last_nu` is
    the previous step's ν (see `_decided`)."""
    vx, vy = nav.vx, nav.vy
    vg = nav.ground_speed
    if vg < 0.1:
        vg = 0.1
        vx, vy = vg * math.cos(nav.heading), vg * math.sin(nav.heading)
    l1 = l1_distance(vg, period, damping)
    ux, uy = line.bx - line.ax, line.by - line.ay
    length = math.hypot(ux, uy)
    if length < 1e-6:
        ux, uy = line.bx - nav.x, line.by - nav.y
        length = math.hypot(ux, uy)
        if length < 1e-6:
            ux, uy, length = math.cos(nav.heading), math.sin(nav.heading), 1.0
        seg = 0.0
    else:
        seg = length
    ux, uy = ux / length, uy / length
    px, py = nav.x - line.ax, nav.y - line.ay
    dist_a = math.hypot(px, py)
    along = px * ux + py * uy
    if dist_a > l1 and along / max(dist_a, 1.0) < -L1_XTRACK_SIN_MAX:
        nu = _angle_from(vx, vy, -px, -py)  # behind the start: towards it
    elif along > seg + vg * L1_PAST_END_S:
        nu = _angle_from(vx, vy, line.bx - nav.x, line.by - nav.y)
    else:
        xtrack = ux * py - uy * px  # > 0: the vehicle is left of the leg
        s = max(-L1_XTRACK_SIN_MAX, min(L1_XTRACK_SIN_MAX, xtrack / max(l1, 0.1)))
        nu = _angle_from(vx, vy, ux, uy) - math.asin(s)
    nu = _decided(nu, last_nu, nav, line.bx, line.by)
    nu_c = max(-0.5 * math.pi, min(0.5 * math.pi, nu))
    return 4.0 * damping * damping * vg * vg / l1 * math.sin(nu_c), nu


def l1_loiter_accel(nav: NavState, circle: Circle, *, period: float, damping: float,
                    radius_scale: float = 1.0,
                    last_nu: float = 0.0) -> tuple[float, bool, float]:
    """ArduPlane's L1 loiter: (lateral acceleration demand [m/s², > 0 to the left], on the
    circle). Outside the circle and while the capture demand (L1 towards the centre) turns
    less than the circle demand, the capture demand flies; else the circle demand: a PD on
    the radial error (ω = 2π/T, Kx = ω², Kv = 2ζω) plus the centripetal v_t²/max(r/2, d),
    and the vehicle is on the circle (ArduPilot's reached_loiter_target). The circle flown
    has the radius circle.radius × radius_scale [m]. Returns (demand, on the circle, ν of the
    capture [rad]); `last_nu` is the previous step's ν (see `_decided`)."""
    vx, vy = nav.vx, nav.vy
    vg = max(nav.ground_speed, 1.0)
    l1 = l1_distance(vg, period, damping)
    omega = TWO_PI / period
    rx, ry = nav.x - circle.cx, nav.y - circle.cy
    d = math.hypot(rx, ry)
    if d > 0.1:
        ex, ey = rx / d, ry / d
    elif nav.ground_speed > 0.1:
        ex, ey = nav.vx / nav.ground_speed, nav.vy / nav.ground_speed
    else:
        ex, ey = math.cos(nav.heading), math.sin(nav.heading)
    nu = _decided(_angle_from(vx, vy, -ex, -ey), last_nu, nav, circle.cx, circle.cy)
    cap = 4.0 * damping * damping * vg * vg / l1 * math.sin(
        max(-0.5 * math.pi, min(0.5 * math.pi, nu)))
    lam = circle.direction
    v_out = vx * ex + vy * ey  # radial, outwards
    v_tan = lam * (ex * vy - ey * vx)  # along the loiter direction
    radius = circle.radius * radius_scale
    err = d - radius
    pd = err * omega * omega + v_out * 2.0 * damping * omega
    if v_out > 0.0 and v_tan < 0.0:
        pd = max(pd, 0.0)
    centripetal = v_tan * v_tan / max(0.5 * radius, radius + err)
    circ = lam * (pd + centripetal)
    if err > 0.0 and lam * cap < lam * circ:
        return cap, False, nu
    return circ, True, nu


def roll_limited_rate(accel: float, airspeed: float, roll_limit_rad: float) -> float:
    """Heading-rate demand [rad/s] of a lateral acceleration demand [m/s²] flown as a
    coordinated turn at bank φ = atan(a/g) within ±roll_limit: g·tan φ / v."""
    lim = G * math.tan(roll_limit_rad)
    a = -lim if accel < -lim else (lim if accel > lim else accel)
    return a / max(airspeed, 1.0)


def turn_distance(wp_radius: float, l1: float, turn_deg: float) -> float:
    """ArduPlane's waypoint acceptance distance without an item radius [m]: the smaller of
    WP_RADIUS and the L1 distance, scaled down linearly for turns under 90° (turn_deg the
    change of course at the waypoint [deg])."""
    d90 = min(wp_radius, l1)
    turn = abs(turn_deg)
    return d90 if turn >= 90.0 else d90 * turn / 90.0
