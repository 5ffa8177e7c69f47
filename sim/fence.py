"""Geofence of the simulated ArduPlane: storage and validation of an uploaded fence
(MAV_MISSION_TYPE_FENCE) and the breach check, after ArduPilot's AC_Fence and
AC_PolyFence_loader.

Storage: inclusion / exclusion polygons (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_*; param1 = the
polygon's vertex count, 3..255, the same on each of its vertices, consecutive), inclusion /
exclusion circles (MAV_CMD_NAV_FENCE_CIRCLE_*; param1 = radius [m] > 0) and one return point.
The whole fence must fit the storage area, counted as AC_PolyFence_loader does: a 4-byte
header, per polygon 1 type + 1 count + 8 bytes per vertex, per circle 1 + 12, the return point
1 + 8. An invalid or too large fence is refused as a whole (MAV_MISSION_ERROR, with the
STATUSTEXT ArduPilot sends) and the old fence is kept.

Breach: the vehicle (its navigation estimate) is inside an exclusion zone or outside an
inclusion zone (the intersection of inclusion zones, ArduPilot's default). A breach is new
when no fence was breached before; it counts once, until the vehicle is clear again.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import shapely
from pymavlink.dialects.v20 import ardupilotmega as M
from shapely.geometry import Point, Polygon

from salvo.geodesy import geodetic_to_enu
from salvo.scenario import Origin

#: ArduPlane's fence storage on a board with 16 KB of storage: 160 + 256 + 256 bytes
FENCE_STORAGE_BYTES = 672
INCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
EXCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_INCLUSION = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_EXCLUSION = M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RETURN_POINT = M.MAV_CMD_NAV_FENCE_RETURN_POINT
FENCE_COMMANDS = frozenset({INCLUSION, EXCLUSION, CIRCLE_INCLUSION, CIRCLE_EXCLUSION,
                            RETURN_POINT})
#: FENCE_TYPE bit of the polygon / circle zones ("Inclusion/Exclusion Circles+Polygons")
TYPE_POLYGON = 4


@dataclass(frozen=True)
class Zones:
    """A loaded fence in local ENU metres: inclusion and exclusion areas (shapely, prepared)
    and the return point (x, y) or None."""

    inclusions: tuple
    exclusions: tuple
    return_point: tuple[float, float] | None

    @property
    def empty(self) -> bool:
        return not self.inclusions and not self.exclusions

    def breached(self, x: float, y: float) -> bool:
        """True inside any exclusion or outside any inclusion."""
        p = Point(x, y)
        return any(z.contains(p) for z in self.exclusions) or \
            any(not z.covers(p) for z in self.inclusions)


NO_ZONES = Zones((), (), None)


def storage_required(items: Sequence) -> int:
    """Bytes the fence needs in ArduPilot's storage format (items already validated)."""
    total, k = 4, 0
    while k < len(items):
        cmd = items[k].command
        if cmd in (INCLUSION, EXCLUSION):
            n = int(items[k].param1)
            total += 2 + 8 * n
            k += n
            continue
        total += 13 if cmd in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION) else 9
        k += 1
    return total


def validate(items: Sequence, storage_bytes: int = FENCE_STORAGE_BYTES) -> str | None:
    """Why ArduPilot would refuse this fence (its STATUSTEXT wording), or None."""
    k, seen_return = 0, False
    while k < len(items):
        it = items[k]
        if it.command not in FENCE_COMMANDS:
            return f"Fence item {k}: command {it.command} is not a fence item"
        if not (-900_000_000 <= it.x <= 900_000_000 and -1_800_000_000 <= it.y <= 1_800_000_000):
            return "Bad lat or lon"
        if it.command in (INCLUSION, EXCLUSION):
            n = it.param1
            if not math.isfinite(n) or n != int(n) or not 3 <= n <= 255:
                return f"Invalid vertex count ({n:g})"
            n = int(n)
            if k + n > len(items):
                return "Incorrect item count"
            for j in range(k + 1, k + n):
                if items[j].command != it.command:
                    return (f"Received incorrect vertex type (want={it.command} "
                            f"got={items[j].command})")
                if items[j].param1 != n:
                    return f"Unexpected vertex count want={n} got={items[j].param1:g}"
            k += n
            continue
        if it.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION) and not it.param1 > 0:
            return "Non-positive circle radius"
        if it.command == RETURN_POINT:
            if seen_return:
                return "Multiple return points"
            seen_return = True
        k += 1
    if storage_required(items) > storage_bytes:
        return "Fence exceeds storage size"
    return None


