"""Snapping marked lines (core.image.snap.snap_line_points, core.image.snap_evidence) against rendered edges of known place.

Issue 21: a snapped line stays on the one straight edge its points lie on
(fitted along its whole length, both ends together), stays as marked where a
second parallel edge is in reach, never leaves the photo, and is weighted by
the evidence. Images are drawn with numpy (bench.snapping.render_polygons:
exact supersampled coverage), so every edge's true place is known.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats

from trapeze import core
from trapeze.core.image import snap
from trapeze.core.image import snap_evidence
from trapeze.core.image.snap_project import snap_project
from bench import snapping as bs

SIZE = (200, 120)


def _edge_image(a, b, grey=0.8, background=0.2, size=SIZE):
    """The photo split by the line through a and b (each well outside it): one side `grey`, the other `background`."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    _, n = _normal(a, b)
    far = 10.0 * float(np.hypot(*size))
    return bs.render_polygons(size, [([a, b, b + far * n, a + far * n], grey)], background=background)


def _normal(a, b):
    d = (np.asarray(b, float) - a) / np.linalg.norm(np.asarray(b, float) - a)
    return d, np.array([-d[1], d[0]])


def test_a_tilted_line_snaps_both_ends_onto_its_edge():
    """A two-point line whose ends are 2 px off its edge on opposite sides (tilted across it) is fitted as one line:
    both ends land on the edge, each moved across only."""
    a, b = np.array([20.3, 60.2]), np.array([180.6, 50.9])
    image = _edge_image(a - 100 * (b - a), b + 100 * (b - a))
    d, n = _normal(a, b)
    points = [a + 0.15 * (b - a) + 2.0 * n, a + 0.85 * (b - a) - 2.0 * n]
    results = snap.snap_line_points(image, points)
    for p, r in zip(points, results):
        assert r.ok, r.note
        assert abs(n @ (r.uv - a)) < 0.05 and abs(d @ (r.uv - p)) < 0.1


def test_a_line_on_a_thin_band_stays_and_says_so():
    """A dark bar 2.5 px wide on a light ground (a frame, a mullion): a line marked on either of its edges, or along
    its middle, stays as marked, its note naming the band; a line on a lone edge of the same contrast snaps."""
    W, H = SIZE
    top, width = 60.3, 2.5
    bar = [((0.0, top), (W, top), (W, top + width), (0.0, top + width))]
    image = bs.render_polygons(SIZE, [(bar[0], 0.15)], background=0.8)
    for v in (top, top + width, top + width / 2):
        points = [(30.0, v + 0.4), (170.0, v - 0.3)]
        results = snap.snap_line_points(image, points)
        assert all(not r.ok and "thin band" in r.note and np.array_equal(r.uv, p) for r, p in zip(results, points))
    lone = bs.render_polygons(SIZE, [(((0.0, top), (W, top), (W, H), (0.0, H)), 0.15)], background=0.8)
    results = snap.snap_line_points(lone, [(30.0, top + 0.9), (170.0, top - 0.8)])
    assert all(r.ok and abs(r.uv[1] - top) < 0.05 for r in results), [r.note for r in results]


def test_a_line_across_two_parallel_edges_never_snaps_tilted():
    """The marked line lies on one edge for 60 % of its length and on a parallel edge 2 px beside it for the rest
    (a step in the outline): it either stays, or snaps onto the one edge its longer part lies on, at both ends;
    never onto a line tilted between the two."""
    W, H = SIZE
    step_u, v0, v1 = 116.0, 60.0, 62.0
    image = bs.render_polygons(SIZE, [(((0.0, v0), (step_u, v0), (step_u, H), (0.0, H)), 0.8),
                                      (((step_u, v1), (W, v1), (W, H), (step_u, H)), 0.8)], background=0.2)
    points = [(20.0, v0 + 0.3), (180.0, v1 - 0.2)]
    results = snap.snap_line_points(image, points)
    if results[0].ok:
        assert all(abs(r.uv[1] - v0) < 0.1 for r in results), [r.uv for r in results]
    else:
        assert all(not r.ok and np.array_equal(r.uv, p) for r, p in zip(results, points))


def test_a_snapped_line_never_leaves_the_photo():
    """A line marked along an edge that runs off the photo, its end just outside it (as York's labelled ends lie up
    to 0.25 px past the border, which the reader accepts): every snapped point is inside [0, W] x [0, H]."""
    W, H = SIZE
    for a, b in (((-5.0, 40.0), (120.0, 70.0)), ((80.0, -3.0), (95.0, 130.0)), ((60.0, 20.0), (210.0, 30.0))):
        a, b = np.asarray(a), np.asarray(b)
        image = _edge_image(a - 100 * (b - a), b + 100 * (b - a))
        d, n = _normal(a, b)
        t0 = max((-a[0] / d[0]) if d[0] > 0 else 0.0, (-a[1] / d[1]) if d[1] > 0 else 0.0)  # where it enters
        t1 = min(((W - a[0]) / d[0]) if d[0] > 0 else math.inf, ((H - a[1]) / d[1]) if d[1] > 0 else math.inf)
        points = [a + (t0 - 0.2) * d + 0.6 * n, a + (t0 + 0.6 * (t1 - t0)) * d - 0.7 * n, a + (t1 + 0.2) * d + 0.5 * n]
        results = snap.snap_line_points(image, points)
        assert results[1].ok, results[1].note
        for r in results:
            assert 0.0 <= r.uv[0] <= W and 0.0 <= r.uv[1] <= H, r.uv


# --------------------------------------------------------------------------- the evidence


