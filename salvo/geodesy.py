"""Local east/north/up metres of a scenario origin ↔ WGS-84, and heading ↔ MAVLink yaw.

Inside salvo headings are mathematical (0 = east, counter-clockwise, radians); MAVLink yaw is
from north, clockwise (NED). These are the only conversions; both the bridge and the
simulator use them at the wire.
"""

from __future__ import annotations

import math

import numpy as np
import pymap3d

from salvo.scenario import Origin


def enu_to_geodetic(origin: Origin, east_m, north_m, up_m=0.0):
    """Local ENU metres → (lat_deg, lon_deg, alt_m AMSL); scalars or arrays."""
    lat, lon, alt = pymap3d.enu2geodetic(east_m, north_m, up_m, origin.lat_deg, origin.lon_deg,
                                         origin.alt_m)
    return lat, lon, alt


def geodetic_to_enu(origin: Origin, lat_deg, lon_deg, alt_m=None):
    """(lat_deg, lon_deg[, alt_m AMSL]) → local ENU metres (east, north, up)."""
    if alt_m is None:
        alt_m = origin.alt_m
    e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m, origin.lat_deg, origin.lon_deg,
                                   origin.alt_m)
    return e, n, u


def heading_to_yaw_rad(heading_rad):
    """Math heading (east, CCW) → NED yaw (north, CW) in [0, 2π)."""
    return np.mod(math.pi / 2 - np.asarray(heading_rad), 2 * math.pi)


def yaw_to_heading_rad(yaw_rad):
    """NED yaw (north, CW) → math heading (east, CCW) in [0, 2π)."""
    return np.mod(math.pi / 2 - np.asarray(yaw_rad), 2 * math.pi)


def enu_velocity_to_ned(ve_m_s, vn_m_s, vu_m_s=0.0):
    """ENU velocity → NED velocity components (vn, ve, vd) [m/s]."""
    return vn_m_s, ve_m_s, -np.asarray(vu_m_s)


def deg_e7(deg) -> int:
    """Degrees → MAVLink int32 degE7, rounded to nearest."""
    return int(round(float(deg) * 1e7))
