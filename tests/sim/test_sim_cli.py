"""`salvo sim` end to end: connection strings a ground station can use as printed, Ctrl-C
stops cleanly (exit 0, truth written), bad options are one line with exit code 2."""

from __future__ import annotations

import contextlib
import csv
import io
import signal
import subprocess
import sys

import pytest

from harness.cli import main
from sim_helpers import SCENARIO, Gcs, free_base_port

SALVO = [sys.executable, "-c", "import sys; from harness.cli import main; sys.exit(main())"]


@pytest.mark.parametrize("processes", [1, 2])
def test_connection_strings_work_and_ctrl_c_stops_cleanly(tmp_path, processes):
    base = free_base_port(3)
    truth = tmp_path / "truth.csv"
    proc = subprocess.Popen([*SALVO, "sim", "--scenario", str(SCENARIO), "--base-port",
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


@pytest.mark.parametrize("args, message", [
    (["--processes", "0"], "processes 0 outside [1, 3] (one per vehicle at most)"),
    (["--wind", "1"], "--wind '1': expected 2 to 4 finite numbers"),
])
def test_option_errors_are_one_line(args, message):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["sim", "--scenario", str(SCENARIO), "--duration", "1", *args])
    assert code == 2
    assert err.getvalue() == f"salvo sim: error: {message}\n"
