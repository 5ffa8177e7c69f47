"""Speed control of the autopilot (SI units): DO_CHANGE_SPEED as a command and as a
mission item (type 0 airspeed, type 1 ground speed, -1 no change, -2 AIRSPEED_CRUISE), and
the speed loop's airspeed demand within AIRSPEED_MIN..AIRSPEED_MAX [m/s]: a ground-speed target
is turned into the airspeed that gives it along the course with the estimated wind. The loop
itself is a = K_SPEED·(v_demand − v) [m/s²].
"""

from __future__ import annotations

import math

from salvo.missionitem import mavlink
from sim.ap_params import _GUIDED, R_ACCEPTED, R_DENIED, R_FAILED, Mode
from sim.estimator import NavState

CMD_UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED

#: Speed loop gain: a = K_SPEED·(v_demand − v) [1/s].
K_SPEED = 2.0


class SpeedControl:
    """Speed targets and the airspeed demand (a mixin of `sim.autopilot.Autopilot`)."""

    def change_speed(self, kind: float, speed: float) -> tuple[int, str | None]:
        """DO_CHANGE_SPEED as a command: type 0 airspeed, 1 ground speed [m/s]."""
        if self.arduplane:
            if self._ap_change_speed(kind, speed):
                return R_ACCEPTED, None
            return R_FAILED, (f"DO_CHANGE_SPEED type {kind:g} speed {speed:g} ignored (airspeed "
                              f"outside [{self.params['AIRSPEED_MIN']:g}, "
                              f"{self.params['AIRSPEED_MAX']:g}] m/s, or type not 0/1)")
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



# ----------------------------------------------------------------- ArduPlane speed (TECS-like)
#: True airspeed SITL's plane flies per metre per second of airspeed it reports and targets
#: (tests/data/arduplane_sitl): VFR_HUD ground speed ÷ airspeed in calm air was 1.0682, 1.0712,
#: 1.0747 at 684, 714, 744 m AMSL (medians over runs A and B); a linear fit in altitude [m AMSL].
#: It is above ArduPilot's own EAS2TAS there (`baro_eas2tas`, 1.060 at 714 m): SITL's airspeed
#: sensor reads about 1 % below the equivalent airspeed.
SITL_EAS2TAS_714M = 1.0712
SITL_EAS2TAS_PER_M = 1.083e-4
#: ArduPilot's atmosphere constants (AP_Baro::get_EAS2TAS): sea-level density [kg/m³], gas
#: constant [J/(kg·K)], lapse rate [K/m]; SITL's ground temperature [°C].
SSL_AIR_DENSITY = 1.225
ISA_GAS_CONSTANT = 287.26
ISA_LAPSE_RATE = 0.0065
SITL_GROUND_TEMP_C = 25.0
#: Time constant of the first-order true-airspeed response to the TECS airspeed demand [s]
#: (the recorded decelerations after DO_CHANGE_SPEED: about 6 m/s in 10-14 s).
TECS_SPEED_TAU_S = 4.0
#: Lag of ArduPlane's measured airspeed behind the true one [s, first order] (sensor filter).
AIRSPEED_ESTIMATE_TAU_S = 1.0


def sitl_eas2tas(alt_amsl_m: float) -> float:
    """True ÷ reported airspeed SITL's plane flies at an altitude [m AMSL] (the fit above)."""
    return SITL_EAS2TAS_714M + SITL_EAS2TAS_PER_M * (alt_amsl_m - 714.0)


def baro_eas2tas(alt_amsl_m: float, field_elevation_m: float) -> float:
    """ArduPilot's EAS2TAS (AP_Baro::get_EAS2TAS) at an altitude [m AMSL] over a field
    [m AMSL]: sea-level density ÷ the density of the standard-atmosphere pressure there at
    SITL's ground temperature less the lapse from the field — what ArduPlane scales its loiter
    radii and WP_RADIUS by (squared). 1.0602 at 714 m over 584 m."""
    pressure = 101325.0 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588
    temp_k = SITL_GROUND_TEMP_C + 273.15 - ISA_LAPSE_RATE * (alt_amsl_m - field_elevation_m)
    return math.sqrt(SSL_AIR_DENSITY * ISA_GAS_CONSTANT * temp_k / pressure)


