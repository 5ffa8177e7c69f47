"""The figures of `salvo plan`, drawn in worker processes while the plan is being made.

matplotlib costs about as much to import as paper_strike costs to plan, and drawing four
figures more than both; neither needs the solver. So on Linux one worker process is forked
before planning starts: it imports matplotlib while the parent plans, then receives the
finished plan (pickled; it draws while the parent writes plan.json), forks once more per
figure after the first so that they are drawn side by side (matplotlib imported once), and
exits when all are written. Elsewhere (no fork) the same figures are drawn one
after the other in this process. The figures are the same either way.

Jobs: "plan" → plan.png (any stage); "optimal" → paths.png, controls.png, states.png (drawn
only when the plan's stage is "optimal").
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import io
import os
import pickle
import signal
import sys
import threading
from pathlib import Path

from planner.ocp.parallel import end_child
from salvo.errors import SalvoError

JOBS = ("plan", "optimal")
_FORK = sys.platform.startswith("linux")


class FigureError(SalvoError):
    """A figure worker failed (its traceback went to stderr)."""


def figures(job: str, plan) -> list[str]:
    """The figures job draws for plan (each written as <name>.png)."""
    if job == "plan":
        return ["plan"]
    if plan.stage == "optimal":
        from planner.ocp.figures import NAMES

        return list(NAMES)
    return []


def outputs(job: str, plan, out: Path) -> list[Path]:
    """The files job writes for plan into out."""
    return [out / f"{name}.png" for name in figures(job, plan)]


def draw(job: str, plan, out: Path) -> list[Path]:
    """Draw job's figures of plan into out (in this process)."""
    return [_draw_figure(name, plan, out) for name in figures(job, plan)]


def _draw_figure(name: str, plan, out: Path, drawn=None) -> Path:
    """Draw figure `name` of plan into out (drawn: plan.png's map canvas, if drawn)."""
    if name == "plan":
        from planner.figures import write_plan_figure

        return write_plan_figure(plan, out / "plan.png", drawn)
    from planner.ocp.figures import write_figure

    return write_figure(plan, out, name)


def _warm_up() -> None:
    """What every job imports: matplotlib's Figure, the Agg canvas, the drawing modules."""
    with _without_property_docs():
        import matplotlib.backends.backend_agg  # noqa: F401
        import matplotlib.collections  # noqa: F401
        import matplotlib.figure  # noqa: F401

        import planner.figures  # noqa: F401
        import planner.ocp.figures  # noqa: F401


@contextlib.contextmanager
def _without_property_docs():
    """matplotlib writes, for every Artist class it defines, the docstring of its `set`
    listing every settable property (`matplotlib.artist.kwdoc`, for help() and Sphinx):
    0.12 of the 0.41 s its import took here (measured). A worker that only draws and exits
    reads no docstring, so its classes are defined with that text left empty; the pixels
    are the same (tests/planner/test_render.py compares them with figures drawn in-process)."""
    import matplotlib.artist as artist

    kwdoc = getattr(artist, "kwdoc", None)
    if kwdoc is None:  # another matplotlib: nothing to leave out
        yield
        return
    artist.kwdoc = lambda *_args, **_kw: ""
    try:
        yield
    finally:
        artist.kwdoc = kwdoc


def _portable(mesh):
    """mesh without what cannot be pickled (its prepared geometries, caches) and what no
    figure reads: its search tree (on a city map 47 of the 86 ms that pickling and
    unpickling the plan took). It cannot `locate`."""
    return dataclasses.replace(mesh, _tree=None)


def _shared(scenario) -> list:
    """What of scenario a worker forked after it existed has already: its geometries
    (sent by reference, not pickled: a city map's 495 footprints and their keep-outs were
    30 of the 86 ms)."""
    if scenario is None:
        return []
    return [scenario.footprints, scenario.keepouts, scenario.keepout_union, scenario.domain,
            scenario.target]


class _Sender(pickle.Pickler):
    """Pickles objects of `shared` as their index (the worker holds them already)."""

    def __init__(self, file, shared: list):
        super().__init__(file, protocol=pickle.HIGHEST_PROTOCOL)
        self._index = {id(obj): k for k, obj in enumerate(shared)}

    def persistent_id(self, obj):
        return self._index.get(id(obj))


class _Receiver(pickle.Unpickler):
    def __init__(self, file, shared: list):
        super().__init__(file)
        self._shared = shared

    def persistent_load(self, pid):
        return self._shared[pid]


def _widen(pipe: int) -> None:
    """Give pipe the largest buffer Linux allows (1 MiB by default), so that `start` hands a
    plan (paper_strike's 133 KiB, a city plan's 242 KiB) over without waiting for the worker
    to finish importing matplotlib: it waited 0.29 s of a fresh paper_strike run there."""
    import fcntl

    try:
        with open("/proc/sys/fs/pipe-max-size") as fh:
            fcntl.fcntl(pipe, fcntl.F_SETPIPE_SZ, int(fh.read()))
    except (OSError, ValueError, AttributeError):
        pass  # a smaller buffer only makes `start` wait


