"""Replays of the ArduPlane SITL recordings (tests/data/arduplane_sitl) in the simulator's
ArduPlane model, and the figures both are compared by — each computed here from positions
(the recording's GLOBAL_POSITION_INT, the simulator's truth log), ENU metres."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path

import numpy as np

from mavlink_bridge.files import read_waypoints
from salvo.geodesy import geodetic_to_enu
from salvo.scenario import Scenario, load_scenario
from sim.world import World

DATA = Path(__file__).resolve().parents[1] / "data" / "arduplane_sitl"
#: Physics rate of the replays [Hz].
REPLAY_HZ = 50.0
#: Simulated time after AUTO [s]: past the latest recorded arrival (192.9 s, run B A3).
REPLAY_S = 205.0


@dataclass(frozen=True)
class Track:
    """Positions over time: t [s after AUTO], x, y [m ENU] (N,) arrays."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray


@dataclass(frozen=True)
class Recorded:
    """One aircraft of one recorded run: its track, and MISSION_ITEM_REACHED (seq → t [s])."""

    track: Track
    reached: dict[int, float]
    text: list[tuple[float, str]]
    #: VFR_HUD (1 Hz): t [s after AUTO], airspeed (equivalent) and ground speed [m/s]
    hud_t: np.ndarray
    airspeed: np.ndarray
    groundspeed: np.ndarray
    #: state of the first sample at or after AUTO: t [s], x, y [m], course [rad], ground
    #: speed [m/s], turn rate [rad/s] (least-squares slope of the course over ±1 s)
    t0: float
    x0: float
    y0: float
    course0: float
    speed0: float
    rate0: float


@cache
def scenario() -> Scenario:
    return load_scenario(DATA / "ardu_strike.toml")


@cache
def _runs() -> dict:
    return json.loads((DATA / "runs_after_auto.json").read_text())["runs"]


@cache
def recorded(run: str, ident: str) -> Recorded:
    """The recording of aircraft `ident` in run "A" or "B"."""
    r = _runs()[run][ident]
    pos = r["pos"]
    t = np.array([p[0] for p in pos])
    lat = np.array([p[1] for p in pos]) * 1e-7
    lon = np.array([p[2] for p in pos]) * 1e-7
    e, n, _ = geodetic_to_enu(scenario().origin, lat, lon)
    first = [p for p in pos if len(p) > 3]
    tf = np.array([p[0] for p in first])
    course = np.unwrap(np.arctan2([p[3] for p in first], [p[4] for p in first]))
    k = int(np.searchsorted(tf, 0.0))
    win = np.abs(tf - tf[k]) <= 1.0
    rate = float(np.polyfit(tf[win], course[win], 1)[0])
    vn, ve = first[k][3], first[k][4]
    hud = np.array(r["hud"], dtype=float)
    return Recorded(track=Track(t, np.asarray(e, float), np.asarray(n, float)),
                    reached={int(s): float(ts) for s, ts in r["reached"]},
                    text=[(float(ts), str(x)) for ts, x in r["text"]],
                    hud_t=hud[:, 0], airspeed=hud[:, 1], groundspeed=hud[:, 2],
                    t0=float(tf[k]), x0=float(e[np.searchsorted(t, tf[k])]),
                    y0=float(n[np.searchsorted(t, tf[k])]), course0=float(math.atan2(vn, ve)),
                    speed0=float(math.hypot(vn, ve)), rate0=rate)


@dataclass(frozen=True)
class Replayed:
    """One aircraft replayed: truth track (t [s after AUTO]), the autopilot's events."""

    track: Track
    reached: dict[int, float]
    text: list[tuple[float, str]]


