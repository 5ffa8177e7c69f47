"""`salvo sim SCENARIO`: run simulated ArduPlane-like vehicles that speak MAVLink 2 over UDP.

Prints one line per vehicle with the string a ground station connects with, e.g.
`A1 sysid 1: udpin:0.0.0.0:14550  (MAVSDK udpin://0.0.0.0:14550)`, then the sim clock's UTC
epoch. Runs until Ctrl-C / SIGTERM (or `--duration` sim seconds), then writes the tlogs and
the truth CSV and exits 0. `--processes P` splits the vehicles over P worker processes on
one clock (`sim.world_parallel`), for more than one core.
"""

from __future__ import annotations

import argparse
import math
import signal

from salvo.errors import SalvoError

#: compass noise σ of the simulated vehicles by default [deg] (0.01 rad)
HEADING_NOISE_DEG = math.degrees(0.01)


class SimCliError(SalvoError):
    """Bad `salvo sim` option."""


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the `sim` options (value syntax and units: `salvo.cli_options`)."""
    from salvo import cli_options as opt

    parser.add_argument("scenario", nargs="?", default=None, metavar="SCENARIO",
                        help="scenario file (scenarios/*.toml)")
    parser.add_argument("--scenario", dest="scenario_option", default=None, metavar="FILE",
                        help="deprecated spelling of SCENARIO")
    parser.add_argument("--vehicles", type=opt.positive_int, default=None, metavar="N",
                        help="number of vehicles (default: one per scenario aircraft)")
    parser.add_argument("--base-port", type=opt.port, default=14550, metavar="PORT",
                        help="vehicle i uses UDP port PORT+i (default 14550)")
    parser.add_argument("--listen", action="store_true",
                        help="vehicles bind their ports (GCS connects out with udpout)")
    parser.add_argument("--speedup", type=opt.nonnegative, default=1.0, metavar="K",
                        help="sim seconds per wall second; 0 = as fast as possible (default 1)")
    parser.add_argument("--hold", action="store_true",
                        help="freeze each vehicle at its start pose until its mission "
                             "releases it (NAV_DELAY or MISSION_START)")
    opt.add_autopilot_option(parser)
    opt.add_disturbance_options(parser, random_direction=False)
    parser.add_argument("--gust-tau", type=opt.positive, default=2.0, metavar="S",
                        help="gust correlation time [s] (default 2)")
    parser.add_argument("--seed", type=opt.nonnegative_int, default=0,
                        help="disturbance seed (integer >= 0, default 0)")
    parser.add_argument("--gps-latency", type=opt.nonnegative, default=0.1, metavar="S",
                        help="GPS latency [s] (default 0.1)")
    parser.add_argument("--heading-noise", type=opt.nonnegative,
                        default=HEADING_NOISE_DEG, metavar="DEG",
                        help=f"compass noise σ [deg] (default {HEADING_NOISE_DEG:.2f})")
    parser.add_argument("--physics-hz", type=opt.positive, default=50.0, metavar="HZ",
                        help="physics rate [Hz] (default 50)")
    parser.add_argument("--duration", type=opt.positive, default=None, metavar="S",
                        help="stop after this many sim seconds [s]")
    parser.add_argument("--tlog-dir", default=None, metavar="DIR",
                        help="write one tlog per vehicle here")
    parser.add_argument("--truth-csv", default=None, metavar="FILE",
                        help="write the truth states here")
    parser.add_argument("--processes", type=opt.positive_int, default=1, metavar="P",
                        help="split the vehicles over this many processes on one clock "
                             "(default 1: all in this one)")
    parser.add_argument("--signing-key", default=None, metavar="FILE",
                        help="MAVLink 2 signing: require signed messages and sign telemetry; "
                             "FILE holds a raw 32-byte key, 64 hex digits or a passphrase "
                             "(SHA-256, as MAVProxy's 'signing setup')")


def scenario_path(args: argparse.Namespace) -> str:
    """SCENARIO, or the deprecated --scenario (not both)."""
    given = [p for p in (args.scenario, args.scenario_option) if p is not None]
    if not given:
        raise SimCliError("the following arguments are required: SCENARIO")
    if len(given) == 2 and given[0] != given[1]:
        raise SimCliError(f"SCENARIO {given[0]!r} and --scenario {given[1]!r} differ; "
                          "give SCENARIO only")
    return given[0]


def wind_spec(args: argparse.Namespace, scale_m: float):
    """--wind, --gusts, --gust-tau → WindSpec [m/s, s]; `scale_m` metres per scenario unit."""
    from sim.vehicle import WindSpec

    speed = args.wind.speed_m_s(scale_m)
    towards = args.wind.towards_rad if args.wind.from_deg is not None else 0.0
    return WindSpec(speed * math.cos(towards), speed * math.sin(towards),
                    args.gusts.si(scale_m), args.gust_tau)


def run(args: argparse.Namespace) -> int:
    """Start the world in this thread; print connection strings; stop on Ctrl-C."""
    from salvo.scenario import UNIT_TO_M, load_scenario
    from salvo.signing import load_signing_key
    from sim.world import World
    from sim.world_parallel import ProcessWorld

    key = load_signing_key(args.signing_key) if args.signing_key else None
    scenario = load_scenario(scenario_path(args))
    scale = UNIT_TO_M[scenario.units]
    wind = wind_spec(args, scale)
    speedup = math.inf if args.speedup == 0 else args.speedup
    options = dict(seed=args.seed, speedup=speedup, hold=args.hold, wind=wind,
                   gps_noise_m=args.gps_noise.si(scale), gps_latency_s=args.gps_latency,
                   heading_noise_rad=math.radians(args.heading_noise), vehicles=args.vehicles,
                   base_port=args.base_port, listen=args.listen, physics_hz=args.physics_hz,
                   tlog_dir=args.tlog_dir, signing_key=key, autopilot=args.autopilot)
    try:
        world = (World.from_scenario(scenario, **options) if args.processes == 1
                 else ProcessWorld(scenario, processes=args.processes, **options))
    except OSError as exc:
        raise SimCliError(f"cannot open UDP port near {args.base_port}: {exc.strerror or exc}") \
            from None
    for ident, sysid, url, sdk_url in world.connection_strings():
        print(f"{ident} sysid {sysid}: {url}  (MAVSDK {sdk_url})", flush=True)
    print(f"sim epoch UTC {world.epoch_utc_s:.0f} s; speedup {speedup:g}; "
          f"hold {'on' if args.hold else 'off'}; signing {'on' if key else 'off'}; "
          f"autopilot {args.autopilot}", flush=True)
    # Ctrl-C and SIGTERM stop the world; set here, as a process started with SIGINT ignored
    # (a background job of a shell without job control) would otherwise not stop on it
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: world.request_stop())
    try:
        world.run(duration_s=args.duration)
    finally:
        try:
            if args.truth_csv:
                world.write_truth_csv(args.truth_csv)
        finally:
            world.stop()
    print(f"stopped at sim time {world.sim_time:.2f} s", flush=True)
    return 0
