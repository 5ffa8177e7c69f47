"""Monte Carlo: seeded disturbances; a Dask LocalCluster gives the same figures as processes."""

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


def test_local_cluster_matches_local_processes(record, tmp_path):
    """... and keeping the logs (local runs) changes no figure; each run has its own."""
    from dataclasses import replace

    from distributed import LocalCluster
    from pymavlink import mavutil

    config = RunConfig(speedup=40.0)
    local = run_campaign(PAPER, record, runs=2, seed=5, ranges=RANGES,
                         config=replace(config, log_dir=str(tmp_path)), workers=2)
    for run in ("run0000", "run0001"):
        names = sorted(p.name for p in (tmp_path / run).iterdir())
        assert names == [f"A{k}{ext}" for k in (1, 2, 3) for ext in (".tlog", ".truth.csv")]
        log = mavutil.mavlink_connection(str(tmp_path / run / "A2.tlog"))
        assert log.recv_match(type="GLOBAL_POSITION_INT") is not None
        log.close()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        dask = run_campaign(PAPER, record, runs=2, seed=5, ranges=RANGES, config=config,
                            cluster=cluster)
    assert [r.index for r in dask.runs] == [0, 1]
    assert local.to_dict() == dask.to_dict()
    assert all(r.infrastructure_error is None for r in local.runs)
