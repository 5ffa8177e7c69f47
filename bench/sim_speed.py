"""Simulator speed benchmark: prints medians of repeated runs.

1. Accelerated: 3 vehicles, 50 Hz physics, default telemetry (position/attitude streams at
   10 Hz sim time, others 5 and 1 Hz) going out over UDP to bound sockets, lockstep as fast as
   possible. Reports sim seconds per wall second (target >= 200x).
2. Real time: 50 vehicles with telemetry out; reports the as-fast-as-possible factor (>= 1
   means one core keeps real time) and the CPU share used when paced at speedup 1.

Usage: python bench/sim_speed.py [--repeats N] [--sim-seconds S]
"""

from __future__ import annotations

import argparse
import math
import socket
import statistics
import time
from pathlib import Path

from salvo.scenario import load_scenario
from sim.world import World

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper_strike.toml"


def _sinks(base: int, n: int) -> list[socket.socket]:
    """Bound UDP sockets standing in for ground stations (never read: the kernel drops)."""
    socks = []
    for i in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", base + i))
        socks.append(s)
    return socks


def _world(n: int, base: int, speedup: float) -> World:
    world = World.from_scenario(load_scenario(SCENARIO), seed=1, vehicles=n, base_port=base,
                                speedup=speedup, gps_noise_m=0.5)
    world.run_for(3.0)  # converge the estimators
    for v in world.vehicles:
        v.autopilot.arm(True, force=False)
    return world


def accelerated(n: int, base: int, sim_seconds: float) -> tuple[float, float]:
    """Sim seconds per wall second, and messages sent per sim second, for one AFAP run."""
    sinks = _sinks(base, n)
    world = _world(n, base, math.inf)
    try:
        sent0 = sum(link.sent for link in world.links)
        t0 = time.perf_counter()
        world.run_for(sim_seconds)
        wall = time.perf_counter() - t0
        msgs = (sum(link.sent for link in world.links) - sent0) / sim_seconds
    finally:
        world.stop()
        for s in sinks:
            s.close()
    return sim_seconds / wall, msgs


def realtime_cpu(n: int, base: int, wall_seconds: float) -> float:
    """CPU seconds per wall second while pacing n vehicles at speedup 1."""
    sinks = _sinks(base, n)
    world = _world(n, base, 1.0)
    try:
        c0, w0 = time.process_time(), time.perf_counter()
        s0 = world.sim_time
        world.run_for(wall_seconds)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        lag = wall - (world.sim_time - s0)
    finally:
        world.stop()
        for s in sinks:
            s.close()
    return cpu / wall, lag


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sim-seconds", type=float, default=120.0)
    ap.add_argument("--base-port", type=int, default=27400)
    args = ap.parse_args()
    runs = [accelerated(3, args.base_port, args.sim_seconds) for _ in range(args.repeats)]
    fast = [r[0] for r in runs]
    print(f"3 vehicles, 50 Hz physics, 10 Hz telemetry ({runs[0][1]:.0f} msgs per sim s), AFAP: "
          f"median {statistics.median(fast):.0f}x real time "
          f"(runs: {', '.join(f'{x:.0f}' for x in fast)})")
    big = [accelerated(50, args.base_port, 10.0)[0] for _ in range(args.repeats)]
    print(f"50 vehicles, telemetry out, AFAP: median {statistics.median(big):.2f}x real time")
    cpu, lag = realtime_cpu(50, args.base_port, 10.0)
    print(f"50 vehicles paced at 1x for 10 s: CPU share {cpu:.0%} of one core, "
          f"end lag {lag * 1000:.0f} ms")


if __name__ == "__main__":
    main()
