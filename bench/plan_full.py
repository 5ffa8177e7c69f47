"""Whole `salvo plan` pipeline timing: heuristic + OCP 1 + OCP 2 for every aircraft.

Prints the first run (cold: includes building the CasADi solvers, in the worker processes
that solve the aircraft side by side), the second (it builds here what the workers built,
so that later workers start warm), then the median of --runs runs after them (warm: solvers
cached per NLP structure).

    python bench/plan_full.py [scenario.toml ...] [--runs 5] [--generated 2,5,10]

With --generated, also a seeded generated city (100 keep-outs, 1 km square) with each given
number of aircraft, to show how the time grows with aircraft count and corridor length
(phases). With --sweep, the cost growth: generated 2 km cities (salvo.synthetic.random_city,
seed 1) with 1, 2, 5, 10 aircraft among 500 keep-outs, and 50, 200, 500, 1000, 2000 keep-outs
(as many as fit) for 3 aircraft; each line then gives the cold and the warm time.
"""

from __future__ import annotations

import argparse
import statistics
import time

from planner.plan import plan
from salvo.errors import SalvoError
from salvo.scenario import load_scenario, parse_scenario
from salvo.synthetic import random_city


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenarios", nargs="*", default=["scenarios/paper_strike.toml"])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--generated", default="", help="aircraft counts, e.g. 2,5,10")
    ap.add_argument("--sweep", action="store_true", help="aircraft 1-10, keep-outs 50-2000")
    ap.add_argument("--grid", default="", help="instead of --sweep's: KEEPOUTSxAIRCRAFT,...")
    args = ap.parse_args()
    if args.sweep or args.grid:
        grid = [(500, n) for n in (1, 2, 5, 10)] + [(k, 3) for k in (50, 200, 500, 1000, 2000)]
        if args.grid:
            grid = [tuple(int(v) for v in g.split("x")) for g in args.grid.split(",")]
        cases = [parse_scenario(random_city(keepouts=k, aircraft=n, seed=1)) for k, n in grid]
    else:
        cases = [load_scenario(path) for path in args.scenarios]
    cases += [parse_scenario(random_city(keepouts=100, aircraft=int(n), seed=1,
                                         size_m=1000.0))
              for n in filter(None, args.generated.split(","))]
    for sc in cases:
        times = []
        try:
            for _ in range(args.runs + 2):
                t0 = time.perf_counter()
                result = plan(sc)
                times.append(time.perf_counter() - t0)
        except SalvoError as exc:
            print(f"{sc.name}: {len(sc.aircraft)} aircraft, {len(sc.keepouts)} keep-outs: "
                  f"failed after {sum(times):.1f} s: {exc}")
            continue
        phases = sum(len(a.corridor.triangles) for a in result.aircraft)
        warm = times[2:]
        print(f"{sc.name}: {len(sc.aircraft)} aircraft, {len(sc.keepouts)} keep-outs, "
              f"{phases} phases, stage {result.stage}, "
              f"arrival {result.arrival_time_s:.3f} s; cold {times[0]:.3f} s, second "
              f"{times[1]:.3f} s, median of {len(warm)} warm {statistics.median(warm):.3f} s "
              f"(min {min(warm):.3f}, max {max(warm):.3f})", flush=True)

if __name__ == "__main__":
    main()
