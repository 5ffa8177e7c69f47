"""planner.ocp.parallel: forked solves give what the same calls give here, in order, and a
worker's failure is raised, not lost."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from factories import PAPER
from planner.ocp.parallel import background, fork_map


def test_results_come_back_in_item_order_from_other_processes():
    items = list(range(7))
    out = fork_map(lambda k: (k * k, os.getpid()), items, max_workers=3)
    assert [v for v, _ in out] == [k * k for k in items]
    pids = {pid for _, pid in out}
    assert os.getpid() not in pids and len(pids) == 3


@pytest.mark.parametrize(("items", "processes"), [(3, 3), (4, 4), (5, 2), (10, 2)])
def test_a_few_items_get_a_process_each_more_one_per_cpu(monkeypatch, items, processes):
    """Two CPUs: up to OVERSUBSCRIBE × 2 = 4 items one process each, more on two."""
    monkeypatch.setenv("SALVO_WORKERS", "2")
    pids = {pid for pid in fork_map(lambda k: os.getpid(), list(range(items)))}
    assert os.getpid() not in pids and len(pids) == processes


def test_with_costs_the_costliest_item_runs_alone(monkeypatch):
    """Two CPUs, three items, one costlier than the other two together: it gets a process
    of its own and the two share the other (not a process each, where it would share a CPU
    with them until they end); results still in item order."""
    monkeypatch.setenv("SALVO_WORKERS", "2")
    out = fork_map(lambda k: (k, os.getpid()), [0, 1, 2], costs=[1.0, 5.0, 2.0])
    assert [k for k, _ in out] == [0, 1, 2]
    pid = {k: p for k, p in out}
    assert pid[0] == pid[2] != pid[1] and os.getpid() not in pid.values()


def test_longest_first_balances_the_processes():
    """Greedy longest-first: each item to the least loaded process."""
    from planner.ocp.parallel import _longest_first

    assert _longest_first([3, 3, 2, 2, 2], 2) == [[0, 2, 4], [1, 3]]
    assert _longest_first([47, 35, 29], 2) == [[0], [1, 2]]
    assert _longest_first([1, 1, 1], 3) == [[0], [1], [2]]


def test_background_work_of_a_worker_is_done_when_fork_map_returns(tmp_path):
    """In a worker, `background` runs its call in another process while the worker goes on
    (the worker returns before the call ends), yet fork_map returns only once it has ended."""

    def slow_write(path):
        time.sleep(0.3)
        path.write_text(str(os.getpid()))

    def job(k):
        background(slow_write, tmp_path / f"{k}.txt")
        return os.getpid(), (tmp_path / f"{k}.txt").exists()

    out = fork_map(job, [0, 1], max_workers=2)
    for k, (worker, written_then) in enumerate(out):
        assert not written_then  # the worker did not wait for it there
        writer = int((tmp_path / f"{k}.txt").read_text())
        assert writer not in (worker, os.getpid())


def test_background_outside_a_worker_runs_at_once(tmp_path):
    background(lambda path: path.write_text("now"), tmp_path / "x.txt")
    assert (tmp_path / "x.txt").read_text() == "now"


def test_salvo_workers_1_forks_nothing(monkeypatch):
    monkeypatch.setenv("SALVO_WORKERS", "1")
    assert fork_map(lambda k: os.getpid(), [1, 2, 3]) == [os.getpid()] * 3


def test_one_worker_runs_here():
    assert fork_map(lambda k: os.getpid(), [1, 2], max_workers=1) == [os.getpid()] * 2


def test_a_worker_exception_is_raised_with_its_traceback():
    def fail(k):
        if k == 2:
            raise ValueError("bad item 2")
        return k

    with pytest.raises(RuntimeError, match="bad item 2"):
        fork_map(fail, [1, 2, 3], max_workers=2)


@pytest.mark.parametrize("margin", ["0", "0.3"])  # 0.3: fixed-time transits in workers too
def test_parallel_plan_is_byte_identical_to_the_serial_one(tmp_path, margin):
    """The optimal stage with worker processes and without (SALVO_WORKERS=1)."""
    docs = []
    for n in ("2", "1"):
        out = tmp_path / n
        proc = subprocess.run([sys.executable, "-m", "harness.cli", "plan", str(PAPER), "-o",
                               str(out), "--no-figures", "--margin", margin],
                              capture_output=True, text=True,
                              env={**os.environ, "SALVO_WORKERS": n}, timeout=600)
        assert proc.returncode == 0, proc.stderr
        docs.append((out / "plan.json").read_bytes())
    assert docs[0] == docs[1]


def test_a_process_running_threads_does_not_fork():
    import threading

    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert fork_map(lambda k: os.getpid(), [1, 2], max_workers=2) == [os.getpid()] * 2
    finally:
        stop.set()
        other.join()


def test_solvers_workers_built_are_built_here_before_the_next_plan(monkeypatch, paper_scenario):
    """A re-planning process forks warm workers: the transit and orbit solvers the last
    plan's workers built are built here first, so the next plan's workers build none."""
    from planner.ocp import collocation, coordinate, orbit_nlp
    from planner.plan import plan

    monkeypatch.setenv("SALVO_WORKERS", "2")
    monkeypatch.setattr(coordinate, "_PENDING", [])
    orbit_nlp._orbit_solver.cache_clear()
    collocation._solver.cache_clear()
    plan(paper_scenario)
    built = list(coordinate._PENDING)
    kinds = {build for build, _ in built}
    assert kinds == {collocation.solver_for, orbit_nlp.solver_for}  # both kinds, in workers
    orbits_before = len(orbit_nlp.BUILT)
    plan(paper_scenario)
    assert coordinate._PENDING == []  # the second plan's workers built nothing
    assert set(orbit_nlp.BUILT[orbits_before:]) == {args for build, args in built
                                                   if build is orbit_nlp.solver_for}
