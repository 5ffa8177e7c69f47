"""`salvo sim`: run simulated ArduPlane-like vehicles that speak MAVLink 2 over UDP.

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


class SimCliError(SalvoError):
    """Bad `salvo sim` option."""


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the `sim` options."""
    parser.add_argument("--scenario", required=True, help="scenario TOML file")
    parser.add_argument("--vehicles", type=int, default=None,
                        help="number of vehicles (default: one per scenario aircraft)")
    parser.add_argument("--base-port", type=int, default=14550,
                        help="vehicle i uses UDP port BASE+i (default 14550)")
    parser.add_argument("--listen", action="store_true",
                        help="vehicles bind their ports (GCS connects out with udpout)")
    parser.add_argument("--speedup", type=float, default=1.0,
                        help="sim seconds per wall second; 0 = as fast as possible")
    parser.add_argument("--hold", action="store_true",
                        help="freeze each vehicle at its start pose until its mission "
                             "releases it (NAV_DELAY or MISSION_START)")
    parser.add_argument("--wind", default="0,0",
                        help="E,N[,GUST_SIGMA[,GUST_TAU]] steady wind and gusts [m/s, s]")
    parser.add_argument("--seed", type=int, default=0, help="disturbance seed")
    parser.add_argument("--gps-noise", type=float, default=0.5, help="GPS 1-sigma [m]")
    parser.add_argument("--gps-latency", type=float, default=0.1, help="GPS latency [s]")
    parser.add_argument("--heading-noise", type=float, default=0.01,
                        help="compass 1-sigma [rad]")
    parser.add_argument("--physics-hz", type=float, default=50.0, help="physics rate [Hz]")
    parser.add_argument("--duration", type=float, default=None,
                        help="stop after this many sim seconds")
    parser.add_argument("--tlog-dir", default=None, help="write one tlog per vehicle here")
    parser.add_argument("--truth-csv", default=None, help="write the truth states here")
    parser.add_argument("--processes", type=int, default=1,
                        help="split the vehicles over this many processes on one clock "
                             "(default 1: all in this one)")
    parser.add_argument("--signing-key", default=None, metavar="FILE",
                        help="MAVLink 2 signing: require signed messages and sign telemetry; "
                             "FILE holds a raw 32-byte key, 64 hex digits or a passphrase "
                             "(SHA-256, as MAVProxy's 'signing setup')")


def parse_wind(text: str):
    """'E,N[,SIGMA[,TAU]]' → WindSpec."""
    from sim.vehicle import WindSpec

    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise SimCliError(f"--wind {text!r}: expected E,N[,GUST_SIGMA[,GUST_TAU]] numbers") \
            from None
    if not 2 <= len(values) <= 4 or not all(math.isfinite(v) for v in values):
        raise SimCliError(f"--wind {text!r}: expected 2 to 4 finite numbers")
    spec = WindSpec(*values)
    if spec.gust_sigma_m_s < 0 or spec.gust_tau_s <= 0:
        raise SimCliError(f"--wind {text!r}: gust sigma must be >= 0 and tau > 0")
    return spec


def run(args: argparse.Namespace) -> int:
    """Start the world in this thread; print connection strings; stop on Ctrl-C."""
    from salvo.scenario import load_scenario
    from salvo.signing import load_signing_key
    from sim.world import World
    from sim.world_parallel import ProcessWorld

    wind = parse_wind(args.wind)
    key = load_signing_key(args.signing_key) if args.signing_key else None
    scenario = load_scenario(args.scenario)
    speedup = math.inf if args.speedup == 0 else args.speedup
    options = dict(seed=args.seed, speedup=speedup, hold=args.hold, wind=wind,
                   gps_noise_m=args.gps_noise, gps_latency_s=args.gps_latency,
                   heading_noise_rad=args.heading_noise, vehicles=args.vehicles,
                   base_port=args.base_port, listen=args.listen, physics_hz=args.physics_hz,
                   tlog_dir=args.tlog_dir, signing_key=key)
    try:
        world = (World.from_scenario(scenario, **options) if args.processes == 1
                 else ProcessWorld(scenario, processes=args.processes, **options))
    except OSError as exc:
        raise SimCliError(f"cannot open UDP port near {args.base_port}: {exc.strerror or exc}") \
            from None
    for ident, sysid, url, sdk_url in world.connection_strings():
        print(f"{ident} sysid {sysid}: {url}  (MAVSDK {sdk_url})", flush=True)
    print(f"sim epoch UTC {world.epoch_utc_s:.0f} s; speedup {speedup:g}; "
          f"hold {'on' if args.hold else 'off'}; signing {'on' if key else 'off'}", flush=True)
    signal.signal(signal.SIGTERM, lambda *_: world.request_stop())
    try:
        world.run(duration_s=args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        try:
            if args.truth_csv:
                world.write_truth_csv(args.truth_csv)
        finally:
            world.stop()
    print(f"stopped at sim time {world.sim_time:.2f} s", flush=True)
    return 0
