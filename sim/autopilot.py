"""Autopilot stage: ArduPlane-like modes, parameters, mission executor and guidance (SI units).

Modes (ArduPlane custom modes): MANUAL 0 (wings level), CIRCLE 1 (steady turn at the loiter
radius), AUTO 10 (mission), RTL 11 (loiter over home), LOITER 12 (loiter where entered),
GUIDED 15 (SET_POSITION_TARGET tracking). Lateral guidance is L1 on legs (Park/Deyst/How,
as ArduPilot's NAVL1_PERIOD/NAVL1_DAMPING) and a vector field with curvature feed-forward on
circles; both give a heading-rate demand, which a rate loop turns into γ = θ̈. The speed loop
holds the demanded ground speed (DO_CHANGE_SPEED type 1, wind from the estimator) or airspeed
(type 0), within the limits. Altitude demands go to the first-order climb model.

Missions follow ArduPilot conventions: item 0 is home and never flown; execution starts at
seq 1; DO items between two NAV items run when the first NAV item completes (so
DO_CHANGE_SPEED after waypoint k sets the speed of the leg k → k+1). NAV_WAYPOINT is
reached inside its acceptance radius (param2, else WP_RADIUS) or past the line through it
normal to the leg (always pass-through). NAV_LOITER_TURNS (whole turns of param1, radius
|param3|, clockwise when param3 > 0) and NAV_LOITER_TIME count from reaching the circle.
NAV_DELAY waits param1 seconds, or with param1 = -1 until UTC hour:min:sec (param2..4, -1 to
ignore hour or minute) of the sim clock. After the last item the vehicle loiters at the last
position. MISSION_ITEM_REACHED is emitted for every item, including DO items and the last.

Replay hold: while `held`, the world freezes the vehicle at its start pose; the executor still
runs DO items and NAV_DELAY timers, and the vehicle is released when a NAV_DELAY expires, on
MISSION_START when no NAV_DELAY is pending (MAVSDK starts every mission with MISSION_START), or
by its first GUIDED setpoint. `next_event_time()` lets the world split a
physics step at a release instant. Hold state: while a NAV_DELAY waits whose timed track
starts at the hold point (a first NAV_WAYPOINT within its acceptance radius of the vehicle,
or a first LOITER_TURNS whose circle passes through it), `hold_pose` is that track's state
there — its tangent, the first leg's speed (within the airspeed range) and turn rate
θ̇ = v·κ(0) (for a LOITER_TURNS first: the circle's turn rate v/r) — as if the vehicle had
arrived at the hold point on its holding circle, so at release it is already in the turn the
track begins with; the world holds the frozen vehicle in that state. Otherwise `hold_pose` is
None (frozen as it is, not turning). It is computed from the mission alone.

Timed track (AUTO after a NAV_DELAY release): when a NAV_DELAY releases, the items after it
(DO_CHANGE_SPEED, NAV_WAYPOINT, NAV_LOITER_TURNS, up to the first item it cannot time) become one
`TimedTrack`: the mission's own path, sampled every TRACK_STEP_M. Through the waypoints it
is a C¹ chain of cubic Hermite pieces whose vertex tangent and curvature are those of the
circle through each waypoint and its neighbours (exact wherever the waypoints sample an arc;
for optimal plans the waypoints are dense samples of a γ-feasible path, which is followed as
it is), curvature linear between the vertices; loiters are exact circles at the commanded
radius (joined where they pass within ON_CIRCLE_M of the entry point, else radially) and
are left where they were joined. A first waypoint within its acceptance radius of the
release position is reached at once. The schedule is the mission's own timing: each leg takes
its chord (loiter: its arc) ÷ the ground speed of the last DO_CHANGE_SPEED, from the release
instant, the path between two waypoints flown at the speed that keeps that time. Curvature
is spread only where it changes faster than PLAN_SHARE·γmax/v² allows (seed plans; each turn's
heading change kept). Lateral guidance: curvature feed-forward TRACK_LEAD_S ahead (the rate
loop's lag) plus a course loop onto the track (K_TRACK_COURSE, cross-track convergence
TRACK_XTRACK_S) whose correction is no faster than TRACK_FEEDBACK_GAMMA_SHARE·γmax can take
out again (stable when the path itself uses the γ limit), the course rate converted to a
heading rate through the wind triangle. Speed: ground speed = schedule speed +
K_SCHEDULE·(scheduled − flown arc length) within the airspeed range, wind-corrected, so
along-track lag does not accumulate into arrival error; every speed step of the schedule is
ramped time-symmetrically (the box average of its kink) within PLAN_SHARE·accel_max and, on
curved track, slowly enough that a·κ stays within STEP_GAMMA_SHARE·γmax. Items on the track
complete when the flown arc length passes their end. Other missions keep the L1/vector-field
guidance above.

The autopilot talks to the link through return codes (MAV_RESULT / MAV_MISSION_RESULT values)
and `events` (tuples the link turns into MISSION_ITEM_REACHED, MISSION_CURRENT, STATUSTEXT).
"""

from __future__ import annotations

import bisect
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import IntEnum

import numpy as np

from salvo.geodesy import geodetic_to_enu
from salvo.missionitem import MissionItem, mavlink
from salvo.scenario import Limits, Origin
from sim.estimator import NavState
from sim.fence import FenceMonitor

TWO_PI = 2.0 * math.pi
#: Heading-rate loop gain: γ = K_RATE·(θ̇_demand − θ̇) [1/s].
K_RATE = 2.5
#: Speed loop gain: a = K_SPEED·(v_demand − v) [1/s].
K_SPEED = 2.0
#: Course loop gain [1/s], and the share of γmax it plans to brake with.
K_COURSE = 1.0
BRAKE_FRACTION = 0.6
#: GUIDED position gain [1/s] of a position-only setpoint, and the setpoint timeout [s, wall
#: clock: the vehicle loiters when no setpoint came for this long].
K_GUIDED = 0.3
GUIDED_TIMEOUT_S = 3.0
#: GUIDED trajectory tracking (setpoints with velocity): along-track position gain [1/s],
#: cross-track convergence time [s], course gain [1/s] and feed-forward leads [s] (the rate
#: and speed loops' time constants, so a ramping reference is met without lag).
K_GUIDED_ALONG = 0.4
GUIDED_XTRACK_S = 4.0
K_GUIDED_COURSE = 0.6
GUIDED_RATE_LEAD_S = 1.0 / K_RATE
GUIDED_SPEED_LEAD_S = 1.0 / K_SPEED
#: A setpoint's time_boot_ms is its time of validity on this vehicle's clock when it lies
#: within [receive − STAMP_MAX_AGE_S, receive + STAMP_MAX_AHEAD_S] (else the receive time is);
#: the reference is extrapolated from it by at most GUIDED_EXTRAPOLATE_S [s].
GUIDED_STAMP_MAX_AGE_S = 1.0
GUIDED_STAMP_MAX_AHEAD_S = 1.0
GUIDED_EXTRAPOLATE_S = 1.0
#: Consecutive setpoints further apart than this [s] give no course or speed rate.
GUIDED_RATE_GAP_S = 0.5
#: Setpoints kept as the path behind the reference, and the segments searched around the
#: last located one.
GUIDED_PATH_POINTS = 100
GUIDED_SEARCH = 12
#: Largest mission the vehicle stores (ArduPilot SITL stores several hundred).
MAX_MISSION_ITEMS = 1000

CMD = mavlink
NAV_WAYPOINT = CMD.MAV_CMD_NAV_WAYPOINT
NAV_LOITER_UNLIM = CMD.MAV_CMD_NAV_LOITER_UNLIM
NAV_LOITER_TURNS = CMD.MAV_CMD_NAV_LOITER_TURNS
NAV_LOITER_TIME = CMD.MAV_CMD_NAV_LOITER_TIME
NAV_RETURN_TO_LAUNCH = CMD.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_TAKEOFF = CMD.MAV_CMD_NAV_TAKEOFF
NAV_DELAY = CMD.MAV_CMD_NAV_DELAY
DO_JUMP = CMD.MAV_CMD_DO_JUMP
DO_CHANGE_SPEED = CMD.MAV_CMD_DO_CHANGE_SPEED
#: NAV commands whose item position is a location (lat/lon/alt).
POSITION_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS,
                               NAV_LOITER_TIME, NAV_TAKEOFF, CMD.MAV_CMD_NAV_LAND})
#: Frames with an AMSL altitude, and frames with an altitude above home.
AMSL_FRAMES = frozenset({CMD.MAV_FRAME_GLOBAL, CMD.MAV_FRAME_GLOBAL_INT})
RELATIVE_FRAMES = frozenset({CMD.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             CMD.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                             CMD.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                             CMD.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
KNOWN_COMMANDS = frozenset(CMD.enums["MAV_CMD"])
KNOWN_FRAMES = frozenset(CMD.enums["MAV_FRAME"])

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
        # AC_Fence: ArduPlane's defaults (FENCE_TYPE 4 = circles + polygons, ACTION 1 = RTL);
        # of ACTION's Plane values only 0 (report) and 1 (RTL) are simulated
        "FENCE_ENABLE": ParamSpec(0.0, 0.0, 1.0, ""),
        "FENCE_TYPE": ParamSpec(4.0, 0.0, 15.0, ""),
        "FENCE_ACTION": ParamSpec(1.0, 0.0, 1.0, ""),
        "SIM_HDG_RATE_MAX": ParamSpec(math.degrees(limits.heading_rate_max_rad_s), 0, 1e3,
                                      "deg/s", read_only=True),
        "SIM_HDG_ACC_MAX": ParamSpec(math.degrees(limits.gamma_max_rad_s2), 0, 1e4,
                                     "deg/s/s", read_only=True),
        "SIM_ACCEL_MAX": ParamSpec(limits.accel_max_m_s2, 0, 1e3, "m/s/s", read_only=True),
    })