def _pencil(vp, count=8, length=120.0, seed=0):
    """`count` two-point segments on lines through the vanishing point `vp`, spread over a 640 x 480 photo (10 of
    them marked: 8 residual degrees of freedom, enough for core.image.snap_evidence's check)."""
    rng = np.random.default_rng(seed)
    lines = []
    for k in range(count):
        start = np.array([60.0 + 520.0 * k / (count - 1), rng.uniform(250, 420)])
        d = (np.asarray(vp, float) - start) / np.linalg.norm(np.asarray(vp, float) - start)
        lines.append(np.array([start, start + length * d]))
    return lines


@pytest.mark.parametrize("vp", [(300.0, -900.0), (5000.0, 260.0)])
def test_the_concurrency_scatter_is_zero_for_lines_through_one_point_and_the_noise_otherwise(vp):
    """concurrency_rss: 0 (to round-off) for segments on lines through one point, finite or nearly at infinity;
    with N(0, sigma) noise on every point, RSS / sigma^2 is chi-square of (points - lines - 2) degrees."""
    exact = _pencil(vp)
    assert snap_evidence.concurrency_rss(exact) < 1e-9  # px^2, of coordinates in the hundreds
    rng = np.random.default_rng(1)
    sigma, trials = 0.3, 60
    dof = 2 * len(exact) - len(exact) - 2
    ratios = [snap_evidence.concurrency_rss([p + rng.normal(0, sigma, p.shape) for p in exact]) / sigma**2
              for _ in range(trials)]
    assert abs(np.mean(ratios) / dof - 1) < 3 * math.sqrt(2 / dof / trials), np.mean(ratios)


def _pencil_project(vp, offsets, seed=0):
    """A photo of light and dark wedges between the lines of a pencil through `vp` (their edges), and a project
    marking every edge by two points moved `offsets(rng)` px across it; one body, principal point known."""
    W, H = 640, 480
    lines = _pencil(vp, count=12, seed=seed)
    far = [np.asarray(vp, float) + 4000.0 * (ln[0] - vp) / np.linalg.norm(ln[0] - vp) for ln in lines]
    near = [np.asarray(vp, float) + 0.02 * (f - vp) for f in far]
    wedges = [([near[k], far[k], far[k + 1], near[k + 1]], 0.25 + 0.5 * (k % 2)) for k in range(len(lines) - 1)]
    image = bs.render_polygons((W, H), wedges, background=0.5)
    rng = np.random.default_rng(seed + 1)
    marks = []
    for ln in lines[1:-1]:  # the edges between two wedges
        _, n = _normal(ln[0], ln[1])
        marks.append([[float(c) for c in p + offsets(rng) * n] for p in ln])
    doc = {"format": "trapeze.project", "version": 1, "units": "m",
           "photos": [{"id": "p", "size": [W, H], "camera": "c"}],
           "cameras": [{"id": "c", "skew": 0, "aspect": 1.0, "principal_point": "center", "focal_px": None}],
           "shapes": [{"id": "edges", "kind": "lines", "direction": "z", "marks": {"p": marks}}]}
    return core.parse_project(doc), image


def test_lines_already_on_their_edges_stay_as_marked():
    """Marks within 0.05 px of their edges (careful labels): snapping cannot make the lines meet clearly better at
    their vanishing point, so every line stays as marked, with the note that says so."""
    project, image = _pencil_project((300.0, -900.0), lambda rng: rng.uniform(-0.05, 0.05))
    _, snaps = snap_project(project, {"p": image})
    assert snaps and all(not s.result.ok and "vanishing points not clearly better" in s.result.note for s in snaps)


def test_clicked_lines_snap_and_are_weighted_no_more_than_their_moves_support():
    """Marks 1-2 px off their edges (clicks): the lines snap onto their edges (within 0.1 px across), and each
    point's variance across is at least the real photos' floor, LINE_MODEL_SIGMA_PX^2."""
    project, image = _pencil_project((300.0, -900.0), lambda rng: rng.choice([-1, 1]) * rng.uniform(1.0, 2.0))
    _, snaps = snap_project(project, {"p": image})
    assert snaps and all(s.result.ok for s in snaps), [s.result.note for s in snaps if not s.result.ok]
    vp = np.array([300.0, -900.0])
    for s in snaps:
        d = (vp - s.result.uv) / np.linalg.norm(vp - s.result.uv)
        assert abs(np.cross(d, s.result.uv - vp)) < 0.1  # on its line through the vanishing point
        assert s.sigma_px >= snap.LINE_MODEL_SIGMA_PX


def test_the_evidence_test_keeps_what_chance_would_give_and_applies_a_clear_gain():
    """LineEvidence.improved at the bounds: a scatter ratio that chance gives under no gain is not improvement (at
    most 1 % of trials under EVIDENCE_MIN_GAIN's ratio); a ratio of a hundredth is, with 5 degrees of freedom."""
    rng = np.random.default_rng(2)
    dof = 12
    chance = [snap_evidence.LineEvidence(before=rng.chisquare(dof) / dof,
                                         after=rng.chisquare(dof) / dof / snap_evidence.EVIDENCE_MIN_GAIN, dof=dof)
              for _ in range(2000)]
    assert np.mean([e.improved for e in chance]) <= 0.01 + 3 * math.sqrt(0.01 * 0.99 / 2000)
    assert snap_evidence.LineEvidence(before=1.0, after=0.01, dof=snap_evidence.EVIDENCE_MIN_DOF).improved
    bound = snap_evidence.LineEvidence(before=1.0, after=0.25, dof=20)
    assert bound.variance_across(0.01, 0.01, 1.0) >= 0.25 * scipy.stats.f.ppf(snap_evidence.EVIDENCE_LEVEL, 20, 20)
