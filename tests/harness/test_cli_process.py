"""What a fresh `salvo` process is, beyond its outputs."""

from __future__ import annotations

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
