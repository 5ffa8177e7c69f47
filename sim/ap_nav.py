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
