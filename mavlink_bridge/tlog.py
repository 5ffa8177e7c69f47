"""Telemetry logs (`.tlog`) as MAVProxy and QGroundControl write them: every MAVLink frame,
each prefixed by its 8-byte big-endian UTC time in microseconds. pymavlink's mavlogdump.py,
MAVExplorer and UAV Log Viewer read them.

The ground side records what it received from a vehicle and what it sent to it, stamped with
its own wall clock on arrival / sending. The file is written under a temporary name beside the
target and renamed on `close()`: a log is whole or absent, never half-written.
"""

from __future__ import annotations

import os
import struct
import tempfile
import threading
import time
from pathlib import Path

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """A tlog being written; `write(frame)` is thread-safe, `close()` publishes the file."""

    def __init__(self, path: str | Path, *, clock=time.time):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, self._tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", dir=self.path.parent)
        self._fh = os.fdopen(fd, "wb")
        self._clock = clock
        self._lock = threading.Lock()
        self.frames = 0

    def write(self, frame: bytes) -> None:
        """Append one MAVLink frame stamped with the clock's time now [UTC µs]."""
        with self._lock:
            if self._fh is None:
                return
            self._fh.write(_STAMP.pack(int(self._clock() * 1e6)) + bytes(frame))
            self.frames += 1

    def close(self) -> Path:
        """Flush, sync and rename into place (idempotent); returns the path."""
        with self._lock:
            if self._fh is None:
                return self.path
            fh, self._fh = self._fh, None
            fh.flush()
            os.fsync(fh.fileno())
            fh.close()
            os.chmod(self._tmp, 0o644)
            os.replace(self._tmp, self.path)
        return self.path
