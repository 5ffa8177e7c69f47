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

With --baseline REV, git revision REV's planner and salvo packages are imported beside the
working ones (as bench/sim_speed.py does) and every run of a scenario is made with both, the
order alternating, so a shared machine slows both alike: the line then adds the baseline's
figures and the median of the per-run warm ratios.
"""

from __future__ import annotations

import argparse
import importlib
import io
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from planner.plan import plan
from salvo.scenario import load_scenario, parse_scenario
from salvo.synthetic import random_city

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("planner", "salvo")


class Baseline:
    """git revision rev's planner and salvo packages beside the working ones: `call` runs a
    function with rev's modules in sys.modules (so its imports inside functions find rev's
    modules too) and puts the working ones back afterwards."""

    def __init__(self, rev: str):
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, *PACKAGES],
                                 check=True, capture_output=True).stdout
        self.where = tempfile.mkdtemp(prefix="plan-baseline-")
        with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
            tar.extractall(self.where, filter="data")
        self.modules: dict = {}
        sc = self.call(lambda: importlib.import_module("salvo.scenario"))
        self.plan = self.call(lambda: importlib.import_module("planner.plan")).plan
        self.load, self.parse = sc.load_scenario, sc.parse_scenario

    def call(self, fn, *args):
        ours = {k: sys.modules.pop(k) for k in list(sys.modules)
                if k.split(".")[0] in PACKAGES}
        sys.modules.update(self.modules)
        sys.path.insert(0, self.where)
        try:
            return fn(*args)
        finally:
            sys.path.remove(self.where)
            self.modules = {k: sys.modules.pop(k) for k in list(sys.modules)
                            if k.split(".")[0] in PACKAGES}
            sys.modules.update(ours)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenarios", nargs="*", default=["scenarios/paper_strike.toml"])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--generated", default="", help="aircraft counts, e.g. 2,5,10")
    ap.add_argument("--sweep", action="store_true", help="aircraft 1-10, keep-outs 50-2000")
    ap.add_argument("--grid", default="", help="instead of --sweep's: KEEPOUTSxAIRCRAFT,...")
    ap.add_argument("--baseline", metavar="REV", help="also run git revision REV's planner")
    args = ap.parse_args()
    importlib.import_module("planner.ocp.coordinate")  # CasADi's import is no solver's cost
    base = Baseline(args.baseline) if args.baseline else None
    if base is not None:
        base.call(importlib.import_module, "planner.ocp.coordinate")
    if args.sweep or args.grid:
        grid = [(500, n) for n in (1, 2, 5, 10)] + [(k, 3) for k in (50, 200, 500, 1000, 2000)]
        if args.grid:
            grid = [tuple(int(v) for v in g.split("x")) for g in args.grid.split(",")]
        tables = [random_city(keepouts=k, aircraft=n, seed=1) for k, n in grid]
    else:
        tables = [Path(p) for p in args.scenarios]
    tables += [random_city(keepouts=100, aircraft=int(n), seed=1, size_m=1000.0)
               for n in filter(None, args.generated.split(","))]
    for table in tables:
        versions = [lambda f, *a: f(*a)]
        functions = [(plan, load_scenario, parse_scenario)]
        if base is not None:
            versions.append(base.call)
            functions.append((base.plan, base.load, base.parse))
        cases = [(call, run, call(load, table) if isinstance(table, Path) else call(parse, table))
                 for call, (run, load, parse) in zip(versions, functions, strict=True)]
        times: list[list[float]] = [[] for _ in cases]
        results = []
        try:
            for k in range(args.runs + 2):
                for v in (range(len(cases)) if k % 2 == 0 else reversed(range(len(cases)))):
                    call, run, sc = cases[v]
                    t0 = time.perf_counter()
                    result = call(run, sc)
                    times[v].append(time.perf_counter() - t0)
                    if v == 0:
                        results = [result]
        except Exception as exc:  # either version's planning error
            sc = cases[0][2]
            print(f"{sc.name}: {len(sc.aircraft)} aircraft, {len(sc.keepouts)} keep-outs: "
                  f"failed: {exc}", flush=True)
            continue
        result, sc = results[0], cases[0][2]
        phases = sum(len(a.corridor.triangles) for a in result.aircraft)
        line = (f"{sc.name}: {len(sc.aircraft)} aircraft, {len(sc.keepouts)} keep-outs, "
                f"{phases} phases, stage {result.stage}, arrival {result.arrival_time_s:.3f} s; "
                + _figures(times[0]))
        if base is not None:
            ratio = statistics.median(a / b for a, b in zip(times[0][2:], times[1][2:],
                                                             strict=True))
            line += f"; baseline {args.baseline}: {_figures(times[1])}; warm ratio {ratio:.2f}"
        print(line, flush=True)
    if base is not None:
        shutil.rmtree(base.where, ignore_errors=True)


def _figures(times: list[float]) -> str:
    warm = times[2:]
    return (f"cold {times[0]:.3f} s, second {times[1]:.3f} s, median of {len(warm)} warm "
            f"{statistics.median(warm):.3f} s (min {min(warm):.3f}, max {max(warm):.3f})")

if __name__ == "__main__":
    main()
