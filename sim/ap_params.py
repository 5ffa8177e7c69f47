"""Autopilot parameters and mode numbers: ArduPlane custom modes, MISSION_STATE values,
command results and the PARAM_SET table (`Params`, ArduPlane names where one exists; SI units:
m, m/s, s, deg/s as ArduPlane's own units where it has the parameter).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

from salvo import cli_options as opt
from salvo.airframe import (
    ARDUPLANE_INTEGER_PARAMS,
    ARDUPLANE_RANGES,
    ARDUPLANE_UNITS,
    ArduPlaneParams,
)
from salvo.missionitem import mavlink
from salvo.scenario import Limits

CMD = mavlink

R_ACCEPTED = CMD.MAV_RESULT_ACCEPTED
R_DENIED = CMD.MAV_RESULT_DENIED
R_FAILED = CMD.MAV_RESULT_FAILED


class Mode(IntEnum):
    """ArduPlane custom mode numbers."""

    MANUAL = 0
    CIRCLE = 1
    AUTO = 10
    RTL = 11
    LOITER = 12
    GUIDED = 15


class MissionState(IntEnum):
    """MAVLink MISSION_STATE values reported in MISSION_CURRENT."""

    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


#: Members compared on every physics step, bound once (an Enum class attribute costs ~0.2 µs).
_MANUAL, _CIRCLE, _AUTO, _GUIDED = Mode.MANUAL, Mode.CIRCLE, Mode.AUTO, Mode.GUIDED
_ACTIVE = MissionState.ACTIVE


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: default, inclusive range, unit; read-only ones refuse PARAM_SET."""

    default: float
    lo: float
    hi: float
    unit: str
    read_only: bool = False
    #: stored as an integer (ArduPilot's AP_Int16): a set value is truncated as AP_Param does
    integer: bool = False


class Params:
    """The vehicle's parameter table (ArduPlane names where one exists)."""

    def __init__(self, specs: dict[str, ParamSpec]):
        self.specs = specs
        self.names = tuple(specs)
        self.values = {name: spec.default for name, spec in specs.items()}
        #: called with the name after every accepted set (the autopilot applies it at once)
        self.on_set: Callable[[str], None] | None = None

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def set(self, name: str, value: float) -> str | None:
        """Set a parameter; return None, or why it was refused (naming value and limit)."""
        spec = self.specs.get(name)
        if spec is None:
            return f"unknown parameter {name!r}"
        if spec.read_only:
            return f"{name} is read-only ({self.values[name]:g} {spec.unit})"
        if not math.isfinite(value) or not spec.lo <= value <= spec.hi:
            return f"{name} {value:g} outside [{spec.lo:g}, {spec.hi:g}] {spec.unit}"
        if spec.integer:  # AP_Param::set_float: + 0.01 towards the sign, then truncated
            value = float(int(value + math.copysign(0.01, value)))
        err = self._inconsistency(name, float(value))
        if err is not None:
            return err
        self.values[name] = float(value)
        if self.on_set is not None:
            self.on_set(name)
        return None

    def _inconsistency(self, name: str, value: float) -> str | None:
        """Why setting `name` to `value` would leave the limits inconsistent, or None:
        AIRSPEED_MIN above AIRSPEED_MAX, or WP_LOITER_RAD (RTL_RADIUS unless 0) tighter than
        the minimum turn radius at AIRSPEED_MAX."""
        v = {**self.values, name: value}  # the table as it would be
        if name in ("AIRSPEED_MIN", "AIRSPEED_MAX") \
                and v["AIRSPEED_MIN"] > v["AIRSPEED_MAX"]:
            return (f"{name} {value:g} m/s refused: AIRSPEED_MIN {v['AIRSPEED_MIN']:g} above "
                    f"AIRSPEED_MAX {v['AIRSPEED_MAX']:g} m/s")
        r_min = v["AIRSPEED_MAX"] / math.radians(v["SIM_HDG_RATE_MAX"])
        for radius in ("WP_LOITER_RAD", "RTL_RADIUS"):
            r = v[radius]
            if name not in (radius, "AIRSPEED_MAX") or (r == 0.0 and radius == "RTL_RADIUS") \
                    or abs(r) >= r_min:
                continue
            if name == radius:
                return (f"{radius} {value:g} m tighter than the minimum turn radius "
                        f"{r_min:.2f} m")
            return (f"AIRSPEED_MAX {value:g} m/s refused: {radius} {r:g} m tighter than "
                    f"its minimum turn radius {r_min:.2f} m")
        return None

    def min_turn_radius(self) -> float:
        """v_max / θ̇max at the parameterised maximum airspeed [m]."""
        return self["AIRSPEED_MAX"] / math.radians(self["SIM_HDG_RATE_MAX"])