@dataclass(frozen=True)
class Mission:
    """A committed mission: the items and their local positions (x, y [m], alt above home [m],
    NaN where an item has no position or keeps the current altitude)."""

    items: tuple[MissionItem, ...]
    local: tuple[tuple[float, float, float], ...]

    @property
    def runnable(self) -> bool:
        """True if there is anything after the home item."""
        return len(self.items) > 1


EMPTY_MISSION = Mission((), ())


def validate_item(item: MissionItem) -> tuple[int, str | None]:
    """MAV_MISSION_RESULT for one uploaded item, and a reason when it is not accepted."""
    if item.command not in KNOWN_COMMANDS:
        return CMD.MAV_MISSION_UNSUPPORTED, f"item {item.seq}: unknown command {item.command}"
    if item.frame not in KNOWN_FRAMES:
        return CMD.MAV_MISSION_UNSUPPORTED_FRAME, f"item {item.seq}: unknown frame {item.frame}"
    if item.seq == 0 or item.command not in POSITION_COMMANDS:
        return CMD.MAV_MISSION_ACCEPTED, None
    if item.frame not in AMSL_FRAMES | RELATIVE_FRAMES:
        return (CMD.MAV_MISSION_UNSUPPORTED_FRAME,
                f"item {item.seq}: frame {item.frame} is not a global frame")
    if not -900_000_000 <= item.x <= 900_000_000:
        return CMD.MAV_MISSION_INVALID_PARAM5_X, f"item {item.seq}: latitude {item.x} degE7"
    if not -1_800_000_000 <= item.y <= 1_800_000_000:
        return CMD.MAV_MISSION_INVALID_PARAM6_Y, f"item {item.seq}: longitude {item.y} degE7"
    if math.isinf(item.z) or abs(item.z) > 1e5:
        return CMD.MAV_MISSION_INVALID_PARAM7, f"item {item.seq}: altitude {item.z}"
    return CMD.MAV_MISSION_ACCEPTED, None


def localise(items: tuple[MissionItem, ...], origin: Origin) -> Mission:
    """Attach local ENU positions to validated items (ArduPilot: lat = lon = 0 means here)."""
    local = []
    for item in items:
        if item.command in POSITION_COMMANDS and item.seq != 0 and (item.x or item.y):
            e, n, _ = geodetic_to_enu(origin, item.x * 1e-7, item.y * 1e-7)
            alt = (item.z - origin.alt_m) if item.frame in AMSL_FRAMES else item.z
            local.append((float(e), float(n), float(alt)))
        elif item.command in POSITION_COMMANDS:
            local.append((math.nan, math.nan, item.z))
        else:
            local.append((math.nan, math.nan, math.nan))
    return Mission(tuple(items), tuple(local))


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


@dataclass(frozen=True)
class GuidedTarget:
    """GUIDED setpoint: position (x, y [m], alt [m] or NaN) and velocity feed-forward [m/s]
    (NaN when ignored by type_mask), stamped in sim time and wall time [s] of receipt;
    `yaw_rate` [rad/s, math convention, CCW] or NaN when ignored, `t_stamp` the sender's
    time_boot_ms [s] (NaN when unknown)."""

    x: float
    y: float
    alt: float
    vx: float
    vy: float
    t_sim: float
    t_wall: float
    yaw_rate: float = math.nan
    t_stamp: float = math.nan

    @property
    def has_position(self) -> bool:
        return not math.isnan(self.x)

    @property
    def has_velocity(self) -> bool:
        return not math.isnan(self.vx)


@dataclass(frozen=True)
class GuidedReference:
    """The trajectory a GUIDED setpoint with velocity implies around its time of validity t0
    [s, sim clock]: position (NaN without one), course χ [rad], ground speed v [m/s], course
    rate w [rad/s] and its rate wdot [rad/s²] and speed rate vdot [m/s²] (the yaw rate field,
    or differences of consecutive setpoints), extrapolated along an arc of slowly changing
    curvature."""

    t0: float
    x: float
    y: float
    chi: float
    v: float
    w: float
    w_mid: float
    wdot: float
    vdot: float
    w_max: float

    @property
    def has_position(self) -> bool:
        return not math.isnan(self.x)

    def rate(self, tau: float) -> float:
        """Course rate [rad/s] at t0 + tau (clamped to the heading-rate limit)."""
        tau = min(max(tau, -GUIDED_STAMP_MAX_AHEAD_S), GUIDED_EXTRAPOLATE_S)
        w = self.w + self.wdot * tau
        return max(-self.w_max, min(self.w_max, w))

    def speed(self, tau: float) -> float:
        """Ground speed [m/s] at t0 + tau."""
        tau = min(max(tau, -GUIDED_STAMP_MAX_AHEAD_S), GUIDED_EXTRAPOLATE_S)
        return max(0.0, self.v + self.vdot * tau)

    def at(self, tau: float) -> tuple[float, float, float]:
        """(x, y [m], course [rad]) at t0 + tau (position NaN without one)."""
        tau = min(max(tau, -GUIDED_STAMP_MAX_AHEAD_S), GUIDED_EXTRAPOLATE_S)
        chi = self.chi + self.w * tau + 0.5 * self.wdot * tau * tau
        if not self.has_position:
            return self.x, self.y, chi
        # chord of the arc: the course half-way along it, the distance flown
        chi_mid = self.chi + 0.5 * self.w * tau + 0.125 * self.wdot * tau * tau
        d = self.v * tau + 0.5 * self.vdot * tau * tau
        return self.x + d * math.cos(chi_mid), self.y + d * math.sin(chi_mid), chi


def arc_errors(x: float, y: float, chi: float, kappa: float, px: float,
               py: float) -> tuple[float, float, float]:
    """Vehicle at (px, py) against a reference at (x, y) with course chi on an arc of
    curvature kappa [1/m, > 0 turning left]: (along-arc lag [m, > 0 behind the reference],
    offset [m, > 0 when the arc is to the vehicle's left], the arc's course where the vehicle
    is abeam [rad])."""
    c, s = math.cos(chi), math.sin(chi)
    dx, dy = x - px, y - py
    if abs(kappa) < 1e-4:
        return dx * c + dy * s, dy * c - dx * s, chi
    r = 1.0 / kappa
    cx, cy = x - r * s, y + r * c  # centre: r to the left (right when r < 0)
    rx, ry = px - cx, py - cy
    d = math.hypot(rx, ry)
    if d < 1e-3:
        return dx * c + dy * s, dy * c - dx * s, chi
    ox, oy = x - cx, y - cy
    dphi = math.atan2(rx * oy - ry * ox, rx * ox + ry * oy)
    lam = 1.0 if kappa > 0 else -1.0
    return dphi * r, lam * (d - abs(r)), math.atan2(ry, rx) + lam * 0.5 * math.pi


class GuidedPath:
    """The path the recent setpoints with a position trace (points at their times of
    validity: t0, x, y, course, curvature, arc length), to locate the vehicle on it."""

    def __init__(self) -> None:
        self.pts: list[tuple[float, float, float, float, float, float]] = []
        self.hint = 0

    def add(self, ref: GuidedReference) -> None:
        s0 = 0.0
        if self.pts:
            q = self.pts[-1]
            s0 = q[5] + math.hypot(ref.x - q[1], ref.y - q[2])
        self.pts.append((ref.t0, ref.x, ref.y, ref.chi, ref.w / max(ref.v, 1.0), s0))
        drop = len(self.pts) - GUIDED_PATH_POINTS
        if drop > 0:
            del self.pts[:drop]
            self.hint = max(0, self.hint - drop)

    def locate(self, t: float, x: float, y: float, chi: float, kappa_lead: float, px: float,
               py: float, lookahead: float) -> tuple[float, float, float, float]:
        """Vehicle at (px, py) on the path up to the reference point (x, y, course chi) at
        time t: (lag along the path to the reference [m], offset [m, > 0 when the path is to
        the vehicle's left], the path's course abeam [rad], its curvature `lookahead` [m]
        further on [1/m]; the reference's `kappa_lead` beyond the reference point)."""
        pts = self.pts
        cut = len(pts)
        while cut > 1 and pts[cut - 1][0] > t + 1e-6:
            cut -= 1
        last = pts[cut - 1]
        s_ref = last[5] + math.hypot(x - last[1], y - last[2])
        end = (t, x, y, chi, kappa_lead, s_ref)
        n_seg = cut  # segments j: pts[j] → pts[j + 1] (the last one ends at the reference)
        lo = max(0, min(self.hint - 2, n_seg - 1))
        hi = min(n_seg, lo + GUIDED_SEARCH)
        best = None
        for j in range(lo, hi):
            a = pts[j]
            b = pts[j + 1] if j + 1 < cut else end
            ux, uy = b[1] - a[1], b[2] - a[2]
            seg = math.hypot(ux, uy)
            if seg < 1e-6:
                continue
            ux, uy = ux / seg, uy / seg
            f = ((px - a[1]) * ux + (py - a[2]) * uy) / seg
            fc = min(max(f, 0.0), 1.0)
            d2 = (a[1] + fc * seg * ux - px) ** 2 + (a[2] + fc * seg * uy - py) ** 2
            if best is None or d2 < best[0]:
                best = (d2, j, f, fc, seg, ux, uy, a, b)
        if best is None:
            return 0.0, 0.0, chi, kappa_lead
        _, j, f, fc, seg, ux, uy, a, b = best
        self.hint = j
        if j == 0 and f < 0.0:
            fc = f  # behind the oldest point kept: extend its first segment backwards
        s_abeam = a[5] + fc * seg
        qx, qy = a[1] + fc * seg * ux - px, a[2] + fc * seg * uy - py
        cross = qx * -uy + qy * ux
        course = a[3] + min(max(fc, 0.0), 1.0) * math.remainder(b[3] - a[3], TWO_PI)
        s_look = s_abeam + lookahead
        kappa = kappa_lead
        for k in range(j, cut):
            q = pts[k + 1] if k + 1 < cut else None
            if q is None:
                break
            if q[5] >= s_look:
                kappa = q[4]
                break
        return s_ref - s_abeam, cross, course, kappa


