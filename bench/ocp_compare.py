"""The paper's central claim, measured: barycentric transit OCP vs the same OCP in Cartesian
coordinates with the keep-outs as smooth nonlinear exclusion constraints.

Same problems (paper_strike's transits, minimum time), same solver and options, same guess,
same phases and nodes. Prints per aircraft: solve time (median of --runs after a warm-up),
iterations, success (IPOPT converged and the path is clear of every keep-out), and the ratio.

    python bench/ocp_compare.py [scenario.toml] [--runs 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

from planner.ocp.check import check
from planner.ocp.collocation import intervals_for, solve_transit
from planner.ocp.problem import cartesian_space, transit_problem
from planner.plan import plan_heuristic
from salvo.scenario import load_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenario", nargs="?", default="scenarios/paper_strike.toml")
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    heuristic = plan_heuristic(sc)
    print(f"{'aircraft':<9}{'form':<13}{'phases':>7}{'median [s]':>12}{'iters':>7}"
          f"{'T [s]':>9}  ok")
    totals = {"barycentric": [0.0, 0], "cartesian": [0.0, 0]}
    for a in heuristic.aircraft:
        pb = transit_problem(a.aircraft, a.corridor, a.seed, sc.limits, mesh=heuristic.mesh)
        intervals = intervals_for(pb)
        space = cartesian_space(sc, pb.corridor, near_m=3 * sc.limits.min_turn_radius_m)
        # the same fixed-time start as the planner (from the flyable guess), then min time
        feasible = solve_transit(pb, intervals=intervals,
                                 transit_time_s=float(pb.guess.t_s[-1]))
        row = {}
        for form, kw in (("barycentric", {}), ("cartesian", {"space": space})):
            warm = solve_transit(pb, intervals=intervals, transit_time_s=float(
                pb.guess.t_s[-1]), **kw) if kw else feasible
            times = []
            for _ in range(args.runs + 1):
                t0 = time.perf_counter()
                sol = solve_transit(pb, warm=warm, **kw)
                times.append(time.perf_counter() - t0)
            report, _ = check(sol, sc.limits, keepouts=sc.keepout_union)
            ok = sol.ok and report.clear_of_keepouts
            med = statistics.median(times[1:])
            row[form] = med
            totals[form][0] += med
            totals[form][1] += ok
            print(f"{a.aircraft.id:<9}{form:<13}{pb.phases:>7}{med:>12.4f}{sol.iterations:>7}"
                  f"{sol.duration_s:>9.2f}  {'yes' if ok else 'NO'} ({sol.ipopt_status})")
        ratio = row["cartesian"] / row["barycentric"]
        print(f"{'':<9}ratio cartesian / barycentric = {ratio:.1f}x")
    b, c = totals["barycentric"], totals["cartesian"]
    n = len(heuristic.aircraft)
    print(f"total: barycentric {b[0]:.3f} s ({b[1]}/{n} ok), cartesian {c[0]:.3f} s "
          f"({c[1]}/{n} ok), ratio {c[0] / b[0]:.1f}x")


if __name__ == "__main__":
    main()
