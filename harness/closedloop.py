"""Closed-loop stage: fly a plan in the simulator over real MAVLink/UDP and judge the arrival.

The one place that joins the planner, the MAVLink bridge and the simulator: the plan goes out
as plan.json data through the bridge's mission (or setpoint-stream) builder, is uploaded with
the bridge's verified protocol client to simulated vehicles listening on UDP, and the verdict
is taken from the telemetry the vehicles send back (arrival instants) and from the simulator's
truth (building entries).

Time: the simulator runs accelerated in lockstep; the release is a whole sim second (NAV_DELAY
carries whole UTC seconds on the vehicles' sim clock) and t = 0 of the plan is that instant.
While the missions are uploaded and started the simulator runs at `PREPARE_SPEEDUP` (the held
vehicles only wait), so the release can be a few sim seconds ahead whatever the upload takes,
and the simulator does not spend minutes of held flight; it is accelerated again once every
vehicle is in AUTO, before its release.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
import os
import random
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.verdict import Limits, Track, Verdict, judge
from salvo.cli_options import DEFAULT_AUTOPILOT
from salvo.errors import SalvoError
from salvo.geodesy import geodetic_to_enu
from salvo.history import StateHistory
from salvo.planfile import Plan
from salvo.scenario import Scenario


class CheckError(SalvoError):
    """Infrastructure failure of a closed-loop run (no vehicle, upload refused, timeout)."""


@dataclass(frozen=True)
class Conditions:
    """Disturbances of one run: wind blowing towards `wind_to_rad` (math convention) at
    `wind_m_s`, gusts σ [m/s], GPS noise σ [m], and per-aircraft start skew [s] (the vehicle's
    clock behind by that much, so its release and schedule are late by it)."""

    wind_m_s: float = 0.0
    wind_to_rad: float = 0.0
    gust_sigma_m_s: float = 0.0
    gps_noise_m: float = 0.0
    start_skew_s: dict = field(default_factory=dict)
    seed: int = 0


@dataclass(frozen=True)
class RunConfig:
    """How to fly: `mode` "mission" or "stream", sim acceleration, limits.

    lead_wall_s: wall time [s] allowed for upload and start before the release; the release
    is that far ahead in sim time (at least 3 sim seconds). A NAV_DELAY time that has already
    passed would hold a vehicle until the next day, as on ArduPilot. signing_key: MAVLink 2
    signing on both sides (32 bytes). link_loss: datagram loss probability on every link, each
    way (a harness.linkem relay per vehicle). log_dir: keep per aircraft the ground side's tlog
    (`ID.tlog`, every frame the bridge received from and sent to that vehicle) and the
    simulator's truth (`ID.truth.csv`) there; None keeps none.
    """

    mode: str = "mission"
    stream_kind: str = "position"
    speedup: float = 40.0
    lead_wall_s: float = 1.0
    margin_s: float = 4.0
    limits: Limits = Limits()
    signing_key: bytes | None = None
    link_loss: float = 0.0
    timeout_s: float = 120.0
    log_dir: str | None = None
    #: the simulator's autopilot model: "arduplane" (ArduPlane's semantics, `sim.ap_arduplane`;
    #: the default, flown with the ground-timed release) or "ideal" (salvo's idealised
    #: autopilot — NAV_DELAY hold and timed track, which no real autopilot has)
    autopilot: str = DEFAULT_AUTOPILOT


@dataclass(frozen=True, eq=False)
class FlownRun:
    """The verdict of one run and what it was judged on (tracks from release, metres)."""

    verdict: Verdict
    tracks: dict[str, Track]
    release_sim_s: float
    wall_s: float
    #: ArduPlane flow: the `mavlink_bridge.ground_timing.GroundTimed` flown (holdings,
    #: releases, the keeper with its per-vehicle records), else None
    ground: object = None


def _ephemeral_range() -> tuple[int, int]:
    """The kernel's range for automatically bound ports (Linux; the IANA range elsewhere)."""
    try:
        lo, hi = map(int, Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split())
        return lo, hi
    except (OSError, ValueError):
        return 49152, 65535


