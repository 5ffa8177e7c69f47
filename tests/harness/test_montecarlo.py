"""Monte Carlo: seeded disturbances; a Dask LocalCluster gives the same figures as processes.

The comparison flies the idealised autopilot, whose runs are lockstep and a function of their
seed alone; the ArduPlane model's ground-timed flow runs its keeper on the wall clock (as the
stream mode does), so its figures vary by milliseconds between two runs of one seed."""

import pytest

from factories import PAPER
from harness.closedloop import RunConfig
from harness.montecarlo import Ranges, conditions_for, run_campaign
from truth_check import plan_record

RANGES = Ranges(wind_m_s=1.524, gust_max_m_s=0.3, gps_noise_m=1.0, skew_max_s=0.05)


def test_conditions_are_a_function_of_the_seed():
    a = conditions_for(3, 11, RANGES, ["A1", "A2"])
    assert a == conditions_for(3, 11, RANGES, ["A1", "A2"])
    assert a != conditions_for(4, 11, RANGES, ["A1", "A2"])
    assert a.wind_m_s == pytest.approx(1.524) and 0 <= a.gust_sigma_m_s <= 0.3
    assert all(0 <= s <= 0.05 for s in a.start_skew_s.values())


@pytest.fixture(scope="module")
def record(paper_plan):
    return plan_record(paper_plan)


def test_local_cluster_matches_local_processes(paper_plan, record, tmp_path):
    """... and keeping the logs (local runs) changes no figure; each run has its own."""
    import json
    import subprocess
    import sys
    from dataclasses import asdict, replace
    from pathlib import Path

    from pymavlink import mavutil

    from planner.planjson import plan_to_dict
    from salvo.planfile import dumps_plan_doc

    config = RunConfig(speedup=40.0, autopilot="ideal")
    local = run_campaign(PAPER, record, runs=2, seed=5, ranges=RANGES,
                         config=replace(config, log_dir=str(tmp_path)), workers=2)
    for run in ("run0000", "run0001"):
        names = sorted(p.name for p in (tmp_path / run).iterdir())
        assert names == [f"A{k}{ext}" for k in (1, 2, 3) for ext in (".tlog", ".truth.csv")]
        log = mavutil.mavlink_connection(str(tmp_path / run / "A2.tlog"))
        assert log.recv_match(type="GLOBAL_POSITION_INT") is not None
        log.close()
    plan_json = tmp_path / "plan.json"
    plan_json.write_text(dumps_plan_doc(plan_to_dict(paper_plan)))
    child = subprocess.run(
        [sys.executable, str(Path(__file__).with_name("dask_campaign.py")), str(PAPER),
         str(plan_json), json.dumps(asdict(RANGES)), "5", "2", str(config.speedup)],
        capture_output=True, text=True, timeout=600)
    assert child.returncode == 0, child.stderr[-3000:]
    dask = json.loads(child.stdout.strip().splitlines()[-1])
    assert [r["index"] for r in dask["runs"]] == [0, 1]
    assert json.loads(json.dumps(local.to_dict())) == dask
    assert all(r.infrastructure_error is None for r in local.runs)