def load(items: Sequence, origin: Origin) -> Zones:
    """Validated fence items → zones in local ENU metres of `origin`."""
    def local(it):
        e, n, _ = geodetic_to_enu(origin, it.x * 1e-7, it.y * 1e-7)
        return float(e), float(n)

    inc, exc, ret, k = [], [], None, 0
    while k < len(items):
        it = items[k]
        if it.command in (INCLUSION, EXCLUSION):
            n = int(it.param1)
            poly = shapely.make_valid(Polygon([local(v) for v in items[k:k + n]]))
            (inc if it.command == INCLUSION else exc).append(poly)
            k += n
            continue
        if it.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION):
            disk = Point(local(it)).buffer(float(it.param1), quad_segs=32)
            (inc if it.command == CIRCLE_INCLUSION else exc).append(disk)
        elif it.command == RETURN_POINT:
            ret = local(it)
        k += 1
    for z in inc + exc:
        shapely.prepare(z)
    return Zones(tuple(inc), tuple(exc), ret)


class FenceState:
    """Breach bookkeeping as AC_Fence keeps it: breached or not, breach count and the time
    of the last new breach [s of sim time]."""

    def __init__(self) -> None:
        self.breached = False
        self.count = 0
        self.breach_time_s = 0.0

    def update(self, breached: bool, t: float) -> int:
        """Record the check at sim time t; +1 for a new breach, -1 cleared, 0 unchanged."""
        if breached == self.breached:
            return 0
        self.breached = breached
        if breached:
            self.count = min(self.count + 1, 65500)
            self.breach_time_s = t
            return 1
        return -1


#: AC_Fence checks the fence at 10 Hz [s]
CHECK_PERIOD_S = 0.1


class FenceMonitor:
    """One vehicle's fence: the stored zones, whether they are enabled (FENCE_ENABLE or
    DO_FENCE_ENABLE, with FENCE_TYPE's polygon bit) and the breach state. `active` is what
    the autopilot tests every step (enabled, polygon bit set and a zone stored)."""

    def __init__(self, origin: Origin, storage_bytes: int = FENCE_STORAGE_BYTES):
        self.origin = origin
        self.storage_bytes = storage_bytes
        self.zones = NO_ZONES
        self.state = FenceState()
        self.enabled = False
        self.types = TYPE_POLYGON
        self.active = False
        self.next_check_s = 0.0

    def configure(self, *, enabled: bool, types: int) -> None:
        self.enabled, self.types = enabled, types
        self._update()

    def commit(self, items: Sequence) -> str | None:
        """Store a complete uploaded fence; the reason it was refused (old fence kept)."""
        reason = validate(items, self.storage_bytes)
        if reason is None:
            self.zones = load(items, self.origin)
            self._update()
        return reason

    def _update(self) -> None:
        self.active = self.enabled and bool(self.types & TYPE_POLYGON) and not self.zones.empty
        if not self.active:
            self.state.update(False, 0.0)  # a disabled fence is not breached

    def check(self, t: float, x: float, y: float) -> int:
        """Check position (x, y) [m] at sim time t; +1 new breach, -1 cleared, 0 neither."""
        self.next_check_s = t + CHECK_PERIOD_S
        return self.state.update(self.zones.breached(x, y), t)
