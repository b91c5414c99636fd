"""core.tool.segments: whether a hand-drawn segment lies on a detected one, and where its ends go on it."""

from __future__ import annotations

import numpy as np
import pytest

from trapeze.core.tool import segments as sg


def _detected(angle_deg=20.0, n=5, length=300.0, at=(400.0, 300.0)):
    """Points along a straight line (exact), its unit direction and normal."""
    d = np.array([np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))])
    pts = np.asarray(at) + np.outer(np.linspace(0.0, length, n), d)
    return pts, d, np.array([-d[1], d[0]])


def _rotated(v, deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def test_the_fitted_line_of_exact_points_is_their_line_along_their_order():
    pts, d, n = _detected()
    c, got = sg.fitted_line(pts)
    assert np.allclose(got, d, atol=1e-12)
    assert np.allclose(sg.distances_across(pts, (c, got)), 0.0, atol=1e-9)
    _, back = sg.fitted_line(pts[::-1])
    assert np.allclose(back, -d, atol=1e-12)


def test_projection_moves_points_across_only():
    pts, d, n = _detected()
    line = sg.fitted_line(pts)
    off = pts[[1, 3]] + np.array([[1.3], [-0.7]]) * n
    on = sg.project_across(off, line)
    assert np.allclose(sg.distances_across(on, line), 0.0, atol=1e-9)  # on the line
    assert np.allclose((on - off) @ d, 0.0, atol=1e-9)  # not moved along it
    assert np.allclose(on, pts[[1, 3]], atol=1e-9)


@pytest.mark.parametrize("off, turn, snaps", [
    ((1.0, 1.0), 0.0, True), ((-1.9, 1.9), 0.0, True), ((1.0, -1.0), 0.0, True),  # both ends within 2 px
    ((0.0, 0.0), 0.3, True),
    ((2.5, 2.5), 0.0, False), ((5.0, 5.0), 0.0, False), ((0.0, 2.5), 0.0, False),  # an end beyond 2 px
])
def test_a_hand_segment_lies_on_a_detected_one_within_two_pixels(off, turn, snaps):
    pts, d, n = _detected()
    p, q = pts[1] + off[0] * n, pts[3] + off[1] * n
    if turn:
        mid = (p + q) / 2
        p, q = mid + _rotated(p - mid, turn), mid + _rotated(q - mid, turn)
    assert (sg.lies_on(p, q, pts) is not None) == snaps


def test_the_angle_test_is_two_degrees_whatever_the_length():
    """A short hand segment turned 3 degrees about a point on the line stays within 2 px at both ends but is
    not the detected edge; 1.5 degrees is."""
    pts, d, n = _detected()
    mid = pts[2]
    for deg, snaps in ((1.5, True), (3.0, False), (5.0, False)):
        half = _rotated(d, deg) * 20.0  # ends 20 px from the middle: 1 px across at 3 degrees
        assert (sg.lies_on(mid - half, mid + half, pts) is not None) == snaps, deg
    assert sg.angle_deg(d, -d) == pytest.approx(0.0, abs=1e-6)  # a line has no orientation


def test_a_separate_stretch_of_the_same_line_is_not_under_it():
    pts, d, n = _detected(length=100.0)
    assert sg.lies_on(pts[0] + 150 * d, pts[0] + 250 * d, pts) is None
    assert sg.lies_on(pts[0] + 80 * d, pts[0] + 250 * d, pts) is not None  # overlapping: it is


def test_the_nearest_of_several_detected_segments_is_taken():
    pts, d, n = _detected()
    near, far = pts + 0.4 * n, pts - 1.5 * n
    p, q = pts[1], pts[3]
    assert sg.segment_under(p, q, [far, near]) == 1
    assert sg.segment_under(p + 10 * n, q + 10 * n, [far, near]) is None
    assert sg.segment_under(p, q, []) is None
    assert sg.lies_on(p, p, pts) is None  # no direction: lies on nothing


def test_a_click_is_a_press_and_release_within_three_region_pixels():
    assert sg.is_click((100.0, 100.0), (102.0, 102.0))  # 2.8 px
    assert not sg.is_click((100.0, 100.0), (103.0, 101.0))  # 3.2 px
