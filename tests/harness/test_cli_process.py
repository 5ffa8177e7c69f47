"""What a fresh `salvo` process is, beyond its outputs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from factories import PAPER

_THREADS_AFTER_PLAN = """
import os, sys
from harness.cli import main
code = main(["plan", sys.argv[1], "--seed-only", "--no-figure", "--out", sys.argv[2]])
print(code, len(os.listdir("/proc/self/task")))
"""


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="threads counted in /proc")
def test_a_salvo_process_runs_no_idle_blas_threads(tmp_path):
    """OpenBLAS starts a thread per CPU when numpy loads it, and they spin after each
    call: a plan made by `salvo` leaves its process with its one thread."""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    done = subprocess.run([sys.executable, "-c", _THREADS_AFTER_PLAN,
                           str(PAPER), str(tmp_path)],
                          env=env, capture_output=True, text=True, timeout=120, check=True)
    code, threads = done.stdout.split()[-2:]
    assert (code, threads) == ("0", "1")


def _salvo(*args: str, **kw) -> subprocess.Popen:
    """The `salvo` executable's code path (harness.cli.console) in a fresh process."""
    return subprocess.Popen([sys.executable, "-m", "harness.cli", *args], text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def test_a_quick_exit_loses_no_output_to_a_pipe(tmp_path):
    """`salvo plan` ends without the interpreter's teardown: what it printed into a pipe and
    every file it names arrive whole, with its exit code."""
    from PIL import Image

    proc = _salvo("plan", str(PAPER), "--seed-only", "--out", str(tmp_path))
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    lines = out.splitlines()
    assert lines[0].split()[:2] == ["aircraft", "seed"]
    wrote = lines[-1].split("; wrote ")[1].split(", ")
    assert wrote == [str(tmp_path / "plan.json"), str(tmp_path / "plan.png")]
    assert json.loads((tmp_path / "plan.json").read_text())["stage"] == "seed"
    Image.open(tmp_path / "plan.png").verify()
    bad = _salvo("plan", str(tmp_path / "absent.toml"), "--out", str(tmp_path))
    out, err = bad.communicate(timeout=60)
    assert (bad.returncode, out, len(err.splitlines())) == (2, "", 1)


def test_a_reader_gone_from_stdout_stops_salvo_without_a_traceback(tmp_path):
    """`salvo plan ... | head -1` once head has exited: exit 141 (as if by SIGPIPE), no
    traceback. The pipe's reading end is closed before salvo starts, so its first write
    fails."""
    read, write = os.pipe()
    os.close(read)
    try:
        done = subprocess.run([sys.executable, "-m", "harness.cli", "plan", str(PAPER),
                               "--seed-only", "--no-figures", "--out", str(tmp_path)],
                              stdout=write, stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(write)
    assert (done.returncode, done.stderr) == (141, "")