def replay(run: str) -> dict[str, Replayed]:
    """Fly run A or B's recorded missions in the ArduPlane model from each aircraft's
    recorded state at the AUTO instant (position, course, ground speed, turn rate; calm, so
    heading = course and airspeed = ground speed), armed and switched to AUTO at once."""
    sc = scenario()
    rec = {ac.id: recorded(run, ac.id) for ac in sc.aircraft}
    aircraft = tuple(replace(ac, start_m=(rec[ac.id].x0, rec[ac.id].y0),
                             start_heading_rad=rec[ac.id].course0,
                             start_speed_m_s=rec[ac.id].speed0) for ac in sc.aircraft)
    world = World.from_scenario(replace(sc, aircraft=aircraft), seed=1, speedup=math.inf,
                                telemetry=False, gps_noise_m=0.0,
                                gps_latency_s=0.0, heading_noise_rad=0.0, autopilot="arduplane",
                                physics_hz=REPLAY_HZ)
    for v in world.vehicles:
        r = rec[v.ident]
        v.body.state[3] = r.rate0
        x, y, th, _, speed, _ = v.body.state
        v.estimator.reset(x=x, y=y, heading=th, pos_sigma_m=0.05, heading_sigma_rad=0.005,
                          wind_sigma_m_s=0.5, converged=True)
        v.estimator.airspeed = speed
        ap = v.autopilot
        ap.commit_mission(0, read_waypoints(DATA / f"wp_run{run}" / f"{v.ident}.waypoints"))
        if run == "B":  # flown after run A in the same SITL session: its floor persisted
            ap.params.set("MIN_GROUNDSPEED", run_a_ground_speed_floor(v.ident))
        ap.arm(True, force=True)
        ap.set_mode(10)  # AUTO
        ap.events.clear()
    seen: dict[str, tuple[dict, list]] = {v.ident: ({}, []) for v in world.vehicles}
    step = 1.0 / REPLAY_HZ
    t = 0.0
    while t < REPLAY_S - 1e-9:
        world.run_for(step)
        t += step
        for v in world.vehicles:
            reached, text = seen[v.ident]
            for ev in v.autopilot.events:
                if ev[0] == "reached":
                    reached.setdefault(ev[1], t + rec[v.ident].t0)
                elif ev[0] == "text":
                    text.append((t + rec[v.ident].t0, ev[2]))
            v.autopilot.events.clear()
    out = {}
    for v in world.vehicles:
        log = v.truth_log()
        out[v.ident] = Replayed(Track(log.t_s + rec[v.ident].t0, log.x_m, log.y_m),
                                *seen[v.ident])
    world.stop()
    return out


def run_a_ground_speed_floor(ident: str) -> float:
    """MIN_GROUNDSPEED [m/s] run A left set: the last DO_CHANGE_SPEED ground speed of its
    mission (ArduPlane sets the parameter, not saved, and it stays until reboot; run B was
    flown after run A without one)."""
    items = read_waypoints(DATA / "wp_runA" / f"{ident}.waypoints")
    return [it.param2 for it in items if it.command == 178 and it.param1 == 1.0][-1]


def edge_crossing_s(track: Track, edge) -> float:
    """First time [s] the track crosses the target edge segment ((x, y), (x, y)) [m], linear
    between samples; NaN if it never does."""
    (ax, ay), (bx, by) = edge
    ux, uy = bx - ax, by - ay
    side = ux * (track.y - ay) - uy * (track.x - ax)
    for k in np.flatnonzero(np.sign(side[:-1]) * np.sign(side[1:]) < 0):
        f = side[k] / (side[k] - side[k + 1])
        px = track.x[k] + f * (track.x[k + 1] - track.x[k])
        py = track.y[k] + f * (track.y[k + 1] - track.y[k])
        s = ((px - ax) * ux + (py - ay) * uy) / (ux * ux + uy * uy)
        if 0.0 <= s <= 1.0:
            return float(track.t[k] + f * (track.t[k + 1] - track.t[k]))
    return math.nan


def distance_to_path(px: np.ndarray, py: np.ndarray, path: Track) -> np.ndarray:
    """Distance [m] of each point (px, py) to the polyline of `path`."""
    ax, ay = path.x[:-1], path.y[:-1]
    dx, dy = np.diff(path.x), np.diff(path.y)
    seg2 = np.maximum(dx * dx + dy * dy, 1e-12)
    out = np.empty(len(px))
    for i, (x, y) in enumerate(zip(px, py, strict=True)):
        f = np.clip(((x - ax) * dx + (y - ay) * dy) / seg2, 0.0, 1.0)
        out[i] = float(np.sqrt(np.min((ax + f * dx - x) ** 2 + (ay + f * dy - y) ** 2)))
    return out


def loiter_items(run: str, ident: str) -> list[int]:
    """Seqs of the NAV_LOITER_TURNS items of an aircraft's mission."""
    items = read_waypoints(DATA / f"wp_run{run}" / f"{ident}.waypoints")
    return [it.seq for it in items if it.command == 18]


def done_s(reached: dict[int, float], seq: int) -> float:
    """When NAV item `seq` completed [s]: its MISSION_ITEM_REACHED, or that of the DO item
    after it, which runs at once (the recordings report the DO items; in these missions every
    NAV item is followed by a DO_CHANGE_SPEED)."""
    return reached[seq] if seq in reached else reached[seq + 1]


def transit_window(reached: dict[int, float], loiters: list[int],
                   crossing_s: float) -> tuple[float, float]:
    """The transit [s after AUTO]: from the last loiter's completion (else the holding
    point's, the first waypoint, seq 2) to the edge crossing."""
    return done_s(reached, max(loiters) if loiters else 2), crossing_s


def fit_circle_radius(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares circle radius [m] through the points."""
    a = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    cx, cy, c = np.linalg.lstsq(a, x * x + y * y, rcond=None)[0]
    return float(math.sqrt(c + cx * cx + cy * cy))


def loiter_radius_m(track: Track, t_from: float, t_to: float) -> float:
    """Radius [m] of the circle fitted to the track between two times [s]."""
    m = (track.t >= t_from) & (track.t <= t_to)
    return fit_circle_radius(track.x[m], track.y[m])