def guided_reference(g: GuidedTarget, prev: GuidedReference | None, *,
                     limits: Limits) -> GuidedReference:
    """The reference of setpoint g (with velocity) following `prev` (the previous setpoint's
    reference of the same stream, or None). Its time of validity is the setpoint's stamp when
    that is plausible on the vehicle's clock (see GUIDED_STAMP_MAX_AGE_S), else its receipt."""
    t0, stamp = g.t_sim, g.t_stamp
    if (math.isfinite(stamp)
            and t0 - GUIDED_STAMP_MAX_AGE_S <= stamp <= t0 + GUIDED_STAMP_MAX_AHEAD_S):
        t0 = stamp
    chi, v = math.atan2(g.vy, g.vx), math.hypot(g.vx, g.vy)
    w_max = 1.5 * limits.heading_rate_max_rad_s
    dt = t0 - prev.t0 if prev is not None else 0.0
    paired = prev is not None and 1e-3 <= dt <= GUIDED_RATE_GAP_S
    w = w_mid = wdot = vdot = 0.0
    if not math.isnan(g.yaw_rate):
        w = w_mid = g.yaw_rate
        if paired:
            wdot = (w - prev.w) / dt
    elif paired and v > 0.5 and prev.v > 0.5:
        w_mid = math.remainder(chi - prev.chi, TWO_PI) / dt
        wdot = (w_mid - prev.w_mid) / dt
        w = w_mid + 0.5 * wdot * dt
    if paired and not math.isnan(g.x) and prev.has_position:
        vdot = (v - prev.v) / dt
    gmax, amax = 1.5 * limits.gamma_max_rad_s2, 1.5 * limits.accel_max_m_s2
    return GuidedReference(
        t0=t0, x=g.x, y=g.y, chi=chi, v=v, w=max(-w_max, min(w_max, w)),
        w_mid=max(-w_max, min(w_max, w_mid)), wdot=max(-gmax, min(gmax, wdot)),
        vdot=max(-amax, min(amax, vdot)), w_max=w_max)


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


def delay_release_time(item: MissionItem, *, now_s: float, started_s: float,
                       epoch_utc_s: float) -> float:
    """Sim time [s] at which a NAV_DELAY item releases (relative or absolute UTC form)."""
    p1 = item.param1 if math.isfinite(item.param1) else 0.0
    if p1 >= 0:
        return started_s + p1
    hour = item.param2 if math.isfinite(item.param2) else -1.0
    minute = item.param3 if math.isfinite(item.param3) else -1.0
    sec = item.param4 if math.isfinite(item.param4) else 0.0
    now_utc = epoch_utc_s + now_s
    if hour >= 0:
        period, offset = 86400.0, hour * 3600.0 + max(minute, 0.0) * 60.0 + sec
    elif minute >= 0:
        period, offset = 3600.0, minute * 60.0 + sec
    else:
        period, offset = 60.0, sec
    # whole periods minus the epoch first: exact when the epoch is whole seconds
    release = (math.floor(now_utc / period) * period - epoch_utc_s) + offset
    if release < now_s - 1e-6:
        release += period
    return release


# ----------------------------------------------------------------- timed track (AUTO after release)
#: Feed-forward lead [s]: the first-order lag of the heading-rate loop (1/K_RATE = 0.4 s)
#: plus the lag of γ-limited transients on paths planned at the heading-acceleration limit
#: (tuned on paper_strike: 0.4 s leaves metres of cross-track error in full-γ S-turns).
TRACK_LEAD_S = 0.7
#: Track course loop: gain [1/s] and cross-track convergence time T [s] (course demand
#: tangent − atan(e / (T·v))).
K_TRACK_COURSE = 0.9
TRACK_XTRACK_S = 3.0
#: Schedule loop gain [1/s]: ground speed = reference speed + K·(reference − progress) [m].
K_SCHEDULE = 0.5
#: Share of the heading-acceleration and acceleration limits the reference plans with.
PLAN_SHARE = 0.97
#: Longest track segment [m] (legs are split so curvature stays local) and loiter arc step.
TRACK_STEP_M = 1.0
#: How far ahead of the current segment the projection searches [segments].
TRACK_SEARCH = 40
#: Iteration cap of the curvature smoothing.
SMOOTH_ITERATIONS = 20000
#: A loiter circle passing this close [m] to where it is entered from is joined there.
ON_CIRCLE_M = 0.5
#: Speed steps on a curved track ramp so slowly that a·κ stays within this share of γmax,
#: κ the largest curvature within STEP_KAPPA_WINDOW_S [s] of the step.
STEP_GAMMA_SHARE = 0.3
#: Share of γmax the track's course feedback may plan to take out its correction with.
TRACK_FEEDBACK_GAMMA_SHARE = 0.3
STEP_KAPPA_WINDOW_S = 2.0
#: Re-timing for the wind (`retime_track`): period [s], how far ahead of now the schedule is
#: re-timed [s] (the nearer part is kept, so the reference is continuous), speed headroom
#: [m/s] left to the schedule loop, and share of the turn-rate limit a re-timed curve may use.
RETIME_PERIOD_S = 1.0
RETIME_LEAD_S = 1.0
RETIME_HEADROOM_M_S = 0.25
RETIME_RATE_SHARE = 0.95
#: Estimated wind [m/s] below which the schedule is re-timed for calm (the mission's own
#: timing wherever it is flyable).
RETIME_MIN_WIND_M_S = 0.5


@dataclass(frozen=True, eq=False)
class TimedTrack:
    """The mission after a NAV_DELAY release as one path with its schedule (see module
    docstring). Vertices (N+1): x, y [m], arc length s [m], tangent [rad], feed-forward
    curvature kappa [1/m] and scheduled time t [s from release]; segments (N): ground speed
    [m/s] and mission seq. `end_s` maps each mission item on the track to the arc length at
    which it completes. `v_before` [m/s] extrapolates the schedule before the release, `h` [s]
    is the half window of the schedule's box average (so speed steps ramp within the
    acceleration limit), `area` the running integral of s(t) at the vertex times [m·s]."""

    t0: float
    x: list
    y: list
    s: list
    tangent: list
    kappa: list
    t: list
    area: list
    speed: list
    seq: list
    end_s: dict
    v_before: float
    h: float
    at_hold: bool = False
    step_t: tuple = ()
    step_dv: tuple = ()
    step_h: tuple = ()
    plan_speed: tuple = ()
    t_end: float = math.nan

    @property
    def length(self) -> float:
        return self.s[-1]

    def scheduled(self, tau: float) -> float:
        """Planned arc length [m] at tau [s from release] (extrapolated outside the track)."""
        t = self.t
        if tau <= 0.0:
            return self.v_before * tau
        if tau >= t[-1]:
            return self.s[-1] + self.speed[-1] * (tau - t[-1])
        k = bisect.bisect_right(t, tau) - 1
        return self.s[k] + self.speed[k] * (tau - t[k])

    def _integral(self, tau: float) -> float:
        """∫₀^tau scheduled(u) du [m·s]."""
        t = self.t
        if tau <= 0.0:
            return 0.5 * self.v_before * tau * tau
        if tau >= t[-1]:
            d = tau - t[-1]
            return self.area[-1] + self.s[-1] * d + 0.5 * self.speed[-1] * d * d
        k = bisect.bisect_right(t, tau) - 1
        d = tau - t[k]
        return self.area[k] + self.s[k] * d + 0.5 * self.speed[k] * d * d

    def reference(self, tau: float) -> tuple[float, float]:
        """(arc length [m], ground speed [m/s]) of the schedule at tau with every speed step
        ramped over its own window: the box average of that kink over ±step_h (so the ramp
        is time-symmetric and keeps the schedule's timing outside the window)."""
        if not self.step_t:
            h = self.h
            s_ref = (self._integral(tau + h) - self._integral(tau - h)) / (2.0 * h)
            v_ref = (self.scheduled(tau + h) - self.scheduled(tau - h)) / (2.0 * h)
            return s_ref, v_ref
        s_ref = self.scheduled(tau)
        t = self.t
        if tau <= 0.0:
            v_ref = self.v_before
        elif tau >= t[-1]:
            v_ref = self.speed[-1]
        else:
            v_ref = self.speed[bisect.bisect_right(t, tau) - 1]
        lo = bisect.bisect_left(self.step_t, tau - self.h)
        hi = bisect.bisect_right(self.step_t, tau + self.h)
        for j in range(lo, hi):
            tj, dv, h = self.step_t[j], self.step_dv[j], self.step_h[j]
            u = tau - tj
            if -h < u < h:
                s_ref += dv * ((u + h) ** 2 / (4.0 * h) - max(u, 0.0))
                v_ref += dv * ((u + h) / (2.0 * h) - (1.0 if u > 0.0 else 0.0))
        return s_ref, v_ref

    def curvature(self, k: int, along: float) -> float:
        """Feed-forward curvature [1/m] at `along` metres into segment k (beyond: clamped)."""
        s = self.s
        while k + 1 < len(s) - 1 and along > s[k + 1] - s[k]:
            along -= s[k + 1] - s[k]
            k += 1
        seg = s[k + 1] - s[k]
        f = min(max(along / seg, 0.0), 1.0) if seg > 0 else 0.0
        return self.kappa[k] + f * (self.kappa[k + 1] - self.kappa[k])

    def locate(self, k: int, x: float, y: float) -> tuple[int, float, float]:
        """Nearest segment at or after k (within TRACK_SEARCH): (index, along [m], cross-track
        [m, left of the track positive])."""
        best = None
        xs, ys = self.x, self.y
        for j in range(k, min(k + TRACK_SEARCH, len(xs) - 1)):
            ax, ay = xs[j], ys[j]
            dx, dy = xs[j + 1] - ax, ys[j + 1] - ay
            seg = math.hypot(dx, dy)
            ux, uy = dx / seg, dy / seg
            along = (x - ax) * ux + (y - ay) * uy
            cross = ux * (y - ay) - uy * (x - ax)
            clamped = min(max(along, 0.0), seg)
            d2 = (along - clamped) ** 2 + cross * cross
            if best is None or d2 < best[0] - 1e-12:
                best = (d2, j, along, cross)
        _, j, along, cross = best
        return j, along, cross


