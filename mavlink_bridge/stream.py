"""Setpoint-stream stage: a plan trajectory resampled into timed guided setpoints.

Each `Setpoint` is stamped with its time [s] from the shared start epoch (the plan's release,
t = 0). Values are stored rounded to the resolution the stream CSV carries (1 ms, 1 mm, 1 mm/s,
1 µrad), so a stream read back from its file compares equal.

Two kinds (type masks in `wire`):

* ``position``: SET_POSITION_TARGET_GLOBAL_INT, frame GLOBAL_RELATIVE_ALT_INT, type_mask
  `TYPE_MASK_POSITION` = 0b0000_1001_1100_0000 (position, velocity and yaw used; acceleration
  and yaw rate ignored).
* ``velocity``: SET_POSITION_TARGET_LOCAL_NED, frame LOCAL_NED, type_mask `TYPE_MASK_VELOCITY`
  = 0b0000_0101_1100_0111 (velocity and yaw rate only).

The player itself (`player.StreamPlayer`) sends every vehicle's stream on one clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavlink_bridge.wire import TYPE_MASK_POSITION, TYPE_MASK_VELOCITY
from salvo.errors import SalvoError
from salvo.geodesy import enu_to_geodetic, heading_to_yaw_rad
from salvo.planfile import Plan

KINDS = {"position": TYPE_MASK_POSITION, "velocity": TYPE_MASK_VELOCITY}


class StreamError(SalvoError):
    """A setpoint stream cannot be built or played; the message names the aircraft."""


@dataclass(frozen=True)
class Setpoint:
    """One setpoint: time from the start epoch [s], position (degE7, altitude above home [m]),
    NED velocity [m/s], NED yaw [rad, from north, clockwise] and yaw rate [rad/s]."""

    t_s: float
    lat_e7: int
    lon_e7: int
    alt_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    yaw_rad: float
    yaw_rate_rad_s: float


@dataclass(frozen=True)
class SetpointStream:
    """One aircraft's timed setpoints at `rate_hz` of a given kind."""

    aircraft_id: str
    kind: str
    rate_hz: float
    setpoints: tuple[Setpoint, ...]

    @property
    def type_mask(self) -> int:
        return KINDS[self.kind]

    @property
    def duration_s(self) -> float:
        return self.setpoints[-1].t_s


def build_streams(plan: Plan, *, rate_hz: float = 10.0,
                  kind: str = "position") -> dict[str, SetpointStream]:
    """Streams for every aircraft of `plan` (plan order)."""
    return {a.id: build_stream(plan, a.id, rate_hz=rate_hz, kind=kind) for a in plan.aircraft}


def build_stream(plan: Plan, aircraft_id: str, *, rate_hz: float = 10.0,
                 kind: str = "position") -> SetpointStream:
    """Resample one aircraft's trajectory at `rate_hz` [Hz]; the last setpoint is the arrival."""
    if kind not in KINDS:
        raise StreamError(f"unknown stream kind {kind!r} (choose from {', '.join(KINDS)})")
    if not rate_hz > 0:
        raise StreamError(f"stream rate must be positive, got {rate_hz} Hz")
    a = plan.by_id(aircraft_id)
    tr = a.trajectory
    end = float(tr.t_s[-1])
    t = np.arange(math.floor(end * rate_hz + 1e-9) + 1) / rate_hz
    if end - t[-1] > 1e-9:
        t = np.r_[t, end]
    x, y = np.interp(t, tr.t_s, tr.x_m), np.interp(t, tr.t_s, tr.y_m)
    heading = np.interp(t, tr.t_s, tr.heading_rad)
    speed = np.interp(t, tr.t_s, tr.speed_m_s)
    rate = np.interp(t, tr.t_s, tr.heading_rate_rad_s)
    lat, lon, _ = enu_to_geodetic(plan.origin, x, y)
    vn, ve = speed * np.sin(heading), speed * np.cos(heading)
    yaw = heading_to_yaw_rad(heading)
    setpoints = tuple(
        Setpoint(t_s=round(float(t[k]), 3), lat_e7=int(round(lat[k] * 1e7)),
                 lon_e7=int(round(lon[k] * 1e7)), alt_m=round(a.altitude_m, 3),
                 vn_m_s=round(float(vn[k]), 3), ve_m_s=round(float(ve[k]), 3), vd_m_s=0.0,
                 yaw_rad=round(float(yaw[k]), 6), yaw_rate_rad_s=round(-float(rate[k]), 6))
        for k in range(len(t)))
    return SetpointStream(aircraft_id=a.id, kind=kind, rate_hz=rate_hz, setpoints=setpoints)
