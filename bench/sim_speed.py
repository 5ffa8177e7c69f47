"""Simulator speed benchmark: prints medians of repeated runs.

1. Accelerated: 3 vehicles, 50 Hz physics, default telemetry (position/attitude streams at
   10 Hz sim time, others 5 and 1 Hz) going out over UDP to bound sockets, lockstep as fast as
   possible. Reports sim seconds per wall second (target >= 200x), the cost per vehicle and
   physics step [µs] and how much of it is telemetry (the same run without sockets).
2. The same 3 vehicles split over 2 worker processes on one clock (`ProcessWorld`, for a
   machine with 2 cores; working tree only), with the ratio to the one-process figure.
3. Real time: 50 vehicles with telemetry out; reports the as-fast-as-possible factor (>= 1
   means one core keeps real time) and the CPU share used when paced at speedup 1.

With `--baseline REV` the simulator package of git revision REV is imported next to the
working one and every repeat runs both back to back (order alternating), so a shared, noisy
machine slows both alike: each figure is then reported with the baseline's and the median of
the per-repeat ratios.

With `--autopilot MODEL` the working tree's vehicles fly that autopilot model ("arduplane",
the simulator's default, or "ideal"); a baseline flies its own default (so `--baseline
04a9044`, whose default was the ideal model, is the ArduPlane model's speed against that
autopilot in the same run).

Usage: python bench/sim_speed.py [--repeats N] [--sim-seconds S] [--baseline REV]
       [--autopilot MODEL]
"""

from __future__ import annotations

import argparse
import importlib
import io
import math
import socket
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from salvo.cli_options import AUTOPILOT_MODELS, DEFAULT_AUTOPILOT
from salvo.scenario import load_scenario
from sim.world import World
from sim.world_parallel import ProcessWorld

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_strike.toml"
PHYSICS_HZ = 50.0


def _sinks(base: int, n: int) -> list[socket.socket]:
    """Bound UDP sockets standing in for ground stations (never read: the kernel drops)."""
    socks = []
    for i in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", base + i))
        socks.append(s)
    return socks


def _world(world_cls: type[World], n: int, base: int, speedup: float, *,
           telemetry: bool = True) -> World:
    world = world_cls.from_scenario(load_scenario(SCENARIO), seed=1, vehicles=n, base_port=base,
                                    speedup=speedup, gps_noise_m=0.5, physics_hz=PHYSICS_HZ,
                                    telemetry=telemetry)
    world.run_for(3.0)  # converge the estimators
    for v in world.vehicles:
        v.autopilot.arm(True, force=False)
    return world


def accelerated(world_cls: type[World], n: int, base: int, sim_seconds: float, *,
                telemetry: bool = True) -> tuple[float, float]:
    """Sim seconds per wall second, and messages sent per sim second, for one AFAP run."""
    sinks = _sinks(base, n) if telemetry else []
    world = _world(world_cls, n, base, math.inf, telemetry=telemetry)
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


def accelerated_split(n: int, base: int, sim_seconds: float, processes: int) -> float:
    """Sim seconds per wall second of n vehicles in `processes` workers, as fast as possible
    (the vehicles loiter unarmed: arming changes nothing they fly there)."""
    sinks = _sinks(base, n)
    world = ProcessWorld(load_scenario(SCENARIO), processes=processes, seed=1, vehicles=n,
                         base_port=base, speedup=math.inf, gps_noise_m=0.5,
                         physics_hz=PHYSICS_HZ)
    try:
        world.run_for(3.0)
        t0 = time.perf_counter()
        world.run_for(sim_seconds)
        return sim_seconds / (time.perf_counter() - t0)
    finally:
        world.stop()
        for s in sinks:
            s.close()


def realtime_cpu(world_cls: type[World], n: int, base: int,
                 wall_seconds: float) -> tuple[float, float]:
    """CPU seconds per wall second while pacing n vehicles at speedup 1, and the end lag [s]."""
    sinks = _sinks(base, n)
    world = _world(world_cls, n, base, 1.0)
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