def _fence_and_airframe(limits: Limits) -> dict[str, ParamSpec]:
    """The entries both models share: AC_Fence with ArduPlane's defaults (FENCE_TYPE 4 =
    circles + polygons, ACTION 1 = RTL; of ACTION's Plane values only 0, report, and 1, RTL,
    are simulated) and the airframe's limits, read-only as SIM_*."""
    return {
        "FENCE_ENABLE": ParamSpec(0.0, 0.0, 1.0, ""),
        "FENCE_TYPE": ParamSpec(4.0, 0.0, 15.0, ""),
        "FENCE_ACTION": ParamSpec(1.0, 0.0, 1.0, ""),
        "SIM_HDG_RATE_MAX": ParamSpec(math.degrees(limits.heading_rate_max_rad_s), 0, 1e3,
                                      "deg/s", read_only=True),
        "SIM_HDG_ACC_MAX": ParamSpec(math.degrees(limits.gamma_max_rad_s2), 0, 1e4,
                                     "deg/s/s", read_only=True),
        "SIM_ACCEL_MAX": ParamSpec(limits.accel_max_m_s2, 0, 1e3, "m/s/s", read_only=True),
    }


def default_params(limits: Limits, *, sysid: int, cruise_m_s: float) -> Params:
    """Parameter table for one vehicle of a scenario."""
    r_min = limits.min_turn_radius_m
    loiter = math.ceil(1.5 * r_min)
    vlo, vhi = limits.v_min_m_s, limits.v_max_m_s
    return Params({
        "SYSID_THISMAV": ParamSpec(sysid, 1, 255, "", read_only=True),
        "AIRSPEED_CRUISE": ParamSpec(cruise_m_s, vlo, vhi, "m/s"),
        "AIRSPEED_MIN": ParamSpec(vlo, vlo, vhi, "m/s"),
        "AIRSPEED_MAX": ParamSpec(vhi, vlo, vhi, "m/s"),
        "WP_RADIUS": ParamSpec(5.0, 0.1, 1000.0, "m"),
        "WP_LOITER_RAD": ParamSpec(loiter, -1000.0, 1000.0, "m"),
        "RTL_RADIUS": ParamSpec(0.0, -1000.0, 1000.0, "m"),
        "NAVL1_PERIOD": ParamSpec(12.0, 4.0, 60.0, "s"),
        "NAVL1_DAMPING": ParamSpec(0.75, 0.6, 1.0, ""),
        **_fence_and_airframe(limits),
    })



# ----------------------------------------------------------------- autopilot models
#: The autopilot models `Autopilot(model=...)` flies: "ideal" — salvo's idealised autopilot
#: (a NAV_DELAY holds the vehicle, and after its release the mission is flown as one timed
#: track that keeps the mission's schedule: no real autopilot does this); "arduplane" —
#: ArduPlane's semantics (`sim.ap_arduplane`). Named once, in the ground, for the commands too.
AUTOPILOT_MODELS = opt.AUTOPILOT_MODELS
def arduplane_params(limits: Limits, values: ArduPlaneParams, *, sysid: int) -> Params:
    """Parameter table of the ArduPlane model: ArduPlane's names with the vehicle's `values`
    (the scenario's, `salvo.airframe`) in ArduPlane's ranges; `limits` are the airframe's
    (`sim.ap_arduplane.airframe_limits`), reported read-only as SIM_*."""
    r = ARDUPLANE_RANGES
    return Params({
        "SYSID_THISMAV": ParamSpec(sysid, 1, 255, "", read_only=True),
        **{name: ParamSpec(value, *r[name], ARDUPLANE_UNITS[name],
                           integer=name in ARDUPLANE_INTEGER_PARAMS)
           for name, value in values.as_dict().items()},
        "RTL_RADIUS": ParamSpec(0.0, -32767.0, 32767.0, "m", integer=True),  # 0: WP_LOITER_RAD
        **_fence_and_airframe(limits),
    })

