"""Figures drawn by planner.render's forked worker: the same files as drawn in-process, and
a failing worker is an error, not a silent gap."""

from __future__ import annotations

import dataclasses
import io
import os
import pickle
import time

import pytest

from planner import render


def test_forked_figures_are_the_in_process_figures(paper_plan, tmp_path, monkeypatch):
    with render.Renderer(("plan", "optimal")) as worker:
        written = worker.draw(paper_plan, tmp_path / "seed")
    assert [p.name for p in written] == ["plan.png"]  # a seed plan has no optimal figures
    as_optimal = dataclasses.replace(paper_plan, stage="optimal")  # seed trajectories
    with render.Renderer(("plan", "optimal")) as worker:
        worker.share(paper_plan.scenario)
        worker.preview(paper_plan.scenario, paper_plan.mesh)  # the map, before the plan
        time.sleep(0.5)
        forked = worker.draw(as_optimal, tmp_path / "forked")
    monkeypatch.setattr(render, "_FORK", False)
    with render.Renderer(("plan", "optimal")) as here:
        again = here.draw(as_optimal, tmp_path / "here")
    names = ["plan.png", "paths.png", "controls.png", "states.png"]
    assert [p.name for p in forked] == [p.name for p in again] == names
    for a, b in zip(forked, again, strict=True):
        png = a.read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
        assert png == b.read_bytes(), a.name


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


