"""Autopilot stage: ArduPlane-like modes, parameters, mission executor and guidance (SI units).

Modes (ArduPlane custom modes): MANUAL 0 (wings level), CIRCLE 1 (steady turn at the loiter
radius), AUTO 10 (mission), RTL 11 (loiter over home), LOITER 12 (loiter where entered),
GUIDED 15 (SET_POSITION_TARGET tracking). Lateral guidance is L1 on legs (Park/Deyst/How,
as ArduPilot's NAVL1_PERIOD/NAVL1_DAMPING) and a vector field with curvature feed-forward on
circles; both give a heading-rate demand, which a rate loop turns into γ = θ̈. The speed loop
holds the demanded ground speed (DO_CHANGE_SPEED type 1, wind from the estimator) or airspeed
(type 0), within the limits. Altitude demands go to the first-order climb model.

Missions follow ArduPilot conventions (item 0 home, execution from seq 1, DO items with the NAV
item before them, the mission kept and flown as ArduPlane stores it); the item semantics —
acceptance, loiter completion, NAV_DELAY forms, the end of a mission — are set out in
`sim.ap_mission` and `sim.ap_loiter`.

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

Timed track (AUTO after a NAV_DELAY release; idealised, see `sim.ap_track`): the items after a
released NAV_DELAY are flown as one path with the mission's own schedule, which no real
autopilot does. Other missions keep the L1/vector-field guidance above.

The autopilot talks to the link through return codes (MAV_RESULT / MAV_MISSION_RESULT values)
and `events` (tuples the link turns into MISSION_ITEM_REACHED, MISSION_CURRENT, STATUSTEXT).

Two models (`model`, `sim.ap_params.AUTOPILOT_MODELS`): "ideal", described above — salvo's
idealised autopilot (NAV_DELAY hold, timed track), which no real autopilot is, the default
for now; and "arduplane", ArduPlane's semantics (`sim.ap_arduplane`): NAV_DELAY done when
armed, no schedule, ArduPlane's DO_CHANGE_SPEED, L1 legs and loiters, GUIDED to a point.

The autopilot is put together from modules by job: parameters and modes `sim.ap_params`,
mission store and executor `sim.ap_mission`, lateral guidance primitives (L1, orbit vector
field, course loop) `sim.ap_nav`, loiter circles and completion `sim.ap_loiter`, GUIDED
`sim.ap_guided`, speed targets and the speed loop `sim.ap_speed`, and the idealised timed track
`sim.ap_track`, the ArduPlane model's airframe and step `sim.ap_arduplane`. `Autopilot` (this
module) holds the state, the commands and the step.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from salvo.airframe import ArduPlaneParams
from salvo.scenario import Limits, Origin
from sim.ap_arduplane import ArduPlaneControl
from sim.ap_guided import (
    GUIDED_PATH_POINTS,
    GUIDED_TIMEOUT_S,
    GuidedControl,
    GuidedPath,
    GuidedReference,
    GuidedTarget,
    guided_reference,
)
from sim.ap_loiter import ArduPlaneLoiter, LoiterControl
from sim.ap_mission import (
    EMPTY_MISSION,
    MAX_MISSION_ITEMS,
    NAV_DELAY,
    NAV_LOITER_TIME,
    NAV_RETURN_TO_LAUNCH,
    POSITION_COMMANDS,
    Mission,
    MissionExecutor,
    MissionStore,
    _Active,
    delay_release_time,
    localise,
    validate_item,
)
from sim.ap_nav import K_RATE, Circle, Line, circle_course, course_rate, l1_course
from sim.ap_params import (
    _ACTIVE,
    _AUTO,
    _CIRCLE,
    _GUIDED,
    _MANUAL,
    AUTOPILOT_MODELS,
    R_ACCEPTED,
    R_DENIED,
    R_FAILED,
    MissionState,
    Mode,
    Params,
    ParamSpec,
    arduplane_params,
    default_params,
)
from sim.ap_speed import K_SPEED, ArduPlaneSpeed, SpeedControl, baro_eas2tas, sitl_eas2tas
from sim.ap_track import TimedTrack, TimedTrackControl, build_track
from sim.estimator import NavState
from sim.fence import FenceMonitor

#: Names other modules and tests import from here (the facade of the autopilot modules).
__all__ = ["AUTOPILOT_MODELS", "Autopilot", "Circle", "EMPTY_MISSION", "GUIDED_TIMEOUT_S",
           "GuidedTarget", "Line", "MAX_MISSION_ITEMS", "Mission", "MissionState", "Mode",
           "ParamSpec", "Params", "R_ACCEPTED", "R_DENIED", "R_FAILED", "TimedTrack",
           "build_track", "delay_release_time", "localise", "validate_item"]


class Autopilot(MissionStore, MissionExecutor, LoiterControl, GuidedControl, SpeedControl,
                TimedTrackControl, ArduPlaneControl, ArduPlaneLoiter, ArduPlaneSpeed):
    """Modes, arming, mission executor and guidance of one simulated ArduPlane.

    `step(t, dt, nav, airspeed, rate)` returns (γ [rad/s²], a [m/s²]) for the next dt;
    `alt_cmd` [m above home] is the altitude demand. `events` collects
    ("reached", seq), ("current", seq) and ("text", severity, message) for the link.
    """

    def __init__(self, *, limits: Limits, origin: Origin, sysid: int,
                 home: tuple[float, float], altitude_m: float, cruise_m_s: float,
                 hold: bool, epoch_utc_s: float,
                 wall_clock: Callable[[], float] = time.monotonic, model: str = "ideal",
                 arduplane: ArduPlaneParams | None = None):
        self.limits = limits
        self.origin = origin
        if model not in AUTOPILOT_MODELS:
            raise ValueError(f"autopilot model {model!r} unknown (models: "
                             f"{', '.join(AUTOPILOT_MODELS)})")
        #: "ideal" (salvo's idealised autopilot: NAV_DELAY hold and timed track) or
        #: "arduplane" (ArduPlane's semantics, `sim.ap_arduplane`)
        self.model = model
        self.arduplane = model == "arduplane"
        #: ArduPlane model: true ÷ reported airspeed as SITL flies it at the vehicle's
        #: altitude, and the factor ArduPlane scales its loiter radii and WP_RADIUS by, its
        #: EAS2TAS² (1 and 1 for the ideal model)
        self.eas2tas = sitl_eas2tas(origin.alt_m + altitude_m) if self.arduplane else 1.0
        self.radius_scale = baro_eas2tas(origin.alt_m + altitude_m, origin.alt_m) ** 2 \
            if self.arduplane else 1.0
        if self.arduplane:
            if arduplane is None:
                raise ValueError("the arduplane model needs the vehicle's ArduPlane parameters")
            self.params = arduplane_params(limits, arduplane, sysid=sysid)
            cruise_m_s = self.params["AIRSPEED_CRUISE"]
        else:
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
        #: ArduPlane model: the circle about the GUIDED position target
        self._guided_circle: Circle | None = None
        #: ArduPlane model: DO_REPOSITION's loiter (radius [m], direction +1 CCW), None:
        #: WP_LOITER_RAD's (ModeGuided's active radius, 0 again on entering GUIDED)
        self._guided_radius: tuple[float, int] | None = None
        #: ArduPlane model: the L1 controller's last ν [rad] (it keeps its turn direction)
        self._l1_nu = 0.0
        #: ArduPlane model: whether the next NAV target is tracked from the previous one
        #: (Plane's auto_state.next_wp_crosstrack), and that previous target (x, y [m])
        self._ap_next_crosstrack = False
        self._ap_last_target: tuple[float, float] | None = None
        #: ArduPlane model: the ground-speed undershoot's airspeed offset [m/s, whole]
        self._gs_offset = 0.0
        #: ArduPlane model: the measured (lagging) equivalent airspeed [m/s], None at first
        self._eas_measured: float | None = None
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
            item = self.mission.items[a.seq]
            p3 = self._item_radius(item)
            if item.command == NAV_LOITER_TIME or not (math.isfinite(p3) and p3 != 0.0):
                # the item's radius is WP_LOITER_RAD
                r = self._loiter_radius(p3)
                a.circle = Circle(a.circle.cx, a.circle.cy, *r)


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
        if self.arduplane:
            self._ap_mode_entered()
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
            self._guided_radius = None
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
            if self.arduplane:
                self._ap_mode_entered()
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

    def set_guided_target(self, target: GuidedTarget) -> str | None:
        """New GUIDED setpoint; None, or why it is ignored. The first one releases a held
        vehicle (replay of a setpoint stream starts at its first setpoint)."""
        if self.mode != Mode.GUIDED:
            return f"setpoint ignored in mode {self.mode.name} (needs GUIDED {int(Mode.GUIDED)})"
        if self.arduplane:
            # ArduPlane GUIDED flies to a position target and loiters there; velocities are
            # not tracked
            if not target.has_position:
                return "setpoint without a position ignored (ArduPlane GUIDED flies to one)"
            self._guided, self._guided_ref = target, None
            if self.held:
                self._guided_release_s = min(self._guided_release_s, self._t)
                self._release()
            return None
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
        if self.arduplane:
            return self._ap_step(dt, nav, airspeed, rate, auto)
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

