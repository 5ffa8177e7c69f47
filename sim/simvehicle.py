"""One simulated aircraft: truth (`Unicycle`), GPS, compass, navigation filter and autopilot
stepped on a sim clock, with its truth history (`TruthLog`). `World` (sim/world.py) runs N of
them on one clock with their MAVLink links (sim/link.py)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from salvo.cli_options import DEFAULT_AUTOPILOT
from salvo.history import StateHistory
from salvo.scenario import Aircraft, Scenario
from sim.ap_arduplane import airframe_limits
from sim.autopilot import Autopilot
from sim.estimator import NavEstimator, NavState
from sim.vehicle import Compass, Gps, Unicycle, Wind, WindSpec

#: The GPS receiver records the truth only within this of a coming fix's validity time
#: (fix time − latency) [s], and when it has no record: a physics step at the slowest rate
#: (50 Hz) and then some, so each fix finds the very step it would in a full history.
GPS_RECORD_MARGIN_S = 0.025
TRUTH_FIELDS = ("t_s", "x_m", "y_m", "heading_rad", "heading_rate_rad_s", "speed_m_s",
                "ground_speed_m_s", "alt_m")


@dataclass(frozen=True, eq=False)
class TruthLog(StateHistory):
    """Truth history of one vehicle: the state history (sim time [s], heading not unwrapped)
    plus heading rate [rad/s], airspeed `speed_m_s` and `ground_speed_m_s` [m/s], altitude
    [m above home]; columns in TRUTH_FIELDS order."""

    heading_rate_rad_s: np.ndarray
    speed_m_s: np.ndarray
    ground_speed_m_s: np.ndarray
    alt_m: np.ndarray


@dataclass(frozen=True)
class SimOptions:
    """Disturbance and sensor options shared by all vehicles (SI units), and the autopilot
    model they fly: "arduplane" (the default: ArduPlane's semantics with the scenario's
    ArduPlane parameters, `salvo.airframe`, `sim.ap_arduplane`) or "ideal" (salvo's idealised
    autopilot — a NAV_DELAY holds the vehicle and the mission after its release is flown as a
    timed track that keeps the mission's schedule, which no real autopilot does)."""

    seed: int = 0
    hold: bool = False
    wind: WindSpec = WindSpec()
    gps_noise_m: float = 0.5
    gps_vel_noise_m_s: float = 0.1
    gps_latency_s: float = 0.1
    gps_rate_hz: float = 5.0
    heading_noise_rad: float = 0.01
    autopilot: str = DEFAULT_AUTOPILOT


class SimVehicle:
    """One aircraft: truth (`body`), sensors, navigation filter and autopilot on a sim clock."""

    def __init__(self, index: int, aircraft: Aircraft, scenario: Scenario, *, sysid: int,
                 options: SimOptions, epoch_utc_s: float):
        self.index = index
        self.ident = aircraft.id
        self.epoch_utc_s = epoch_utc_s
        self.sysid = sysid
        self.scenario = scenario
        self.options = options
        o = options
        x, y = aircraft.start_m
        self.start = (x, y, aircraft.start_heading_rad)
        limits = scenario.limits
        ardu = scenario.arduplane_params(aircraft) if o.autopilot == "arduplane" else None
        if ardu is not None:  # the airframe its ArduPlane parameters fly, not the plan's limits
            limits = airframe_limits(ardu, scenario.origin.alt_m + aircraft.altitude_m)
        self.body = Unicycle(limits, x=x, y=y, heading=aircraft.start_heading_rad,
                             speed=aircraft.start_speed_m_s, altitude=aircraft.altitude_m)
        rw, rg, rc = self._generators(0)
        self.wind = Wind(o.wind, rw)
        self.gps = Gps(noise_m=o.gps_noise_m, vel_noise_m_s=o.gps_vel_noise_m_s,
                       latency_s=o.gps_latency_s, rng=rg)
        self.compass = Compass(noise_rad=o.heading_noise_rad, rng=rc)
        self.estimator = NavEstimator(gps_noise_m=o.gps_noise_m,
                                      gps_vel_noise_m_s=o.gps_vel_noise_m_s,
                                      heading_noise_rad=o.heading_noise_rad,
                                      latency_s=o.gps_latency_s)
        self.autopilot = Autopilot(limits=limits, origin=scenario.origin, sysid=sysid,
                                   home=(x, y), altitude_m=aircraft.altitude_m,
                                   cruise_m_s=aircraft.start_speed_m_s, hold=o.hold,
                                   epoch_utc_s=epoch_utc_s, model=o.autopilot,
                                   arduplane=ardu)
        self.t = 0.0
        self.gps_period = 1.0 / o.gps_rate_hz
        self._next_gps = 0.0
        #: the GPS records at t when t + _gps_lead - (next fix time) is >= 0 and, modulo the
        #: fix period, within twice the margin (see GPS_RECORD_MARGIN_S)
        self._gps_lead = o.gps_latency_s + GPS_RECORD_MARGIN_S
        self.last_fix = None
        self._release_seen = False
        self._nav: NavState | None = None
        #: Truth rows (TRUTH_FIELDS) one after the other in one flat list: cheaper to grow
        #: every step than a list of row tuples.
        self._truth: list[float] = []
        self._log()

    def _generators(self, phase: int) -> list[np.random.Generator]:
        seq = np.random.SeedSequence([self.options.seed, self.index, phase])
        return [np.random.default_rng(s) for s in seq.spawn(3)]

    def nav(self) -> NavState:
        """What guidance and telemetry see: the filter, or the frozen pose while held."""
        nav = self._nav
        if nav is None:
            if self.autopilot.held:
                x, y, th, _, v, _ = self.body.state
                nav = NavState.of(x, y, th, v * math.cos(th), v * math.sin(th), 0.0, 0.0)
            else:
                nav = self.estimator.nav()
            self._nav = nav
        return nav

    def advance(self, t1: float) -> None:
        """Step to sim time t1 [s], splitting at a pending NAV_DELAY release."""
        while self.t < t1 - 1e-12:
            te = self.autopilot.next_event_time()
            tm = te if self.t + 1e-9 < te < t1 else t1
            self._segment(tm - self.t)

    def _segment(self, dt: float) -> None:
        ap, body, est = self.autopilot, self.body, self.estimator
        t = self.t
        x, y, th, om0, v0, _ = body.state
        gps = self.gps
        past = t + self._gps_lead - self._next_gps
        if (past >= 0.0 and past % self.gps_period <= 2.0 * GPS_RECORD_MARGIN_S) or gps.empty:
            if ap.held:
                gps.record(t, x, y, 0.0, 0.0)
            else:
                gvx, gvy = body.ground_velocity
                gps.record(t, x, y, gvx, gvy)
        if t >= self._next_gps - 1e-9:
            self.last_fix = self.gps.sample(t)
            if not (ap.held and est.converged):  # the release re-initialises the filter
                est.fuse(self.last_fix, self.compass.measure(th))
            self._next_gps += self.gps_period
        ap.estimator_ok = est.converged
        # `nav()` spelt out (the pose read above is still the body's)
        if ap.held:
            nav = NavState.of(x, y, th, v0 * math.cos(th), v0 * math.sin(th), 0.0, 0.0)
        else:
            nav = est.nav()
        self._nav = nav
        gamma, accel = ap.step(t, dt, nav, v0, om0)
        if ap.released_at is not None and not self._release_seen:
            self._on_release(t)
        if ap.held:
            body.freeze(*(ap.hold_pose or (None, 0.0, None)))
            est.propagate(dt, 0.0, 0.0)
        else:
            body.alt_cmd = ap.alt_cmd
            body.step(dt, gamma, accel, self.wind.step(dt))
            est.propagate(dt, 0.5 * (om0 + body.state[3]), 0.5 * (v0 + body.state[4]))
        self.t = t + dt
        self._nav = None
        self._log()

    def _on_release(self, t: float) -> None:
        """Reseed the disturbances and pin the filter on the frozen pose at release time t."""
        self._release_seen = True
        rw, rg, rc = self._generators(1)
        self.wind.reset(rw)
        self.gps.reset(rg)
        self.compass.reset(rc)
        x, y, th, _, v, _ = self.body.state
        o = self.options
        self.estimator.reset(x=x, y=y, heading=th, pos_sigma_m=max(o.gps_noise_m, 0.05),
                             heading_sigma_rad=max(o.heading_noise_rad, 0.005),
                             wind_sigma_m_s=2.0, converged=True)
        self.estimator.airspeed = v
        self._next_gps = t + self.gps_period

    def _log(self) -> None:
        """Append the truth row of now (columns TRUTH_FIELDS) to the flat history."""
        x, y, th, om, v, h = self.body.state
        gvx, gvy = self.body.ground_velocity
        self._truth += (self.t, x, y, th, om, v, math.hypot(gvx, gvy), h)

    def truth_rows(self) -> list[tuple]:
        """Copy of the truth history rows (columns TRUTH_FIELDS)."""
        return list(zip(*[iter(self._truth[:])] * len(TRUTH_FIELDS), strict=True))

    def truth_log(self) -> TruthLog:
        """Copy of the truth history as arrays (safe while the world runs: the list grows a
        whole row at a time, and its copy is taken at once)."""
        rows = np.array(self._truth[:], dtype=float).reshape(-1, len(TRUTH_FIELDS))
        return TruthLog(*(rows[:, k].copy() for k in range(len(TRUTH_FIELDS))))
