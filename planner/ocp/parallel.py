"""Independent solves side by side in forked processes (CasADi calls hold the GIL: threads
do not help, measured). Results come back pickled and are exactly what the same calls give
in this process: every solve is deterministic and depends only on its own inputs.

Used for the aircraft's minimum-time transits (the bulk of the optimal stage on a city map),
then their fixed-time transits and orbits. Without fork (not Linux), in a process running
other threads (a forked child gets only the calling thread, and locks another thread held
stay locked there), with one item or one worker, everything runs here in order.
"""

from __future__ import annotations

import os
import pickle
import sys
import threading
import traceback
from collections.abc import Callable, Sequence
from typing import NoReturn

_FORK = sys.platform.startswith("linux")
#: a process per item for up to this many items per CPU: solves differ in cost (the lead's
#: transit is the longest), and a few items dealt round-robin to one process per CPU leave
#: a CPU waiting (paper_strike's three aircraft on two CPUs, warm: 0.34 → 0.29 s, measured);
#: more items than that go one process per CPU (five or ten aircraft on four processes were
#: 10-14 % slower warm, 50-60 % cold: their solvers built side by side)
OVERSUBSCRIBE = 2
#: set in a fork_map worker: `background` forks there
_IN_WORKER = False
#: this worker's `background` children, waited for before it returns its results
_BACKGROUND: list[int] = []


def workers() -> int:
    """Worker processes to use: the CPUs this process may run on (SALVO_WORKERS overrides;
    1 = no worker processes)."""
    env = os.environ.get("SALVO_WORKERS", "").strip()
    if env.isdigit() and int(env) >= 1:
        return int(env)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def can_fork() -> bool:
    """Whether fork_map would use worker processes for two items."""
    return _FORK and workers() > 1 and threading.active_count() == 1


def fork_map(fn: Callable, items: Sequence, *, max_workers: int | None = None,
             costs: Sequence[float] | None = None) -> list:
    """[fn(item) for item in items], the items dealt round-robin to up to max_workers forked
    processes (default: one per item for up to OVERSUBSCRIBE × `workers()` items, else
    `workers()`; none when that is 1). With costs (each item's, estimated), more items
    than CPUs go to one process per CPU instead, dealt by `_longest_first`. An exception in
    a worker is raised here as RuntimeError with the worker's traceback."""
    cpus = workers()
    if max_workers is None:
        max_workers = cpus if costs is not None or len(items) > OVERSUBSCRIBE * cpus \
            else len(items)
    n = min(len(items), max_workers)
    if n <= 1 or not can_fork():
        return [fn(item) for item in items]
    shares = _longest_first(costs, n) if costs is not None else \
        [list(range(w, len(items), n)) for w in range(n)]
    sys.stdout.flush()
    sys.stderr.flush()
    children = []
    for w in range(n):
        read, write = os.pipe()
        pid = os.fork()
        if pid == 0:  # worker: never returns
            os.close(read)
            for _, other in children:
                os.close(other)
            _work(fn, [(k, items[k]) for k in shares[w]], write)
        os.close(write)
        children.append((pid, read))
    results: dict[int, object] = {}
    errors = []
    for pid, read in children:
        with os.fdopen(read, "rb") as fh:
            data = fh.read()
        os.waitpid(pid, 0)
        try:
            ok, payload = pickle.loads(data)
        except Exception:  # the worker died before writing (killed, out of memory)
            errors.append(f"worker {pid} gave no result")
            continue
        if ok:
            results.update(payload)
        else:
            errors.append(payload)
    if errors:
        raise RuntimeError("parallel solve failed:\n" + "\n".join(errors))
    return [results[k] for k in range(len(items))]


def _longest_first(costs: Sequence[float], n: int) -> list[list[int]]:
    """Item indices for n processes: each item, the costliest first, to the process with the
    least cost so far (ties: the lower index). The costliest item then runs alone where it
    outweighs the others, instead of sharing a CPU with them until they end."""
    shares: list[list[int]] = [[] for _ in range(n)]
    load = [0.0] * n
    for k in sorted(range(len(costs)), key=lambda k: (-costs[k], k)):
        w = min(range(n), key=lambda w: (load[w], w))
        shares[w].append(k)
        load[w] += costs[k]
    return shares


def background(fn: Callable, *args) -> None:
    """fn(*args) in a forked child when called in a fork_map worker, so that the worker goes
    on meanwhile (a stored solver's write is ≈ 45 % of its build, and sat on the lead's
    solve); the worker waits for all such children before it returns its results, so what
    they write exists when fork_map returns. Elsewhere fn(*args) runs here, now."""
    if not _IN_WORKER:
        fn(*args)
        return
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        end_child(fn, *args)
    _BACKGROUND.append(pid)


def end_child(fn: Callable, *args) -> NoReturn:
    """A forked child's last act: run fn(*args) and exit with the code it returns (None: 0);
    1 with the traceback on stderr if it raises, 130 on Ctrl-C. Never returns (os._exit:
    nothing of the parent's is flushed or cleaned up twice)."""
    code = 1
    try:
        code = fn(*args) or 0
    except KeyboardInterrupt:
        code = 130
    except BaseException:
        traceback.print_exc()
    finally:
        sys.stderr.flush()
        os._exit(code)


def _work(fn: Callable, jobs: list, write: int) -> None:
    global _IN_WORKER, _BACKGROUND
    _IN_WORKER, _BACKGROUND = True, []  # not the forking worker's children, if nested
    code = 0
    try:
        try:
            payload = (True, {k: fn(item) for k, item in jobs})
        except BaseException:
            payload = (False, traceback.format_exc())
            code = 1
        for pid in _BACKGROUND:
            os.waitpid(pid, 0)
        with os.fdopen(write, "wb") as fh:
            fh.write(pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL))
    finally:
        os._exit(code)
