"""Trajectory stage record: the time history each aircraft flies, t = 0 at the common release.

Produced from a Dubins seed and its schedule slot (`seed_trajectory`) or by the optimal stage
(planner.ocp). Heading is unwrapped (continuous).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from planner.dubins import Seed
from planner.path import circle_segment
from planner.schedule import Slot
from salvo.history import StateHistory
from salvo.scenario import Aircraft

ARRAYS = ("t_s", "x_m", "y_m", "heading_rad", "heading_rate_rad_s", "speed_m_s",
          "gamma_rad_s2", "accel_m_s2", "phase")


@dataclass(frozen=True, eq=False)
class Trajectory(StateHistory):
    """The state history (heading unwrapped) with the planner's extra arrays (N,), sampled at
    ≥ 10 Hz over orbit and transit; phase 0 = orbit, i ≥ 1 = the i-th corridor triangle of
    the transit. source: "seed" or "optimal" (or "reintegrated": one OCP's fine
    re-integration, t from that OCP's start, phase 0-based within it)."""

    heading_rate_rad_s: np.ndarray
    speed_m_s: np.ndarray
    gamma_rad_s2: np.ndarray
    accel_m_s2: np.ndarray
    phase: np.ndarray
    source: str
    stats: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])


def seed_trajectory(aircraft: Aircraft, seed: Seed, slot: Slot, entry_s: np.ndarray, *,
                    rate_hz: float = 10.0) -> Trajectory:
    """The seed flown as scheduled: k orbits at the orbit speed, then the transit at the
    slot's constant speed. entry_s: (K,) seed arc length [m] at which the path enters each
    corridor triangle (phase k+1). γ and a are 0: the seed turns and changes speed
    instantly."""
    orbit = slot.orbit
    start = (*aircraft.start_m, aircraft.start_heading_rad)
    dt = 1.0 / rate_hz
    pieces = []
    if orbit.count:
        seg = circle_segment(start, orbit.radius_m, orbit.direction, orbit.count)
        n = max(2, math.ceil(orbit.time_s / dt) + 1)
        t = np.linspace(0.0, orbit.time_s, n)
        poses = seg.poses(t * orbit.speed_m_s)
        rate = np.full(n, orbit.speed_m_s * seg.curvature_1_m)
        pieces.append((t, poses, rate, np.full(n, orbit.speed_m_s), np.zeros(n, int)))
    v = slot.transit_speed_m_s
    n = max(2, math.ceil(slot.transit_time_s / dt) + 1)
    t = np.linspace(0.0, slot.transit_time_s, n)
    s_t = np.minimum(t * v, seed.length_m)
    seg_pose = seed.poses_at(s_t)
    rate = v * seed.curvature_at(s_t)
    tt = t + orbit.time_s
    ph = np.searchsorted(entry_s, s_t, side="right")
    if pieces:
        tt, seg_pose, rate, ph = tt[1:], seg_pose[1:], rate[1:], ph[1:]
    pieces.append((tt, seg_pose, rate, np.full(len(tt), v), ph))
    t_all = np.concatenate([p[0] for p in pieces])
    pose = np.vstack([p[1] for p in pieces])
    zeros = np.zeros(len(t_all))
    return Trajectory(t_all, pose[:, 0], pose[:, 1], np.unwrap(pose[:, 2]),
                      np.concatenate([p[2] for p in pieces]),
                      np.concatenate([p[3] for p in pieces]), zeros, zeros.copy(),
                      np.concatenate([p[4] for p in pieces]).astype(np.int64), "seed")
