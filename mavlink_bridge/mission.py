"""Mission stage: a plan aircraft → a timed waypoint `Mission` (MISSION_ITEM_INT items), and the
timing report that mission implies against the plan.

Item layout per dialect (frame MAV_FRAME_GLOBAL_RELATIVE_ALT_INT for positions, MAV_FRAME_MISSION
for commands without a position):

* ``ardupilot`` (ArduPlane): seq 0 home (MAV_FRAME_GLOBAL, the scenario origin, AMSL);
  NAV_DELAY with param1 = -1 and the release as UTC hour/min/sec (params 2-4, the vehicle's
  clock); NAV_WAYPOINT at the start pose (the hold point, reached at once from the start
  pose); DO_CHANGE_SPEED + NAV_LOITER_TURNS about the orbit centre moved so that the circle
  of the whole-metre radius still passes through the start pose, tangent to the start heading
  (`loiter_centre`) (whole turns <= 255 per item, radius as ArduPilot stores it: whole metres
  up to 255 m, tens of metres above; param3 > 0 clockwise, param2 = 1 exit on heading to the
  next waypoint — ArduPlane does not keep it and always does —, param4 = 1 track from the
  exit);
  then the transit as DO_CHANGE_SPEED + NAV_WAYPOINT items sampled from the trajectory.
* ``px4`` (PX4 fixed-wing has neither LOITER_TURNS nor an absolute NAV_DELAY, and no home
  item): NAV_WAYPOINT at the start pose, then orbit and transit both as sampled waypoints.
  The release is the ground station's synchronized mission start at the release epoch
  (`fleet.start_all(..., at_utc=release)`).
* ``generic``: like px4 but with the absolute NAV_DELAY release first.

Bringing the aircraft onto its start pose at the release instant: in the simulator the vehicle
is held at its start pose (`salvo sim --hold`, which runs NAV_DELAY while held) and released at
the absolute UTC second by NAV_DELAY; the next item, the hold point, is where it already is, so
the residual is the vehicles' clock error only (the release is in the vehicle's clock: pass
`release_utc` in that clock, e.g. shifted by `Telemetry.clock_offset_s`). A real fixed-wing
cannot stop: it loiters where NAV_DELAY found it and then flies to the hold point, which leaves
an arrival error of up to the holding circle's period plus that leg (2π r / v ≈ 8 s for
r = 11.6 m at 9.1 m/s); the mission form cannot remove it — use the setpoint stream (whose
player corrects along-track lag) when that matters.

Waypoint spacing (`DENSE` options: the waypoints sample the planned path closely enough for
an autopilot to follow the path itself, curvature from the waypoint sequence — what the
closed-loop check flies): from each waypoint the next is the farthest trajectory sample such
that the
chord stays within `sagitta_m` of every sample in between (on an arc of radius R this gives
spacing 2·sqrt(2·R·sagitta)), turns at most `max_turn_deg`, is at most `max_spacing_m` long
and spans a planned-speed change of at most `speed_step_m_s`. Each NAV_WAYPOINT sets its
acceptance radius (param2: `acceptance_radius_m`, default 1 m, or a quarter of a shorter leg)
so the autopilot's default WP_RADIUS never applies, and param4 = planned NED yaw [deg] (the
last one: the arrival heading).

Timing: legs are grouped into runs of near-constant planned speed; each run gets one
DO_CHANGE_SPEED (param1 = 1 ground speed, param2 m/s) = Σ chord / Σ planned leg time, so
flying the chords at the commanded speeds takes exactly the planned time. The residuals left by
whole-metre loiter radii (absorbed in the orbit speed) and by the whole-second NAV_DELAY release
(absorbed by scaling the waypoint speeds) are absorbed by speed, not left as arrival error.
Nothing is ever timed from MISSION_ITEM_REACHED. Seq 0 has current = 1 (as MAVSDK requires).
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

import numpy as np

from mavlink_bridge.wire import MissionItem, mavlink
from salvo.ardupilot_mission import loiter_turns_radius_m
from salvo.errors import SalvoError
from salvo.geodesy import deg_e7, enu_to_geodetic, geodetic_to_enu, heading_to_yaw_rad
from salvo.planfile import Plan, PlanAircraft

DIALECTS = ("ardupilot", "px4", "generic")
#: ArduPilot stores at most this many whole loiter turns per item.
MAX_TURNS_PER_ITEM = 255
#: Commanded speeds may fall below v_min by this fraction (chords are shorter than arcs).
CHORD_SPEED_ALLOWANCE = 0.05
#: Commanded speeds may exceed v_max by this fraction (collocation rounding of the plan and
#: degE7 rounding of the waypoints over a run of at least MIN_RUN_S).
SPEED_TOLERANCE = 2e-3
#: Shortest run of one DO_CHANGE_SPEED [s] (unless the transit is shorter).
MIN_RUN_S = 1.0
#: Waypoint options that sample the planned path densely (sagitta 2 cm, legs at most 4 m and
#: 10°): the path between the waypoints is then the plan's own to within centimetres.
DENSE = {"sagitta_m": 0.02, "max_spacing_m": 4.0, "max_turn_deg": 10.0}
def ground_timed_waypoints(plan: Plan) -> dict:
    """Transit waypoint options for the ground-timed release (`build_transit_mission`), in
    proportion to the plan's tightest turn radius R: sagitta R/50, legs at most 0.6 R and 45°
    (for R = 105 m: 2.1 m, 63 m), few enough for ArduPlane's mission storage; param2 = 0 so
    ArduPlane's own turn distance anticipates each turn (L1 lags the plan's turns otherwise);
    a waypoint 2 R beyond the arrival point."""
    r = plan.limits.min_turn_radius_m
    return {"sagitta_m": r / 50.0, "max_spacing_m": 0.6 * r, "max_turn_deg": 45.0,
            "acceptance_radius_m": 0.0, "extend_m": 2.0 * r}


_FRAME_POS = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
_FRAME_CMD = mavlink.MAV_FRAME_MISSION


class MissionError(SalvoError):
    """A plan cannot be turned into a mission; the message names the aircraft."""


@dataclass(frozen=True)
class Mission:
    """One aircraft's timed waypoint mission and the release epoch it was built for."""

    aircraft_id: str
    dialect: str
    release_utc: dt.datetime
    items: tuple[MissionItem, ...]

    @property
    def has_home(self) -> bool:
        """True when seq 0 is the ArduPilot home item (the vehicle may replace it)."""
        return self.dialect == "ardupilot"