def free_udp_ports(count: int) -> int:
    """A base port with `count` consecutive free UDP ports on loopback, outside the kernel's
    ephemeral range: a port probed free there can be handed to any socket's automatic bind
    (a simulator's or relay's outbound socket) before its listener binds it."""
    lo, hi = _ephemeral_range()
    spans = [(a, b - count) for a, b in ((10000, lo), (hi + 1, 65536)) if b - count > a]
    pick = random.Random(os.getpid() * 1_000_003 + time.monotonic_ns())
    for _ in range(200):
        a, b = pick.choice(spans) if spans else (1024, 65536 - count)
        base = pick.randrange(a, b)
        socks = []
        try:
            for i in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("0.0.0.0", base + i))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise CheckError("no free block of UDP ports on loopback")


def fly(scenario: Scenario, plan: Plan, *, conditions: Conditions = Conditions(),
        config: RunConfig = RunConfig(),
        progress: Callable[[float, dict], None] | None = None) -> FlownRun:
    """Fly `plan` (the plan-file record) in the simulator and judge it.

    progress(t_from_release_s, {aircraft: distance_to_arrival_m}) is called while flying.
    """
    from mavlink_bridge.fleet import Fleet, parse_connect
    from mavlink_bridge.mission import DENSE, build_missions
    from sim.vehicle import WindSpec
    from sim.world import World

    wall0 = time.monotonic()
    wind = WindSpec(east_m_s=conditions.wind_m_s * math.cos(conditions.wind_to_rad),
                    north_m_s=conditions.wind_m_s * math.sin(conditions.wind_to_rad),
                    gust_sigma_m_s=conditions.gust_sigma_m_s)
    n = len(scenario.aircraft)
    vehicle_base = free_udp_ports(n)
    speedup = config.speedup if config.mode != "stream" else min(config.speedup,
                                                                  STREAM_MAX_SPEEDUP)
    config = dataclasses.replace(config, speedup=speedup)
    world = World.from_scenario(scenario, seed=conditions.seed, speedup=speedup,
                                hold=True, wind=wind, gps_noise_m=conditions.gps_noise_m,
                                base_port=vehicle_base,
                                clock_offsets_s=dict(conditions.start_skew_s),
                                signing_key=config.signing_key, autopilot=config.autopilot)
    world.max_lag_s = SIM_CLOCK_MAX_LAG_S
    relays = _relays(vehicle_base, n, config)
    world.start()
    try:
        specs = [parse_connect(f"{ident}={url}") for ident, url in
                 _ground_urls(world, relays)]
        with Fleet(specs, heartbeat_timeout_s=10.0, signing_key=config.signing_key) as fleet:
            recorded = {aid: ch.record_positions() for aid, ch in fleet.channels.items()}
            if config.log_dir is not None:  # renamed into place when the fleet closes
                for aid, ch in fleet.channels.items():
                    ch.start_tlog(Path(config.log_dir) / f"{aid}.tlog")
            late = max([0.0, *(float(s) for s in conditions.start_skew_s.values())])
            ground = None
            if config.autopilot == "arduplane":
                release, end, ground = _fly_ground_timed(world, fleet, plan, scenario, recorded,
                                                 config, late, progress)
            elif config.mode == "mission":
                world.set_speedup(PREPARE_SPEEDUP)
                release = _upload_timed(world, fleet, plan, config, build_missions, DENSE)
                end = release + plan.arrival_time_s + config.margin_s + late
                _start(fleet, "AUTO", config.timeout_s)
                world.set_speedup(config.speedup)
                _watch(world, end, release, plan, recorded, scenario, progress,
                       config.timeout_s)
            elif config.mode == "stream":
                release = float(math.ceil(world.sim_time
                                          + max(3.0, config.lead_wall_s * config.speedup)))
                end = release + plan.arrival_time_s + config.margin_s + late
                player = _play_streams(world, fleet, plan, scenario, release, end, config)
                _watch(world, end, release, plan, recorded, scenario, progress,
                       config.timeout_s)
                player.join(timeout=5.0)
            else:
                raise CheckError(f"mode {config.mode!r}: expected mission or stream")
            tracks = _tracks(recorded, world, release, end, scenario)
    finally:
        world.stop()
        for relay in relays:
            relay.stop()
        if config.log_dir is not None:
            write_truth_logs(world, config.log_dir)
    verdict = judge(plan, tracks, list(scenario.footprints), limits=config.limits,
                    extra={"mode": config.mode,
                           "conditions": conditions_dict(conditions, scenario.units),
                           **({} if ground is None else {"ground_timed": ground_dict(ground)})})
    return FlownRun(verdict, tracks, release, time.monotonic() - wall0, ground)