def _waiting(fh) -> bool:
    """Whether more input waits in the pipe (not at its end): reading it would not block.
    (Bytes already in fh's buffer are not seen: then the map is drawn needlessly, no more.)"""
    import select

    return bool(fh.peek(1)[:1]) if select.select([fh], [], [], 0)[0] else False


class Renderer:
    """Figure jobs: a worker started now (forked, on Linux), fed a plan later by `start`
    (it draws while the caller writes plan.json) and waited for by `finish`.

    Use as a context manager: leaving it without `start` (an error while planning) kills the
    worker rather than waiting for it to finish importing matplotlib. scenario: the one to
    be planned, if loaded already (the worker then has its geometries, and the plan is sent
    without them)."""

    def __init__(self, jobs=JOBS, scenario=None):
        self.jobs = tuple(jobs)
        self._shared = _shared(scenario)
        self._worker: tuple[int, int] | None = None  # (pid, write end of its input)
        self._drawing: int | None = None  # pid of the worker once fed
        self._given: tuple | None = None  # (plan, out)
        if not _FORK or not self.jobs or threading.active_count() > 1:
            return  # drawn here by `finish` (a forked child would get only this thread)
        read, write = os.pipe()
        _widen(write)
        pid = os.fork()
        if pid == 0:  # the worker: never returns
            os.close(write)
            end_child(_serve, self.jobs, read, self._shared)
        os.close(read)
        self._worker = (pid, write)

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        if self._worker is not None:  # never given a plan: it has nothing to finish
            with contextlib.suppress(ProcessLookupError):
                os.kill(self._worker[0], signal.SIGKILL)
            self.close()
        if self._drawing is not None:  # fed, not waited for (an error since): let it end
            os.waitpid(self._drawing, 0)
            self._drawing = None

    def preview(self, scenario, mesh) -> None:
        """The scenario's mesh, while the plan is being made: the worker draws plan.png's map
        from them meanwhile (`planner.figures.map_canvas`; the plan's layers go over it)."""
        if self._worker is not None and "plan" in self.jobs:
            self._send(("map", scenario, _portable(mesh)))

    def start(self, plan, out: Path) -> None:
        """Give the worker plan and the folder out: it starts drawing at once."""
        self._given = (plan, Path(out))
        if self._worker is None:
            return
        self._send(("plan", dataclasses.replace(plan, mesh=_portable(plan.mesh)), Path(out)))
        pid = self._worker[0]
        os.close(self._worker[1])  # end of input
        self._worker, self._drawing = None, pid

    def _send(self, message: tuple) -> None:
        buf = io.BytesIO()
        _Sender(buf, self._shared).dump(message)
        try:
            with os.fdopen(os.dup(self._worker[1]), "wb") as fh:
                fh.write(buf.getvalue())
        except BrokenPipeError:
            pass  # the worker died; its exit status says so in `finish`

    def finish(self) -> list[Path]:
        """Every job's figures of the plan given to `start`; the files written, in job
        order. Raises FigureError when the worker fails."""
        plan, out = self._given
        if self._drawing is None:
            return [p for job in self.jobs for p in draw(job, plan, out)]
        pid, self._drawing = self._drawing, None
        if os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) != 0:
            raise FigureError("drawing the figures failed (see above)")
        return [p for job in self.jobs for p in outputs(job, plan, out)]

    def draw(self, plan, out: Path) -> list[Path]:
        """`start` then `finish`."""
        self.start(plan, out)
        return self.finish()

    def close(self) -> int:
        """End of input for a worker never given a plan; wait for it; its exit code (0
        without one)."""
        if self._worker is None:
            return 0
        pid, write = self._worker
        self._worker = None
        os.close(write)
        return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])


def _serve(jobs: tuple[str, ...], read: int, shared: list) -> int:
    """Worker body: import, wait for the pickled ("plan", plan, out) — drawing plan.png's map
    from a ("map", scenario, mesh) meanwhile, unless the plan is there already — draw the first
    figure here and each other one in a forked sibling; the exit code (0 = drawn, or no
    input: the parent gave up). Run by `end_child`.

    What exists before drawing (the parent's heap, matplotlib, the plan) is frozen out of
    the garbage collector: drawing makes many objects, and each full collection would walk
    them all again (the four figures of a city plan drawn in one process with a plan's heap:
    17 % less CPU, paper_strike's 6 %, measured)."""
    _warm_up()
    message, drawn = None, None
    with os.fdopen(read, "rb") as fh:
        while message is None or message[0] == "map":
            if message is not None and not _waiting(fh):
                from planner.figures import map_canvas

                drawn = map_canvas(*message[1:])
            try:
                message = _Receiver(fh, shared).load()
            except EOFError:
                break
    if message is None or message[0] != "plan":
        return 0
    _, plan, out = message
    gc.freeze()
    names = [name for job in jobs for name in figures(job, plan)]
    siblings = []
    for name in names[1:]:
        pid = os.fork()
        if pid == 0:  # a sibling: draws this one figure and exits as the worker does
            names, siblings = [name], []
            break
        siblings.append(pid)
    code = 0
    try:
        for name in names[:1]:
            _draw_figure(name, plan, out, drawn)
    finally:
        for pid in siblings:
            if os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) != 0:
                code = 1
    return code