@dataclass(frozen=True)
class TimingReport:
    """Timing the mission implies (leg lengths ÷ commanded speeds, summed) against the plan.

    Times are seconds after the planned release epoch; `error_s` = implied − planned arrival.
    """

    aircraft_id: str
    planned_arrival_s: float
    implied_arrival_s: float
    release_offset_s: float
    arrival_offset_m: float
    n_waypoints: int

    @property
    def error_s(self) -> float:
        return self.implied_arrival_s - self.planned_arrival_s


def build_missions(plan: Plan, *, release_utc: dt.datetime, dialect: str = "ardupilot",
                   **options) -> dict[str, Mission]:
    """Missions for every aircraft of `plan` (plan order); options as `build_mission`."""
    return {a.id: build_mission(plan, a.id, release_utc=release_utc, dialect=dialect, **options)
            for a in plan.aircraft}


def build_mission(plan: Plan, aircraft_id: str, *, release_utc: dt.datetime,
                  dialect: str = "ardupilot", sagitta_m: float = 0.5,
                  max_spacing_m: float = 60.0, max_turn_deg: float = 45.0,
                  speed_step_m_s: float = 0.1, acceptance_radius_m: float = 1.0) -> Mission:
    """Timed waypoint mission for one aircraft released at `release_utc` (timezone-aware)."""
    if dialect not in DIALECTS:
        raise MissionError(f"unknown dialect {dialect!r} (choose from {', '.join(DIALECTS)})")
    if release_utc.tzinfo is None:
        raise MissionError("release epoch must be a timezone-aware UTC datetime")
    release_utc = release_utc.astimezone(dt.UTC)
    a = plan.by_id(aircraft_id)
    b = _Builder(plan, a, dialect, acceptance_radius_m)
    tr = a.trajectory
    t, x, y, heading, speed = tr.t_s, tr.x_m, tr.y_m, tr.heading_rad, tr.speed_m_s
    orbit_items = dialect == "ardupilot" and a.orbit.count > 0
    if orbit_items:  # the loiter exits at the start pose, where the transit begins
        k = int(np.searchsorted(t, a.orbit.time_s + 1e-9))
        t, x, y = np.r_[a.orbit.time_s, t[k:]], np.r_[a.start_m[0], x[k:]], \
            np.r_[a.start_m[1], y[k:]]
        heading, speed = np.r_[heading[k - 1], heading[k:]], np.r_[speed[k], speed[k:]]
    idx = waypoint_indices(x, y, heading, speed, sagitta_m=sagitta_m,
                           max_spacing_m=max_spacing_m, max_turn_rad=math.radians(max_turn_deg),
                           speed_step_m_s=speed_step_m_s, min_leg_m=4 * acceptance_radius_m)
    east, north = b.quantized(x[idx], y[idx])
    chords = np.hypot(np.diff(east), np.diff(north))
    runs = _speed_runs(speed, t, idx, speed_step_m_s)
    run_speed = [float(np.sum(chords[s:e]) / (t[idx[e]] - t[idx[s]])) for s, e in runs]

    orbit_time, orbit_speed, radius = 0.0, 0.0, 0.0
    if orbit_items:
        orbit_time = a.orbit.time_s
        radius, orbit_speed = _whole_metre_orbit(plan, a)
    planned_arrival = release_utc + dt.timedelta(seconds=a.arrival_time_s)
    wp_time = float(t[-1] - t[0])
    release_at, scale = _release(plan, a, dialect, release_utc, planned_arrival, orbit_time,
                                 wp_time, run_speed, [orbit_speed] if orbit_items else [])

    if dialect != "px4":
        b.nav_delay(release_at)
    b.hold_point(east[0], north[0])
    if orbit_items:
        b.change_speed(orbit_speed)
        b.loiter_turns(a, radius)
    yaw_deg = np.degrees(heading_to_yaw_rad(heading[idx]))
    yaw_deg[-1] = math.degrees(float(heading_to_yaw_rad(a.arrival_heading_rad)))
    for (s, e), speed in zip(runs, run_speed, strict=True):
        b.change_speed(speed * scale)
        for k in range(s + 1, e + 1):
            b.waypoint(east[k], north[k], float(yaw_deg[k]),
                       min(acceptance_radius_m, chords[k - 1] / 4))
    return Mission(aircraft_id=a.id, dialect=dialect, release_utc=release_utc,
                   items=tuple(b.items))


