"""Solvers kept on disk: the IPOPT solver (CasADi nlpsol) and index layout of one transcription
structure, serialised by the process that first built it and loaded by later ones instead of
being formed and built again (a fresh `salvo plan` of paper_strike: 1.19 s → 0.88 s, measured).

A file is keyed by the structure, the CasADi version, the source of the transcription
(planner/ocp/collocation.py) and the file layout (`FORMAT`), so a change of any builds anew;
it is written atomically, a file that does not load is built anew and replaced, and the folder
is kept under `CAP_BYTES` by removing the least recently used files. A loaded solver is the
same expression graph as a built one: plans come out byte-identical.

Folder: $SALVO_SOLVER_CACHE, else $XDG_CACHE_HOME/salvo/solvers, else ~/.cache/salvo/solvers;
SALVO_SOLVER_CACHE=off keeps nothing.
"""

from __future__ import annotations

import hashlib
import io
import os
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path

import casadi as ca
import numpy as np

from planner.ocp.parallel import background
from salvo.atomic import write_atomic

#: largest total size of the folder [bytes] (a plan of paper_strike keeps 13 MB,
#: helsinki_block 24 MB)
CAP_BYTES = 512 << 20
_SOURCE = Path(__file__).with_name("collocation.py")
#: the file layout's version (part of the key: a file of another layout is never read)
FORMAT = "2"
#: solvers loaded from disk by this process (tests read it)
LOADED: list[str] = []


def folder() -> Path | None:
    """The cache folder, or None when caching is off."""
    env = os.environ.get("SALVO_SOLVER_CACHE", "").strip()
    if env.lower() == "off":
        return None
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME", "").strip() or Path.home() / ".cache"
    return Path(base) / "salvo" / "solvers"


def cached(structure, build: Callable[[], tuple[ca.Function, object]],
           layout_type: type) -> tuple[ca.Function, object]:
    """(solver, layout) of `structure`: loaded from the cache folder if there, else built by
    `build()` and stored."""
    where = folder()
    if where is None:
        return build()
    path = where / f"{_key(structure)}.npz"
    loaded = _load(path, layout_type)
    if loaded is not None:
        LOADED.append(path.name)
        return loaded
    solver, layout = build()
    background(_store, path, solver, layout)  # in a worker: written while it solves
    return solver, layout


def _key(structure) -> str:
    digest = hashlib.sha256()
    for part in (FORMAT, ca.__version__, _SOURCE.read_bytes(), repr(structure)):
        digest.update(part if isinstance(part, bytes) else part.encode())
        digest.update(b"\0")
    return digest.hexdigest()[:32]


def _load(path: Path, layout_type: type):
    """(solver, layout) from `path`, or None when absent or unreadable (then built anew)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            solver = ca.Function.deserialize(data["solver"].tobytes().decode())
            layout = layout_type(**{f.name: _field(data, f.name)
                                    for f in fields(layout_type)})
        os.utime(path)  # least recently used goes first
    except Exception:  # noqa: BLE001 (absent, truncated, foreign: build anew)
        return None
    return solver, layout


def _field(data, name: str):
    if f"{name}__rows" in data:  # a tuple of arrays, stacked along their first axis
        return tuple(np.split(data[name], np.cumsum(data[f"{name}__rows"])[:-1]))
    value = data[name]
    return int(value) if value.ndim == 0 else value


def _store(path: Path, solver: ca.Function, layout) -> None:
    arrays = {"solver": np.frombuffer(solver.serialize().encode(), dtype=np.uint8)}
    for f in fields(layout):
        value = getattr(layout, f.name)
        if isinstance(value, tuple):  # one member, not one per phase (a 37-phase layout read
            # in 2 ms, was 11 ms: a zip member each)
            arrays[f.name] = np.concatenate([np.asarray(v) for v in value])
            arrays[f"{f.name}__rows"] = np.array([len(v) for v in value])
        else:
            arrays[f.name] = np.asarray(value)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    try:
        write_atomic(path, buf.getvalue())
        _prune(path.parent)
    except OSError:
        pass  # a read-only or full disk costs speed, never a plan


def _prune(where: Path, cap_bytes: int = CAP_BYTES) -> None:
    """Remove the least recently used files until the folder holds at most cap_bytes."""
    files = sorted(where.glob("*.npz"), key=lambda p: p.stat().st_mtime)
    total = sum(p.stat().st_size for p in files)
    for p in files:
        if total <= cap_bytes:
            break
        total -= p.stat().st_size
        p.unlink(missing_ok=True)
