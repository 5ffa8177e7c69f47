"""Mission store and executor of the autopilot (SI units, sim clock).

Missions follow ArduPilot conventions: item 0 is home and never flown; execution starts at
seq 1; DO items between two NAV items run when the first NAV item completes (so
DO_CHANGE_SPEED after waypoint k sets the speed of the leg k → k+1). A committed mission is
kept as ArduPlane keeps it (`salvo.ardupilot_mission`) and flown from that, so only what
ArduPlane stores can steer the vehicle (no waypoint yaw, whole-metre radii). NAV_WAYPOINT is
reached inside its acceptance radius (param2, whole metres; 0: WP_RADIUS) or past the line
through it normal to the leg (always pass-through). Loiter items complete as `sim.ap_loiter`
says. NAV_DELAY waits param1 seconds, or with param1 = -1 until UTC hour:min:sec (param2..4) of
the sim clock (-1 would ignore the hour or minute, but ArduPlane stores them as uint8, so a
mission's -1 arrives as 255 and means hour 255, about ten days ahead, as on ArduPlane).
After the last item the vehicle loiters at the last position (the ArduPlane model: RTL, as
ArduPlane). MISSION_ITEM_REACHED is emitted for every item, including DO items and the last.
The ArduPlane model (`sim.ap_arduplane`) differs where ArduPlane does: NAV_DELAY is done
when armed, DO_CHANGE_SPEED as ArduPlane's, a waypoint without its own radius is accepted at
the turn distance, the first NAV target after entering AUTO is flown direct-to, loiters are
counted and left as `sim.ap_loiter.ArduPlaneLoiter`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from salvo.ardupilot_mission import stored_mission
from salvo.geodesy import deg_e7, enu_to_geodetic, geodetic_to_enu
from salvo.missionitem import MissionItem, mavlink
from salvo.scenario import Origin
from sim.ap_nav import Circle, Line
from sim.ap_params import _ACTIVE, _AUTO, _GUIDED, MissionState, Mode
from sim.estimator import NavState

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


class _Active:
    """Execution state of the current NAV item."""

    __slots__ = ("seq", "kind", "line", "circle", "radius", "reached_circle", "swept",
                 "last_phi", "t_reached", "release_s", "hold", "lining_up", "crosstrack")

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
        #: ArduPlane model: a loiter's turns or time are done, it waits to line up
        self.lining_up = False
        #: ArduPlane model: the leg is tracked from its origin (else flown direct-to)
        self.crosstrack = True


class MissionStore:
    """Mission storage (a mixin of `sim.autopilot.Autopilot`)."""

    # ----------------------------------------------------------------- missions (storage)
    @property
    def mission(self) -> Mission:
        """The active flight mission (mission_type 0)."""
        return self.missions.get(CMD.MAV_MISSION_TYPE_MISSION, EMPTY_MISSION)

    def _home_geo(self) -> tuple[int, int, float]:
        """Home as (lat degE7, lon degE7, altitude AMSL [m]): home is on the origin's level."""
        lat, lon, _ = enu_to_geodetic(self.origin, self.home[0], self.home[1], 0.0)
        return deg_e7(lat), deg_e7(lon), self.origin.alt_m

    def stored(self, mission_type: int) -> tuple[MissionItem, ...]:
        """Items stored for a mission type (mission, fence or rally)."""
        m = self.missions.get(mission_type)
        return m.items if m is not None else ()

    def commit_mission(self, mission_type: int, items: tuple[MissionItem, ...]) -> int:
        """Replace a whole mission at once (after a complete, validated upload or a clear);
        returns the MAV_MISSION_RESULT (a fence is validated as a whole, and refused whole).

        A flight mission is kept as ArduPlane keeps it (`salvo.ardupilot_mission`: its frames,
        whole-metre radii, no waypoint yaw or hold time, seq 0 replaced by this vehicle's
        home), and flown from what was kept; rally items are kept as sent."""
        items = tuple(replace(it, seq=k, mission_type=mission_type)
                      for k, it in enumerate(items))
        if mission_type == CMD.MAV_MISSION_TYPE_MISSION:
            items = stored_mission(items, home=self._home_geo())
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


