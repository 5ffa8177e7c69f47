"""Option values every salvo command parses the same way (argparse `type=` functions).

Conventions:
* lengths and speeds are in the scenario's units (its `units`: ft or m; speeds per second),
  or carry an explicit unit: ``1m``, ``3.3ft`` (``m`` / ``ft``; for a speed: per second);
* wind is ``SPEED@DIR``: SPEED a speed as above, blowing *from* DIR degrees clockwise from
  north (meteorological); `salvo montecarlo` also takes a bare SPEED (a random direction per
  run);
* times are seconds, angles degrees, probabilities and fractions plain numbers;
* a malformed value is an `argparse.ArgumentTypeError`, which salvo's parser reports as one
  line (`salvo CMD: error: argument --wind: ...`) with exit code 2.
"""

from __future__ import annotations

import argparse
import math
import re
from dataclasses import dataclass

#: GPS position noise σ every command defaults to (0: noise-free, a deterministic gate).
GPS_NOISE_DEFAULT = 0.0

#: length units a value may name, in metres
UNITS_M = {"m": 1.0, "ft": 0.3048}

_NUMBER = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?"
_QUANTITY = re.compile(rf"\s*({_NUMBER})\s*(m|ft)?\s*")
_WIND = re.compile(rf"\s*({_NUMBER}\s*(?:m|ft)?)\s*(?:@\s*({_NUMBER})\s*)?")


@dataclass(frozen=True)
class Quantity:
    """A length [or speed per second] as typed: `value` in `unit`, or in the scenario's
    units when `unit` is None."""

    value: float
    unit: str | None = None

    def si(self, scale_m: float) -> float:
        """The value in metres (m/s); `scale_m` = metres per scenario unit."""
        return self.value * (scale_m if self.unit is None else UNITS_M[self.unit])

    def __str__(self) -> str:
        return f"{self.value:g}{self.unit or ''}"


@dataclass(frozen=True)
class Wind:
    """A steady wind as typed: speed, and the compass direction it blows from [deg, 0 =
    from north, clockwise], None for a random direction (montecarlo)."""

    speed: Quantity
    from_deg: float | None = None

    def speed_m_s(self, scale_m: float) -> float:
        return self.speed.si(scale_m)

    @property
    def towards_rad(self) -> float:
        """The direction it blows towards, mathematical convention [rad, 0 = east, CCW]."""
        if self.from_deg is None:
            raise ValueError("a wind of random direction has no fixed direction")
        return towards_rad(self.from_deg)


#: no wind (from north, so it has a direction; montecarlo's calm default has none)
CALM = Wind(Quantity(0.0), 0.0)


def towards_rad(from_deg: float) -> float:
    """Compass direction a wind blows from [deg] → mathematical angle it blows towards [rad],
    in (−π, π]."""
    return math.remainder(math.radians(90.0 - (from_deg + 180.0)), 2 * math.pi)


def from_deg(towards: float) -> float:
    """Mathematical angle a wind blows towards [rad] → compass direction it blows from [deg,
    in [0, 360)]."""
    deg = round((90.0 - math.degrees(towards) + 180.0) % 360.0, 9)
    return 0.0 if deg in (0.0, 360.0) else deg


def _finite(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return v


def quantity(text: str) -> Quantity:
    """``NUMBER[m|ft]`` ≥ 0 → Quantity (no unit: the scenario's units)."""
    m = _QUANTITY.fullmatch(text)
    if not m:
        raise argparse.ArgumentTypeError(f"expected a number in the scenario's units or with "
                                         f"m / ft (e.g. 1.5 or 1.5m), got {text!r}")
    value = _finite(m.group(1), "a finite number")
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return Quantity(value, m.group(2))


def _wind(text: str, *, direction_optional: bool) -> Wind:
    form = "SPEED or SPEED@DIR" if direction_optional else "SPEED@DIR"
    m = _WIND.fullmatch(text)
    if not m or (m.group(2) is None and not direction_optional):
        raise argparse.ArgumentTypeError(f"expected {form} (SPEED in the scenario's units or "
                                         f"with m / ft, blowing from DIR degrees clockwise "
                                         f"from north, e.g. 5@270), got {text!r}")
    try:
        speed = quantity(m.group(1))
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"SPEED {exc}; in {text!r}") from None
    if m.group(2) is None:
        return Wind(speed)
    direction = _finite(m.group(2), "DIR in degrees")
    if not 0.0 <= direction <= 360.0:
        raise argparse.ArgumentTypeError(f"DIR must be within [0, 360] degrees, got {text!r}")
    return Wind(speed, direction % 360.0)


