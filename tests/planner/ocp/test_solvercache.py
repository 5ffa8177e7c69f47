"""The solver cache on disk: a loaded solver plans byte for byte what a built one plans; a
file that does not load is built anew; `off` keeps nothing; the folder stays under its cap."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from planner.ocp import collocation, coordinate, solvercache
from planner.plan import plan
from planner.planjson import dumps_plan


@pytest.fixture()
def fresh(monkeypatch, tmp_path):
    """An empty cache folder, and no solver cached or pending (built by workers of earlier
    tests) in this process."""
    monkeypatch.setenv("SALVO_SOLVER_CACHE", str(tmp_path / "solvers"))
    monkeypatch.setenv("SALVO_WORKERS", "1")
    monkeypatch.setattr(coordinate, "_PENDING", [])
    collocation._solver.cache_clear()
    yield tmp_path / "solvers"
    collocation._solver.cache_clear()


def test_loaded_solvers_plan_the_same_bytes(fresh, paper_scenario):
    built = dumps_plan(plan(paper_scenario))
    files = sorted(fresh.glob("*.npz"))
    assert files, "nothing was stored"
    collocation._solver.cache_clear()
    before = len(solvercache.LOADED)
    loaded = dumps_plan(plan(paper_scenario))
    assert sorted(solvercache.LOADED[before:]) == [p.name for p in files]  # none built
    assert sorted(fresh.glob("*.npz")) == files
    assert loaded == built


def test_a_loaded_layout_is_the_built_one_field_by_field(fresh):
    structure = collocation.Structure((3, 1, 5))
    _, built = collocation.solver_for(structure)
    collocation._solver.cache_clear()
    before = len(solvercache.LOADED)
    _, loaded = collocation.solver_for(structure)
    assert len(solvercache.LOADED) == before + 1
    for f in fields(built):
        a, b = getattr(built, f.name), getattr(loaded, f.name)
        if isinstance(a, tuple):
            assert isinstance(b, tuple) and len(b) == len(a) == 3, f.name
            for x, y in zip(a, b, strict=True):
                assert x.shape == y.shape and x.dtype == y.dtype, f.name
                assert np.array_equal(x, y), f.name
        else:
            assert type(b) is type(a) and np.array_equal(a, b), f.name


def test_an_unreadable_file_is_built_anew(fresh):
    structure = collocation.Structure((3, 4))
    solver, layout = collocation.solver_for(structure)
    (path,) = fresh.glob("*.npz")
    path.write_bytes(b"not a solver")
    collocation._solver.cache_clear()
    before = len(solvercache.LOADED)
    again, layout2 = collocation.solver_for(structure)
    assert solvercache.LOADED[before:] == []  # built, not loaded
    assert np.array_equal(layout2.defect_rows, layout.defect_rows)
    collocation._solver.cache_clear()
    collocation.solver_for(structure)  # the replaced file loads
    assert solvercache.LOADED[-1] == path.name


def test_off_keeps_nothing(monkeypatch, tmp_path):
    monkeypatch.setenv("SALVO_SOLVER_CACHE", "off")
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    collocation._solver.cache_clear()
    collocation.solver_for(collocation.Structure((2, 2)))
    collocation._solver.cache_clear()
    assert list(tmp_path.rglob("*")) == []


def test_the_least_recently_used_go_first(tmp_path):
    import os

    for k in range(5):
        p = tmp_path / f"{k}.npz"
        p.write_bytes(b"x" * 100)
        os.utime(p, (1000 + k, 1000 + k))
    solvercache._prune(tmp_path, cap_bytes=250)
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == ["3.npz", "4.npz"]