def build_track(mission: Mission, first: int, *, x: float, y: float, course: float | None,
                t0: float, speed: float, rate: float | None, ground_speed: float,
                limits: Limits, wp_radius: float = 5.0) -> TimedTrack | None:
    """The timed track of mission items from `first` on, flown from (x, y) at release t0 [s],
    or None when no flyable leg follows. It stops before any item it cannot time (another
    NAV_DELAY, DO_JUMP, RTL, unlimited loiter). `speed` [m/s] is the ground speed before the
    first DO_CHANGE_SPEED; `course` [rad], `rate` [rad/s] and `ground_speed` [m/s] the state
    at release (course = rate = None: the path's own tangent and curvature at (x, y), the
    hold preview). A first NAV_WAYPOINT within its acceptance radius (param2, else
    `wp_radius`) of (x, y) is reached at once, and a loiter whose circle passes within
    ON_CIRCLE_M of the point it is entered from is joined where it passes (no radial leg):
    then the track starts at the hold point (`at_hold`)."""
    px, py = [x], [y]
    fixed = [(math.nan, math.nan)]  # per vertex: exact (tangent, curvature), NaN = from waypoints
    pieces = []  # per leg: (speed, seq, nominal length [m]: chord, or exact arc on a circle)
    at_once: list[int] = []
    at_hold = False
    v = speed
    for seq in range(first, len(mission.items)):
        item = mission.items[seq]
        cmd = item.command
        if cmd == DO_CHANGE_SPEED:
            if math.isfinite(item.param2) and item.param2 > 0 and int(item.param1) in (0, 1):
                v = item.param2
            continue
        if cmd not in (NAV_WAYPOINT, NAV_LOITER_TURNS):
            break
        wx, wy, _ = mission.local[seq]
        if math.isnan(wx):
            wx, wy = px[-1], py[-1]
        if cmd == NAV_WAYPOINT:
            accept = item.param2 if math.isfinite(item.param2) and item.param2 > 0 else wp_radius
            if not pieces and math.hypot(wx - x, wy - y) <= accept:
                at_once.append(seq)
                at_hold = True
                continue
            _append_line(px, py, fixed, pieces, wx, wy, v, seq)
            continue
        p3 = item.param3
        r = abs(p3) if math.isfinite(p3) and p3 != 0.0 else None
        if r is None or not math.isfinite(item.param1) or item.param1 < 1:
            break
        lam = -1 if p3 > 0 else 1
        phi = math.atan2(py[-1] - wy, px[-1] - wx)
        if abs(math.hypot(px[-1] - wx, py[-1] - wy) - r) > ON_CIRCLE_M:
            _append_line(px, py, fixed, pieces, wx + r * math.cos(phi), wy + r * math.sin(phi),
                         v, seq)
        elif not pieces:
            at_hold = True
        fixed[-1] = (phi + lam * 0.5 * math.pi, lam / r)
        sweep = math.floor(item.param1) * TWO_PI
        n = max(8, math.ceil(sweep * r / TRACK_STEP_M))
        for i in range(1, n + 1):
            a = phi + lam * sweep * i / n
            px.append(wx + r * math.cos(a))
            py.append(wy + r * math.sin(a))
            fixed.append((a + lam * 0.5 * math.pi, lam / r))
            pieces.append((v, seq, r * sweep / n))
    if not pieces:
        return None
    v0 = max(ground_speed, 0.5)
    pin = None if course is None else (course, (rate or 0.0) / v0)
    x, y, tangent, kappa, seg_piece = _fine_path(np.asarray(px), np.asarray(py), fixed, pin)
    seg_len = np.hypot(np.diff(x), np.diff(y))
    # each leg takes its nominal length ÷ its commanded speed (the mission's own timing);
    # the path between the waypoints is flown at the speed that keeps that
    piece_len = np.bincount(seg_piece, weights=seg_len, minlength=len(pieces))
    piece_v = np.array([p[0] for p in pieces], dtype=float)
    piece_t = np.array([p[2] for p in pieces], dtype=float) / piece_v
    seg_v = (piece_len / piece_t)[seg_piece]
    seg_seq = np.array([p[1] for p in pieces], dtype=int)[seg_piece]
    weight = 0.5 * (np.r_[0.0, seg_len] + np.r_[seg_len, 0.0])
    kappa = smooth_curvature(kappa, weight, seg_len,
                             PLAN_SHARE * limits.gamma_max_rad_s2 / np.maximum(seg_v, v0) ** 2)
    s = np.r_[0.0, np.cumsum(seg_len)]
    sched = _schedule(s, seg_v, kappa, ground_speed, limits)
    end_s = {int(q): 0.0 for q in at_once}
    end_s.update({int(q): float(s[k + 1]) for k, q in enumerate(seg_seq)})
    return TimedTrack(t0=t0, x=x.tolist(), y=y.tolist(), s=s.tolist(), tangent=tangent.tolist(),
                      kappa=kappa.tolist(), seq=seg_seq.tolist(), end_s=end_s,
                      v_before=ground_speed, at_hold=at_hold, plan_speed=tuple(seg_v.tolist()),
                      t_end=sched["t"][-1], **sched)


def _schedule(s: np.ndarray, seg_v: np.ndarray, kappa: np.ndarray, ground_speed: float,
              limits: Limits) -> dict:
    """The schedule of a track flown at segment ground speeds `seg_v` from the release at
    `ground_speed`: vertex times, running integral of s(t), and every speed step with its ramp
    half window (the TimedTrack fields t, area, speed, h, step_t, step_dv, step_h)."""
    seg_len = np.diff(s)
    dt = seg_len / seg_v
    t = np.r_[0.0, np.cumsum(dt)]
    area = np.r_[0.0, np.cumsum(s[:-1] * dt + 0.5 * seg_v * dt ** 2)]
    # speed steps of the schedule (the release included), each ramped at most at the
    # acceleration limit and, where the track is curved, slowly enough that the heading
    # acceleration a·κ of speeding up on the curve leaves STEP_GAMMA_SHARE of γmax
    dv = np.diff(np.r_[ground_speed, seg_v])
    at = np.flatnonzero(np.abs(dv) > 1e-9)
    amax = PLAN_SHARE * limits.accel_max_m_s2
    lo = np.searchsorted(t, t[at] - STEP_KAPPA_WINDOW_S, side="left")
    hi = np.searchsorted(t, t[at] + STEP_KAPPA_WINDOW_S, side="right")
    akap = np.abs(kappa)
    step_h = []
    for i, a, b in zip(at, lo, hi, strict=True):
        kap = float(np.max(akap[a:b])) if b > a else 0.0
        accel = min(amax, STEP_GAMMA_SHARE * limits.gamma_max_rad_s2 / max(kap, 1e-9))
        step_h.append(max(0.05, abs(float(dv[i])) / (2.0 * accel)))
    return {"t": t.tolist(), "area": area.tolist(), "speed": seg_v.tolist(),
            "h": max(step_h, default=0.05), "step_t": tuple(float(t[i]) for i in at),
            "step_dv": tuple(float(dv[i]) for i in at), "step_h": tuple(step_h)}


def retime_track(tr: TimedTrack, tau: float, wind_e: float, wind_n: float, *,
                 v_lo: float, v_hi: float, limits: Limits) -> TimedTrack:
    """The track with its schedule beyond tau + RETIME_LEAD_S [s from release] re-timed for
    the wind (wind_e, wind_n) [m/s] so that it stays flyable and still ends at the planned
    arrival: segment j is flown at u_j = clip(c·v_j, lo_j, hi_j), v_j its planned speed and c
    the one factor that keeps the planned end time; hi_j is the ground speed airspeed v_hi
    gives along the segment (less RETIME_HEADROOM_M_S for the schedule loop where c raises
    the speed above the plan, and no faster than RETIME_RATE_SHARE of the turn-rate limit
    allows on curves), lo_j likewise from v_lo. Calm and feasible: unchanged (c = 1). The
    schedule before the re-timed part is kept, so the reference does not jump."""
    t = np.asarray(tr.t)
    n = len(t) - 1
    k1 = int(np.searchsorted(t, tau + RETIME_LEAD_S, side="left"))
    if k1 >= n or not tr.plan_speed:
        return tr
    v = np.asarray(tr.plan_speed[k1:])
    s = np.asarray(tr.s)
    seg_len = np.diff(s)[k1:]
    tang = np.asarray(tr.tangent)
    mid = 0.5 * (tang[k1:-1] + tang[k1 + 1:])
    kap = np.asarray(tr.kappa)
    kmax = np.maximum(np.abs(kap[k1:-1]), np.abs(kap[k1 + 1:]))
    # ground speed along the tangent at airspeed va: w∥ + sqrt(va² − w⊥²)
    w_par = wind_e * np.cos(mid) + wind_n * np.sin(mid)
    w_perp2 = (wind_e * wind_e + wind_n * wind_n) - w_par * w_par
    cap = w_par + np.sqrt(np.maximum(v_hi * v_hi - w_perp2, 0.0))
    floor = np.maximum(w_par + np.sqrt(np.maximum(v_lo * v_lo - w_perp2, 0.0)), 0.5)
    turn = RETIME_RATE_SHARE * limits.heading_rate_max_rad_s / np.maximum(kmax, 1e-9)
    hi = np.minimum(cap, np.maximum(v, np.minimum(cap - RETIME_HEADROOM_M_S, turn)))
    lo = np.minimum(np.maximum(floor, np.minimum(v, floor + RETIME_HEADROOM_M_S)), hi)
    budget = tr.t_end - t[k1]
    if not budget > 0.0:
        return tr
    a, b = 0.1, 10.0
    for _ in range(60):
        c = 0.5 * (a + b)
        if float(np.sum(seg_len / np.clip(c * v, lo, hi))) > budget:
            a = c
        else:
            b = c
    u = np.clip(0.5 * (a + b) * v, lo, hi)
    seg_v = np.r_[np.asarray(tr.speed[:k1]), u]
    return replace(tr, **_schedule(s, seg_v, kap, tr.v_before, limits))