def _fly_ground_timed(world, fleet, plan: Plan, scenario, recorded, config: RunConfig,
                      late: float, progress):
    """ArduPlane as it is (`mavlink_bridge.ground_timing`, what `salvo fly` runs): transit
    missions, armed in GUIDED, held on circles through the start poses, synchronised, released
    into AUTO at the start poses and kept on time by the schedule keeper; in stream mode no
    mission, released along a GUIDED target moved on the path. Returns (release epoch [sim s],
    end [sim s], the `ground_timing.GroundTimed`)."""
    from mavlink_bridge.ground_timing import prepare
    from mavlink_bridge.mission import build_transit_mission, ground_timed_waypoints

    stream = config.mode == "stream"
    world.set_speedup(PREPARE_SPEEDUP)
    if not stream:
        fleet.upload({a.id: build_transit_mission(plan, a.id, **ground_timed_waypoints(plan))
                      for a in plan.aircraft})
    _start(fleet, "GUIDED", config.timeout_s)
    world.set_speedup(min(config.speedup, GROUND_TIMED_MAX_SPEEDUP))
    timed = prepare(fleet, plan, clock=lambda: world.sim_time, timeout_s=config.timeout_s,
                    stream=stream)
    release = timed.epoch_s
    end = release + plan.arrival_time_s + config.margin_s + late
    thread = timed.keeper.start(end)
    try:
        _watch(world, end, release, plan, recorded, scenario, progress, config.timeout_s)
    finally:
        timed.keeper.stop()
        thread.join(timeout=5.0)
    return release, end, timed


def ground_dict(ground) -> dict:
    """The ground-timed flow as report.json writes it: the release epoch [sim s] (t = 0 of
    the plan; the truth CSVs' t_s is sim time), per aircraft its release from the holding
    [s from the epoch], extra laps, fitted holding radius [m] and the keeper's commands."""
    out = {"release_epoch_sim_s": ground.epoch_s, "aircraft": {}}
    for aid, v in ground.keeper.vehicles.items():
        out["aircraft"][aid] = {
            "release_s": ground.releases_s[aid] - ground.epoch_s, "laps": ground.laps[aid],
            "holding_radius_m": ground.holdings[aid].radius_m, "commands_sent": v.sent,
            "commands_acked": v.accepted, "commands_refused": v.refused,
            "release_acked": v.release_acked_s is not None, "latency_s": v.latency_s,
            **({} if v.carrot is None else {"targets_sent": v.targets_sent,
                                             "targets_acked": v.targets_accepted,
                                             "targets_refused": v.targets_refused})}
    out["events"] = list(ground.keeper.events)
    return out


def write_truth_logs(world, log_dir: str | Path) -> list[Path]:
    """The simulator's truth per aircraft as `ID.truth.csv` in `log_dir` (atomic)."""
    from sim.world import truth_csv

    paths = []
    for v in world.vehicles:
        paths.append(Path(log_dir) / f"{v.ident}.truth.csv")
        truth_csv(paths[-1], [(v.ident, v.sysid, v.truth_rows())])
    return paths