def wind(text: str) -> Wind:
    """``SPEED@DIR`` → Wind."""
    return _wind(text, direction_optional=False)


def wind_or_speed(text: str) -> Wind:
    """``SPEED`` (random direction) or ``SPEED@DIR`` → Wind."""
    return _wind(text, direction_optional=True)


def _bounded(what: str, ok, kind=float):
    def parse(text: str):
        if kind is int:
            try:
                v = int(text)
            except ValueError:
                raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") \
                    from None
        else:
            v = _finite(text, "a finite number")
        if not ok(v):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return v

    parse.__name__ = f"{kind.__name__} {what}"
    return parse


positive = _bounded("> 0", lambda v: v > 0)
nonnegative = _bounded(">= 0", lambda v: v >= 0)
fraction = _bounded("within [0, 1]", lambda v: 0.0 <= v <= 1.0)
probability = _bounded("within [0, 1)", lambda v: 0.0 <= v < 1.0)
positive_int = _bounded("an integer >= 1", lambda v: v >= 1, int)
nonnegative_int = _bounded("an integer >= 0", lambda v: v >= 0, int)
port = _bounded("a UDP port 1..65535", lambda v: 1 <= v <= 65535, int)


#: The simulator's autopilot models, as every command names them (sim.ap_params flies them):
#: "arduplane", ArduPlane's semantics (the default), and "ideal", salvo's idealised autopilot.
AUTOPILOT_MODELS = ("arduplane", "ideal")
DEFAULT_AUTOPILOT = "arduplane"


def add_autopilot_option(parser: argparse.ArgumentParser) -> None:
    """--autopilot MODEL of the commands that fly the simulator (`salvo sim`, `check`)."""
    parser.add_argument("--autopilot", choices=AUTOPILOT_MODELS, default=DEFAULT_AUTOPILOT,
                        help="the simulated vehicles' autopilot: arduplane (default) — "
                             "ArduPlane's semantics (NAV_DELAY passes when armed, no schedule "
                             "kept, L1, LOITER_TURNS and DO_CHANGE_SPEED as ArduPlane) with the "
                             "scenario's [arduplane] parameters, the rest derived from its "
                             "limits; ideal — salvo's idealised autopilot, which no real "
                             "autopilot is: NAV_DELAY holds the vehicle and the mission after "
                             "its release is flown as a timed track that keeps the mission's "
                             "schedule")


def add_disturbance_options(parser: argparse.ArgumentParser, *, random_direction: bool,
                            gusts_help: str = "gust σ") -> None:
    """--wind, --gusts and --gps-noise, with the same syntax, units and defaults everywhere."""
    if random_direction:
        parser.add_argument("--wind", type=wind_or_speed, default=Wind(Quantity(0.0)),
                            metavar="SPEED[@DIR]",
                            help="steady wind: SPEED in the scenario's units per second (or "
                                 "with m / ft), blowing from DIR degrees clockwise from north; "
                                 "without @DIR a random direction per run (default calm)")
    else:
        parser.add_argument("--wind", type=wind, default=CALM, metavar="SPEED@DIR",
                            help="steady wind: SPEED in the scenario's units per second (or "
                                 "with m / ft), blowing from DIR degrees clockwise from north, "
                                 "e.g. 5@270 (default calm)")
    parser.add_argument("--gusts", type=quantity, default=Quantity(0.0), metavar="SIGMA",
                        help=f"{gusts_help} in the scenario's units per second (or with m / "
                             "ft; default 0)")
    parser.add_argument("--gps-noise", type=quantity, default=Quantity(GPS_NOISE_DEFAULT),
                        metavar="SIGMA",
                        help="GPS position noise σ in the scenario's units (or with m / ft, "
                             f"e.g. 1m; default {GPS_NOISE_DEFAULT:g})")