def build_transit_mission(plan: Plan, aircraft_id: str, *, sagitta_m: float = 0.5,
                          max_spacing_m: float = 60.0, max_turn_deg: float = 45.0,
                          speed_step_m_s: float = 0.1, acceptance_radius_m: float = 1.0,
                          extend_m: float = 0.0) -> Mission:
    """ArduPlane mission of the transit only (home, then the NAV_WAYPOINTs sampled from the
    trajectory after the orbit, the start pose itself left out): for a release by the ground
    (`mavlink_bridge.holding`): the vehicle holds elsewhere, is switched to AUTO as it passes
    its start pose, and is kept on time by airspeed commands, so the mission carries neither
    NAV_DELAY nor orbit nor DO_CHANGE_SPEED (a ground-speed item would only set
    MIN_GROUNDSPEED on ArduPlane). `extend_m` > 0 adds a waypoint that far beyond the arrival
    point along the arrival heading, so the arrival point is not the mission's last item
    (ArduPlane accepts a last waypoint early and then ends the mission: RTL). `release_utc`
    of the record is the Unix epoch (unused)."""
    a = plan.by_id(aircraft_id)
    b = _Builder(plan, a, "ardupilot", acceptance_radius_m)
    tr = a.trajectory
    k = int(np.searchsorted(tr.t_s, (a.orbit.time_s if a.orbit.count > 0 else 0.0) - 1e-9))
    x, y, heading, speed = tr.x_m[k:], tr.y_m[k:], tr.heading_rad[k:], tr.speed_m_s[k:]
    idx = waypoint_indices(x, y, heading, speed, sagitta_m=sagitta_m,
                           max_spacing_m=max_spacing_m, max_turn_rad=math.radians(max_turn_deg),
                           speed_step_m_s=speed_step_m_s, min_leg_m=4 * acceptance_radius_m)
    east, north = b.quantized(x[idx], y[idx])
    chords = np.hypot(np.diff(east), np.diff(north))
    yaw_deg = np.degrees(heading_to_yaw_rad(heading[idx]))
    yaw_deg[-1] = math.degrees(float(heading_to_yaw_rad(a.arrival_heading_rad)))
    for j in range(1, len(idx)):
        b.waypoint(east[j], north[j], float(yaw_deg[j]),
                   min(acceptance_radius_m, chords[j - 1] / 4))
    if extend_m > 0:
        h = a.arrival_heading_rad
        b.waypoint(float(x[-1] + extend_m * math.cos(h)), float(y[-1] + extend_m * math.sin(h)),
                   float(yaw_deg[-1]), acceptance_radius_m)
    return Mission(aircraft_id=a.id, dialect="ardupilot",
                   release_utc=dt.datetime.fromtimestamp(0, dt.UTC), items=tuple(b.items))