def _upload_timed(world, fleet, plan: Plan, config: RunConfig, build_missions, options) -> float:
    """Upload missions released at a whole sim second far enough ahead; if the (verified,
    possibly retried) upload took so long that the release is about to pass, upload again
    with a release as far ahead as that upload took, and more. Returns the release [sim s]."""
    lead_wall = config.lead_wall_s
    for _ in range(4):
        release = float(math.ceil(world.sim_time + max(3.0, lead_wall * world.speedup)))
        release_utc = dt.datetime.fromtimestamp(world.epoch_utc_s + release, dt.UTC)
        t0 = time.monotonic()
        fleet.upload(build_missions(plan, release_utc=release_utc, **options))
        took = time.monotonic() - t0
        if world.sim_time < release - config.lead_wall_s * world.speedup / 2:
            return release
        lead_wall = 2.0 * took + config.lead_wall_s
    raise CheckError(f"uploads keep taking longer than the lead ({took:.1f} s wall, the last "
                     f"lead {lead_wall:.1f} s)")


def _relays(vehicle_base: int, n: int, config: RunConfig) -> list:
    """With `config.link_loss`, a seeded lossy relay (harness.linkem) in front of every vehicle:
    vehicle i sends to the relay on vehicle_base + i, which forwards to a ground port."""
    if config.link_loss <= 0:
        return []
    from harness.linkem import Impairment, Relay

    ground = free_udp_ports(n)
    return [Relay(("127.0.0.1", vehicle_base + i), ("127.0.0.1", ground + i),
                  impairment=Impairment(loss=config.link_loss), seed=i).start()
            for i in range(n)]


def _ground_urls(world, relays) -> list[tuple[str, str]]:
    """(aircraft id, the URL the ground side listens on) per vehicle."""
    urls = [(ident, url) for ident, _sysid, url, _ in world.connection_strings()]
    if not relays:
        return urls
    return [(ident, f"udpin:0.0.0.0:{relay.forward_address[1]}")
            for (ident, _), relay in zip(urls, relays, strict=True)]


def _play_streams(world, fleet, plan: Plan, scenario: Scenario, release: float, end: float,
                  config: RunConfig):
    """Stream mode: arm, GUIDED, and play every vehicle's setpoint stream on the sim clock
    from the release instant (the first setpoint releases a held vehicle)."""
    import threading

    from mavlink_bridge.player import StreamPlayer
    from mavlink_bridge.stream import build_streams

    streams = build_streams(plan, rate_hz=STREAM_RATE_HZ, kind=config.stream_kind)
    _start(fleet, "GUIDED", config.timeout_s)
    player = StreamPlayer(fleet, streams, origin=scenario.origin,
                          clock=lambda: world.sim_time, link_timeout_s=2.0,
                          preview_s=STREAM_PREVIEW_S)
    _wait_sim(world, release - STREAM_PREVIEW_S - 1.0 / STREAM_RATE_HZ, config.timeout_s)
    thread = threading.Thread(target=player.play, kwargs={"start_at": release,
                                                          "until_s": end - release},
                              name="stream-player", daemon=True)
    thread.start()
    return thread


#: simulator acceleration while missions are uploaded and started (held vehicles)
PREPARE_SPEEDUP = 0.5
#: the simulator drops sim time when it falls this far behind the wall clock [s, wall]
#: (`World.max_lag_s`): the ground side here runs on the sim clock, so it loses nothing by a
#: pause, but a catch-up burst after one (the default 0.5 s wall: 5 sim seconds flat out at
#: 10x) starves its loop — measured on paper_strike in stream mode, the process stopped for
#: 0.4 s every 1.4 s: cross-track 0.48–0.97 m at 0.5 s, 0.36–0.37 m (as unstopped) at 0.05 s
SIM_CLOCK_MAX_LAG_S = 0.05
#: fastest simulator acceleration for the ground-timed (ArduPlane) flow: its release and
#: speed commands run on the simulator's clock in this process (as the stream mode)
GROUND_TIMED_MAX_SPEEDUP = 10.0
#: setpoint rate of the stream mode [Hz]
STREAM_RATE_HZ = 10.0
#: fastest simulator acceleration for the stream mode: its player runs on the simulator's
#: clock in this process, and beyond ~10x wall-clock jitter shows in the arrival times
STREAM_MAX_SPEEDUP = 10.0
#: how far ahead of its time of validity the stream mode sends each setpoint [s] (stamped, so
#: the simulator's GUIDED mode buffers it and starts a turn in time)
STREAM_PREVIEW_S = 0.4


