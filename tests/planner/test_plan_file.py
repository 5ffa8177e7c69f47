"""`salvo plan`: plan.json schema, SI units, byte-identical reruns, the figure and the table."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from factories import PAPER
from salvo.scenario import FT


def _runs(tmp_path_factory, *extra):
    outs = []
    for name in ("a", "b"):
        out = tmp_path_factory.mktemp(name)
        proc = subprocess.run([sys.executable, "-m", "harness.cli", "plan", str(PAPER), "-o",
                               str(out), *extra], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        outs.append((out, proc.stdout))
    return outs


@pytest.fixture(scope="module")
def seed_runs(tmp_path_factory):
    return _runs(tmp_path_factory, "--seed-only")


@pytest.fixture(scope="module")
def optimal_runs(tmp_path_factory):
    return _runs(tmp_path_factory, "--no-figure")


def test_plan_json_is_byte_identical(seed_runs, optimal_runs):
    for (a, _), (b, _) in (seed_runs, optimal_runs):
        assert (a / "plan.json").read_bytes() == (b / "plan.json").read_bytes()


def test_optimal_plan_file(optimal_runs):
    doc = json.loads((optimal_runs[0][0] / "plan.json").read_text())
    assert doc["stage"] == "optimal" and doc["status"] == "ok"
    arrival = doc["arrival_time_s"]
    for a in doc["aircraft"]:
        traj = a["trajectory"]
        assert traj["source"] == "optimal"
        t = np.array(traj["t_s"])
        assert t[0] == 0.0 and np.diff(t).max() <= 0.1 + 1e-9
        assert t[-1] == pytest.approx(arrival, abs=1e-3)
        assert a["arrival_point_m"] == pytest.approx([traj["x_m"][-1], traj["y_m"][-1]])
        # the arrival point lies on the aircraft's own target edge
        (ax, ay), (bx, by) = a["target_edge"]["a_m"], a["target_edge"]["b_m"]
        px, py = a["arrival_point_m"]
        assert abs((bx - ax) * (py - ay) - (by - ay) * (px - ax)) / math.hypot(bx - ax,
                                                                                by - ay) < 1e-3
        assert "solve_time_s" not in traj.get("stats", {})


def test_plan_json_schema_and_units(seed_runs):
    doc = json.loads((seed_runs[0][0] / "plan.json").read_text())
    assert doc["schema"] == "salvo.plan" and doc["version"] == 1 and doc["stage"] == "seed"
    arrival = doc["arrival_time_s"]
    assert [a["id"] for a in doc["aircraft"]] == ["A1", "A2", "A3"]
    for a in doc["aircraft"]:
        assert a["start"]["x_m"] == pytest.approx(60 * FT)
        assert a["arrival_time_s"] == pytest.approx(arrival, abs=1e-9)
        assert set(a["orbit"]) >= {"count", "time_s", "center_m", "radius_m", "direction"}
        seed = a["seed"]
        assert seed["time_s"] == pytest.approx(seed["length_m"] / (30 * FT))
        samples = np.array(seed["samples"])
        steps = np.linalg.norm(np.diff(samples[:, :2], axis=0), axis=1)
        assert steps.max() <= 1.0
        assert samples[0, :2] == pytest.approx([60 * FT, 60 * FT])
        assert samples[-1, :2] == pytest.approx(a["arrival_point_m"])
        assert seed["samples_t_s"][-1] == pytest.approx(arrival)
        # samples cover the orbit too: their length is orbit + transit
        orbit_len = 2 * math.pi * a["orbit"]["radius_m"] * a["orbit"]["count"]
        assert steps.sum() == pytest.approx(orbit_len + seed["length_m"], rel=1e-3)
        traj = a["trajectory"]
        t = np.array(traj["t_s"])
        assert t[0] == 0.0 and t[-1] == pytest.approx(arrival)
        assert np.diff(t).max() <= 0.1 + 1e-9
        assert len({len(traj[k]) for k in traj if isinstance(traj[k], list)}) == 1


def test_table_and_figure(seed_runs):
    out, stdout = seed_runs[0]
    assert "aircraft" in stdout and "A3" in stdout and "arrival" in stdout
    png = (out / "plan.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 50_000


def test_seed_only_without_figures_imports_neither_casadi_nor_matplotlib(tmp_path):
    """Nor scipy's raster and graph modules: on paper_strike the mesh's bound shows that no
    search could beat a corridor seed, so the search's raster is never built."""
    code = ("import sys; from harness.cli import main; "
            f"main(['plan', {str(PAPER)!r}, '-o', {str(tmp_path)!r}, '--seed-only', "
            "'--no-figures']); print(sorted(m for m in ('casadi', 'matplotlib', "
            "'scipy.ndimage', 'scipy.sparse') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().endswith("[]")
    assert (tmp_path / "plan.json").exists() and not (tmp_path / "plan.png").exists()
