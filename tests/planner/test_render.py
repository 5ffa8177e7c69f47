"""Figures drawn by planner.render's forked worker: the same files as drawn in-process, and
a failing worker is an error, not a silent gap."""

from __future__ import annotations

import dataclasses
import os
import time

import pytest

from planner import render


def test_forked_figures_are_the_in_process_figures(paper_plan, tmp_path, monkeypatch):
    with render.Renderer(("plan", "optimal")) as worker:
        written = worker.draw(paper_plan, tmp_path / "forked")
    assert [p.name for p in written] == ["plan.png"]  # a seed plan has no optimal figures
    monkeypatch.setattr(render, "_FORK", False)
    with render.Renderer(("plan",)) as here:
        (again,) = here.draw(paper_plan, tmp_path / "here")
    png = (tmp_path / "forked" / "plan.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert png == again.read_bytes()


def test_a_failing_worker_raises(paper_plan, tmp_path):
    broken = dataclasses.replace(paper_plan, aircraft=("not an aircraft plan",))
    with render.Renderer(("plan",)) as worker, pytest.raises(render.FigureError):
        worker.draw(broken, tmp_path)
    assert not (tmp_path / "plan.png").exists()


def test_a_worker_given_no_plan_exits_cleanly():
    worker = render.Renderer(("plan", "optimal"))
    assert worker.close() == 0


def test_leaving_without_a_plan_kills_the_worker_mid_import(monkeypatch):
    """An error while planning must not wait for the worker's matplotlib import: the worker
    (its import stood in for by a minute's sleep) is killed and reaped at once."""
    monkeypatch.setattr(render, "_warm_up", lambda: time.sleep(60))
    t0 = time.monotonic()
    with pytest.raises(RuntimeError), render.Renderer(("plan",)) as worker:
        pid = worker._worker[0]
        raise RuntimeError("planning failed")
    assert time.monotonic() - t0 < 30
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)  # already reaped
