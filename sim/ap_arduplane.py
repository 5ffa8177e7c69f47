"""The ArduPlane model of the autopilot: the airframe it flies and its control loops (SI units).

What ArduPlane does, as flown by ArduPlane SITL 4.7.0-dev (the recordings in
tests/data/arduplane_sitl) and as its source says (ArduPlane/commands_logic.cpp, mode_auto.cpp,
mode_guided.cpp, GCS_Mavlink.cpp, libraries/AP_L1_Control): NAV_DELAY does not hold an armed
vehicle; nothing keeps a schedule; DO_CHANGE_SPEED as `sim.ap_speed.ArduPlaneSpeed`;
NAV_WAYPOINT is reached inside its acceptance radius (param2; 0: the turn distance from
WP_RADIUS) or past the line through it normal to the leg; legs are flown with L1
(`sim.ap_nav.l1_leg_accel`: NAVL1_PERIOD, NAVL1_DAMPING), loiters with the L1 loiter controller
on the commanded radius × EAS2TAS² (`sim.ap_nav.l1_loiter_accel`), counted and left as
`sim.ap_loiter.ArduPlaneLoiter`; GUIDED with a position target (MAV_CMD_DO_REPOSITION;
SET_POSITION_TARGET_GLOBAL_INT sets only the altitude on ArduPlane) flies to it and loiters
there (WP_LOITER_RAD, or DO_REPOSITION's radius and direction), and takes its speed from
DO_CHANGE_SPEED / GUIDED_CHANGE_SPEED.

The lateral acceleration demand is flown as a coordinated turn at bank atan(a/g) within
ROLL_LIMIT_DEG (and the bank the airframe sustains, AIRFRAME_BANK_MAX_DEG), heading rate
g·tan φ / v, reached through a first-order roll response (ROLL_TAU_S); the true airspeed
follows the TECS demand first-order (TECS_SPEED_TAU_S). The first NAV target after entering
AUTO is flown direct-to from where the vehicle is, later legs along the line from the previous
target (a waypoint or a loiter's centre), as Plane::set_next_WP. The airframe
(`airframe_limits`) is the vehicle's (its ArduPlane parameters, `salvo.airframe`, with SITL's
plane's constants): true airspeed AIRSPEED_MIN..MAX × EAS2TAS, any
roll-limited turn, heading acceleration and acceleration bounded by its constants here.
"""

from __future__ import annotations

import math

from salvo.airframe import ArduPlaneParams
from salvo.scenario import Limits
from sim.ap_mission import NAV_DELAY, NAV_LOITER_TURNS, NAV_WAYPOINT, Mission
from sim.ap_nav import (
    Circle,
    G,
    Line,
    l1_distance,
    l1_leg_accel,
    l1_loiter_accel,
    roll_limited_rate,
    turn_distance,
)
from sim.ap_params import _AUTO, _CIRCLE, _GUIDED, _MANUAL
from sim.ap_speed import TECS_SPEED_TAU_S, sitl_eas2tas
from sim.estimator import NavState

#: Time constant of the heading-rate (roll) response to the L1 demand [s]: γ = (θ̇_d − θ̇)/τ
#: (fitted with AIRFRAME_BANK_MAX_DEG to the recorded starts, see below).
ROLL_TAU_S = 0.3
#: The largest bank [deg] the SITL plane sustains in AUTO turns. Its ROLL_LIMIT_DEG is 65 (a
#: peak reached for a fraction of a second), but in the hard turns of the six recorded AUTO
#: starts it averaged 44–47°; 47 fits their positions over the first 10 s and the crossing
#: times best (grid over 40–65° and τ 0.3–2 s). The turn is limited to the smaller of the two.
#: (Run A's A3 reaches its holding point with the loiter centre almost behind it, a knife
#: edge: from 55° up the model enters that loiter turning the other way, 4.7–5.4 s late.)
AIRFRAME_BANK_MAX_DEG = 47.0
#: Airframe heading acceleration [rad/s²] and acceleration [m/s²] limits.
AIRFRAME_GAMMA_MAX_RAD_S2 = 1.5
AIRFRAME_ACCEL_MAX_M_S2 = 2.0


