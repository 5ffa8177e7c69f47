"""World stage: N simulated vehicles on one sim clock, in real time or accelerated lockstep.

Python API (what a harness uses)::

    from salvo.scenario import load_scenario
    from sim.world import World, WindSpec

    world = World.from_scenario(load_scenario("scenarios/paper_strike.toml"), seed=1,
                                speedup=50.0, hold=True, base_port=14550)
    world.start()                      # background thread; or world.run_for(sim_seconds)
    world.connection_strings()         # per vehicle: id, sysid, pymavlink and MAVSDK URLs
    world.sim_time                     # [s] since spawn; UTC = world.epoch_utc_s + sim_time
    log = world.truth_log(0)           # TruthLog: t_s, x_m, y_m, heading_rad, speed_m_s, ... arrays
    world.stop()                       # joins the thread, closes sockets and tlogs

Vehicles spawn airborne at the scenario start poses at the start speed, disarmed, in LOITER
(circling tangent to the start pose). With `hold=True` each stays frozen at its start pose,
flying, until its mission releases it (NAV_DELAY expiry or MISSION_START). While a NAV_DELAY
waits whose timed track starts at the hold point (the salvo mission layout), the vehicle is
held in that track's state there — heading, the first leg's speed and turn rate
θ̇ = v·κ(0) (a LOITER_TURNS first: the circle's turn rate) — as if it had arrived on its
holding circle (`Autopilot.hold_pose`); otherwise frozen as it is, not turning. The physics step
is split at a NAV_DELAY release so the release happens at that exact sim instant. On release
every random generator is reseeded from (seed, vehicle index) and the navigation filter is
re-initialised on the frozen pose, so what a vehicle flies after release depends only on the
seed, its mission and the release instant: not on wall-clock jitter or how long it was held.

`ProcessWorld` (sim/world_parallel.py) runs the vehicles of one such world in several worker
processes, each an ordinary `World` over its share, kept on one clock (`share_clock`).

`speedup` K: sim time runs K times wall time; `speedup=math.inf` (or 0) runs as fast as
possible; a paced world that falls more than `max_lag_s` behind the wall clock drops the sim
time over that rather than catching up. Every MAVLink timestamp and the NAV_DELAY UTC clock
follow sim time; the mission protocol's timeouts and the GUIDED setpoint timeout stay wall
clock for outside clients.
"""

from __future__ import annotations

import math
import select
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import replace
from pathlib import Path

from salvo.cli_options import DEFAULT_AUTOPILOT
from salvo.errors import SalvoError
from salvo.scenario import Scenario
from sim.ap_params import AUTOPILOT_MODELS
from sim.link import VehicleLink
from sim.simvehicle import TRUTH_FIELDS, SimOptions, SimVehicle, TruthLog
from sim.vehicle import WindSpec

__all__ = ["SimError", "SimVehicle", "TruthLog", "WindSpec", "World"]

#: How often the loop polls sockets while stepping flat out [s, wall] (and sends the frames
#: queued meanwhile: fewer, fuller datagrams; 2 ms keeps replies prompt).
POLL_INTERVAL_S = 0.002
#: How long a world sharing a clock waits on its sockets when it is as far ahead of the
#: slowest as it may run [s, wall].
LOCKSTEP_WAIT_S = 5e-5
#: Real-time mode drops sim time rather than bursting when it falls this far behind [s, wall]
#: (`World.max_lag_s`; a burst runs flat out, the clients on the sim clock meanwhile starved).
MAX_LAG_S = 0.5


class SimError(SalvoError):
    """Bad simulator option (value and limit in the message)."""


