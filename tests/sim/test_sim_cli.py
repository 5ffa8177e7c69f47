"""`salvo sim` end to end: connection strings a ground station can use as printed, Ctrl-C
stops cleanly (exit 0, truth written), a killed parent leaves no worker running, bad options
are one line with exit code 2."""

from __future__ import annotations

import contextlib
import csv
import io
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harness.cli import main
from sim_helpers import SCENARIO, Gcs, free_base_port

SALVO = [sys.executable, "-c", "import sys; from harness.cli import main; sys.exit(main())"]


@pytest.mark.parametrize("processes", [1, 2])
def test_connection_strings_work_and_ctrl_c_stops_cleanly(tmp_path, processes):
    base = free_base_port(3)
    truth = tmp_path / "truth.csv"
    proc = subprocess.Popen([*SALVO, "sim", str(SCENARIO), "--base-port",
                             str(base), "--speedup", "20", "--processes", str(processes),
                             "--truth-csv", str(truth)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    gcs = []
    try:
        lines = [proc.stdout.readline() for _ in range(4)]
        for i, line in enumerate(lines[:3]):
            port = base + i
            assert line == (f"A{i + 1} sysid {i + 1}: udpin:0.0.0.0:{port}  "
                            f"(MAVSDK udpin://0.0.0.0:{port})\n")
        assert lines[3].startswith("sim epoch UTC ") and "speedup 20" in lines[3]
        for i in range(3):
            gcs.append(Gcs(base + i, sysid=i + 1))
            assert gcs[-1].heartbeat(timeout=20.0).get_srcSystem() == i + 1
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        for g in gcs:
            g.close()
    assert proc.returncode == 0, err
    assert err == ""
    assert out.startswith("stopped at sim time ")
    with truth.open() as f:
        rows = list(csv.DictReader(f))
    assert {r["id"] for r in rows} == {"A1", "A2", "A3"}
    assert min(float(r["t_s"]) for r in rows if r["id"] == "A3") == 0.0


def _running(pid: int) -> bool:
    """The process exists and is not a zombie (an orphan's exit may wait for its reaper)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return False
    return fields[0] != "Z"


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads /proc (Linux)")
def test_killed_parent_leaves_no_worker_running():
    """`--processes 2` killed (SIGKILL: no Ctrl-C, no stop order): its paced workers notice
    the parent is gone and exit, instead of flying on orphaned for ever."""
    base = free_base_port(3)
    proc = subprocess.Popen([*SALVO, "sim", str(SCENARIO), "--base-port", str(base),
                             "--speedup", "5", "--processes", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        [proc.stdout.readline() for _ in range(4)]  # the workers are up
        kids = [int(p) for t in Path(f"/proc/{proc.pid}/task").iterdir()
                for p in (t / "children").read_text().split()]
        assert len(kids) >= 2  # the two workers (and multiprocessing's resource tracker)
        proc.kill()
        proc.wait(timeout=10)
        deadline = time.monotonic() + 10.0
        while any(_running(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [k for k in kids if _running(k)]
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()


@pytest.mark.parametrize("args, message", [
    (["--processes", "5"], "processes 5 outside [1, 3] (one per vehicle at most)"),
    (["--processes", "0"], "argument --processes: must be an integer >= 1, got '0'"),
    (["--wind", "1,0"], "argument --wind: expected SPEED@DIR (SPEED in the scenario's units "
                        "or with m / ft, blowing from DIR degrees clockwise from north, e.g. "
                        "5@270), got '1,0'"),
    (["--scenario", "other.toml"], f"SCENARIO {str(SCENARIO)!r} and --scenario 'other.toml' "
                                   "differ; give SCENARIO only"),
])
def test_option_errors_are_one_line(args, message):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["sim", str(SCENARIO), "--duration", "1", *args])
    assert code == 2
    assert err.getvalue() == f"salvo sim: error: {message}\n"


def test_wind_and_noise_options_in_scenario_units():
    """paper_strike is in feet: 5 ft/s from the west blows east at 1.524 m/s; a unit given
    explicitly wins; the deprecated --scenario still names the scenario."""
    import argparse

    from sim.cli import HEADING_NOISE_DEG, configure, scenario_path, wind_spec

    parser = argparse.ArgumentParser()
    configure(parser)
    args = parser.parse_args(["--scenario", "x.toml", "--wind", "5@270", "--gusts", "1",
                              "--gust-tau", "3"])
    assert scenario_path(args) == "x.toml"
    w = wind_spec(args, 0.3048)
    assert w.east_m_s == pytest.approx(1.524) and abs(w.north_m_s) < 1e-12
    assert (w.gust_sigma_m_s, w.gust_tau_s) == (pytest.approx(0.3048), 3.0)
    w = wind_spec(parser.parse_args(["x.toml", "--wind", "2m@180", "--gusts", "0.5m"]), 0.3048)
    assert abs(w.east_m_s) < 1e-12 and w.north_m_s == pytest.approx(2.0)  # from the south
    assert w.gust_sigma_m_s == 0.5
    calm = parser.parse_args(["x.toml"])
    assert wind_spec(calm, 0.3048).calm and calm.gps_noise.si(0.3048) == 0.0
    assert calm.heading_noise == HEADING_NOISE_DEG and calm.gust_tau == 2.0
