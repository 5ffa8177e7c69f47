"""A Monte Carlo campaign on a Dask LocalCluster, run by test_montecarlo in a fresh interpreter:
dask leaves a thread behind in the process that used it, and a process with threads forks no
workers (planner.ocp.parallel), which later tests rely on.

    python dask_campaign.py SCENARIO PLAN_JSON RANGES_JSON SEED RUNS SPEEDUP → campaign JSON
"""

from __future__ import annotations

import json
import sys

from distributed import LocalCluster

from harness.closedloop import RunConfig
from harness.montecarlo import Ranges, run_campaign
from salvo.planfile import load_plan


def main(scenario: str, plan_json: str, ranges_json: str, seed: str, runs: str,
         speedup: str) -> None:
    ranges = Ranges(**json.loads(ranges_json))
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        campaign = run_campaign(scenario, load_plan(plan_json), runs=int(runs), seed=int(seed),
                                ranges=ranges, config=RunConfig(speedup=float(speedup),
                                                                autopilot="ideal"),
                                cluster=cluster)
    print(json.dumps(campaign.to_dict()))


if __name__ == "__main__":
    main(*sys.argv[1:])
