"""Whole `salvo plan` pipeline timing: heuristic + OCP 1 + OCP 2 for every aircraft.

Prints the first (cold: includes building the CasADi solvers) run, then the median of --runs
runs in the same process after it (warm: solvers cached per NLP structure).

    python bench/plan_full.py [scenario.toml ...] [--runs 5] [--generated 2,5,10]

With --generated, also a seeded generated city (100 keep-outs, 1 km square) with each given
number of aircraft, to show how the time grows with aircraft count and corridor length
(phases).
"""

from __future__ import annotations

import argparse
import statistics
import time

from planner.plan import plan
from salvo.scenario import load_scenario, parse_scenario
from salvo.synthetic import random_city


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenarios", nargs="*", default=["scenarios/paper_strike.toml"])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--generated", default="", help="aircraft counts, e.g. 2,5,10")
    args = ap.parse_args()
    cases = [load_scenario(path) for path in args.scenarios]
    cases += [parse_scenario(random_city(keepouts=100, aircraft=int(n), seed=1,
                                         size_m=1000.0))
              for n in filter(None, args.generated.split(","))]
    for sc in cases:
        times = []
        for _ in range(args.runs + 1):
            t0 = time.perf_counter()
            result = plan(sc)
            times.append(time.perf_counter() - t0)
        phases = sum(len(a.corridor.triangles) for a in result.aircraft)
        print(f"{sc.name}: {len(sc.aircraft)} aircraft, {phases} phases, stage {result.stage}, "
              f"arrival {result.arrival_time_s:.3f} s; cold {times[0]:.3f} s, median of "
              f"{args.runs} warm {statistics.median(times[1:]):.3f} s "
              f"(min {min(times[1:]):.3f}, max {max(times[1:]):.3f})")


if __name__ == "__main__":
    main()