def conditions_dict(c: Conditions, units: str) -> dict:
    """The conditions as report.json writes them: speeds and lengths in the scenario's
    `units` and in SI, the wind's direction as the compass bearing it blows from [deg]."""
    from salvo.cli_options import from_deg
    from salvo.scenario import UNIT_TO_M

    scale = UNIT_TO_M[units]
    return {"units": units, "wind_speed": c.wind_m_s / scale, "wind_m_s": c.wind_m_s,
            "wind_from_deg": from_deg(c.wind_to_rad),
            "gust_sigma": c.gust_sigma_m_s / scale, "gust_sigma_m_s": c.gust_sigma_m_s,
            "gps_noise": c.gps_noise_m / scale, "gps_noise_m": c.gps_noise_m,
            "start_skew_s": dict(c.start_skew_s), "seed": c.seed}


def _start(fleet, mode: str, timeout_s: float) -> None:
    """Arm and switch every vehicle to `mode` together; arming is refused until each
    vehicle's navigation has converged, so retry that (wall-clock bounded)."""
    from mavlink_bridge.fleet import FleetError

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            fleet.start(mode=mode, release_by_command=False)
            return
        except FleetError as exc:
            if "ARM_DISARM" not in str(exc) or time.monotonic() > deadline:
                raise CheckError(f"start refused: {exc}") from None
            time.sleep(0.1)


def _wait_sim(world, until_s: float, timeout_s: float) -> None:
    """Wait until the sim clock reaches until_s [s]; CheckError after timeout_s wall seconds."""
    deadline = time.monotonic() + timeout_s
    while world.sim_time < until_s:
        if time.monotonic() > deadline:
            raise CheckError(f"sim time {world.sim_time:.2f} s, waited for {until_s:.2f} s: "
                             f"not reached within {timeout_s:.0f} s wall time")
        time.sleep(0.01)


def _watch(world, end_sim_s, release, plan: Plan, recorded, scenario, progress, timeout_s):
    """Wait (wall clock bounded) until the sim reaches end_sim_s, reporting progress."""
    deadline = time.monotonic() + timeout_s
    goals = {a.id: np.asarray(a.arrival_point_m) for a in plan.aircraft}
    while world.sim_time < end_sim_s:
        if time.monotonic() > deadline:
            raise CheckError(f"sim reached only {world.sim_time:.1f} s of {end_sim_s:.1f} s "
                             f"within {timeout_s:.0f} s wall time")
        if progress is not None:
            dist = {}
            for aid, pos in recorded.items():
                if pos:
                    e, nn, _ = geodetic_to_enu(scenario.origin, pos[-1].lat_e7 * 1e-7,
                                               pos[-1].lon_e7 * 1e-7)
                    dist[aid] = float(np.hypot(e - goals[aid][0], nn - goals[aid][1]))
            progress(world.sim_time - release, dist)
        time.sleep(0.05)


def _tracks(recorded, world, release, end, scenario: Scenario) -> dict[str, Track]:
    """Telemetry (GLOBAL_POSITION_INT) and truth up to sim time `end`, seconds from release,
    local ENU metres (the simulator keeps running while they are read)."""
    tracks = {}
    for idx, a in enumerate(scenario.aircraft):
        pos = sorted((p for p in recorded.get(a.id, []) if p.time_boot_s <= end),
                     key=lambda p: p.time_boot_s)
        if not pos:
            continue
        t = np.array([p.time_boot_s for p in pos]) - release
        lat = np.array([p.lat_e7 for p in pos]) * 1e-7
        lon = np.array([p.lon_e7 for p in pos]) * 1e-7
        e, nn, _ = geodetic_to_enu(scenario.origin, lat, lon)
        course = np.arctan2([p.vn_m_s for p in pos], [p.ve_m_s for p in pos])
        truth = world.truth_log(idx)
        keep = truth.t_s <= end
        tracks[a.id] = Track(t, np.asarray(e), np.asarray(nn), np.unwrap(course),
                             aircraft_id=a.id,
                             truth=StateHistory(truth.t_s[keep] - release, truth.x_m[keep],
                                                truth.y_m[keep], truth.heading_rad[keep]))
    return tracks
