"""Ground-timed flight on ArduPlane as it is: hold, synchronise, release, keep on time.

`prepare` takes a fleet whose vehicles are armed in GUIDED with the transit missions
(`mission.build_transit_mission`) uploaded, and runs the holding of `mavlink_bridge.holding`:
it reads each vehicle's WP_LOITER_RAD, AIRSPEED_MIN and AIRSPEED_MAX (PARAM_REQUEST_READ),
sends its holding circle as MAV_CMD_DO_REPOSITION (centre, radius, direction), waits until
every vehicle flies on its circle, fits the circle flown after a lap and moves the target onto
the flown radius, chooses the release epoch, and returns a `keeper_link.FleetKeeper` (not yet
started) whose schedules are holding arc + transit and whose releases switch each vehicle to
AUTO at its start pose — or, in stream mode (`stream=True`, no mission needed), move each
vehicle's GUIDED target off its holding circle along its path from its start pose on
(`mavlink_bridge.carrot`). What `salvo check` runs in the loop is exactly this.

Times are one clock for the fleet [s] (`clock()`): each vehicle's GLOBAL_POSITION_INT
time_boot plus its `time_offsets_s` entry (see `keeper_link`); positions are local ENU metres
about the plan's origin.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from mavlink_bridge import wire
from mavlink_bridge.carrot import Carrot, keepout_area
from mavlink_bridge.holding import (
    Holding,
    arc_schedule,
    choose_epoch,
    fit_circle,
    holding_centre,
    holding_circle,
)
from mavlink_bridge.keeper_link import FleetKeeper
from mavlink_bridge.protocol import command_int, read_param
from mavlink_bridge.schedule_keeper import WINDOW_M, ScheduleKeeper, transit_schedule
from salvo.errors import SalvoError
from salvo.geodesy import geodetic_to_enu
from salvo.planfile import Plan

#: the release epoch is at least this far ahead of the synchronisation [s]
LEAD_MIN_S = 20.0
#: how far ArduPlane's true airspeed may exceed its equivalent airspeed (EAS2TAS − 1) for the
#: slowest holding speed a vehicle is asked for: 1.06–1.07 at SITL's altitudes
EAS2TAS_ALLOWANCE = 0.1
#: a vehicle is on its holding circle within this fraction of the radius of it (ArduPlane
#: flies loiters up to 15 % wider than commanded)
CAPTURE_BAND = 0.35
#: laps flown on the nominal circle before its radius is fitted (the fit uses the last one)
FIT_LAPS = 1.5


class GroundTimingError(SalvoError):
    """The holding could not be set up (no position, no answer, no feasible epoch)."""


@dataclass(frozen=True)
class GroundTimed:
    """The prepared flight: release epoch T0 [s] (plan t = 0), per aircraft its holding,
    its release instant [s] and extra laps, and the keeper that flies it."""

    epoch_s: float
    holdings: dict[str, Holding]
    releases_s: dict[str, float]
    laps: dict[str, int]
    keeper: FleetKeeper


def host_clock_offset_s(telemetry) -> float:
    """What puts a vehicle's GLOBAL_POSITION_INT time_boot [s] on this computer's UTC clock
    (`time.time`, which also times the releases, the epoch and the silence checks): the
    vehicle's boot-to-UTC offset (SYSTEM_TIME) less the offset of its UTC from ours. A vehicle
    clock off ours would otherwise shift its release off its schedule by as much (ArduPlane
    SITL's GPS clock starts at a whole second and stands still until the first connection:
    1.8–3.2 s behind, different per instance)."""
    return telemetry.boot_to_unix_s - telemetry.clock_offset_s


def clock_mark(telemetry) -> tuple[float, float] | None:
    """(vehicle time_boot [s], local monotonic time it arrived [s]) of the last position."""
    pos = telemetry.position
    return None if pos is None else (pos.time_boot_s, telemetry.position_at)


def check_real_time(marks: dict, telemetry: dict, *, tolerance: float = 0.01) -> None:
    """GroundTimingError naming the first vehicle whose clock ran off real time by more than
    `tolerance` (a fraction) between its `marks` (`clock_mark` then) and now: the ground flow
    puts vehicle times on this computer's clock with one offset, so a simulator run faster
    (SITL --speedup 2) would be released off its start poses without it."""
    for aid, mark in marks.items():
        now = clock_mark(telemetry[aid])
        if mark is None or now is None or now[1] - mark[1] < 5.0:
            continue
        rate = (now[0] - mark[0]) / (now[1] - mark[1])
        if abs(rate - 1.0) > tolerance:
            raise GroundTimingError(f"{aid}: its clock runs {rate:.2f}x real time (a "
                                    "simulator's speedup?); --ground-timed needs vehicles in "
                                    "real time")


def _local(plan: Plan, pos: wire.GlobalPosition) -> tuple[float, float]:
    e, n, _ = geodetic_to_enu(plan.origin, pos.lat_e7 * 1e-7, pos.lon_e7 * 1e-7)
    return float(e), float(n)


def send_target(ch, plan: Plan, centre_m: tuple[float, float], radius_m: float, clockwise: bool,
                alt_m: float, *, aircraft_id: str) -> None:
    """The holding as ArduPlane takes it (`wire.reposition_args`: DO_REPOSITION in GUIDED at
    the centre, the commanded radius [m]), retried until acknowledged."""
    command_int(ch, *wire.reposition_args(plan.origin, centre_m, radius_m, not clockwise, alt_m),
                aircraft_id=aircraft_id, retries=10)


def _collect(fleet, plan: Plan, clock, until_s: float, timeout_s: float, tracks: dict,
             offsets: dict) -> None:
    """Append every new position (t, x, y, ground speed) per aircraft until clock ≥ until_s."""
    deadline = time.monotonic() + timeout_s
    while clock() < until_s:
        if time.monotonic() > deadline:
            raise GroundTimingError(f"holding: clock {clock():.1f} s did not reach "
                                    f"{until_s:.1f} s within {timeout_s:.0f} s wall time")
        for aid, ch in fleet.channels.items():
            pos = ch.telemetry.position
            rows = tracks.setdefault(aid, [])
            t = None if pos is None else pos.time_boot_s + offsets.get(aid, 0.0)
            if t is not None and (not rows or t > rows[-1][0]):
                rows.append((t, *_local(plan, pos),
                             math.hypot(pos.vn_m_s, pos.ve_m_s)))
        time.sleep(0.002)


def _await_capture(fleet, plan: Plan, nominal: dict, clock, hold_s: float,
                   timeout_s: float) -> float:
    """Wait until every vehicle has flown on its nominal holding circle (within
    CAPTURE_BAND of its radius) for `hold_s` [s]; the clock then [s]. A vehicle sent to its
    circle from far away (after take-off) would otherwise be fitted, and scheduled, off it."""
    deadline = time.monotonic() + timeout_s
    since: dict = {}
    while True:
        now = clock()
        far = {}
        for aid, ch in fleet.channels.items():
            pos, h = ch.telemetry.position, nominal[aid]
            off = math.inf if pos is None else abs(math.dist(_local(plan, pos), h.centre_m)
                                                   - h.radius_m)
            if off > CAPTURE_BAND * h.radius_m:
                since.pop(aid, None)
                far[aid] = off
            else:
                since.setdefault(aid, now)
        if not far and all(now - t >= hold_s for t in since.values()):
            return now
        if time.monotonic() > deadline:
            worst = max(far or {a: 0.0 for a in since}, key=lambda a: far.get(a, 0.0))
            raise GroundTimingError(f"{worst}: not on its holding circle within "
                                    f"{timeout_s:.0f} s wall time ({far.get(worst, 0.0):.0f} m "
                                    "off it)")
        time.sleep(0.02)


def prepare(fleet, plan: Plan, *, clock: Callable[[], float], timeout_s: float = 120.0,
            lead_min_s: float = LEAD_MIN_S, keeper_options: dict | None = None,
            time_offsets_s: dict | None = None, stream: bool = False) -> GroundTimed:
    """Hold every aircraft on its circle, fit it, choose the epoch; the keeper to run
    (releases into AUTO, or with `stream` along a moving GUIDED target)."""
    by_id = {a.id: a for a in plan.aircraft}
    names = ("WP_LOITER_RAD", "AIRSPEED_MIN", "AIRSPEED_MAX") \
        + (("NAVL1_PERIOD", "NAVL1_DAMPING") if stream else ())
    params = {}
    for aid, ch in fleet.channels.items():
        params[aid] = {name: read_param(ch, name, aircraft_id=aid, retries=10)
                       for name in names}
    offsets = dict(time_offsets_s or {})
    nominal = {}
    for aid, ch in fleet.channels.items():
        a, r = by_id[aid], params[aid]["WP_LOITER_RAD"]
        radius, cw = holding_circle(
            a.start_m, a.start_heading_rad, abs(r), r > 0,
            () if plan.geometry is None else plan.geometry.keepouts_m,
            min_radius_m=plan.limits.min_turn_radius_m)
        nominal[aid] = Holding(holding_centre(a.start_m, a.start_heading_rad, radius, cw),
                               radius, cw, a.start_m)
        send_target(ch, plan, nominal[aid].centre_m, radius, cw, a.altitude_m, aircraft_id=aid)
    v_typ = max(a.start_speed_m_s for a in plan.aircraft)
    lap_s = max(h.circumference_m for h in nominal.values()) * 1.3 / v_typ
    t_set = _await_capture(fleet, plan, nominal, clock, 0.25 * lap_s, timeout_s)
    tracks: dict = {}
    _collect(fleet, plan, clock, t_set + FIT_LAPS * lap_s, timeout_s, tracks, offsets)
    holdings = {}
    for aid, ch in fleet.channels.items():
        rows = [r for r in tracks.get(aid, []) if r[0] >= t_set + (FIT_LAPS - 1.0) * lap_s]
        if len(rows) < 10:
            raise GroundTimingError(f"{aid}: too few positions while holding ({len(rows)})")
        _, _, radius = fit_circle([r[1] for r in rows], [r[2] for r in rows])
        a, h = by_id[aid], nominal[aid]
        holdings[aid] = Holding(holding_centre(a.start_m, a.start_heading_rad, radius,
                                               h.clockwise), radius, h.clockwise, a.start_m)
        send_target(ch, plan, holdings[aid].centre_m, h.radius_m, h.clockwise, a.altitude_m,
                    aircraft_id=aid)  # the same commanded radius, the centre moved
    # built before the positions the schedules start from are taken: the keepers' first
    # match is searched near them, and in the 0.35 s this union takes over 495 footprints a
    # simulator at 10x flies a vehicle 30 m, near half a holding lap (corpus_12, with the rest
    # of the set-up: 3/4 of a lap, and the vehicles were matched a lap behind)
    area = keepout_area(() if plan.geometry is None else plan.geometry.keepouts_m) \
        if stream else None
    now = clock()
    ids = list(fleet.channels)
    here = {}
    for aid in ids:
        pos = fleet.channels[aid].telemetry.position
        here[aid] = _local(plan, pos)
    orbit_s = [by_id[aid].orbit.time_s if by_id[aid].orbit.count > 0 else 0.0 for aid in ids]
    prefs = [float(transit_schedule(by_id[aid], 0.0).v_at(o)) for aid, o in zip(ids, orbit_s,
                                                                              strict=True)]
    # holding speeds the plan allows and every vehicle flies: its airspeed range (ArduPlane's
    # equivalent airspeed; the true airspeed is higher by EAS2TAS, allowed for up to 10 %)
    v_lo = max(plan.limits.v_min_m_s,
               max(p["AIRSPEED_MIN"] for p in params.values()) * (1.0 + EAS2TAS_ALLOWANCE))
    v_hi = min(plan.limits.v_max_m_s, min(p["AIRSPEED_MAX"] for p in params.values()))
    try:
        epoch, laps = choose_epoch(now, [holdings[aid].to_exit_m(*here[aid]) for aid in ids],
                                   [holdings[aid].circumference_m for aid in ids], orbit_s,
                                   v_lo_m_s=v_lo, v_hi_m_s=v_hi, v_pref_m_s=prefs,
                                   lead_min_s=lead_min_s)
    except ValueError as exc:
        raise GroundTimingError(str(exc)) from None
    keepers, releases = {}, {}
    for aid, off, k in zip(ids, orbit_s, laps, strict=True):
        releases[aid] = epoch + off
        sched = arc_schedule(holdings[aid], *here[aid], now, releases[aid], k).then(
            transit_schedule(by_id[aid], epoch))
        p = params[aid]
        options = {"window_m": min(WINDOW_M, 0.5 * holdings[aid].circumference_m),
                   **(keeper_options or {})}  # never a lap ahead on the holding circle
        keepers[aid] = ScheduleKeeper(sched, airspeed_min_m_s=p["AIRSPEED_MIN"],
                                      airspeed_max_m_s=p["AIRSPEED_MAX"], **options)
    carrots = None
    if stream:
        carrots = {aid: Carrot.of(by_id[aid], epoch, period_s=params[aid]["NAVL1_PERIOD"],
                                  damping=params[aid]["NAVL1_DAMPING"], keepouts=area)
                   for aid in ids}
    keeper = FleetKeeper(fleet.channels, keepers, origin=plan.origin, clock=clock,
                         releases=releases, time_offsets_s=offsets, carrots=carrots)
    return GroundTimed(epoch, holdings, releases, dict(zip(ids, laps, strict=True)), keeper)