def airframe_limits(p: ArduPlaneParams, alt_amsl_m: float) -> Limits:
    """The airframe's limits at an altitude [m AMSL] for its ArduPlane parameters: true
    airspeed AIRSPEED_MIN..MAX × EAS2TAS, the roll-limited heading rate at the lowest speed,
    and the airframe constants."""
    k = sitl_eas2tas(alt_amsl_m)
    v_lo, v_hi = p.AIRSPEED_MIN * k, p.AIRSPEED_MAX * k
    rate = G * math.tan(math.radians(p.ROLL_LIMIT_DEG)) / v_lo
    return Limits(v_min_m_s=v_lo, v_max_m_s=v_hi, heading_rate_max_rad_s=rate,
                  gamma_max_rad_s2=AIRFRAME_GAMMA_MAX_RAD_S2,
                  accel_max_m_s2=AIRFRAME_ACCEL_MAX_M_S2)


def next_turn_deg(mission: Mission, seq: int, line: Line) -> float:
    """Course change [deg] at waypoint `seq` onto the leg to the next NAV position (90 when
    there is none, as ArduPlane's next_turn_angle)."""
    for item, (x, y, _) in zip(mission.items[seq + 1:], mission.local[seq + 1:], strict=True):
        if item.command not in (NAV_WAYPOINT, NAV_LOITER_TURNS) and math.isnan(x):
            continue
        if math.isnan(x):
            return 90.0
        a_in = math.atan2(line.by - line.ay, line.bx - line.ax)
        a_out = math.atan2(y - line.by, x - line.bx)
        return math.degrees(abs(math.remainder(a_out - a_in, 2.0 * math.pi)))
    return 90.0


class ArduPlaneControl:
    """The ArduPlane model's step (a mixin of `sim.autopilot.Autopilot`)."""

    def _ap_turn_distance(self, seq: int, line: Line, nav: NavState) -> float:
        """Acceptance radius [m] of a waypoint without its own: ArduPlane's turn distance of
        WP_RADIUS × EAS2TAS² and the L1 distance, for the turn at the waypoint."""
        p = self.params.values
        l1 = l1_distance(max(nav.ground_speed, 0.1), p["NAVL1_PERIOD"], p["NAVL1_DAMPING"])
        return turn_distance(p["WP_RADIUS"] * self.radius_scale, l1,
                             next_turn_deg(self.mission, seq, line))

    def _ap_lateral_accel(self, nav: NavState, auto: bool) -> float | None:
        """Lateral acceleration demand [m/s², > 0 left] of the mode, or None (wings level)."""
        mode = self.mode
        if mode == _MANUAL:
            return None
        p = self.params.values
        period, damping = p["NAVL1_PERIOD"], p["NAVL1_DAMPING"]
        circle = self._loiter
        if mode == _CIRCLE:
            r, lam = self._loiter_radius(0.0)
            return lam * nav.ground_speed ** 2 / (r * self.radius_scale)
        if auto and mode == _AUTO:
            a = self._active
            if a is not None and a.kind != NAV_DELAY:
                if a.circle is None:
                    line = a.line if a.crosstrack else Line(nav.x, nav.y, a.line.bx, a.line.by)
                    acc, self._l1_nu = l1_leg_accel(nav, line, period=period,
                                                    damping=damping, last_nu=self._l1_nu)
                    return acc
                circle = a.circle
        elif mode == _GUIDED and self._guided is not None and self._guided.has_position:
            g = self._guided
            c = self._guided_circle
            if c is None or c.cx != g.x or c.cy != g.y:
                c = self._guided_circle = Circle(g.x, g.y, *(self._guided_radius
                                                             or self._loiter_radius(0.0)))
            circle = c
        acc, _, self._l1_nu = l1_loiter_accel(nav, circle, period=period, damping=damping,
                                              radius_scale=self.radius_scale,
                                              last_nu=self._l1_nu)
        return acc

    def _ap_step(self, dt: float, nav: NavState, airspeed: float, rate: float,
                 auto: bool) -> tuple[float, float]:
        """(γ [rad/s²], a [m/s²]) of the ArduPlane model for the next dt [s]."""
        acc = self._ap_lateral_accel(nav, auto)
        roll_limit = math.radians(min(self.params["ROLL_LIMIT_DEG"], AIRFRAME_BANK_MAX_DEG))
        omega = 0.0 if acc is None else roll_limited_rate(acc, airspeed, roll_limit)
        v_d = self._ap_true_airspeed_demand(nav, airspeed, dt)
        return (omega - rate) / ROLL_TAU_S, (v_d - airspeed) / TECS_SPEED_TAU_S

