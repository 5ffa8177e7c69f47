"""Lines and arcs: poses in closed form; the samplers match sampling segment by segment."""

import math

import numpy as np
import pytest

from planner.path import Segment, polyline, poses_along, sample_segments

SEGMENTS = [Segment((0.0, 0.0), 0.3, 12.0, 0.0),
            Segment((11.4, 3.5), 0.3, 7.3, 1 / 12.7),
            Segment((15.0, 9.9), 0.3 + 7.3 / 12.7, 0.0, 0.0),
            Segment((15.0, 9.9), 0.3 + 7.3 / 12.7, 19.1, -1 / 9.0),
            Segment((30.2, 12.0), -1.2, 4.0, 0.0)]


def test_poses_along_lines_and_arcs_in_closed_form():
    idx = np.array([0, 1, 1, 3, 4, 2, 3])
    s = np.array([0.0, 0.0, 7.3, 10.0, 4.0, 0.0, 19.1])
    poses = poses_along(SEGMENTS, idx, s)
    for (x, y, h), i, si in zip(poses, idx, s, strict=True):
        g = SEGMENTS[i]
        (x0, y0), h0, k = g.start_m, g.start_heading_rad, g.curvature_1_m
        assert h == h0 + k * si
        if k == 0:
            np.testing.assert_allclose((x, y), (x0 + si * math.cos(h0), y0 + si * math.sin(h0)))
        else:  # on the turn circle, centre left (k > 0) or right of the start heading
            cx, cy = x0 - math.sin(h0) / k, y0 + math.cos(h0) / k
            assert math.hypot(x - cx, y - cy) == pytest.approx(1 / abs(k))
            np.testing.assert_allclose((x, y), (cx + math.sin(h) / k, cy - math.cos(h) / k))


def test_sample_segments_equals_sampling_each_segment():
    spacing = 0.5
    poses, arc = sample_segments(SEGMENTS, spacing)
    want_poses, want_arc, s0 = [SEGMENTS[0].poses(np.zeros(1))], [np.zeros(1)], 0.0
    for seg in SEGMENTS:
        s = np.linspace(0.0, seg.length_m, max(1, math.ceil(seg.length_m / spacing)) + 1)[1:]
        want_poses.append(seg.poses(s))
        want_arc.append(s0 + s)
        s0 += seg.length_m
    np.testing.assert_array_equal(poses, np.vstack(want_poses))
    np.testing.assert_array_equal(arc, np.concatenate(want_arc))
    assert np.all(np.diff(arc) <= spacing + 1e-12)


def test_polyline_keeps_line_ends_and_samples_arcs():
    pts, arc = polyline(SEGMENTS, 0.5)
    # a line contributes its end only; an arc one point per ≤ 0.5 m of arc
    counts = [1 if g.kind == "line" else math.ceil(g.length_m / 0.5) for g in SEGMENTS]
    assert len(pts) == 1 + sum(counts) == len(arc)
    ends = np.cumsum(counts)
    np.testing.assert_array_equal(pts[ends], [g.end_pose[:2] for g in SEGMENTS])
    np.testing.assert_allclose(arc[ends], np.cumsum([g.length_m for g in SEGMENTS]))