class ArduPlaneSpeed:
    """Speed as ArduPlane's (a mixin of `sim.autopilot.Autopilot`; Plane::do_change_speed and
    the TECS airspeed demand): DO_CHANGE_SPEED type 0 (airspeed) sets the target only inside
    [AIRSPEED_MIN, AIRSPEED_MAX] (else ignored), -2 returns to AIRSPEED_CRUISE; type 1 (ground
    speed) sets MIN_GROUNDSPEED, a floor; nothing keeps a schedule. The demand is the target
    equivalent airspeed, raised by the ground-speed undershoot below MIN_GROUNDSPEED, within
    the airspeed limits, flown as true airspeed (× EAS2TAS) through a first-order response."""

    def _ap_change_speed(self, kind: float, speed: float) -> bool:
        """Apply DO_CHANGE_SPEED (item or command); False when ArduPlane ignores it."""
        kind = int(kind) if math.isfinite(kind) else -1
        if not math.isfinite(speed):
            return False
        p = self.params
        if kind == 0:
            if speed == -2.0:
                self._speed_override = False
                self.speed_target = p["AIRSPEED_CRUISE"]
                return True
            if p["AIRSPEED_MIN"] <= speed <= p["AIRSPEED_MAX"]:
                self._speed_override = True
                self.speed_target = speed
                self._text(6, f"Set airspeed {int(speed)} m/s")
                return True
            return False
        if kind == 1:
            self._text(6, f"Set groundspeed {int(speed)}")
            p.values["MIN_GROUNDSPEED"] = float(speed)  # as aparm.min_groundspeed.set
            return True
        return False

    def _ap_mode_entered(self) -> None:
        """A new mode forgets the DO_CHANGE_SPEED / GUIDED_CHANGE_SPEED airspeed, as
        Plane's Mode::enter (new_airspeed_cm = -1): AIRSPEED_CRUISE again until the next one."""
        self._speed_override = False
        self.speed_target = self.params["AIRSPEED_CRUISE"]

    def guided_change_speed(self, kind: float, speed: float) -> tuple[int, str | None]:
        """MAV_CMD_GUIDED_CHANGE_SPEED (ArduPlane model, GUIDED only): type 0 airspeed
        [m/s] within AIRSPEED_MIN..MAX becomes the target; the ideal model does not know it."""
        if not self.arduplane:
            return CMD_UNSUPPORTED, None  # as any command the ideal model does not know
        if self.mode != _GUIDED:
            return R_FAILED, f"GUIDED_CHANGE_SPEED refused in mode {self.mode.name}"
        p = self.params
        if not (math.isfinite(kind) and int(kind) == 0 and math.isfinite(speed)
                and p["AIRSPEED_MIN"] <= speed <= p["AIRSPEED_MAX"]):
            return R_FAILED, (f"GUIDED_CHANGE_SPEED type {kind:g} speed {speed:g} refused "
                              f"(airspeed type 0 within [{p['AIRSPEED_MIN']:g}, "
                              f"{p['AIRSPEED_MAX']:g}] m/s)")
        self._speed_override = True
        self.speed_target = float(speed)
        return R_ACCEPTED, None

    def _ap_true_airspeed_demand(self, nav: NavState, airspeed: float, dt: float) -> float:
        """True airspeed demand [m/s] at true airspeed `airspeed` [m/s] (measured with the lag
        AIRSPEED_ESTIMATE_TAU_S, updated for a step of dt [s]): the TECS target
        (EAS) plus ArduPlane's ground-speed undershoot offset, within AIRSPEED_MIN..MAX, ×
        EAS2TAS. With MIN_GROUNDSPEED set, the offset is how far the measured airspeed plus
        the undershoot (MIN_GROUNDSPEED − forward ground speed, as EAS) lies above the target,
        rounded to whole m/s, and kept while it falls by less than 1.2 m/s (Plane's
        hysteresis; so an offset, once reached, can stay)."""
        p = self.params.values
        target = self.speed_target if self._speed_override else p["AIRSPEED_CRUISE"]
        k = self.eas2tas
        measured = self._eas_measured
        measured = airspeed / k if measured is None else \
            measured + (airspeed / k - measured) * min(dt / AIRSPEED_ESTIMATE_TAU_S, 1.0)
        self._eas_measured = measured
        floor = p["MIN_GROUNDSPEED"]
        if floor > 0.0:
            forward = nav.vx * math.cos(nav.heading) + nav.vy * math.sin(nav.heading)
            above = measured + (floor - forward) / k - target
            offset = float(int(above + 0.5)) if above > 0.0 else 0.0
            last = self._gs_offset
            if offset < last and last - offset < 1.2:
                offset = last
            self._gs_offset = offset
            target += offset
        lo, hi = p["AIRSPEED_MIN"], p["AIRSPEED_MAX"]
        return k * (lo if target < lo else (hi if target > hi else target))