def waypoint_indices(x, y, heading, speed, *, sagitta_m: float, max_spacing_m: float,
                     max_turn_rad: float, speed_step_m_s: float, min_leg_m: float) -> np.ndarray:
    """Indices of trajectory samples kept as waypoints (first and last always kept); a last
    leg shorter than `min_leg_m` is avoided by splitting the last two legs evenly."""
    n = len(x)
    limits = {"sagitta_m": sagitta_m, "max_spacing_m": max_spacing_m,
              "max_turn_rad": max_turn_rad, "speed_step_m_s": speed_step_m_s}
    keep = [0]
    i = 0
    while i < n - 1:
        j = i + 1
        while j + 1 < n and _chord_fits(x, y, heading, speed, i, j + 1, **limits):
            j += 1
        keep.append(j)
        i = j
    if len(keep) > 2 and math.dist((x[keep[-2]], y[keep[-2]]), (x[-1], y[-1])) < min_leg_m:
        mid = (keep[-3] + keep[-1]) // 2  # split the last two legs evenly instead
        if mid > keep[-3] and _chord_fits(x, y, heading, speed, mid, n - 1, **limits):
            keep[-2] = mid
    return np.asarray(keep)


def _chord_fits(x, y, heading, speed, i, k, *, sagitta_m, max_spacing_m, max_turn_rad,
                speed_step_m_s) -> bool:
    dx, dy = x[k] - x[i], y[k] - y[i]
    length = math.hypot(dx, dy)
    if length > max_spacing_m or abs(heading[k] - heading[i]) > max_turn_rad:
        return False
    if np.ptp(speed[i + 1:k + 1]) > speed_step_m_s:
        return False
    if length == 0:
        return False
    off = np.abs((x[i:k + 1] - x[i]) * dy - (y[i:k + 1] - y[i]) * dx) / length
    return bool(np.max(off) <= sagitta_m)


def _speed_runs(speed, t, idx, step) -> list[tuple[int, int]]:
    """Runs (first, last) of waypoint indices whose legs span at most `step` m/s of speed,
    each at least MIN_RUN_S long (so degE7 rounding cannot move its speed noticeably)."""
    runs, s = [], 0
    lo = hi = speed[idx[0] + 1]
    for m in range(len(idx) - 1):
        leg = speed[idx[m] + 1:idx[m + 1] + 1]
        lo2, hi2 = min(lo, leg.min()), max(hi, leg.max())
        if hi2 - lo2 > step and m > s and t[idx[m]] - t[idx[s]] >= MIN_RUN_S:
            runs.append((s, m))
            s, lo2, hi2 = m, leg.min(), leg.max()
        lo, hi = lo2, hi2
    runs.append((s, len(idx) - 1))
    return runs