class MissionExecutor:
    """Mission execution in AUTO (a mixin of `sim.autopilot.Autopilot`)."""

    def _delay_pending(self) -> bool:
        """True when the next NAV item from the current one is a NAV_DELAY (never in the
        ArduPlane model: its NAV_DELAY does not hold an armed vehicle)."""
        if self.arduplane:
            return False
        for item in self.mission.items[max(self.current, 1):]:
            if item.command == NAV_DELAY:
                return True
            if item.command in POSITION_COMMANDS:
                return False
        return False

    def _start_auto(self) -> None:
        if self.mission_state == MissionState.COMPLETE or not 1 <= self.current < len(
                self.mission.items):
            self.current = 1
            self._jumps = {}
        self._active = None
        self._track = None
        self._leg_origin = None
        self._ap_next_crosstrack = False  # ArduPlane: no cross-track to the first target
        self.mission_state = MissionState.ACTIVE
        self.events.append(("current", self.current))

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
        if cmd == DO_CHANGE_SPEED and self.arduplane:
            self._ap_change_speed(item.param1, item.param2)
            self._complete(seq)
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
        if self.arduplane and cmd in POSITION_COMMANDS:
            # Plane::set_next_WP: the first NAV target after entering AUTO is flown direct
            # from where the vehicle is (no cross-track), later ones along the line from the
            # previous target (a waypoint or a loiter's centre)
            last = self._ap_last_target
            a.crosstrack = self._ap_next_crosstrack and last is not None
            origin = last if a.crosstrack else (nav.x, nav.y)
            self._ap_next_crosstrack = True
            self._ap_last_target = (x, y)
        if cmd in (NAV_WAYPOINT, NAV_TAKEOFF, CMD.MAV_CMD_NAV_LAND):
            a.line = Line(origin[0], origin[1], x, y)
            p2 = item.param2
            a.radius = p2 if math.isfinite(p2) and p2 > 0 else self.params["WP_RADIUS"]
            if self.arduplane and not (math.isfinite(p2) and p2 > 0):
                a.radius = self._ap_turn_distance(seq, a.line, nav)
        elif cmd in (NAV_LOITER_TURNS, NAV_LOITER_TIME, NAV_LOITER_UNLIM):
            r, lam = self._loiter_radius(self._item_radius(item))
            a.circle = Circle(x, y, r, lam)
        elif cmd == NAV_RETURN_TO_LAUNCH:
            a.circle = Circle(self.home[0], self.home[1], *self._rtl_radius())
        elif cmd == NAV_DELAY:
            a.release_s = delay_release_time(item, now_s=t, started_s=t,
                                             epoch_utc_s=self.epoch_utc_s)
            self._enter_loiter_here()
            if self.held and not self.arduplane:
                a.hold = self._hold_preview(seq, nav)
        self._active = a
        self.events.append(("current", seq))
        return True

    def _item_done(self, t: float, nav: NavState) -> bool:
        a = self._active
        if a is None:
            return False  # held before a NAV item
        if a.kind == NAV_DELAY and self.arduplane:
            # ModeAuto::verify_nav_delay: done whenever armed; the timer only when disarmed
            if self.armed or t >= a.release_s:
                self._release()
                return True
            return False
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
            return self._ap_loiter_done(t, nav, a) if self.arduplane \
                else self._loiter_done(t, nav, a)
        return False  # LOITER_UNLIM, RTL

    def _complete(self, seq: int) -> None:
        """Report item `seq` reached and move to the next one (or finish)."""
        self.events.append(("reached", seq))
        if seq + 1 < len(self.mission.items):
            self.current = seq + 1
        else:
            self.mission_state = MissionState.COMPLETE
            self._enter_end_loiter()
            if self.arduplane:  # Plane::exit_mission_callback
                self._text(6, "Mission complete, changing mode to RTL")
                self.set_mode(int(Mode.RTL))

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

