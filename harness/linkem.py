"""Link emulation: a seeded UDP relay that drops, duplicates, reorders and delays datagrams.

Put it between a ground station and a vehicle: side A sends to the relay's listen address (its
address is learned from its first datagram), the relay forwards to `forward`, and replies come
back the same way. Each direction has its own seeded random stream, so for the same seed and
the same arrival order the same datagrams are dropped, duplicated and delayed.

`salvo linkem --listen 127.0.0.1:14560 --forward 127.0.0.1:14550 --loss 0.3 --dup 0.05
--reorder 0.05 --delay 50ms±20ms --seed 1`
"""

from __future__ import annotations

import argparse
import heapq
import re
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from salvo.errors import SalvoError

#: extra delay of a reordered datagram [s]: long enough for the next ones to overtake it
REORDER_HOLD_S = 0.03


class LinkemError(SalvoError):
    """Bad relay options (address, probability or delay)."""


@dataclass(frozen=True)
class Impairment:
    """Per-direction faults: probabilities in [0, 1], delay mean and jitter (σ) [s]."""

    loss: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0

    def __post_init__(self):
        for name in ("loss", "dup", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise LinkemError(f"--{name}: probability {v:g} outside [0, 1]")
        if self.delay_s < 0 or self.jitter_s < 0:
            raise LinkemError(f"--delay: {self.delay_s:g}±{self.jitter_s:g} s must be >= 0")


@dataclass
class DirectionStats:
    """Datagram counts of one direction."""

    received: int = 0
    forwarded: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0


@dataclass
class _Direction:
    impairment: Impairment
    rng: np.random.Generator
    stats: DirectionStats = field(default_factory=DirectionStats)


class Relay:
    """The relay; `start()` runs it on a background thread until `stop()`."""

    def __init__(self, listen: tuple[str, int], forward: tuple[str, int], *,
                 impairment: Impairment = Impairment(),
                 back_impairment: Impairment | None = None, seed: int = 0):
        seeds = np.random.SeedSequence(seed).spawn(2)
        self._dirs = {
            "a_to_b": _Direction(impairment, np.random.default_rng(seeds[0])),
            "b_to_a": _Direction(back_impairment or impairment, np.random.default_rng(seeds[1])),
        }
        self._forward = forward
        self._a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._a.bind(listen)
            self._b.bind((listen[0], 0))
        except OSError as exc:
            self.close()
            raise LinkemError(f"--listen {listen[0]}:{listen[1]}: {exc.strerror}") from None
        self._peer_a: tuple[str, int] | None = None
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._counter = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def forward_address(self) -> tuple[str, int]:
        return self._forward

    @property
    def listen_address(self) -> tuple[str, int]:
        return self._a.getsockname()

    @property
    def stats(self) -> dict[str, DirectionStats]:
        return {k: d.stats for k, d in self._dirs.items()}

    def start(self) -> Relay:
        self._thread = threading.Thread(target=self.run, name="linkem", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.close()

    def close(self) -> None:
        self._a.close()
        self._b.close()

    def __enter__(self) -> Relay:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def run(self) -> None:
        """Relay until stop(): receive, impair, and send what is due."""
        sel = selectors.DefaultSelector()
        sel.register(self._a, selectors.EVENT_READ, "a_to_b")
        sel.register(self._b, selectors.EVENT_READ, "b_to_a")
        try:
            while not self._stop.is_set():
                wait = 0.05
                if self._queue:
                    wait = max(0.0, min(wait, self._queue[0][0] - time.monotonic()))
                for key, _ in sel.select(timeout=wait):
                    sock, direction = key.fileobj, key.data
                    try:
                        data, addr = sock.recvfrom(65535)
                    except OSError:
                        continue
                    if direction == "a_to_b":
                        self._peer_a = addr
                    self._impair(direction, data)
                self._flush()
        finally:
            sel.close()

    def _impair(self, direction: str, data: bytes) -> None:
        d = self._dirs[direction]
        imp, rng = d.impairment, d.rng
        d.stats.received += 1
        lost, dup, reorder, u1, u2 = rng.random(5)
        if lost < imp.loss:
            d.stats.dropped += 1
            return
        copies = [data, data] if dup < imp.dup else [data]
        d.stats.duplicated += len(copies) - 1
        delay = imp.delay_s + imp.jitter_s * float(np.sqrt(-2 * np.log(max(u1, 1e-12)))
                                                   * np.cos(2 * np.pi * u2))
        if reorder < imp.reorder:
            delay += REORDER_HOLD_S  # later datagrams overtake this one
            d.stats.reordered += 1
        due = time.monotonic() + max(0.0, delay)
        for i, payload in enumerate(copies):
            self._counter += 1
            heapq.heappush(self._queue, (due + 1e-6 * i, self._counter, direction, payload))

    def _flush(self) -> None:
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now:
            _, _, direction, payload = heapq.heappop(self._queue)
            target = self._forward if direction == "a_to_b" else self._peer_a
            sock = self._b if direction == "a_to_b" else self._a
            if target is None:
                continue
            try:
                sock.sendto(payload, target)
                self._dirs[direction].stats.forwarded += 1
            except OSError:
                self._dirs[direction].stats.dropped += 1


def parse_address(text: str, option: str) -> tuple[str, int]:
    """HOST:PORT → (host, port)."""
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) < 65536:
        raise LinkemError(f"{option}: expected HOST:PORT, got {text!r}")
    return host or "127.0.0.1", int(port)


def parse_delay(text: str) -> tuple[float, float]:
    """'50ms±20ms', '50ms+-20ms', '0.05' or '0.05s' → (mean, jitter) [s]."""
    m = re.fullmatch(r"\s*([0-9.]+)\s*(ms|s)?\s*(?:(?:±|\+-|\+/-)\s*([0-9.]+)\s*(ms|s)?)?\s*",
                     text)
    if not m:
        raise LinkemError(f"--delay: expected e.g. 50ms±20ms, got {text!r}")

    def sec(value, unit):
        return float(value) / (1000.0 if unit == "ms" else 1.0)

    mean = sec(m.group(1), m.group(2))
    jitter = sec(m.group(3), m.group(4) or m.group(2)) if m.group(3) else 0.0
    return mean, jitter


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", required=True, help="HOST:PORT the relay listens on")
    parser.add_argument("--forward", required=True, help="HOST:PORT it forwards to")
    parser.add_argument("--loss", type=float, default=0.0, help="drop probability per datagram")
    parser.add_argument("--dup", type=float, default=0.0, help="duplicate probability")
    parser.add_argument("--reorder", type=float, default=0.0, help="reorder probability")
    parser.add_argument("--delay", default="0", help="delay mean±jitter, e.g. 50ms±20ms")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=None, help="stop after S seconds")


def run(args: argparse.Namespace) -> int:
    delay, jitter = parse_delay(args.delay)
    imp = Impairment(args.loss, args.dup, args.reorder, delay, jitter)
    relay = Relay(parse_address(args.listen, "--listen"), parse_address(args.forward,
                                                                          "--forward"),
                  impairment=imp, seed=args.seed)
    host, port = relay.listen_address
    print(f"linkem: {host}:{port} <-> {args.forward}  loss {imp.loss:g} dup {imp.dup:g} "
          f"reorder {imp.reorder:g} delay {imp.delay_s * 1e3:g}±{imp.jitter_s * 1e3:g} ms",
          flush=True)
    relay.start()
    try:
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        relay.stop()
        for name, st in relay.stats.items():
            print(f"linkem {name}: received {st.received} forwarded {st.forwarded} "
                  f"dropped {st.dropped} duplicated {st.duplicated} reordered {st.reordered}")
    return 0