def _whole_metre_orbit(plan: Plan, a: PlanAircraft) -> tuple[float, float]:
    """Loiter radius ArduPilot keeps exactly (whole metres up to 255 m, tens of metres above:
    `salvo.ardupilot_mission.loiter_turns_radius_m`), nearest first, and the orbit speed that
    keeps the planned orbit time with it [m, m/s]."""
    r = a.orbit.radius_m
    near = {math.floor(r), math.ceil(r), 10 * math.floor(r / 10), 10 * math.ceil(r / 10)}
    kept = sorted((c for c in near if loiter_turns_radius_m(c) == c), key=lambda c: abs(c - r))
    for radius in kept:
        speed = a.orbit.count * 2 * math.pi * radius / a.orbit.time_s
        v_hi = plan.limits.v_max_m_s * (1 + SPEED_TOLERANCE)
        if radius >= 1 and plan.limits.v_min_m_s <= speed <= v_hi:
            return float(radius), speed
    raise MissionError(f"{a.id}: no whole-metre loiter radius near {r:.2f} m flies "
                       f"{a.orbit.count} turns in {a.orbit.time_s:.3f} s within the speed limits")


def _release(plan, a, dialect, release_utc, planned_arrival, orbit_time, wp_time, wp_speeds,
             fixed_speeds):
    """Whole-second release instant and the scale of `wp_speeds` that absorbs its offset."""
    if dialect == "px4":
        return release_utc, 1.0
    base = release_utc.replace(microsecond=0)
    candidates = sorted({base, base + dt.timedelta(seconds=1)},
                        key=lambda r: abs((r - release_utc).total_seconds()))
    v_lo = plan.limits.v_min_m_s * (1 - CHORD_SPEED_ALLOWANCE)
    for release_at in candidates:
        scale = wp_time / ((planned_arrival - release_at).total_seconds() - orbit_time)
        speeds = [v * scale for v in wp_speeds] + fixed_speeds
        if min(speeds) >= v_lo and max(speeds) <= plan.limits.v_max_m_s * (1 + SPEED_TOLERANCE):
            return release_at, scale
    raise MissionError(f"{a.id}: no whole-second release near {release_utc.isoformat()} keeps "
                       f"commanded speeds within [{v_lo:.3f}, {plan.limits.v_max_m_s:.3f}] m/s")


class _Builder:
    """Appends items with consecutive seq numbers."""

    def __init__(self, plan: Plan, a: PlanAircraft, dialect: str, acceptance_radius_m: float):
        self.origin = plan.origin
        self.a = a
        self.acceptance = acceptance_radius_m
        self.items: list[MissionItem] = []
        if dialect == "ardupilot":
            o = plan.origin
            self._add(mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT,
                      x=deg_e7(o.lat_deg), y=deg_e7(o.lon_deg), z=o.alt_m)

    def quantized(self, east, north):
        """Local points → degE7 → back to local metres, as the vehicle will see them."""
        lat, lon, _ = enu_to_geodetic(self.origin, np.asarray(east), np.asarray(north))
        lat_e7 = np.round(np.asarray(lat) * 1e7)
        lon_e7 = np.round(np.asarray(lon) * 1e7)
        e, n, _ = geodetic_to_enu(self.origin, lat_e7 / 1e7, lon_e7 / 1e7)
        return np.asarray(e), np.asarray(n)

    def _add(self, frame, command, **fields):
        seq = len(self.items)
        self.items.append(MissionItem(seq=seq, frame=frame, command=command,
                                      current=int(seq == 0), **fields))

    def _position(self, east, north):
        lat, lon, _ = enu_to_geodetic(self.origin, east, north)
        return {"x": deg_e7(lat), "y": deg_e7(lon), "z": self.a.altitude_m}

    def hold_point(self, east, north):
        yaw = math.degrees(float(heading_to_yaw_rad(self.a.start_heading_rad)))
        self._add(_FRAME_POS, mavlink.MAV_CMD_NAV_WAYPOINT, param2=self.acceptance,
                  param4=yaw, **self._position(east, north))

    def nav_delay(self, release_at: dt.datetime):
        self._add(_FRAME_CMD, mavlink.MAV_CMD_NAV_DELAY, param1=-1, param2=release_at.hour,
                  param3=release_at.minute, param4=release_at.second)

    def change_speed(self, speed_m_s: float):
        self._add(_FRAME_CMD, mavlink.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=speed_m_s,
                  param3=-1)

    def loiter_turns(self, a: PlanAircraft, radius_m: float):
        signed = radius_m if a.orbit.direction == "cw" else -radius_m
        centre = loiter_centre(a, radius_m)
        left = a.orbit.count
        while left:
            turns = min(left, MAX_TURNS_PER_ITEM)
            self._add(_FRAME_POS, mavlink.MAV_CMD_NAV_LOITER_TURNS, param1=turns, param2=1,
                      param3=signed, param4=1, **self._position(*centre))
            left -= turns

    def waypoint(self, east, north, yaw_deg: float, acceptance_m: float):
        self._add(_FRAME_POS, mavlink.MAV_CMD_NAV_WAYPOINT, param2=acceptance_m,
                  param4=yaw_deg, **self._position(east, north))


