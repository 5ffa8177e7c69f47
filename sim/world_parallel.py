"""World stage over several processes: the vehicles of one `World` split across worker
processes on one sim clock (`salvo sim --processes P`), for more than one core's worth.

Vehicles never interact, so each worker runs an ordinary `World` over its share (every
vehicle exactly as in the whole world: id, sysid, UDP port, seeds; `World.from_scenario`'s
`only`), owns those vehicles' sockets and tlogs, and the parent keeps the clocks together:

- as fast as possible, in lockstep: every worker advances to the same sim time, one
  `SYNC_CHUNK_S` at a time, and reports back before the next chunk starts;
- paced (speedup K), each worker paces itself from one shared wall instant, so all follow
  sim = K · (wall − start) to within their pacing jitter.

What a vehicle flies is what it flies in a single-process world with the same options (its
truth is byte-identical; tests/sim checks that). The parent holds no vehicles: truth comes
back from the workers on request (`truth_logs`, `write_truth_csv`).
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import signal
import threading
import time
from pathlib import Path

from salvo.scenario import Scenario
from sim.world import TRUTH_FIELDS, SimError, TruthLog, World, truth_csv

__all__ = ["ProcessWorld"]

#: As fast as possible, no worker runs further than this ahead of the slowest [s, sim].
SYNC_SLACK_S = 0.1
#: How long the workers get to build their worlds (imports included) [s, wall].
START_TIMEOUT_S = 60.0
#: Paced workers start together this long after the order [s, wall].
START_DELAY_S = 0.2
#: How often a worker checks that its parent is alive [s, wall].
PARENT_POLL_S = 0.5


def _worker(conn, stop, clock, slot: int, scenario: Scenario, options: dict,
            only: list[int]) -> None:
    """Worker `slot`: build its share of the world, then follow the parent's orders; its sim
    time goes to clock[slot] (the lockstep reads everyone's there)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the parent, which stops us
    try:
        world = World.from_scenario(scenario, only=only, **options)
    except SimError as exc:
        conn.send(("error", str(exc)))
        return
    except OSError as exc:
        ports = ", ".join(str(options.get("base_port", 14550) + i) for i in only)
        conn.send(("error", f"cannot open UDP port {ports}: {exc.strerror or exc}"))
        return
    world.share_clock(clock, slot, SYNC_SLACK_S)
    conn.send(("ready", world.connection_strings()))
    threading.Thread(target=_watch_parent, args=(stop, world), daemon=True).start()
    try:
        while True:
            order, arg = conn.recv()
            if order == "run":  # arg = (start instant when paced, sim seconds or None)
                world.run(duration_s=arg[1], start_wall=arg[0])
            elif order == "truth":
                conn.send(("truth", [(v.ident, v.sysid, v.truth_log()) for v in world.vehicles]))
                continue
            else:  # "stop"
                break
            conn.send(("at", world.sim_time))
    except (EOFError, BrokenPipeError):
        pass  # the parent is gone: no one to report to
    finally:
        world.stop()
        conn.close()


def _watch_parent(stop, world: World) -> None:
    """Stop the worker's world on the parent's order — or when the parent is gone (killed:
    no order will come, and a paced world would run on, orphaned, for ever)."""
    parent = mp.parent_process()
    while not stop.wait(PARENT_POLL_S):
        if parent is not None and not parent.is_alive():
            break
    world.request_stop()


class ProcessWorld:
    """`World.from_scenario(scenario, **options)` run by `processes` worker processes (see
    module docstring). Vehicle i goes to worker i mod processes."""

    def __init__(self, scenario: Scenario, *, processes: int, **options):
        n = len(scenario.aircraft) if options.get("vehicles") is None else options["vehicles"]
        if isinstance(processes, bool) or not isinstance(processes, int) \
                or not 1 <= processes <= n:
            raise SimError(f"processes {processes!r} outside [1, {n}] (one per vehicle at most)")
        options = dict(options)
        if options.get("epoch_utc_s") is None:  # one UTC clock for all workers
            options["epoch_utc_s"] = float(math.floor(time.time()))
        self.epoch_utc_s = options["epoch_utc_s"]
        speedup = options.get("speedup", 1.0)
        self.speedup = math.inf if speedup == 0 else speedup
        self.sim_time = 0.0
        ctx = mp.get_context("spawn")  # never fork a parent that may run threads
        self._stop = ctx.Event()
        self._procs, self._conns, self._pending = [], [], []
        self._clock = clock = ctx.Array("d", processes, lock=False)  # workers' sim times [s]
        shares = [list(range(k, n, processes)) for k in range(processes)]
        for slot, share in enumerate(shares):
            ours, theirs = ctx.Pipe()
            proc = ctx.Process(target=_worker, name=f"salvo-sim-worker-{slot + 1}", daemon=True,
                               args=(theirs, self._stop, clock, slot, scenario, options, share))
            proc.start()
            theirs.close()
            self._procs.append(proc)
            self._conns.append(ours)
            self._pending.append(True)  # its "ready"
        try:
            replies = self._replies("ready", START_TIMEOUT_S)
        except (SimError, KeyboardInterrupt):
            self.stop()
            raise
        self._strings = sorted((line for reply in replies for line in reply),
                               key=lambda line: line[1])  # by sysid: vehicle order

    def _order(self, order: str, arg=None) -> None:
        for k, conn in enumerate(self._conns):
            conn.send((order, arg))
            self._pending[k] = True

    def _replies(self, kind: str, timeout_s: float | None) -> list:
        """The awaited reply of every worker, which must be `kind` (an error reply is
        raised). Interrupted (Ctrl-C), it stops the workers, collects what they still owe and
        re-raises, so the pipes stay in step."""
        out = []
        try:
            for k, (conn, proc) in enumerate(zip(self._conns, self._procs, strict=True)):
                if not conn.poll(timeout_s):
                    raise SimError(f"simulator worker {proc.name} did not answer within "
                                   f"{timeout_s:g} s")
                try:
                    got, value = conn.recv()
                except EOFError:
                    raise SimError(f"simulator worker {proc.name} exited "
                                   f"(code {proc.exitcode})") from None
                self._pending[k] = False
                if got == "error":
                    raise SimError(value)
                if got != kind:
                    raise SimError(f"simulator worker {proc.name} sent {got!r}, not {kind!r}")
                out.append(value)
        except KeyboardInterrupt:
            self.request_stop()
            for k, conn in enumerate(self._conns):
                if self._pending[k] and conn.poll(START_TIMEOUT_S):
                    conn.recv()
                    self._pending[k] = False
            raise
        return out

    def sim_times(self) -> list[float]:
        """Each worker's sim time now [s] (they move while `run` runs)."""
        return list(self._clock)

    def connection_strings(self) -> list[tuple[str, int, str, str]]:
        """Per vehicle, in vehicle order: (id, sysid, pymavlink/MAVProxy URL, MAVSDK URL)."""
        return list(self._strings)

    def request_stop(self) -> None:
        """Ask a running `run` to return (safe from signal handlers)."""
        self._stop.set()

    def run(self, *, duration_s: float | None = None) -> None:
        """Run until `request_stop()` (or for duration_s sim seconds)."""
        if self._stop.is_set():
            return
        start = None if math.isinf(self.speedup) else time.perf_counter() + START_DELAY_S
        self._order("run", (start, duration_s))
        self.sim_time = min(self._replies("at", None))

    def run_for(self, sim_seconds: float) -> None:
        """Advance sim_seconds of sim time."""
        self.run(duration_s=sim_seconds)

    def truth_logs(self) -> list[tuple[str, int, TruthLog]]:
        """(id, sysid, truth history) of every vehicle, in vehicle order."""
        self._order("truth")
        got = [v for share in self._replies("truth", START_TIMEOUT_S) for v in share]
        return sorted(got, key=lambda v: v[1])

    def write_truth_csv(self, path: str | Path) -> None:
        """All vehicles' truth in one CSV, as `World.write_truth_csv` writes it."""
        truth_csv(path, [(ident, sysid, zip(*(getattr(log, f).tolist() for f in TRUTH_FIELDS),
                                            strict=True))
                         for ident, sysid, log in self.truth_logs()])

    def stop(self) -> None:
        """Stop the workers (they close their sockets and tlogs) and wait for them."""
        self._stop.set()
        for conn in self._conns:
            with contextlib.suppress(OSError):  # a worker that already exited
                conn.send(("stop", None))
        for proc in self._procs:
            proc.join(timeout=10.0)
            if proc.is_alive():
                proc.kill()
                proc.join()
        for conn in self._conns:
            conn.close()
        self._conns, self._procs, self._pending = [], [], []

    def __enter__(self) -> ProcessWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
