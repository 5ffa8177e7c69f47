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
        x0, y0 = self.start_m
        h0, k = self.start_heading_rad, self.curvature_1_m
        s = np.asarray(s, dtype=float)
        h = h0 + k * s
        if k == 0:
            x = x0 + s * math.cos(h0)
            y = y0 + s * math.sin(h0)
        else:
            x = x0 + (np.sin(h) - math.sin(h0)) / k
            y = y0 - (np.cos(h) - math.cos(h0)) / k
        return np.column_stack([x, y, h])

    @property
    def end_pose(self) -> tuple[float, float, float]:
        x, y, h = self.poses(np.array([self.length_m]))[0]
        return float(x), float(y), float(h)


def sample_segments(segments, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Dense poses (N, 3) [x, y, heading] no more than spacing_m apart, and their arc length s
    (N,) [m]; segment joints are included once."""
    poses, arc = [], []
    s0 = 0.0
    for i, seg in enumerate(segments):
        n = max(1, math.ceil(seg.length_m / spacing_m))
        s = np.linspace(0.0, seg.length_m, n + 1)
        if i:
            s = s[1:]
        poses.append(seg.poses(s))
        arc.append(s0 + s)
        s0 += seg.length_m
    if not poses:
        return np.zeros((0, 3)), np.zeros(0)
    return np.vstack(poses), np.concatenate(arc)


def polyline(segments, arc_spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) vertices [m] of a path — lines as their two ends, arcs sampled every
    arc_spacing_m (chords inside an arc by at most spacing²/8R) — and their arc length (N,)."""
    pts = [np.array(segments[0].start_m, dtype=float)[None, :]]
    arc, s0 = [np.zeros(1)], 0.0
    for seg in segments:
        n = 1 if seg.kind == "line" else max(1, math.ceil(seg.length_m / arc_spacing_m))
        s = np.linspace(0.0, seg.length_m, n + 1)[1:]
        pts.append(seg.poses(s)[:, :2])
        arc.append(s0 + s)
        s0 += seg.length_m
    return np.vstack(pts), np.concatenate(arc)


def circle_segment(start_pose, radius_m: float, direction: str, turns: float) -> Segment:
    """`turns` full circles of radius_m [m], "ccw" or "cw", from pose (x, y, heading)."""
    k = (1.0 if direction == "ccw" else -1.0) / radius_m
    x, y, h = start_pose
    return Segment((float(x), float(y)), float(h), 2 * math.pi * radius_m * turns, k)
