"""The ArduPlane parameters a scenario's aircraft fly with (the scenario's `[arduplane]` table).

ArduPlane's names and ArduPlane's units whatever the scenario's `units` (m, m/s, s, deg): these
are values set on the autopilot. A parameter the table does not give is derived from the
scenario's `[limits]`, as a user would tune an ArduPlane for that airframe:

- AIRSPEED_MIN / AIRSPEED_MAX = v_min / v_max in whole m/s (ArduPlane stores integers) inside
  them, AIRSPEED_MIN no lower than ArduPlane's 5 m/s; (ArduPlane flies these as equivalent
  airspeed, so the true airspeed is EAS2TAS higher: a few % at low altitude);
  AIRSPEED_CRUISE the aircraft's start speed within them;
- NAVL1_PERIOD = π R / v_max (R = v_max / θ̇max, the plan's tightest turn), which with
  NAVL1_DAMPING 0.75 puts the L1 distance at 0.75 R (SITL's plane: 15 s for R = 105 m at
  22 m/s, what plane.parm sets);
- ROLL_LIMIT_DEG 45 (ArduPlane's default), WP_RADIUS the smaller of R and ArduPlane's 90 m,
  WP_LOITER_RAD 1.5 R (the holding circle), MIN_GROUNDSPEED 0.

The simulator's ArduPlane model flies these; `salvo check` reads them back over MAVLink as
`salvo fly` does from a real autopilot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: ArduPlane's ranges of the parameters a scenario may set (ArduPlane/Parameters.cpp,
#: AP_L1_Control, AP_TECS; m, m/s, s, deg)
ARDUPLANE_RANGES = {
    "AIRSPEED_MIN": (5.0, 100.0), "AIRSPEED_CRUISE": (5.0, 100.0),
    "AIRSPEED_MAX": (5.0, 100.0), "MIN_GROUNDSPEED": (0.0, 100.0),
    "ROLL_LIMIT_DEG": (0.0, 90.0), "NAVL1_PERIOD": (1.0, 60.0), "NAVL1_DAMPING": (0.6, 1.0),
    "WP_RADIUS": (1.0, 32767.0), "WP_LOITER_RAD": (-32767.0, 32767.0),
}
#: their units
ARDUPLANE_UNITS = {"AIRSPEED_MIN": "m/s", "AIRSPEED_CRUISE": "m/s", "AIRSPEED_MAX": "m/s",
                   "MIN_GROUNDSPEED": "m/s", "ROLL_LIMIT_DEG": "deg", "NAVL1_PERIOD": "s",
                   "NAVL1_DAMPING": "", "WP_RADIUS": "m", "WP_LOITER_RAD": "m"}
#: the parameters ArduPlane stores as integers (AP_Int16: whole m/s and m)
ARDUPLANE_INTEGER_PARAMS = frozenset({"AIRSPEED_MIN", "AIRSPEED_MAX", "WP_RADIUS",
                                      "WP_LOITER_RAD"})
#: ArduPlane's own defaults used where the limits say nothing
ARDUPLANE_ROLL_LIMIT_DEG = 45.0
ARDUPLANE_NAVL1_DAMPING = 0.75
ARDUPLANE_WP_RADIUS_M = 90.0
#: the slowest speed a plan for ArduPlane asks for, over the vehicles' AIRSPEED_MIN: true
#: over equivalent airspeed (EAS2TAS, up to 10 %) and a reserve of 35 % for the ground's
#: schedule keeper to slow down with in a tailwind (paper_strike, wind 5 ft/s from a random
#: direction, gusts up to 1 ft/s, GPS σ 1 m: arrival spread p95 0.62 s over 200 runs planned
#: down to 1.3 x, 0.38 s over 60 runs down to 1.45 x; in 1.5 m/s from the north 1.23 s
#: planned down to v_min = 3 m/s)
HELD_SPEED_FACTOR = 1.45


@dataclass(frozen=True)
class ArduPlaneParams:
    """The parameters one aircraft's ArduPlane flies with (ArduPlane names and units)."""

    AIRSPEED_MIN: float
    AIRSPEED_CRUISE: float
    AIRSPEED_MAX: float
    MIN_GROUNDSPEED: float
    ROLL_LIMIT_DEG: float
    NAVL1_PERIOD: float
    NAVL1_DAMPING: float
    WP_RADIUS: float
    WP_LOITER_RAD: float

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


def derived_params(v_min_m_s: float, v_max_m_s: float, turn_radius_m: float,
                   cruise_m_s: float) -> dict[str, float]:
    """The parameters derived from the limits (see the module docstring)."""
    lo = float(max(math.ceil(v_min_m_s - 1e-9), ARDUPLANE_RANGES["AIRSPEED_MIN"][0]))
    hi = float(max(math.floor(v_max_m_s + 1e-9), lo))
    period = min(max(round(math.pi * turn_radius_m / v_max_m_s, 1), 1.0), 60.0)
    return {"AIRSPEED_MIN": lo, "AIRSPEED_CRUISE": min(max(cruise_m_s, lo), hi),
            "AIRSPEED_MAX": hi, "MIN_GROUNDSPEED": 0.0,
            "ROLL_LIMIT_DEG": ARDUPLANE_ROLL_LIMIT_DEG, "NAVL1_PERIOD": period,
            "NAVL1_DAMPING": ARDUPLANE_NAVL1_DAMPING,
            "WP_RADIUS": float(min(math.ceil(turn_radius_m), ARDUPLANE_WP_RADIUS_M)),
            "WP_LOITER_RAD": float(math.ceil(1.5 * turn_radius_m))}


def arduplane_params(given: dict[str, float], *, v_min_m_s: float, v_max_m_s: float,
                     turn_radius_m: float, cruise_m_s: float) -> ArduPlaneParams:
    """The table `given` (already range-checked) completed from the limits [SI]."""
    return ArduPlaneParams(**{**derived_params(v_min_m_s, v_max_m_s, turn_radius_m,
                                               cruise_m_s), **given})


def check_arduplane_table(table: dict, fail) -> dict[str, float]:
    """The `[arduplane]` table's entries as floats; `fail(field, message)` builds the error
    for an unknown name, a non-number or a value outside ArduPlane's range."""
    out = {}
    for name, value in table.items():
        field = f"arduplane.{name}"
        if name not in ARDUPLANE_RANGES:
            raise fail(field, f"unknown parameter (known: {', '.join(ARDUPLANE_RANGES)})")
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value):
            raise fail(field, f"expected a number, got {value!r}")
        lo, hi = ARDUPLANE_RANGES[name]
        if not lo <= value <= hi:
            raise fail(field, f"{value:g} outside ArduPlane's range [{lo:g}, {hi:g}]")
        if name in ARDUPLANE_INTEGER_PARAMS and value != int(value):
            raise fail(field, f"{value:g}: ArduPlane stores {name} as a whole number")
        out[name] = float(value)
    lo = out.get("AIRSPEED_MIN", -math.inf)
    if lo > out.get("AIRSPEED_MAX", math.inf):
        raise fail("arduplane.AIRSPEED_MIN", f"{lo:g} above AIRSPEED_MAX "
                                             f"{out['AIRSPEED_MAX']:g}")
    return out