def test_a_figure_failing_in_a_sibling_raises(paper_plan, tmp_path, monkeypatch):
    """Each figure after the first is drawn by its own forked sibling: one that fails there
    (here controls.png) fails the whole, while the others are still written (the seed
    plan's trajectories stand in for optimal ones)."""
    as_optimal = dataclasses.replace(paper_plan, stage="optimal")
    draw_figure = render._draw_figure

    def failing(name, plan, out, *drawn):
        if name == "controls":
            raise RuntimeError("no controls today")
        return draw_figure(name, plan, out, *drawn)

    monkeypatch.setattr(render, "_draw_figure", failing)
    with render.Renderer(("plan", "optimal")) as worker, pytest.raises(render.FigureError):
        worker.draw(as_optimal, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paths.png", "plan.png", "states.png"]


def test_the_scenario_goes_to_the_worker_by_reference(paper_plan):
    """Once the worker holds the scenario (`share`), its geometries are sent as references
    to the worker's copy, not pickled again."""
    sc = paper_plan.scenario
    shared = render._shared(sc)
    buf = io.BytesIO()
    render._Sender(buf, shared).dump(sc)
    assert len(buf.getvalue()) < len(pickle.dumps(sc)) / 2
    again = render._Receiver(io.BytesIO(buf.getvalue()), shared).load()
    assert again.footprints is sc.footprints and again.keepout_union is sc.keepout_union
    assert again.aircraft == sc.aircraft and again.aircraft is not sc.aircraft


def test_a_scenario_shared_after_the_fork_is_the_one_drawn(paper_plan, tmp_path, monkeypatch):
    """A worker forked before the scenario was loaded (as `salvo plan` forks it) is sent it
    once by `share`; the map and the plan sent after refer to the worker's copy of its
    geometries, and plan.png is the one drawn in this process."""
    sc = paper_plan.scenario
    sizes = []
    sender = render._Sender

    class Counting(sender):  # records each message's size as sent
        def __init__(self, file, shared):
            self._buf, self._file = io.BytesIO(), file
            super().__init__(self._buf, shared)

        def dump(self, obj):
            super().dump(obj)
            sizes.append((obj[0], len(self._buf.getvalue())))
            self._file.write(self._buf.getvalue())

    monkeypatch.setattr(render, "_Sender", Counting)
    with render.Renderer(("plan",)) as worker:
        worker.share(sc)
        worker.share(sc)  # once only
        worker.preview(sc, paper_plan.mesh)
        (forked,) = worker.draw(paper_plan, tmp_path / "forked")
    assert [kind for kind, _ in sizes] == ["scenario", "map", "plan"]
    whole = len(pickle.dumps(("map", sc, render._portable(paper_plan.mesh)), protocol=5))
    assert whole - sizes[1][1] > len(pickle.dumps(render._shared(sc), protocol=5)) / 2
    monkeypatch.setattr(render, "_FORK", False)
    with render.Renderer(("plan",)) as here:
        (again,) = here.draw(paper_plan, tmp_path / "here")
    assert forked.read_bytes() == again.read_bytes()


def test_a_window_leaves_out_only_what_draws_no_pixel(paper_plan):
    """draw_map with the axes' window drops the polygons and triangles outside it: the
    pixels are those of the whole map drawn under the same limits."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from planner.figures import draw_map

    window = (120.0, 100.0, 190.0, 170.0)  # round paper_strike's target

    def pixels(**kw):
        fig = Figure(figsize=(4, 4), dpi=80)
        ax = fig.subplots()
        draw_map(ax, paper_plan.scenario, paper_plan.mesh, **kw)
        ax.set_xlim(window[0], window[2])
        ax.set_ylim(window[1], window[3])
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba()), ax

    culled, ax = pixels(window=window)
    whole, _ = pixels()
    assert np.array_equal(culled, whole)
    kept = len(ax.collections[-1].get_paths())
    assert 0 < kept < len(paper_plan.scenario.footprints)  # something was left out


def test_start_hands_the_plan_over_without_waiting_for_the_import(paper_plan, tmp_path,
                                                                   monkeypatch):
    """A plan of a few hundred KiB (here padded to 300 KB) fits the worker's widened pipe:
    `start` returns while the worker still imports (its import stood in for by a 2 s
    sleep), so plan.json is written meanwhile."""
    monkeypatch.setattr(render, "_warm_up", lambda: time.sleep(2.0))
    big = dataclasses.replace(paper_plan, status="x" * 300_000)
    with render.Renderer(("plan",)) as worker:
        worker.share(paper_plan.scenario)
        t0 = time.monotonic()
        worker.start(big, tmp_path)
        took = time.monotonic() - t0
        (written,) = worker.finish()
    assert took < 1.0 and written.exists()


def test_plan_png_over_a_map_drawn_before_is_the_one_drawn_at_once(paper_plan, tmp_path):
    """plan.png drawn over the map canvas of the scenario and its mesh (what the worker
    draws while the plan is made) is byte for byte the one drawn from scratch; a canvas of
    another map is not used."""
    from planner.figures import map_canvas, write_plan_figure

    final = dataclasses.replace(paper_plan, stage="optimal")
    scratch = write_plan_figure(final, tmp_path / "scratch.png").read_bytes()
    over = write_plan_figure(final, tmp_path / "over.png",
                             map_canvas(paper_plan.scenario, paper_plan.mesh))
    assert over.read_bytes() == scratch
    sc = paper_plan.scenario
    other = dataclasses.replace(sc, footprints=sc.footprints[:-1])
    again = write_plan_figure(final, tmp_path / "again.png", map_canvas(other, paper_plan.mesh))
    assert again.read_bytes() == scratch


@pytest.mark.parametrize("optimal", [False, True])
def test_the_mesh_is_offered_before_the_aircraft_are_planned(paper_scenario, optimal,
                                                             monkeypatch):
    """on_mesh gets the scenario and the plan's own mesh once, before any corridor is
    searched, with or without the optimal stage."""
    import planner.plan as planning

    seen = []
    find_corridor = planning.find_corridor

    def searched(*args, **kw):
        seen.append("corridor")
        return find_corridor(*args, **kw)

    monkeypatch.setattr(planning, "find_corridor", searched)
    result = planning.plan(paper_scenario, optimal=optimal,
                           on_mesh=lambda sc, mesh: seen.append((sc, mesh)))
    (sc, mesh), *later = seen
    assert sc is paper_scenario and mesh.triangles.tobytes() == result.mesh.triangles.tobytes()
    assert later and set(later) == {"corridor"}


def test_the_workers_import_leaves_out_set_docs_not_pixels(paper_plan, tmp_path):
    """A fresh process that imported matplotlib as the worker does (`_warm_up`: no property
    signature or docstring for the Artists' `set`) draws the same four figures, byte for
    byte, as this process with matplotlib imported as usual."""
    import subprocess
    import sys

    as_optimal = dataclasses.replace(paper_plan, stage="optimal",
                                     mesh=render._portable(paper_plan.mesh))
    (tmp_path / "plan.pickle").write_bytes(pickle.dumps(as_optimal))
    code = (
        "import inspect, pickle, sys\n"
        "from pathlib import Path\n"
        "from planner import render\n"
        "render._warm_up()\n"
        "from matplotlib.lines import Line2D\n"
        "assert 'antialiased' not in (Line2D.set.__doc__ or ''), 'docstrings written'\n"
        "assert 'antialiased' not in str(inspect.signature(Line2D.set)), 'signature made'\n"
        "line = Line2D([0, 1], [0, 1])\n"
        "line.set(lw=2.5, color='red')  # set and its aliases work as before\n"
        "assert line.get_linewidth() == 2.5 and line.get_color() == 'red'\n"
        "plan = pickle.loads(Path(sys.argv[1]).read_bytes())\n"
        "for job in render.JOBS:\n"
        "    render.draw(job, plan, Path(sys.argv[2]))\n")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "plan.pickle"),
                    str(tmp_path / "worker")], check=True, timeout=120)
    here = [p for job in render.JOBS for p in render.draw(job, as_optimal, tmp_path / "here")]
    assert [p.name for p in here] == ["plan.png", "paths.png", "controls.png", "states.png"]
    for p in here:
        assert (tmp_path / "worker" / p.name).read_bytes() == p.read_bytes(), p.name