def baseline_world(rev: str) -> type[World]:
    """The `World` class of the sim package as of git revision `rev`, imported beside the
    working one (its modules are swapped out of `sys.modules` again afterwards)."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "sim"], check=True,
                             capture_output=True).stdout
    where = tempfile.mkdtemp(prefix="sim-baseline-")
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(where, filter="data")
    ours = {k: sys.modules.pop(k) for k in list(sys.modules) if k.split(".")[0] == "sim"}
    sys.path.insert(0, where)
    try:
        return importlib.import_module("sim.world").World
    finally:
        sys.path.remove(where)
        for k in [k for k in sys.modules if k.split(".")[0] == "sim"]:
            del sys.modules[k]
        sys.modules.update(ours)


def _compare(measure: Callable[[type[World]], float], repeats: int,
             base_cls: type[World] | None,
             work: type[World] = World) -> tuple[list[float], list[float]]:
    """`measure` for the working World (`work`) and (order alternating) the baseline's, per
    repeat."""
    ours, theirs = [], []
    for k in range(repeats):
        if base_cls is not None and k % 2:
            theirs.append(measure(base_cls))
        ours.append(measure(work))
        if base_cls is not None and not k % 2:
            theirs.append(measure(base_cls))
    return ours, theirs


def _report(label: str, unit: str, ours: list[float], theirs: list[float], rev: str | None,
            fmt: str = ".0f") -> None:
    line = (f"{label}: median {statistics.median(ours):{fmt}}{unit} "
            f"(runs: {', '.join(f'{x:{fmt}}' for x in ours)})")
    if theirs:
        ratio = statistics.median(a / b for a, b in zip(ours, theirs, strict=True))
        line += (f"; baseline {rev} {statistics.median(theirs):{fmt}}{unit}, "
                 f"ratio {ratio:.2f}")
    print(line)


def with_autopilot(model: str) -> type[World]:
    """World whose vehicles fly autopilot `model`."""

    class ModelWorld(World):
        @classmethod
        def from_scenario(cls, scenario, **options):
            return super().from_scenario(scenario, autopilot=model, **options)

    return ModelWorld


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sim-seconds", type=float, default=120.0)
    ap.add_argument("--base-port", type=int, default=27400)
    ap.add_argument("--baseline", metavar="REV", help="also run git revision REV's sim/")
    ap.add_argument("--autopilot", choices=AUTOPILOT_MODELS, default=DEFAULT_AUTOPILOT,
                    help="autopilot model of the working tree's vehicles (default "
                         f"{DEFAULT_AUTOPILOT})")
    args = ap.parse_args()
    work = with_autopilot(args.autopilot)
    rev = args.baseline
    base_cls = baseline_world(rev) if rev else None
    port, secs = args.base_port, args.sim_seconds

    msgs = accelerated(work, 3, port, 10.0)[1]
    fast = _compare(lambda cls: accelerated(cls, 3, port, secs)[0], args.repeats, base_cls, work)
    _report(f"3 vehicles, {PHYSICS_HZ:.0f} Hz physics, 10 Hz telemetry ({msgs:.0f} msgs per "
            "sim s), AFAP", "x real time", *fast, rev)
    quiet = _compare(lambda cls: accelerated(cls, 3, port, secs, telemetry=False)[0],
                     args.repeats, base_cls, work)
    per_step = [[1e6 / (x * PHYSICS_HZ * 3) for x in runs] for runs in fast]
    per_quiet = [[1e6 / (x * PHYSICS_HZ * 3) for x in runs] for runs in quiet]
    _report("  per vehicle and physics step, with telemetry", " µs", *per_step, rev)
    _report("  per vehicle and physics step, no sockets", " µs", *per_quiet, rev)
    split = [accelerated_split(3, port, secs, 2) for _ in range(args.repeats)]
    ratio = statistics.median(split) / statistics.median(fast[0])
    print(f"3 vehicles in 2 processes (ProcessWorld), AFAP: median "
          f"{statistics.median(split):.0f}x real time (runs: "
          f"{', '.join(f'{x:.0f}' for x in split)}); {ratio:.2f} times one process")
    big = _compare(lambda cls: accelerated(cls, 50, port, 10.0)[0], args.repeats, base_cls, work)
    _report("50 vehicles, telemetry out, AFAP", "x real time", *big, rev, fmt=".2f")
    for cls, name in [(work, "working tree")] + ([(base_cls, rev)] if base_cls else []):
        cpu, lag = realtime_cpu(cls, 50, port, 10.0)
        print(f"50 vehicles paced at 1x for 10 s ({name}): CPU share {cpu:.0%} of one core, "
              f"end lag {lag * 1000:.0f} ms")


if __name__ == "__main__":
    main()