def _three_point_circle(ax, ay, bx, by, cx, cy) -> float:
    """Signed curvature [1/m, CCW positive] of the circle through a, b, c (0 if collinear)."""
    cross = (bx - ax) * (cy - by) - (by - ay) * (cx - bx)
    d = math.hypot(bx - ax, by - ay) * math.hypot(cx - bx, cy - by) * math.hypot(cx - ax,
                                                                                  cy - ay)
    return 2.0 * cross / d if d > 1e-12 else 0.0


def _vertex_geometry(px: np.ndarray, py: np.ndarray, fixed: list, pin) -> tuple:
    """Tangent [rad, unwrapped along the chords] and curvature [1/m] at every vertex: exact
    where given (loiter circles, `pin` at the first vertex), else those of the circle through
    the vertex and its neighbours (the first and last vertex: through the nearest three),
    which is exact wherever the waypoints sample a circle."""
    dx, dy = np.diff(px), np.diff(py)
    chord = np.hypot(dx, dy)
    direction = np.unwrap(np.arctan2(dy, dx))
    n = len(px)
    tangent, kappa = np.empty(n), np.empty(n)
    for i in range(n):
        ref = direction[min(i, n - 2)] if i == 0 else direction[i - 1]
        given = pin if (i == 0 and pin is not None) else fixed[i]
        if not math.isnan(given[0]):
            tangent[i] = ref + math.remainder(given[0] - ref, TWO_PI)
            kappa[i] = given[1]
            continue
        if n < 3:
            tangent[i], kappa[i] = ref, 0.0
            continue
        j = min(max(i - 1, 0), n - 3)  # circle through vertices j, j+1, j+2
        k = _three_point_circle(px[j], py[j], px[j + 1], py[j + 1], px[j + 2], py[j + 2])
        kappa[i] = k
        if i == 0:
            tangent[i] = direction[0] - math.asin(max(-1.0, min(1.0, 0.5 * k * chord[0])))
        else:
            tangent[i] = direction[i - 1] + math.asin(max(-1.0, min(1.0,
                                                                    0.5 * k * chord[i - 1])))
    return tangent, kappa


def _fine_path(px: np.ndarray, py: np.ndarray, fixed: list, pin):
    """Waypoint polyline → a C¹ path through the waypoints sampled at most TRACK_STEP_M apart:
    cubic Hermite pieces between the vertex tangents of `_vertex_geometry` (tangent length
    as for a circular arc, so arcs are reproduced), with curvature interpolated linearly
    between the vertex curvatures. Returns x, y, tangent, curvature (vertices) and the leg
    index of every fine segment."""
    dx, dy = np.diff(px), np.diff(py)
    chord = np.hypot(dx, dy)
    tangent, kappa = _vertex_geometry(px, py, fixed, pin)
    xs, ys, ts, ks, qs = [px[:1]], [py[:1]], [tangent[:1]], [kappa[:1]], []
    for i in range(len(chord)):
        n = max(1, math.ceil(chord[i] / TRACK_STEP_M))
        u = np.arange(1, n + 1) / n
        delta = max(-3.0, min(3.0, tangent[i + 1] - tangent[i]))
        mag = chord[i] * (2.0 * math.tan(0.25 * delta) / math.sin(0.5 * delta)
                          if abs(delta) > 1e-6 else 1.0)
        h00, h10 = 2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u
        h01, h11 = -2 * u ** 3 + 3 * u ** 2, u ** 3 - u ** 2
        c0, s0 = mag * math.cos(tangent[i]), mag * math.sin(tangent[i])
        c1, s1 = mag * math.cos(tangent[i + 1]), mag * math.sin(tangent[i + 1])
        xs.append(h00 * px[i] + h10 * c0 + h01 * px[i + 1] + h11 * c1)
        ys.append(h00 * py[i] + h10 * s0 + h01 * py[i + 1] + h11 * s1)
        d00, d10 = 6 * u ** 2 - 6 * u, 3 * u ** 2 - 4 * u + 1
        d01, d11 = -6 * u ** 2 + 6 * u, 3 * u ** 2 - 2 * u
        ddx = d00 * px[i] + d10 * c0 + d01 * px[i + 1] + d11 * c1
        ddy = d00 * py[i] + d10 * s0 + d01 * py[i + 1] + d11 * s1
        ts.append(tangent[i] + np.remainder(np.arctan2(ddy, ddx) - tangent[i] + math.pi,
                                            TWO_PI) - math.pi)
        ks.append(kappa[i] + u * (kappa[i + 1] - kappa[i]))
        qs.append(np.full(n, i))
    return (np.concatenate(xs), np.concatenate(ys), np.concatenate(ts), np.concatenate(ks),
            np.concatenate(qs))


def _append_line(px: list, py: list, fixed: list, pieces: list, x: float, y: float, v: float,
                 seq: int) -> None:
    """Append a leg to (x, y) unless it is degenerate (shorter than 1 mm)."""
    length = math.hypot(x - px[-1], y - py[-1])
    if length < 1e-3:
        return
    px.append(x)
    py.append(y)
    fixed.append((math.nan, math.nan))
    pieces.append((v, seq, length))


def smooth_curvature(kappa: np.ndarray, weight: np.ndarray, seg_len: np.ndarray,
                     slope_max: np.ndarray) -> np.ndarray:
    """Vertex curvatures [1/m] whose change per metre stays within `slope_max` [1/m²]:
    violations are spread to the neighbours, conserving each vertex's turn κ·weight (so the
    heading change of every turn is kept); the first vertex is pinned (the state at release).
    Already feasible profiles come back unchanged."""
    k = kappa.astype(float).copy()
    w = weight.astype(float).copy()
    w[0] = np.inf
    w[-1] = max(w[-1], 1e-6)
    lim = slope_max * seg_len
    inv = 1.0 / w
    for _ in range(SMOOTH_ITERATIONS):
        d = np.diff(k)
        excess = np.abs(d) - lim
        if excess.max() <= 1e-3 * lim.max():
            break
        bad = excess > 0
        m = np.where(bad, 0.5 * np.sign(d) * excess / (inv[:-1] + inv[1:]), 0.0)
        k[:-1] += m * inv[:-1]
        k[1:] -= m * inv[1:]
    return k


class _Active:
    """Execution state of the current NAV item."""

    __slots__ = ("seq", "kind", "line", "circle", "radius", "reached_circle", "swept",
                 "last_phi", "t_reached", "release_s", "hold")

    def __init__(self, seq: int, kind: int):
        self.seq = seq
        self.kind = kind
        self.line: Line | None = None
        self.circle: Circle | None = None
        self.radius = 0.0
        self.reached_circle = False
        self.swept = 0.0
        self.last_phi = 0.0
        self.t_reached = 0.0
        self.release_s = math.inf
        self.hold: tuple[float, float, float] | None = None


