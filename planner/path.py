"""Lines and circular arcs: the geometry shared by Dubins seeds and orbits (metres, radians)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Segment:
    """A line (curvature 0) or an arc of signed curvature [1/m] (+ = left/ccw turn).

    start_m: (x, y) [m]; start_heading_rad: heading at the start (unwrapped); length_m ≥ 0.
    """

    start_m: tuple[float, float]
    start_heading_rad: float
    length_m: float
    curvature_1_m: float

    @property
    def kind(self) -> str:
        return "line" if self.curvature_1_m == 0 else "arc"

    def poses(self, s: np.ndarray) -> np.ndarray:
        """(N, 3) poses [x, y, heading] at arc lengths s ∈ [0, length] [m]."""
        s = np.asarray(s, dtype=float).reshape(-1)
        return poses_along((self,), np.zeros(len(s), dtype=np.int64), s)

    @property
    def end_pose(self) -> tuple[float, float, float]:
        x, y, h = self.poses(np.array([self.length_m]))[0]
        return float(x), float(y), float(h)


def poses_along(segments, idx: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(N, 3) poses [x, y, heading] at arc length s[j] [m] into segment segments[idx[j]], in
    one vectorised pass over any number of segments."""
    table = np.array([(*g.start_m, g.start_heading_rad, g.curvature_1_m,
                       math.sin(g.start_heading_rad), math.cos(g.start_heading_rad))
                      for g in segments])[idx]
    x0, y0, h0, k, sin0, cos0 = table.T
    h = h0 + k * s
    arc = k != 0
    k_arc = np.where(arc, k, 1.0)  # lines take the other branch
    x = np.where(arc, x0 + (np.sin(h) - sin0) / k_arc, x0 + s * cos0)
    y = np.where(arc, y0 - (np.cos(h) - cos0) / k_arc, y0 + s * sin0)
    return np.column_stack([x, y, h])


def _spaced(segments, counts: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segment index, local arc length [m] and path arc length [m] of counts[i] equal steps
    (np.linspace(0, length, n + 1)[1:], last point the segment end exactly) along each."""
    n = np.array(counts)
    lengths = np.array([g.length_m for g in segments])
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    idx = np.repeat(np.arange(len(segments)), n)
    ends = np.cumsum(n) - 1
    step = np.arange(1, len(idx) + 1) - np.repeat(ends + 1 - n, n)
    local = step * (lengths / n)[idx]
    local[ends] = lengths
    return idx, local, starts[idx] + local


def sample_segments(segments, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Dense poses (N, 3) [x, y, heading] no more than spacing_m apart, and their arc length s
    (N,) [m]; segment joints are included once."""
    if not segments:
        return np.zeros((0, 3)), np.zeros(0)
    counts = [max(1, math.ceil(g.length_m / spacing_m)) for g in segments]
    idx, local, arc = _spaced(segments, counts)
    idx, local, arc = np.r_[0, idx], np.r_[0.0, local], np.r_[0.0, arc]
    return poses_along(segments, idx, local), arc


def polyline(segments, arc_spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) vertices [m] of a path — lines as their two ends, arcs sampled every
    arc_spacing_m (chords inside an arc by at most spacing²/8R) — and their arc length (N,)."""
    counts = [1 if g.kind == "line" else max(1, math.ceil(g.length_m / arc_spacing_m))
              for g in segments]
    idx, local, arc = _spaced(segments, counts)
    pts = poses_along(segments, idx, local)[:, :2]
    return np.vstack([np.array(segments[0].start_m, dtype=float)[None, :], pts]), \
        np.r_[0.0, arc]


def circle_segment(start_pose, radius_m: float, direction: str, turns: float) -> Segment:
    """`turns` full circles of radius_m [m], "ccw" or "cw", from pose (x, y, heading)."""
    k = (1.0 if direction == "ccw" else -1.0) / radius_m
    x, y, h = start_pose
    return Segment((float(x), float(y)), float(h), 2 * math.pi * radius_m * turns, k)