class World:
    """N vehicles and their MAVLink links on one sim clock (see module docstring)."""

    def __init__(self, vehicles: list[SimVehicle], links: list[VehicleLink], *,
                 speedup: float, physics_hz: float, epoch_utc_s: float):
        if not vehicles:
            raise SimError("no vehicles to simulate")
        self.vehicles = vehicles
        self.links = links
        self.speedup = math.inf if speedup == 0 else speedup
        self.dt = 1.0 / physics_hz
        self.epoch_utc_s = epoch_utc_s
        #: paced, how far behind the wall clock the sim may fall before it drops sim time
        #: rather than catching up flat out [s, wall]: a client keeping wall time wants it
        #: caught up; one running on the sim clock in this process (the closed-loop harness)
        #: wants no burst, during which its loop falls behind the vehicles it steers
        self.max_lag_s = MAX_LAG_S
        self.steps = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._socks = [s for link in links for s in link.sockets()]
        # Accelerated: frames wait for the next poll (every POLL_INTERVAL_S wall) or a full
        # datagram instead of one datagram per link per tick; paced: sent at once.
        for link in links:
            link.batch = math.isinf(self.speedup)
        #: (shared sim times of all the worlds on this clock, our slot in it, slack [s]):
        #: as fast as possible, this world never runs further ahead of the slowest
        self._lockstep: tuple[Sequence[float], int, float] | None = None

    @classmethod
    def from_scenario(cls, scenario: Scenario, *, seed: int = 0, speedup: float = 1.0,
                      hold: bool = False, wind: WindSpec | None = None,
                      gps_noise_m: float = 0.5, gps_latency_s: float = 0.1,
                      gps_rate_hz: float = 5.0, heading_noise_rad: float = 0.01,
                      vehicles: int | None = None, base_port: int = 14550,
                      listen: bool = False, physics_hz: float = 50.0,
                      telemetry: bool = True, tlog_dir: str | Path | None = None,
                      epoch_utc_s: float | None = None,
                      signing_key: bytes | None = None,
                      clock_offsets_s: dict[str, float] | None = None,
                      only: Sequence[int] | None = None,
                      autopilot: str = DEFAULT_AUTOPILOT) -> World:
        """Vehicles at the scenario start poses (or `vehicles` copies of them, cycling).

        Vehicle i gets sysid i+1 and UDP port base_port+i: it sends there (a ground station
        listens with udpin) or, with `listen`, binds it. `telemetry=False` opens no sockets.
        `epoch_utc_s` is the UTC time [s] of sim time 0 (default: now, whole seconds).
        `signing_key` (32 bytes, e.g. from `salvo.signing.load_signing_key`): every vehicle
        signs what it sends (MAVLink 2 signing) and drops unsigned, wrongly signed and
        replayed frames (counted in its link's `stats`).
        `clock_offsets_s` {aircraft id: s}: that vehicle's UTC clock is behind by s seconds
        (its UTC is epoch + sim time − s), so its NAV_DELAY release and everything timed from
        it are s late; its telemetry time stamps (SYSTEM_TIME) follow its own clock.
        `autopilot`: the autopilot model, "arduplane" (ArduPlane's semantics, the default) or
        "ideal" (salvo's idealised autopilot: NAV_DELAY hold and timed track, which no real
        autopilot has); see `SimOptions`.
        `only`: simulate just these vehicle indices of the n (each exactly as in the whole
        world: id, sysid, port and seeds), as one worker of a `ProcessWorld` does.
        """
        if signing_key is not None and (not isinstance(signing_key, bytes | bytearray)
                                        or len(signing_key) != 32):
            size = f" of {len(signing_key)}" if isinstance(signing_key, bytes | bytearray) else ""
            raise SimError(f"signing_key must be 32 bytes, not {type(signing_key).__name__}{size}")
        if autopilot not in AUTOPILOT_MODELS:
            raise SimError(f"autopilot {autopilot!r} unknown (have {', '.join(AUTOPILOT_MODELS)})")
        _check("speedup", speedup, 0.0, math.inf)
        _check("physics_hz", physics_hz, 50.0, 2000.0)
        _check("gps_rate_hz", gps_rate_hz, 1.0, physics_hz)
        _check("gps_noise_m", gps_noise_m, 0.0, 100.0)
        _check("gps_latency_s", gps_latency_s, 0.0, 1.0)
        _check("heading_noise_rad", heading_noise_rad, 0.0, 1.0)
        n = len(scenario.aircraft) if vehicles is None else vehicles
        _check("vehicles", n, 1, 250)
        offsets = dict(clock_offsets_s or {})
        known = {a.id for a in scenario.aircraft}
        for ident, skew in offsets.items():
            if ident not in known:
                raise SimError(f"clock offset for unknown aircraft {ident!r} "
                               f"(have {', '.join(sorted(known))})")
            _check(f"clock offset of {ident}", skew, -3600.0, 3600.0)
        if telemetry:
            _check("base_port", base_port, 1024, 65535 - n + 1)
        epoch = float(math.floor(time.time())) if epoch_utc_s is None else float(epoch_utc_s)
        opts = SimOptions(seed=seed, hold=hold, wind=wind or WindSpec(), gps_noise_m=gps_noise_m,
                          gps_latency_s=gps_latency_s, gps_rate_hz=gps_rate_hz,
                          heading_noise_rad=heading_noise_rad, autopilot=autopilot)
        picked = range(n) if only is None else sorted(set(only))
        if not picked or not 0 <= picked[0] <= picked[-1] < n:
            raise SimError(f"vehicle indices {list(picked)} outside 0..{n - 1}")
        sims = []
        for i in picked:
            ac = scenario.aircraft[i % len(scenario.aircraft)]
            if i >= len(scenario.aircraft):
                ac = replace(ac, id=f"{ac.id}-{i + 1}")
            sims.append(SimVehicle(i, ac, scenario, sysid=i + 1, options=opts,
                                   epoch_utc_s=epoch - float(offsets.get(ac.id, 0.0))))
        links = []
        if telemetry:
            tdir = Path(tlog_dir) if tlog_dir is not None else None
            if tdir is not None:
                tdir.mkdir(parents=True, exist_ok=True)
            for sv in sims:
                tlog = tdir / f"{sv.ident}.tlog" if tdir is not None else None
                links.append(VehicleLink(sv, port=base_port + sv.index, listen=listen,
                                         tlog_path=tlog, epoch_utc_s=sv.epoch_utc_s,
                                         signing_key=signing_key))
        return cls(sims, links, speedup=speedup, physics_hz=physics_hz, epoch_utc_s=epoch)

    # ----------------------------------------------------------------- clock
    @property
    def sim_time(self) -> float:
        """Sim time [s] since spawn."""
        return self.vehicles[0].t

    def step(self) -> None:
        """One physics tick for every vehicle, then telemetry due at the new time."""
        t1 = (self.steps + 1) * self.dt
        for v in self.vehicles:
            v.advance(t1)
        self.steps += 1
        for link in self.links:
            link.tick(t1)

    def poll(self, timeout_s: float = 0.0) -> None:
        """Send queued frames, then handle every datagram waiting on the vehicles' sockets
        (wait up to timeout_s)."""
        for link in self.links:
            link.flush()
        if not self._socks:
            if timeout_s > 0:
                time.sleep(timeout_s)
            return
        ready, _, _ = select.select(self._socks, [], [], timeout_s)
        if ready:
            for link in self.links:
                link.poll()

    def run_for(self, sim_seconds: float) -> None:
        """Advance sim_seconds of sim time in this thread at the world's speedup."""
        self._run(self.sim_time + sim_seconds)

    def run(self, *, duration_s: float | None = None, start_wall: float | None = None) -> None:
        """Run in this thread until `request_stop()` (or for duration_s sim seconds).

        `start_wall`: the `time.perf_counter()` instant (the system's monotonic clock on
        Linux) at which the current sim time is due when paced; worlds in several processes
        given the same instant keep one clock."""
        self._run(math.inf if duration_s is None else self.sim_time + duration_s, start_wall)

    def set_speedup(self, speedup: float) -> None:
        """Change the acceleration K of a running world from the next step on (0 or inf: as
        fast as possible); sim time stays continuous."""
        _check("speedup", speedup, 0.0, math.inf)
        self.speedup = math.inf if speedup == 0 else speedup

    def share_clock(self, clock: Sequence[float], slot: int, slack_s: float) -> None:
        """Run on one clock with other worlds (other processes: `ProcessWorld`): publish our
        sim time in clock[slot] after every step and, as fast as possible, never step more
        than slack_s [s] ahead of the slowest entry (waiting on our sockets meanwhile)."""
        self._lockstep = (clock, slot, slack_s)
        clock[slot] = self.sim_time

    def request_stop(self) -> None:
        """Ask the running loop to return (safe from signal handlers and other threads)."""
        self._stop.set()

    def _run(self, t_end: float, start_wall: float | None = None) -> None:
        wall0 = time.perf_counter() if start_wall is None else start_wall
        sim0 = self.sim_time
        last_poll = wall0
        speedup, lockstep = self.speedup, self._lockstep
        while not self._stop.is_set() and self.sim_time < t_end - 1e-9:
            now = time.perf_counter()
            if self.speedup != speedup:  # set_speedup: pace anew from here
                wall0, sim0, speedup = now, self.sim_time, self.speedup
            if math.isinf(self.speedup):
                if lockstep is not None:
                    clock, slot, slack = lockstep
                    if self.sim_time + 0.5 * self.dt >= min(clock) + slack:
                        self.poll(LOCKSTEP_WAIT_S)  # the slowest world is that far behind
                        last_poll = time.perf_counter()
                        continue
                    self.step()
                    clock[slot] = self.sim_time
                else:
                    self.step()
                if now - last_poll >= POLL_INTERVAL_S:
                    self.poll()
                    last_poll = now
                continue
            target = sim0 + (now - wall0) * self.speedup
            if target - self.sim_time > self.max_lag_s * self.speedup + self.dt:
                wall0, sim0 = now, self.sim_time
                target = sim0
            if self.sim_time + self.dt <= target + 1e-12:
                self.step()
                if now - last_poll >= POLL_INTERVAL_S:
                    self.poll()
                    last_poll = now
            else:
                wait = (self.sim_time + self.dt - target) / self.speedup
                self.poll(min(wait, 0.05))
                last_poll = time.perf_counter()
        for link in self.links:
            link.flush()

    def start(self) -> None:
        """Run in a background thread until `stop()`."""
        if self._thread is not None:
            raise SimError("world already started")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, args=(math.inf,), name="salvo-sim",
                                        daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the loop, close sockets and tlogs."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for link in self.links:
            link.close()

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # ----------------------------------------------------------------- outputs
    def vehicle(self, key: int | str) -> SimVehicle:
        """A vehicle by index or aircraft id."""
        if isinstance(key, int):
            return self.vehicles[key]
        for v in self.vehicles:
            if v.ident == key:
                return v
        raise SimError(f"no vehicle {key!r} (have {', '.join(v.ident for v in self.vehicles)})")

    def truth_log(self, key: int | str) -> TruthLog:
        """Truth history of one vehicle (index or id)."""
        return self.vehicle(key).truth_log()

    def connection_strings(self) -> list[tuple[str, int, str, str]]:
        """Per vehicle: (id, sysid, pymavlink/MAVProxy URL, MAVSDK URL)."""
        return [(link.vehicle.ident, link.vehicle.sysid, link.pymavlink_url, link.mavsdk_url)
                for link in self.links]

    def write_truth_csv(self, path: str | Path) -> None:
        """All vehicles' truth in one CSV: id, sysid and the TruthLog columns (atomic)."""
        truth_csv(path, [(v.ident, v.sysid, v.truth_rows()) for v in self.vehicles])


def truth_csv(path: str | Path, vehicles: list[tuple[str, int, Iterable[Sequence[float]]]]
              ) -> None:
    """Write (id, sysid, truth rows) per vehicle as one CSV: id, sysid and the TRUTH_FIELDS
    columns (atomic)."""
    from salvo.atomic import write_atomic

    lines = ["id,sysid," + ",".join(TRUTH_FIELDS)]
    for ident, sysid, rows in vehicles:
        lines.extend(f"{ident},{sysid}," + ",".join(f"{c:.6f}" for c in row) for row in rows)
    write_atomic(Path(path), "\n".join(lines) + "\n")


def _check(name: str, value: float, lo: float, hi: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value) \
            or not lo <= value <= hi:
        raise SimError(f"{name} {value!r} outside [{lo:g}, {hi:g}]")