class Autopilot:
    """Modes, arming, mission executor and guidance of one simulated ArduPlane.

    `step(t, dt, nav, airspeed, rate)` returns (γ [rad/s²], a [m/s²]) for the next dt;
    `alt_cmd` [m above home] is the altitude demand. `events` collects
    ("reached", seq), ("current", seq) and ("text", severity, message) for the link.
    """

    def __init__(self, *, limits: Limits, origin: Origin, sysid: int,
                 home: tuple[float, float], altitude_m: float, cruise_m_s: float,
                 hold: bool, epoch_utc_s: float,
                 wall_clock: Callable[[], float] = time.monotonic):
        self.limits = limits
        self.origin = origin
        self.params = default_params(limits, sysid=sysid, cruise_m_s=cruise_m_s)
        self.home = home
        self.alt_cmd = altitude_m
        self.epoch_utc_s = epoch_utc_s
        self.wall_clock = wall_clock
        self.held = hold
        self.released_at: float | None = None
        self.armed = False
        self.mode = Mode.LOITER
        self.missions: dict[int, Mission] = {}
        self.current = 0
        self.mission_state = MissionState.NO_MISSION
        self.events: list[tuple] = []
        self.estimator_ok = False
        self.speed_is_ground = False
        self.speed_target = cruise_m_s
        #: a DO_CHANGE_SPEED speed is in force (else speed_target follows AIRSPEED_CRUISE)
        self._speed_override = False
        self._active: _Active | None = None
        self._leg_origin: tuple[float, float] | None = None
        self._jumps: dict[int, int] = {}
        self._loiter: Circle | None = None
        #: `_loiter` is the RTL circle (RTL_RADIUS, else WP_LOITER_RAD), not a WP_LOITER_RAD one
        self._loiter_rtl = False
        self._guided: GuidedTarget | None = None
        self._guided_ref: GuidedReference | None = None
        self._guided_refs: list[GuidedReference] = []
        self._guided_path = GuidedPath()
        self._guided_release_s = math.inf
        self._last_nav: NavState | None = None
        self._t = 0.0
        self._rate = 0.0
        self._track: TimedTrack | None = None
        self._track_k = 0
        self._track_s = 0.0
        self._retime_at = math.inf
        #: the geofence (sim.fence): zones, breach state, enabled by FENCE_ENABLE or command
        self.fence = FenceMonitor(origin)
        self.params.on_set = self._param_set

    # ----------------------------------------------------------------- parameters
    def _param_set(self, name: str) -> None:
        """Apply an accepted parameter set at once (called by `Params.set`, the PARAM_SET
        path): AIRSPEED_CRUISE becomes the speed target unless a DO_CHANGE_SPEED is in force;
        WP_LOITER_RAD / RTL_RADIUS re-size the circles built from them, about the same centre
        (ArduPlane reads them live), so the per-step path never rebuilds a circle."""
        if name in ("FENCE_ENABLE", "FENCE_TYPE"):  # a FENCE_TYPE change keeps the enable
            enabled = bool(self.params["FENCE_ENABLE"]) if name == "FENCE_ENABLE" \
                else self.fence.enabled
            self.fence.configure(enabled=enabled, types=int(self.params["FENCE_TYPE"]))
            return
        if name == "AIRSPEED_CRUISE":
            if not self._speed_override:
                self.speed_is_ground = False
                self.speed_target = self.params["AIRSPEED_CRUISE"]
            return
        if name not in ("WP_LOITER_RAD", "RTL_RADIUS"):
            return
        c = self._loiter
        if c is not None and (self._loiter_rtl or name == "WP_LOITER_RAD"):
            self._loiter = self._resized(c, rtl=self._loiter_rtl)
        a = self._active
        if a is None or a.circle is None:
            return
        if a.kind == NAV_RETURN_TO_LAUNCH:
            a.circle = self._resized(a.circle, rtl=True)
        elif name == "WP_LOITER_RAD":
            p3 = self.mission.items[a.seq].param3
            if not (math.isfinite(p3) and p3 != 0.0):  # the item's radius is WP_LOITER_RAD
                a.circle = self._resized(a.circle, rtl=False)

    def _rtl_radius(self) -> tuple[float, int]:
        """Radius [m] and direction (+1 CCW) of the RTL circle (RTL_RADIUS, else
        WP_LOITER_RAD)."""
        r = self.params["RTL_RADIUS"] or self.params["WP_LOITER_RAD"]
        return abs(r), (-1 if r > 0 else 1)

    def _resized(self, c: Circle, *, rtl: bool) -> Circle:
        r, lam = self._rtl_radius() if rtl else self._loiter_radius(0.0)
        return Circle(c.cx, c.cy, r, lam)

    # ----------------------------------------------------------------- missions (storage)
    @property
    def mission(self) -> Mission:
        """The active flight mission (mission_type 0)."""
        return self.missions.get(CMD.MAV_MISSION_TYPE_MISSION, EMPTY_MISSION)

    def stored(self, mission_type: int) -> tuple[MissionItem, ...]:
        """Items stored for a mission type (mission, fence or rally)."""
        m = self.missions.get(mission_type)
        return m.items if m is not None else ()

    def commit_mission(self, mission_type: int, items: tuple[MissionItem, ...]) -> int:
        """Replace a whole mission at once (after a complete, validated upload or a clear);
        returns the MAV_MISSION_RESULT (a fence is validated as a whole, and refused whole)."""
        items = tuple(replace(it, seq=k, mission_type=mission_type)
                      for k, it in enumerate(items))
        if mission_type == CMD.MAV_MISSION_TYPE_FENCE:
            reason = self.fence.commit(items)
            if reason is not None:
                self._text(4, reason)
                return CMD.MAV_MISSION_ERROR
        self.missions[mission_type] = localise(items, self.origin)
        if mission_type != CMD.MAV_MISSION_TYPE_MISSION:
            return CMD.MAV_MISSION_ACCEPTED
        self._active = None
        self._track = None
        self._jumps = {}
        if not self.mission.runnable:
            self.current = 0
            self.mission_state = MissionState.NO_MISSION
            if self.mode == Mode.AUTO:
                self._enter_loiter_here()
                self.mode = Mode.LOITER
                self._text(4, "mission cleared in AUTO: LOITER")
        else:
            if not 1 <= self.current < len(items):
                self.current = 1
            self.mission_state = (MissionState.ACTIVE if self.mode == Mode.AUTO
                                  else MissionState.NOT_STARTED)
        self.events.append(("current", self.current))
        return CMD.MAV_MISSION_ACCEPTED

    # ----------------------------------------------------------------- geofence
    def fence_enable(self, value: float) -> tuple[int, str | None]:
        """MAV_CMD_DO_FENCE_ENABLE: 1 enables the configured fences, 0 disables them (not
        persisted in FENCE_ENABLE, as on ArduPilot)."""
        if value not in (0.0, 1.0):
            return R_DENIED, f"DO_FENCE_ENABLE param1 {value:g} not 0 or 1"
        self.fence.configure(enabled=value == 1.0, types=int(self.params["FENCE_TYPE"]))
        return R_ACCEPTED, None

    def _fence_check(self, t: float, nav: NavState) -> None:
        """AC_Fence::check at 10 Hz on the estimate: a new breach is announced (STATUSTEXT,
        FENCE_STATUS) and, with FENCE_ACTION 1 and armed, answered by RTL."""
        change = self.fence.check(t, nav.x, nav.y)
        if change == 0:
            return
        self.events.append(("fence",))
        if change < 0:
            return
        self._text(5, "Polygon fence breached")
        if self.params["FENCE_ACTION"] == 1.0 and self.armed and self.mode != Mode.RTL:
            self.set_mode(int(Mode.RTL))
            self._text(5, "Fence breach: RTL")

    # ----------------------------------------------------------------- commands
    def arm(self, arm: bool, *, force: bool) -> tuple[int, str | None]:
        """COMPONENT_ARM_DISARM: arming needs a converged estimator unless forced."""
        if not arm:
            self.armed = False
            return R_ACCEPTED, None
        if self.armed:
            return R_ACCEPTED, None
        if not self.estimator_ok and not force:
            return R_FAILED, "PreArm: navigation estimator not converged"
        self.armed = True
        return R_ACCEPTED, None

    def set_mode(self, mode: int) -> tuple[int, str | None]:
        """Change mode; AUTO needs a mission beyond home."""
        try:
            new = Mode(mode)
        except ValueError:
            return R_FAILED, f"mode {mode} unknown (modes: {', '.join(str(int(m)) for m in Mode)})"
        if new == Mode.AUTO and not self.mission.runnable:
            return R_FAILED, "AUTO refused: no mission (upload items after home, seq 0)"
        if new == self.mode:
            return R_ACCEPTED, None
        self.mode = new
        nav = self._last_nav
        if new == Mode.AUTO:
            self._start_auto()
        elif self.mission.runnable:
            self.mission_state = (MissionState.PAUSED if self.mission_state == MissionState.ACTIVE
                                  else self.mission_state)
        if new == Mode.LOITER and nav is not None:
            self._enter_loiter_here()
        elif new == Mode.RTL:
            self._loiter = Circle(self.home[0], self.home[1], *self._rtl_radius())
            self._loiter_rtl = True
        elif new == Mode.GUIDED:
            self._guided = None
            self._enter_loiter_here()
        return R_ACCEPTED, None

    def mission_start(self, first: float, last: float) -> tuple[int, str | None]:
        """MISSION_START: AUTO from item `first` (0 = current); releases a held vehicle."""
        n = len(self.mission.items)
        if not self.mission.runnable:
            return R_FAILED, "MISSION_START refused: no mission"
        for name, val in (("first", first), ("last", last)):
            if not math.isfinite(val) or not 0 <= val < n:
                return R_DENIED, f"MISSION_START {name} item {val} outside [0, {n - 1}]"
        if int(first) >= 1:
            self.current = int(first)
            self._active = None
            self._track = None
        if self.mode != Mode.AUTO:
            self.mode = Mode.AUTO
            self._start_auto()
        elif self.mission_state == MissionState.COMPLETE:
            self._start_auto()
        if not self._delay_pending():
            self._release()  # else the pending NAV_DELAY releases it, as on ArduPilot
        return R_ACCEPTED, None

    def _delay_pending(self) -> bool:
        """True when the next NAV item from the current one is a NAV_DELAY."""
        for item in self.mission.items[max(self.current, 1):]:
            if item.command == NAV_DELAY:
                return True
            if item.command in POSITION_COMMANDS:
                return False
        return False

    def set_current(self, seq: float) -> tuple[int, str | None]:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT."""
        n = len(self.mission.items)
        if not self.mission.runnable:
            return R_DENIED, "no mission to set the current item of"
        if not math.isfinite(seq) or not 0 <= seq < n:
            return R_DENIED, f"mission item {seq} outside [0, {n - 1}]"
        self.current = max(1, int(seq))
        self._active = None
        self._track = None
        self._leg_origin = None
        if self.mission_state == MissionState.COMPLETE:
            self.mission_state = (MissionState.ACTIVE if self.mode == Mode.AUTO
                                  else MissionState.NOT_STARTED)
        self.events.append(("current", self.current))
        return R_ACCEPTED, None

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

    def set_guided_target(self, target: GuidedTarget) -> str | None:
        """New GUIDED setpoint; None, or why it is ignored. The first one releases a held
        vehicle (replay of a setpoint stream starts at its first setpoint)."""
        if self.mode != Mode.GUIDED:
            return f"setpoint ignored in mode {self.mode.name} (needs GUIDED {int(Mode.GUIDED)})"
        if target.has_velocity:
            refs = self._guided_refs
            prev = refs[-1] if self._guided is not None and self._guided_ref is not None \
                and refs else None
            ref = guided_reference(target, prev, limits=self.limits)
            if prev is None or prev.has_position != ref.has_position:
                refs.clear()
                self._guided_path = GuidedPath()
            if prev is None or ref.t0 > prev.t0 + 1e-6:  # a stale or repeated one is dropped
                refs.append(ref)
                if len(refs) > GUIDED_PATH_POINTS:
                    del refs[0]
                if ref.has_position:
                    self._guided_path.add(ref)
            self._guided_ref = refs[-1]
        else:
            self._guided_ref = None
        self._guided = target
        if self.held:
            # a stamped setpoint sent ahead releases the vehicle at its time of validity, in
            # the state it describes (as if arriving on its holding circle)
            ref = self._guided_ref
            self._guided_release_s = min(self._guided_release_s,
                                         ref.t0 if ref is not None else self._t)
            if self._guided_release_s <= self._t:
                self._release()
        return None

    # ----------------------------------------------------------------- state helpers
    def _text(self, severity: int, text: str) -> None:
        self.events.append(("text", severity, text))

    def _release(self) -> None:
        if self.held:
            self.held = False
            self.released_at = self._t

    def _start_auto(self) -> None:
        if self.mission_state == MissionState.COMPLETE or not 1 <= self.current < len(
                self.mission.items):
            self.current = 1
            self._jumps = {}
        self._active = None
        self._track = None
        self._leg_origin = None
        self.mission_state = MissionState.ACTIVE
        self.events.append(("current", self.current))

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

    # ----------------------------------------------------------------- executor
    def next_event_time(self) -> float:
        """Sim time [s] of the next pending release (NAV_DELAY or a stamped first GUIDED
        setpoint), or +inf."""
        a = self._active
        if a is not None and a.kind == NAV_DELAY and self._auto_running():
            return a.release_s
        if self.held and self.mode == _GUIDED:
            return self._guided_release_s
        return math.inf

    def _auto_running(self) -> bool:
        return (self.mode == _AUTO and self.armed and self.mission.runnable
                and self.mission_state == _ACTIVE)

    def _run_mission(self, t: float, nav: NavState) -> None:
        items = self.mission.items
        for _ in range(4 * len(items) + 4):
            if self.mission_state != MissionState.ACTIVE:
                return
            if self._active is None and not self._start_item(t, nav):
                continue
            if not self._item_done(t, nav):
                return
            self._advance(t, nav)

    def _start_item(self, t: float, nav: NavState) -> bool:
        """Begin item `current`; return False when it completed at once (DO items)."""
        items, local = self.mission.items, self.mission.local
        seq = self.current
        item = items[seq]
        cmd = item.command
        if cmd == DO_JUMP:
            self._do_jump(seq, item)
            return False
        if cmd == DO_CHANGE_SPEED:
            kind = int(item.param1) if math.isfinite(item.param1) else 0
            if math.isfinite(item.param2) and kind in (0, 1):
                lo, hi = self.params["AIRSPEED_MIN"], self.params["AIRSPEED_MAX"]
                spd = item.param2 if item.param2 < 0 else (
                    item.param2 if kind == 1 else min(max(item.param2, lo), hi))
                self._apply_speed(kind, spd)
            self._complete(seq)
            return False
        if cmd not in POSITION_COMMANDS and cmd not in (NAV_DELAY, NAV_RETURN_TO_LAUNCH):
            self._text(4, f"mission item {seq}: command {cmd} not flown by the sim, skipped")
            self._complete(seq)
            return False
        if self.held and cmd != NAV_DELAY:
            return True  # wait for MISSION_START; _item_done holds it
        a = _Active(seq, cmd)
        x, y, alt = local[seq]
        if math.isnan(x):
            x, y = nav.x, nav.y
        if math.isfinite(alt) and cmd != NAV_DELAY:
            self.alt_cmd = alt
        origin = self._leg_origin or (nav.x, nav.y)
        if cmd in (NAV_WAYPOINT, NAV_TAKEOFF, CMD.MAV_CMD_NAV_LAND):
            a.line = Line(origin[0], origin[1], x, y)
            p2 = item.param2
            a.radius = p2 if math.isfinite(p2) and p2 > 0 else self.params["WP_RADIUS"]
        elif cmd in (NAV_LOITER_TURNS, NAV_LOITER_TIME, NAV_LOITER_UNLIM):
            r, lam = self._loiter_radius(item.param3)
            a.circle = Circle(x, y, r, lam)
        elif cmd == NAV_RETURN_TO_LAUNCH:
            a.circle = Circle(self.home[0], self.home[1], *self._rtl_radius())
        elif cmd == NAV_DELAY:
            a.release_s = delay_release_time(item, now_s=t, started_s=t,
                                             epoch_utc_s=self.epoch_utc_s)
            self._enter_loiter_here()
            if self.held:
                a.hold = self._hold_preview(seq, nav)
        self._active = a
        self.events.append(("current", seq))
        return True

    def _item_done(self, t: float, nav: NavState) -> bool:
        a = self._active
        if a is None:
            return False  # held before a NAV item
        if a.kind == NAV_DELAY:
            if t >= a.release_s:
                self._release()
                self._start_track(a, nav)
                return True
            return False
        if self.held:
            return False
        if self._track is not None and a.seq in self._track.end_s:
            return self._track_s >= self._track.end_s[a.seq] - 1e-6
        if a.kind in (NAV_WAYPOINT, NAV_TAKEOFF, CMD.MAV_CMD_NAV_LAND):
            ln = a.line
            dx, dy = ln.bx - nav.x, ln.by - nav.y
            if dx * dx + dy * dy <= a.radius * a.radius:
                return True
            lx, ly = ln.bx - ln.ax, ln.by - ln.ay
            return lx * dx + ly * dy < 0.0 and (lx * lx + ly * ly) > 0.01
        if a.kind in (NAV_LOITER_TURNS, NAV_LOITER_TIME):
            return self._loiter_done(t, nav, a)
        return False  # LOITER_UNLIM, RTL

    def _start_track(self, a: _Active, nav: NavState) -> None:
        """Build the timed track of the items after a NAV_DELAY that just released."""
        speed = self.speed_target if self.speed_is_ground else nav.ground_speed
        self._track = build_track(self.mission, a.seq + 1, x=nav.x, y=nav.y,
                                  course=nav.course, t0=a.release_s,
                                  speed=speed, rate=self._rate, ground_speed=nav.ground_speed,
                                  limits=self.limits, wp_radius=self.params["WP_RADIUS"])
        self._track_k = 0
        self._track_s = 0.0
        # first re-timing one period after release: at the release step the navigation
        # estimate is still the held one (the world resets it just after), and what is flown
        # after release must not depend on how long the vehicle was held
        self._retime_at = a.release_s + RETIME_PERIOD_S

    def _hold_preview(self, seq: int, nav: NavState) -> tuple[float, float, float] | None:
        """(heading [rad], heading rate [rad/s], speed [m/s]) a vehicle held at NAV_DELAY
        `seq` is held in: the state of its first timed track at the hold point (tangent,
        the first leg's speed within the airspeed range, speed × curvature), as if it had
        arrived there on its holding circle; None when the track does not start at the hold
        point."""
        speed = self.speed_target if self.speed_is_ground else nav.ground_speed
        tr = build_track(self.mission, seq + 1, x=nav.x, y=nav.y, course=None, t0=0.0,
                         speed=speed, rate=None, ground_speed=nav.ground_speed,
                         limits=self.limits, wp_radius=self.params["WP_RADIUS"])
        if tr is None or not tr.at_hold:
            return None
        lo, hi = self.params["AIRSPEED_MIN"], self.params["AIRSPEED_MAX"]
        v = max(lo, min(hi, tr.speed[0]))
        rmax = self.limits.heading_rate_max_rad_s
        rate = max(-rmax, min(rmax, v * tr.kappa[0]))
        return math.remainder(tr.tangent[0], TWO_PI), rate, v

    @property
    def hold_pose(self) -> tuple[float, float, float] | None:
        """(heading [rad], heading rate [rad/s], speed [m/s]) a held vehicle is held in while a
        NAV_DELAY waits (see `_hold_preview`), or None: frozen as it is, not turning."""
        a = self._active
        if self.held and a is not None and a.kind == NAV_DELAY and self._auto_running():
            return a.hold
        refs = self._guided_refs
        if self.held and self.mode == Mode.GUIDED and self._guided_ref is not None and refs:
            # the setpoint valid at the release, turning at the rate towards the next one
            # (a first setpoint has no rate of its own)
            i = self._guided_index(self._guided_release_s)
            ref = refs[i]
            w = refs[i + 1].w_mid if i + 1 < len(refs) else ref.w
            rmax = self.limits.heading_rate_max_rad_s
            return ref.chi, max(-rmax, min(rmax, w)), ref.v
        return None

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
        if done and math.isfinite(item.param2) and item.param2 >= 1.0:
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

    def _complete(self, seq: int) -> None:
        """Report item `seq` reached and move to the next one (or finish)."""
        self.events.append(("reached", seq))
        if seq + 1 < len(self.mission.items):
            self.current = seq + 1
        else:
            self.mission_state = MissionState.COMPLETE
            self._enter_end_loiter()

    def _advance(self, t: float, nav: NavState) -> None:
        a = self._active
        self._active = None
        if a.circle is not None and a.kind != NAV_RETURN_TO_LAUNCH:
            self._leg_origin = (nav.x, nav.y)
        elif a.line is not None:
            self._leg_origin = (a.line.bx, a.line.by)
        else:
            self._leg_origin = None
        self._complete(a.seq)

    def _do_jump(self, seq: int, item: MissionItem) -> None:
        n = len(self.mission.items)
        target = int(item.param1) if math.isfinite(item.param1) else -1
        repeat = int(item.param2) if math.isfinite(item.param2) else 0
        left = self._jumps.get(seq, repeat)
        if 1 <= target < n and (repeat < 0 or left > 0):
            self._jumps[seq] = left - 1 if repeat >= 0 else -1
            self.events.append(("reached", seq))
            self.current = target
        else:
            self._complete(seq)

    def _enter_end_loiter(self) -> None:
        for x, y, _ in reversed(self.mission.local):
            if not math.isnan(x):
                r, lam = self._loiter_radius(0.0)
                self._loiter = Circle(x, y, r, lam)
                self._loiter_rtl = False
                return
        self._enter_loiter_here()

    # ----------------------------------------------------------------- guidance
    def step(self, t: float, dt: float, nav: NavState, airspeed: float,
             rate: float) -> tuple[float, float]:
        """Run modes, mission and guidance at sim time t; return (γ, a) for the next dt."""
        self._t = t
        self._last_nav = nav
        self._rate = rate
        if self.fence.active and t >= self.fence.next_check_s:
            self._fence_check(t, nav)
        if self._loiter is None:
            self._enter_loiter_here()
        # the mode and mission checks inlined (each step; `_auto_running` spelt out)
        auto = (self.mode == _AUTO and self.armed and self.mission_state == _ACTIVE
                and self.mission.runnable)
        if auto:
            self._run_mission(t, nav)
            auto = self.mission_state == _ACTIVE
        if self.held:
            if self.mode == _GUIDED and self._guided_release_s <= t + 1e-9:
                self._release()
            if self.held:
                return 0.0, 0.0
        track = self._track
        if auto and track is not None and self._track_s < track.length:
            omega, ground = self._track_guidance(nav, airspeed)
            speed = self._airspeed_for(nav, ground)
        else:
            mode = self.mode
            omega = self._rate_demand(nav, mode, auto)
            speed = self._speed_demand(nav, mode)
        rmax = self.limits.heading_rate_max_rad_s
        omega = -rmax if omega < -rmax else (rmax if omega > rmax else omega)
        gamma = K_RATE * (omega - rate)
        return gamma, K_SPEED * (speed - airspeed)

    def _track_guidance(self, nav: NavState, airspeed: float) -> tuple[float, float]:
        """(heading-rate demand [rad/s], ground-speed demand [m/s]) on the timed track."""
        tr = self._track
        k, along, cross = tr.locate(self._track_k, nav.x, nav.y)
        self._track_k = k
        seg = tr.s[k + 1] - tr.s[k]
        f = min(max(along / seg, 0.0), 1.0)
        self._track_s = max(self._track_s, tr.s[k] + f * seg)
        vg = max(nav.ground_speed, 1.0)
        tangent = tr.tangent[k] + f * (tr.tangent[k + 1] - tr.tangent[k])
        kappa = tr.curvature(k, along + vg * TRACK_LEAD_S)
        chi_d = tangent - math.atan(cross / (TRACK_XTRACK_S * vg))
        # course feedback no faster than the heading acceleration left beside the
        # feed-forward can take out again without overshoot (stable when γ saturates)
        e = math.remainder(chi_d - nav.course, TWO_PI)
        g_fb = TRACK_FEEDBACK_GAMMA_SHARE * self.limits.gamma_max_rad_s2
        chi_rate = vg * kappa + math.copysign(
            min(K_TRACK_COURSE * abs(e), math.sqrt(2.0 * g_fb * abs(e))), e)
        # course rate → heading rate for the wind triangle (constant wind and airspeed)
        proj = nav.vx * math.cos(nav.heading) + nav.vy * math.sin(nav.heading)
        omega = chi_rate * vg * vg / (max(airspeed, 1.0) * max(proj, 0.5 * vg))
        if self._t >= self._retime_at:
            lo, hi = self.params["AIRSPEED_MIN"], self.params["AIRSPEED_MAX"]
            windy = math.hypot(nav.wind_e, nav.wind_n) >= RETIME_MIN_WIND_M_S
            tr = self._track = retime_track(tr, self._t - tr.t0, nav.wind_e * windy,
                                            nav.wind_n * windy, v_lo=lo, v_hi=hi,
                                            limits=self.limits)
        while self._retime_at <= self._t:
            self._retime_at += RETIME_PERIOD_S
        s_ref, v_ref = tr.reference(self._t - tr.t0)
        ground = max(0.5, v_ref + K_SCHEDULE * (s_ref - self._track_s))
        return omega, ground

    def _rate_demand(self, nav: NavState, mode: Mode, auto: bool) -> float:
        """Heading-rate demand [rad/s] off the timed track in `mode` (`auto`: AUTO running)."""
        if mode == _MANUAL:
            return 0.0
        if mode == _CIRCLE:
            r, lam = self._loiter_radius(0.0)
            return lam * nav.ground_speed / r
        p = self.params.values
        # L1 look-ahead distance ζ·T·|v_g|/π [m] (ArduPilot's NAVL1_DAMPING, NAVL1_PERIOD)
        l1 = p["NAVL1_DAMPING"] * p["NAVL1_PERIOD"] * nav.ground_speed / math.pi
        if not l1 > 2.0:
            l1 = 2.0
        gmax = self.limits.gamma_max_rad_s2
        circle = self._loiter
        if auto:
            a = self._active
            if a is not None and a.kind != NAV_DELAY:
                if a.circle is None:
                    return course_rate(nav, l1_course(nav, a.line, l1), 0.0, gmax)
                circle = a.circle
        elif mode == _GUIDED:
            g = self._guided
            if g is not None and self.wall_clock() - g.t_wall <= GUIDED_TIMEOUT_S:
                if self._guided_ref is not None:
                    return self._guided_track(nav)[0]
                vx, vy = self._guided_velocity(nav, g)
                r, lam = self._loiter_radius(0.0)
                if math.hypot(g.x - nav.x, g.y - nav.y) > 2.0 * r:
                    return course_rate(nav, math.atan2(vy, vx), 0.0, gmax)
                circle = Circle(g.x, g.y, r, lam)
            elif g is not None:
                self._guided = None
                if g.has_position:
                    r, lam = self._loiter_radius(0.0)
                    self._loiter = Circle(g.x, g.y, r, lam)
                    self._loiter_rtl = False
                else:
                    self._enter_loiter_here()
                circle = self._loiter
        chi_d, ff = circle_course(nav, circle, l1)
        return course_rate(nav, chi_d, ff, gmax)

    def _guided_velocity(self, nav: NavState, g: GuidedTarget) -> tuple[float, float]:
        """Desired ground velocity [m/s] to a position-only setpoint: towards it at the
        speed target."""
        dx, dy = g.x - nav.x, g.y - nav.y
        d = max(math.hypot(dx, dy), 1e-6)
        s = self.speed_target
        return s * dx / d, s * dy / d

    def _guided_track(self, nav: NavState) -> tuple[float, float]:
        """(heading-rate demand [rad/s], ground-speed demand [m/s]) tracking the trajectory a
        setpoint with velocity implies (`GuidedReference`) at the vehicle's time.

        With a position, the vehicle is located on the reference's osculating arc (the
        circle of its course rate ÷ speed through the reference point): the along-arc lag
        goes to the speed (K_GUIDED_ALONG, plus the speed an inner or outer lane needs), the
        offset from the arc to a course offset onto it (converging in GUIDED_XTRACK_S), and
        the course feed-forward is the arc's curvature at the vehicle's ground speed. Course
        rate and speed feed-forward are led by the rate and speed loops' time constants; the
        course rate goes through the wind triangle to a heading rate."""
        t = self._t
        ref = self._guided_at(t)
        x, y, chi = ref.at(t - ref.t0)
        r_s = self._guided_at(t + GUIDED_SPEED_LEAD_S)
        v_lead = r_s.speed(t + GUIDED_SPEED_LEAD_S - r_s.t0)
        vg = max(nav.ground_speed, 1.0)
        r_w = self._guided_at(t + GUIDED_RATE_LEAD_S)
        tau_w = t + GUIDED_RATE_LEAD_S - r_w.t0
        kappa = r_w.rate(tau_w) / max(r_w.speed(tau_w), 1.0)
        tau = t - ref.t0
        if ref.has_position:
            k_now = ref.rate(tau) / max(ref.speed(tau), 1.0)
            along, cross, chi_p = arc_errors(x, y, chi, k_now, nav.x, nav.y)
            if along > 0.0:  # behind the reference: on the path the setpoints traced
                along, cross, chi_p, kappa = self._guided_path.locate(
                    self._t, x, y, chi, kappa, nav.x, nav.y, vg * GUIDED_RATE_LEAD_S)
            else:
                self._guided_path.hint = len(self._guided_path.pts) - 1
            lane = min(max(1.0 + kappa * cross, 0.5), 1.5)  # > 1: outside the turn
            ground = v_lead * lane + K_GUIDED_ALONG * along
            chi_d = chi_p + math.atan(cross / (GUIDED_XTRACK_S * vg))
            ff = vg * kappa / min(max(1.0 + kappa * cross, 0.5), 2.0)
        else:
            ground, chi_d, ff = v_lead, chi, vg * kappa
        e = math.remainder(chi_d - nav.course, TWO_PI)
        gmax = self.limits.gamma_max_rad_s2
        mag = min(K_GUIDED_COURSE * abs(e), math.sqrt(2.0 * BRAKE_FRACTION * gmax * abs(e)))
        chi_rate = ff + math.copysign(mag, e)
        # course rate → heading rate for the wind triangle (constant wind and airspeed)
        air = max(math.hypot(nav.vx - nav.wind_e, nav.vy - nav.wind_n), 1.0)
        proj = nav.vx * math.cos(nav.heading) + nav.vy * math.sin(nav.heading)
        return chi_rate * vg * vg / (air * max(proj, 0.5 * vg)), max(0.5, ground)

    def _guided_at(self, t: float) -> GuidedReference:
        """The setpoint reference in force at sim time t (see `_guided_index`)."""
        return self._guided_refs[self._guided_index(t)]

    def _guided_index(self, t: float) -> int:
        """Index of the setpoint reference in force at sim time t: the latest valid by then
        (setpoints may come ahead of their time of validity), else the earliest."""
        refs = self._guided_refs
        i = len(refs) - 1
        while i > 0 and refs[i].t0 > t:
            i -= 1
        return i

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