def loiter_centre(a: PlanAircraft, radius_m: float) -> tuple[float, float]:
    """Centre [m] of the whole-metre loiter circle: the planned centre moved along the line
    from the start so that the circle still passes through the start pose (the hold point),
    tangent to the start heading as the planned orbit is."""
    sx, sy = a.start_m
    cx, cy = a.orbit.center_m
    d = math.hypot(cx - sx, cy - sy)
    if d < 1e-9:
        return cx, cy
    f = radius_m / d
    return sx + f * (cx - sx), sy + f * (cy - sy)


def mission_timing(mission: Mission, plan: Plan) -> TimingReport:
    """Walk the items as the autopilot flies them — NAV_DELAY releases (or, without one, the
    hold point is left at the release epoch), DO_CHANGE_SPEED sets the ground speed, each
    NAV_WAYPOINT leg takes length ÷ speed, LOITER_TURNS takes turns · 2π|r| ÷ speed and exits
    where it was entered — and compare the implied arrival with the plan's."""
    a = plan.by_id(mission.aircraft_id)
    items = mission.items[1:] if mission.has_home else mission.items
    epoch = mission.release_utc
    clock = speed = None
    release_offset = 0.0
    pos = None
    n_wp = 0
    has_delay = any(i.command == mavlink.MAV_CMD_NAV_DELAY for i in items)
    for item in items:
        if item.command == mavlink.MAV_CMD_NAV_DELAY:
            release_offset = _time_of_day_offset(epoch, item)
            clock = release_offset
        elif item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            speed = item.param2
        elif item.command == mavlink.MAV_CMD_NAV_LOITER_TURNS:
            clock += item.param1 * 2 * math.pi * abs(item.param3) / speed
        elif item.command == mavlink.MAV_CMD_NAV_WAYPOINT:
            here = _local(plan, item)
            if pos is None:  # the hold point: where the aircraft is at the release
                clock = clock if has_delay else 0.0
            else:
                clock += math.dist(pos, here) / speed
                n_wp += 1
            pos = here
        else:
            raise MissionError(f"{a.id}: seq {item.seq}: unexpected command "
                               f"{item.command} in a timed mission")
    if clock is None:
        raise MissionError(f"{a.id}: mission never releases")
    return TimingReport(aircraft_id=a.id, planned_arrival_s=a.arrival_time_s,
                        implied_arrival_s=clock, release_offset_s=release_offset,
                        arrival_offset_m=math.dist(pos, a.arrival_point_m), n_waypoints=n_wp)


def _local(plan: Plan, item: MissionItem) -> tuple[float, float]:
    e, n, _ = geodetic_to_enu(plan.origin, item.x / 1e7, item.y / 1e7)
    return float(e), float(n)


def _time_of_day_offset(epoch: dt.datetime, item: MissionItem) -> float:
    """Seconds from `epoch` to the NAV_DELAY UTC time of day nearest to it."""
    day = epoch.replace(hour=0, minute=0, second=0, microsecond=0)
    at = day + dt.timedelta(hours=item.param2, minutes=item.param3, seconds=item.param4)
    offset = (at - epoch).total_seconds()
    return offset - 86400 * round(offset / 86400)
