"""Speed control of the autopilot (SI units): DO_CHANGE_SPEED as a command and as a
mission item (type 0 airspeed, type 1 ground speed, -1 no change, -2 AIRSPEED_CRUISE), and
the speed loop's airspeed demand within AIRSPEED_MIN..AIRSPEED_MAX [m/s]: a ground-speed target
is turned into the airspeed that gives it along the course with the estimated wind. The loop
itself is a = K_SPEED·(v_demand − v) [m/s²].
"""

from __future__ import annotations

import math

from sim.ap_params import _GUIDED, R_ACCEPTED, R_DENIED, Mode
from sim.estimator import NavState

#: Speed loop gain: a = K_SPEED·(v_demand − v) [1/s].
K_SPEED = 2.0


class SpeedControl:
    """Speed targets and the airspeed demand (a mixin of `sim.autopilot.Autopilot`)."""

    def change_speed(self, kind: float, speed: float) -> tuple[int, str | None]:
        """DO_CHANGE_SPEED as a command: type 0 airspeed, 1 ground speed [m/s]."""
        if not math.isfinite(kind) or int(kind) not in (0, 1, 2, 3):
            return R_DENIED, f"DO_CHANGE_SPEED speed type {kind} not 0..3"
        if int(kind) >= 2:
            return R_ACCEPTED, None  # climb/descent speed: altitude model has its own rate
        if not math.isfinite(speed):
            return R_DENIED, f"DO_CHANGE_SPEED speed {speed} is not a number"
        if speed in (-1.0, -2.0):
            self._apply_speed(int(kind), speed)
            return R_ACCEPTED, None
        lo, hi = self.params["AIRSPEED_MIN"], self.params["AIRSPEED_MAX"]
        if int(kind) == 0 and not lo <= speed <= hi:
            return R_DENIED, f"airspeed {speed:g} m/s outside [{lo:g}, {hi:g}]"
        if int(kind) == 1 and not 0 < speed <= hi + 20.0:
            return R_DENIED, f"ground speed {speed:g} m/s outside (0, {hi + 20.0:g}]"
        self._apply_speed(int(kind), speed)
        return R_ACCEPTED, None

    def _apply_speed(self, kind: int, speed: float) -> None:
        """DO_CHANGE_SPEED: -1 no change, -2 or 0 back to AIRSPEED_CRUISE (followed again on
        a PARAM_SET), else this speed overrides AIRSPEED_CRUISE."""
        if speed == -1.0:
            return
        if speed == -2.0 or speed == 0.0:
            self._speed_override = False
            self.speed_is_ground = False
            self.speed_target = self.params["AIRSPEED_CRUISE"]
            return
        self._speed_override = True
        self.speed_is_ground = kind == 1
        self.speed_target = speed

    def _speed_demand(self, nav: NavState, mode: Mode) -> float:
        """Airspeed demand [m/s] within AIRSPEED_MIN..MAX off the timed track in `mode`."""
        ground, target = self.speed_is_ground, self.speed_target
        if mode == _GUIDED and self._guided is not None and self._guided_ref is not None:
            ground, target = True, self._guided_track(nav)[1]
        if ground:
            return self._airspeed_for(nav, target)
        p = self.params.values
        lo, hi = p["AIRSPEED_MIN"], p["AIRSPEED_MAX"]
        return lo if target < lo else (hi if target > hi else target)

    def _airspeed_for(self, nav: NavState, ground: float) -> float:
        """Airspeed [m/s, within AIRSPEED_MIN..MAX] that gives `ground` m/s along the course."""
        chi = nav.course if nav.ground_speed > 0.5 else nav.heading
        ax = ground * math.cos(chi) - nav.wind_e
        ay = ground * math.sin(chi) - nav.wind_n
        p = self.params.values
        return max(p["AIRSPEED_MIN"], min(p["AIRSPEED_MAX"], math.hypot(ax, ay)))

