"""Sub-pixel snapping (core/image/snap.py, core/image/snap_project.py, `trapeze snap`) against known corners.

Ground truth: images drawn with numpy (bench/snapping.py: exact supersampled
coverage, so every corner's true pixel is known), and OpenCV's sub-pixel
corners of its chessboard photos (shared data; skipped, saying why, when
absent). Clicks are seeded, up to 2.5 px from the corner.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from trapeze import core
from trapeze.cli import main
from trapeze.core.image import snap, snap_shape
from trapeze.core.base.conventions import MARK_COV_FIELD
from trapeze.core.base.geometry import dlt_homography
from devkit import synthetic as syn
from trapeze.core.model.project_model import Lines
from trapeze.core.image.snap_project import set_mark, snap_project
from trapeze.core.solving.solver import solve_full
from bench import datasets as ds
from bench import snapping as bs

REQUIRE_ENV = "TRAPEZE_REQUIRE_SHARED_DATA"


@pytest.fixture(scope="module")
def views():
    return bs.box_views()


def _clicks(seed, uv, n):
    rng = np.random.default_rng(seed)
    return [bs.click_near(rng, uv) for _ in range(n)]


# --------------------------------------------------------------------------- corners


@pytest.mark.parametrize("kind", ["Y", "L"])
def test_box_corners_snap_to_the_true_projection_within_0_3_px(views, kind):
    """Every seen corner of six rendered boxes, clicked up to 2.5 px off, lands within 0.3 px of its projection,
    or stays where it was clicked because its edges near it and along their length part: two Y corners of faces
    seen almost edge-on (two edges a pixel or two apart), at most one snap in ten, never an L."""
    worst, count, kept = 0.0, 0, 0
    for k, view in enumerate(views):
        for lab, uv in view.corners.items():
            if view.kind[lab] != kind:
                continue
            for click in _clicks(k * 10 + int(lab, 2), uv, 5):
                r = snap.snap_corner(view.image, click)
                count += 1
                if not r.ok:
                    assert kind == "Y" and "along their length" in r.note, (k, lab, r.note)
                    assert np.array_equal(r.uv, click)
                    kept += 1
                    continue
                assert r.moved_px == pytest.approx(np.hypot(*(r.uv - click)))
                worst = max(worst, float(np.hypot(*(r.uv - uv))))
    assert count >= 60 and kept <= 0.1 * count
    assert worst < 0.3


def test_the_cycles_renders_corners_snap_within_0_3_px_or_stay():
    """The synthetic example's Cycles renders (textured boxes on a checkered ground): the snapped marks are within
    0.3 px RMS of the true projections (0.6 px at worst); the others stay where they were clicked, with a note."""
    base = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples", "synthetic")
    with open(os.path.join(base, "truth.json"), encoding="utf-8") as f:
        truth = json.load(f)
    project = core.load_project(os.path.join(base, "project.json"))
    rng = np.random.default_rng(5)
    errors, kept = [], 0
    for photo in project.photos:
        P = truth["photos"][photo.id]
        K, R, t = (np.array(P[k], float) for k in ("K", "R", "t"))
        image = snap.as_image(bs.read_image(project.image_path(photo)))
        for shape in project.shapes:
            for lab in shape.marked_points(photo.id)[0]:
                X = np.array(truth["shapes"][shape.id]["corners"][lab], float)
                uv = core.camera.Camera(K, R, t).project(X)
                for click in (bs.click_near(rng, uv) for _ in range(3)):
                    r = snap.snap_corner(image, click)
                    if r.ok:
                        errors.append(float(np.hypot(*(r.uv - uv))))
                    else:
                        assert r.note and np.array_equal(r.uv, click)
                        kept += 1
    assert len(errors) >= 8, (len(errors), kept)  # measured: 13 of 123 clicks snapped, 0.23 px RMS
    assert math.sqrt(np.mean(np.square(errors))) < 0.3 and max(errors) < 0.6, errors


def test_shape_aware_snapping_on_the_cycles_renders_within_0_3_px_and_keeps_hidden_corners():
    """The synthetic example's Cycles renders, every corner of each shape clicked up to 2.5 px off and snapped along
    the edges toward its clicked neighbours: each snapped visible corner within the issue's 0.3 px of its true
    projection, never farther from it than its click by more than 3 of its std, most visible corners snapped more
    often than by the generic snap; every corner the other box hides stays where it was clicked, with a note."""
    snaps = bs.example_snaps(2, 5)
    visible = [(uv, c, r) for hidden, uv, c, r in snaps if not hidden]
    hidden = [(c, r) for h, uv, c, r in snaps if h]
    assert len(hidden) >= 6  # the long box's corners behind the tall one, in the front and right photos
    for click, r in hidden:
        assert not r.ok and r.note and np.array_equal(r.uv, click)
    errors = []
    for uv, click, r in visible:
        if r.ok:
            e = float(np.hypot(*(r.uv - uv)))
            assert e < 0.3, (uv, e)
            assert e <= float(np.hypot(*(click - uv))) + 3 * r.sigma_px
            errors.append(e)
    generic = sum(r.ok for h, _, _, r in bs.example_snaps(2, 5, shape_aware=False) if not h)
    # measured: 34 of 74 visible clicks snapped (0.12 px RMS), the generic snap 10
    assert len(errors) >= 0.3 * len(visible) and len(errors) >= 2 * generic, (len(errors), len(visible), generic)


def test_shape_aware_snapping_on_rendered_boxes_lands_on_the_truth():
    """The numpy-rendered boxes (flat faces): corners snapped along the edges toward their clicked neighbours land
    within 0.1 px of the true projection, and a corner's edges toward neighbours closer than the strip needs give
    no corner (the mark stays)."""
    worst, count = 0.0, 0
    for k, view in enumerate(bs.box_views()):
        rng = np.random.default_rng(k)
        clicks = {lab: bs.click_near(rng, uv) for lab, uv in view.corners.items()}
        for lab, uv in view.corners.items():
            nbs = core.image.snap_project.corner_neighbours("parallelepiped", lab, clicks)
            r = snap.snap_corner(view.image, clicks[lab], neighbours=nbs)
            if r.ok:
                count += 1
                worst = max(worst, float(np.hypot(*(r.uv - uv))))
    assert count >= 30 and worst < 0.1, (count, worst)
    view = bs.box_views(n=1)[0]
    lab, uv = next(iter(view.corners.items()))
    r = snap.snap_corner(view.image, uv + 1.0, neighbours=[uv + (5.0, 0.0), uv + (0.0, 5.0)])
    assert not r.ok and "edges toward its neighbours" in r.note


def test_corner_neighbours_follow_each_shapes_edges():
    """A box corner's neighbours are the three labels one digit away, a trapezium corner's its two sides' ends;
    only marked ones count, and a point has none."""
    marks = {lab: (float(i), 0.0) for i, lab in enumerate(core.base.conventions.BOX_LABELS)}
    got = core.image.snap_project.corner_neighbours("parallelepiped", "000", marks)
    assert sorted(float(p[0]) for p in got) == [1.0, 2.0, 4.0]  # 001, 010, 100
    trap = {"X1": (0.0, 0.0), "X2": (1.0, 0.0), "X3": (0.0, 1.0), "X4": (1.0, 1.0)}
    assert sorted(tuple(p) for p in core.image.snap_project.corner_neighbours("trapezium", "X1", trap)) == [(0.0, 1.0), (1.0, 0.0)]
    del trap["X3"]
    assert len(core.image.snap_project.corner_neighbours("trapezium", "X1", trap)) == 1
    assert core.image.snap_project.corner_neighbours("point", "P", {"P": (0.0, 0.0)}) == []


def test_covariance_matches_the_errors_under_image_noise():
    """With noise, eᵀC⁻¹e/2 averages about 1 (0.3 to 3: the covariance is neither far too small nor far too large)."""
    chi2 = []
    for view in bs.box_views(noise=0.02, n=3):
        for lab, uv in view.corners.items():
            for click in _clicks(int(lab, 2), uv, 4):
                r = snap.snap_corner(view.image, click)
                if r.ok:
                    e = r.uv - uv
                    chi2.append(float(e @ np.linalg.solve(r.cov, e)))
    assert len(chi2) >= 60
    assert 0.3 < np.mean(chi2) / 2 < 3.0
    # and the covariance is a covariance: symmetric, positive definite
    assert np.allclose(r.cov, r.cov.T) and np.all(np.linalg.eigvalsh(r.cov) > 0)


def _checkerboard(H_board_to_image, squares=(6, 5), size=(320, 240), background=0.5):
    """A perspective chessboard of unit squares, and its inner corners' true pixels."""
    def to_image(p):
        x = H_board_to_image @ np.array([p[0], p[1], 1.0])
        return x[:2] / x[2]

    polys = []
    for i in range(squares[0]):
        for j in range(squares[1]):
            quad = [to_image(p) for p in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1))]
            polys.append((quad, 0.9 if (i + j) % 2 else 0.1))
    corners = [to_image((i, j)) for i in range(1, squares[0]) for j in range(1, squares[1])]
    return bs.render_polygons(size, polys, background=background), corners


def test_x_junctions_of_a_perspective_chessboard_snap_within_0_1_px():
    src = np.array([[0, 0], [6, 0], [6, 5], [0, 5]], float)
    dst = np.array([[40.3, 30.1], [270.8, 52.4], [250.2, 205.7], [60.6, 190.2]])
    image, corners = _checkerboard(dlt_homography(src, dst))
    worst = 0.0
    for k, uv in enumerate(corners):
        for click in _clicks(k, uv, 3):
            r = snap.snap_corner(image, click)
            assert r.ok, r.note
            worst = max(worst, float(np.hypot(*(r.uv - uv))))
    assert worst < 0.1


def test_colour_images_snap_like_grey_ones(views):
    """An (H, W, 3) image whose channels differ in contrast gives the corner a grey image gives."""
    view = views[0]
    colour = np.stack([view.image, 0.5 * view.image, 1.0 - view.image], axis=2)
    for lab, uv in view.corners.items():
        click = _clicks(3, uv, 1)[0]
        a, b = snap.snap_corner(view.image, click), snap.snap_corner(colour, click)
        assert a.ok and b.ok
        assert np.hypot(*(a.uv - b.uv)) < 0.05


def _need_chessboard():
    ok, why = ds.available(ds.CHESSBOARD)
    if not ok:
        if os.environ.get(REQUIRE_ENV):
            pytest.fail(f"{why} ({REQUIRE_ENV} is set: the real-data tests must run here)")
        pytest.skip(why)


def test_chessboard_photos_snap_back_to_opencv_corners_within_0_25_px_rms():
    """Corners of grid rectangles moved up to 2.5 px from OpenCV's sub-pixel corners all snap back, to 0.25 px RMS."""
    _need_chessboard()
    raw = ds.chessboard_corners("raw")
    errors = []
    for pid in ds.chessboard_photo_ids():
        image = bs.read_image(os.path.join(ds.dataset_dir(ds.CHESSBOARD), "images", f"left{pid}.jpg"))
        rng = np.random.default_rng(int(pid))
        for _, c0, r0, c1, r1 in ds.CHESSBOARD_RECTANGLES:
            for c, r in ((c0, r0), (c1, r0), (c1, r1), (c0, r1)):
                uv = raw[pid][ds.chessboard_corner_index(c, r)]
                res = snap.snap_corner(image, bs.click_near(rng, uv))
                assert res.ok, (pid, c, r, res.note)
                errors.append(np.hypot(*(res.uv - uv)))
    assert len(errors) == 13 * 24
    assert math.sqrt(np.mean(np.square(errors))) < 0.25


def test_the_left_boards_outermost_corners_all_snap_onto_opencvs_within_their_noise():
    """Issue 20: every corner of the board's outermost inner rows and columns (whose X's arms run one square and
    meet the board's white margin), in all 13 left photos, clicked 3 times up to 2.5 px off, snaps, and lands on
    OpenCV's sub-pixel corner within the two's noise: OpenCV's is known to its calibration's RMS reprojection
    error (0.195 px, both coordinates: 0.138 px each), the snap's to its covariance, so d^2 / (sigma_cv^2 +
    the snap's larger variance) is at most chi-square of two degrees at the 1 % family-wise bound, and 2 on
    average within what the count allows."""
    import scipy.stats

    _need_chessboard()
    raw = ds.chessboard_corners("raw")
    sigma_cv2 = ds.chessboard_reference().rms ** 2 / 2
    outer = [(c, r) for r in range(ds.CB_ROWS) for c in range(ds.CB_COLS)
             if c in (0, ds.CB_COLS - 1) or r in (0, ds.CB_ROWS - 1)]
    z = []
    for pid in ds.chessboard_photo_ids():
        image = snap.as_image(bs.read_image(os.path.join(ds.dataset_dir(ds.CHESSBOARD), "images", f"left{pid}.jpg")))
        rng = np.random.default_rng(100 + int(pid))
        for c, r in outer:
            uv = raw[pid][ds.chessboard_corner_index(c, r)]
            for _ in range(3):
                res = snap.snap_corner(image, bs.click_near(rng, uv))
                assert res.ok, (pid, c, r, res.note)
                z.append(float(np.sum((res.uv - uv) ** 2)) / (sigma_cv2 + np.linalg.eigvalsh(res.cov)[-1]))
    z = np.array(z)
    assert len(z) == 13 * len(outer) * 3 and len(outer) == 26
    assert z.max() <= scipy.stats.chi2.ppf(1 - 0.01 / len(z), 2), z.max()
    assert z.mean() <= 2 * (1 + 3 / math.sqrt(len(z))), z.mean()


# --------------------------------------------------------------------------- marks that stay


def test_a_flat_window_keeps_the_mark_with_a_note():
    image = np.full((100, 100), 0.4)
    image[:, 80:] = 0.9  # an edge, but far from the click
    r = snap.snap_corner(image, (30.2, 40.7))
    assert not r.ok and r.cov is None and r.moved_px == 0.0
    np.testing.assert_array_equal(r.uv, [30.2, 40.7])
    assert "flat" in r.note


def test_a_single_edge_is_no_corner():
    image = bs.render_polygons((100, 100), [([(0, 0), (100, 0), (100, 47.3), (0, 52.1)], 0.9)])
    r = snap.snap_corner(image, (50.0, 49.0))
    assert not r.ok and "one edge" in r.note
    np.testing.assert_array_equal(r.uv, [50.0, 49.0])


def test_a_blank_image_keeps_the_mark():
    r = snap.snap_corner(np.zeros((50, 50)), (20.0, 20.0))
    assert not r.ok and "blank" in r.note


@pytest.mark.parametrize("uv", [(-0.5, 10.0), (10.0, 100.5), (float("nan"), 3.0)])
def test_a_mark_outside_the_image_is_kept(views, uv):
    r = snap.snap_corner(np.zeros((100, 80)), uv)
    assert not r.ok and "outside the image (80 x 100 px)" in r.note


def test_a_corner_further_than_max_move_is_not_reached(views):
    view = views[0]
    lab, uv = next(iter(view.corners.items()))
    click = uv + np.array([2.0, 1.5])  # 2.5 px away
    far = snap.snap_corner(view.image, click, max_move_px=1.5)
    assert not far.ok and "more than the 1.5 px" in far.note
    np.testing.assert_array_equal(far.uv, click)
    near = snap.snap_corner(view.image, click, max_move_px=3.0)
    assert near.ok and np.hypot(*(near.uv - uv)) < 0.3


def test_every_kept_marks_note_says_why_that_it_stays_and_what_to_do(views, monkeypatch):
    """Issue 21: a kept mark's note reads as a reason, not as a success: why, that the mark stays as marked, and (a
    corner's) what to do about it; a corner whose edges are too loose to place it says so in those words."""
    view = views[0]
    lab, uv = next(iter(view.corners.items()))
    flat = np.full((100, 100), 0.4)
    flat[:, 80:] = 0.9
    edge = bs.render_polygons((100, 100), [([(0, 0), (100, 0), (100, 47.3), (0, 52.1)], 0.9)])
    corners = [snap.snap_corner(flat, (30.2, 40.7)), snap.snap_corner(edge, (50.0, 49.0)),
               snap.snap_corner(np.zeros((50, 50)), (20.0, 20.0)), snap.snap_corner(np.zeros((100, 80)), (-0.5, 10.0)),
               snap.snap_corner(view.image, uv + np.array([2.0, 1.5]), max_move_px=1.5)]
    marked = ([(10.0, 10.0), (10.5, 10.2)], [(10.0, 10.0)], [(20.0, 30.0), (24.0, 30.0)], [(20.0, 30.0), (60.0, 31.0)])
    lines = [snap.snap_line_points(flat, pts)[0] for pts in marked]
    for r in corners + lines:
        assert not r.ok and ("stays as marked" in r.note or "mark" in r.note.split(":")[-1]), r.note
    for r in corners[:2] + corners[4:]:
        assert r.note.split("stays as marked; ")[1], r.note  # what to do
    # the shape-aware snap's loose corner (every corner loose, here): its std is named as too large for a snap
    monkeypatch.setattr(snap_shape, "HINT_MAX_SIGMA_PX", 0.0)
    nbs = core.image.snap_project.corner_neighbours("parallelepiped", lab, view.corners)
    loose = snap.snap_corner(view.image, uv + 0.5, neighbours=nbs)
    assert not loose.ok and "would place it only to" in loose.note and "a snap needs 0 px or better" in loose.note
    assert "it stays as marked; check by eye" in loose.note


def test_snapping_never_moves_a_mark_further_than_max_move():
    """On pure noise (edges everywhere, corners nowhere in particular) every snap stays within max_move_px."""
    image = np.random.default_rng(0).uniform(size=(120, 120))
    rng = np.random.default_rng(1)
    for _ in range(60):
        click = rng.uniform(10, 110, 2)
        r = snap.snap_corner(image, click, max_move_px=2.0)
        assert r.moved_px <= 2.0
        assert np.hypot(*(r.uv - click)) <= 2.0 + 1e-12


def test_a_prepared_image_snaps_like_its_array(views):
    """SnapImage (the pixels and their range, made once) gives what the array gives, float32 pixels too."""
    view = views[1]
    prepared = snap.as_image(view.image.astype(np.float32))
    assert prepared.shape == view.image.shape and snap.as_image(prepared) is prepared
    for uv in view.corners.values():
        click = _clicks(9, uv, 1)[0]
        a, b = snap.snap_corner(view.image, click), snap.snap_corner(prepared, click)
        assert a.ok and b.ok and np.hypot(*(a.uv - b.uv)) < 1e-4


def test_an_image_that_is_not_an_image_is_refused():
    with pytest.raises(core.TrapezeError, match="H x W"):
        snap.snap_corner(np.zeros(10), (1.0, 1.0))
    with pytest.raises(core.TrapezeError, match="real numbers"):
        snap.snap_corner(np.zeros((10, 10), dtype=complex), (1.0, 1.0))


# --------------------------------------------------------------------------- points on an edge


def test_line_points_move_across_onto_their_edge():
    """Points 1-2 px off a rendered edge move onto it along its normal; along it they stay where they were."""
    a, b = np.array([20.3, 30.2]), np.array([180.6, 75.9])  # the edge, from a to b
    image = bs.render_polygons((200, 120), [([a, b, (200, 120), (0, 120)], 0.8)], background=0.2)
    direction = (b - a) / np.linalg.norm(b - a)
    normal = np.array([-direction[1], direction[0]])
    offsets = [1.5, -1.0, 2.0]
    points = [a + s * (b - a) + off * normal for s, off in zip((0.2, 0.5, 0.8), offsets)]
    results = snap.snap_line_points(image, points)
    for p, r in zip(points, results):
        assert r.ok, r.note
        assert abs(normal @ (r.uv - a)) < 0.05  # on the edge
        assert abs(direction @ (r.uv - p)) < 0.05  # not moved along it
        assert r.cov.shape == (2, 2) and normal @ r.cov @ normal < direction @ r.cov @ direction


@pytest.mark.parametrize("distractor", ["texture", "crossing"])
def test_a_line_point_by_a_distraction_lands_on_the_true_edge_or_stays(distractor):
    """A 25 px segment from a point next to a short parallel texture edge 2-3.5 px off the true edge, or a shadow's
    edge crossing it (bench.snapping.render_distracted_edge), either lands on the true edge within what the image
    claims for it across (its covariance less the real photos' floor, snap.LINE_MODEL_SIGMA_PX: chi-square of one
    degree, each point under the 1 % family-wise bound, and on average at most 1 within what the number of points
    allows) or stays where it was clicked, with a note; most of them snap."""
    import scipy.stats

    rng = np.random.default_rng(5)
    chi2, kept, total = [], 0, 0
    for noise in (0.0, 0.02):
        for _ in range(40):
            img, on_edge, normal, pts = bs.render_distracted_edge(rng, distractor, noise=noise)
            r = snap.snap_line_points(img, pts[:2])[0]
            total += 1
            if not r.ok:
                assert np.array_equal(r.uv, pts[0]) and r.note and r.cov is None
                kept += 1
                continue
            e = float(normal @ (r.uv - on_edge))
            chi2.append(e * e / (float(normal @ r.cov @ normal) - snap.LINE_MODEL_SIGMA_PX**2))
    chi2 = np.array(chi2)
    bound = scipy.stats.chi2.ppf(1 - 0.01 / total, 1)
    assert chi2.max() <= bound, (chi2.max(), bound)
    assert chi2.mean() <= 1 + 3 * math.sqrt(2 / len(chi2)), chi2.mean()
    assert len(chi2) >= total / 2, (len(chi2), kept)


def test_line_points_need_a_line():
    image = np.zeros((50, 50))
    assert not snap.snap_line_points(image, [(10.0, 10.0)])[0].ok
    kept = snap.snap_line_points(image, [(10.0, 10.0), (10.5, 10.2)])
    assert all(not r.ok and "too close" in r.note for r in kept)


# --------------------------------------------------------------------------- projects


def _box_project(view, tmp_path=None, image_name="box.png"):
    rng = np.random.default_rng(42)
    marks = {lab: bs.click_near(rng, uv) for lab, uv in view.corners.items()}
    doc = view.project_dict(marks)
    # a trapezium on one face too (a list of marks in the file, labelled X1..X4 in memory)
    face = next(f for f in core.BOX_FACES.values() if all(lab in view.corners for lab in f))
    doc["shapes"].append({"id": "face", "kind": "trapezium", "known": {"r": 1.0, "angle_deg": 90.0},
                          "marks": {"photo": core.trapezium_from_cyclic([marks[lab] for lab in face]).tolist()}})
    if tmp_path is not None:
        from PIL import Image

        Image.fromarray(np.clip(view.image * 255 + 0.5, 0, 255).astype(np.uint8)).save(tmp_path / image_name)
        doc["photos"][0]["image"] = image_name
    return doc, face


def test_snap_project_writes_back_every_kind_and_leaves_the_input_alone(views):
    view = views[0]
    doc, face = _box_project(view)
    project = core.parse_project(doc)
    before = core.project_to_dict(project)
    snapped, snaps = snap_project(project, {"photo": view.image})
    assert core.project_to_dict(project) == before
    assert len(snaps) == len(view.corners) + 4 and all(s.result.ok for s in snaps)
    box, trap = snapped.shape("box"), snapped.shape("face")
    for lab, uv in view.corners.items():
        assert np.hypot(*(box.marks["photo"][lab] - uv)) < 0.3
    for lab, uv in zip(core.base.conventions.TRAPEZIUM_LABELS, core.trapezium_from_cyclic([view.corners[f] for f in face])):
        assert np.hypot(*(trap.marked_points("photo")[1][core.base.conventions.TRAPEZIUM_LABELS.index(lab)] - uv)) < 0.3
    # the covariances go into the file and come back through the reader, without a warning
    data = core.project_to_dict(snapped)
    assert set(data["shapes"][0][MARK_COV_FIELD]["photo"]) == set(view.corners)
    again = core.parse_project(json.loads(json.dumps(data)))
    assert again.warnings == []
    assert again.shape("box").extra[MARK_COV_FIELD] == data["shapes"][0][MARK_COV_FIELD]


def test_snap_project_snaps_a_points_mark_as_a_corner_and_the_file_keeps_its_covariance(views):
    """A point (kind "point", a control point at the box's corner) clicked near a corner of the rendered box snaps
    there by its window alone (a point has no shape edges), within 0.3 px of the truth; its covariance is written under the label "P", read back
    without a warning, and whitens the mark as a corner's (core.solving.mark_weights)."""
    view = views[0]
    doc, _ = _box_project(view)
    rng = np.random.default_rng(3)
    pins = [lab for lab in view.corners if view.kind[lab] == "L"][:1] + [lab for lab in view.corners
                                                                          if view.kind[lab] == "Y"][:1]
    for lab in pins:
        X = np.array([int(c) for c in lab], float) @ syn.box_edges(view.lengths, (90.0, 90.0, 90.0))
        doc["shapes"].append({"id": f"pin{lab}", "kind": "point", "known": {"position": [float(c) for c in X]},
                              "marks": {"photo": [float(c) for c in bs.click_near(rng, view.corners[lab])]}})
    snapped, snaps = snap_project(core.parse_project(doc), {"photo": view.image})
    data = core.project_to_dict(snapped)
    again = core.parse_project(json.loads(json.dumps(data)))
    assert again.warnings == []
    moved = 0
    for lab in pins:
        (s,) = [s for s in snaps if s.shape == f"pin{lab}"]
        assert s.label == "P" and not s.on_edge
        if not s.result.ok:  # a Y whose edges near it and along them part stays, as any corner
            assert "along their length" in s.result.note and np.array_equal(s.result.uv, s.before)
            continue
        moved += 1
        uv = again.shape(f"pin{lab}").marks["photo"]["P"]
        assert np.hypot(*(uv - view.corners[lab])) < 0.3
        c = again.shape(f"pin{lab}").extra[MARK_COV_FIELD]["photo"]["P"]
        assert c == pytest.approx([s.result.cov[0, 0], s.result.cov[0, 1], s.result.cov[1, 1]])
        W = core.solving.mark_weights.corner_whiteners(again.shape(f"pin{lab}"), "photo", ["P"], 1.0)
        assert W is not None and np.linalg.norm(W[0], 2) > 3  # a snapped mark counts many clicks
    assert moved >= 1


def test_set_mark_moves_one_mark_of_any_kind():
    tz = core.Trapezium(id="t", marks={"p": {lab: np.zeros(2) for lab in core.base.conventions.TRAPEZIUM_LABELS}})
    set_mark(tz, "p", "X3", (1.0, 2.0))
    labels, points = tz.marked_points("p")
    np.testing.assert_array_equal(points, [[0, 0], [0, 0], [1, 2], [0, 0]])
    box = core.Parallelepiped(id="b", marks={"p": {"000": np.zeros(2)}})
    set_mark(box, "p", "000", (3.0, 4.0))
    np.testing.assert_array_equal(box.marks["p"]["000"], [3.0, 4.0])


def test_photos_without_a_usable_image_keep_their_marks_with_a_reason(views):
    view = views[0]
    doc, _ = _box_project(view)
    project = core.parse_project(doc)
    for images, reason in (({}, "has no image"), ({"photo": "its image x.png does not exist"}, "x.png does not exist"),
                           ({"photo": np.zeros((10, 10))}, "the image is 10 x 10 px but the photo's size is 640 x 480")):
        snapped, snaps = snap_project(project, images)
        assert all(not s.result.ok and reason in s.result.note for s in snaps)
        assert core.project_to_dict(snapped) == core.project_to_dict(project)


@pytest.mark.parametrize("bad, message", [
    ({"photo": {"111": [1.0, 0.0]}}, "not a covariance"),
    ({"photo": {"111": [1.0, 2.0, 1.0]}}, "not a covariance"),
    ({"photo": {"111": [1.0, 0.0, True]}}, "not a covariance"),
    ({"photo": {"999": [1.0, 0.0, 1.0]}}, "not one of the shape's marks"),
    ({"other": {}}, "in which the shape has no marks"),
    ([], "expected"),
])
def test_the_reader_refuses_a_malformed_covariance(views, bad, message):
    doc, _ = _box_project(views[0])
    doc["shapes"][0][MARK_COV_FIELD] = bad
    with pytest.raises(core.ProjectFormatError, match=message):
        core.parse_project(doc)


def _with_lines(doc, view, face, offsets=(1.5, -1.2, 2.0)):
    """`doc` with a lines set along the two parallel edges face[0]-face[1] and face[3]-face[2] of the box, each
    marked by three points pushed `offsets` px off the edge; returns the doc and the edges' true end points."""
    edges = [(view.corners[face[0]], view.corners[face[1]]), (view.corners[face[3]], view.corners[face[2]])]
    letter = "abc"[next(k for k in range(3) if face[0][k] != face[1][k])]
    lines = []
    for a, b in edges:
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]])
        lines.append([[float(c) for c in a + s * (b - a) + off * n] for s, off in zip((0.3, 0.5, 0.7), offsets)])
    doc["shapes"].append({"id": "edges", "kind": "lines", "direction": {"shape": "box", "edge": letter},
                          "marks": {"photo": lines}})
    return doc, edges


def test_snap_project_moves_line_points_across_onto_their_edges(views):
    """A lines set's points, 1-2 px off the box's edges, move onto them (perpendicularly), with a covariance known
    across the edge that the file keeps and the solver reads back."""
    view = views[0]
    doc, face = _box_project(view)
    doc, edges = _with_lines(doc, view, face)
    project = core.parse_project(doc)
    snapped, snaps = snap_project(project, {"photo": view.image})
    on_edge = [s for s in snaps if s.shape == "edges"]
    assert [s.label for s in on_edge] == ["1.1", "1.2", "1.3", "2.1", "2.2", "2.3"]
    assert all(s.on_edge and s.result.ok for s in on_edge), [s.result.note for s in on_edge]
    lines = snapped.shape("edges").marks["photo"]
    for (a, b), before, after in zip(edges, project.shape("edges").marks["photo"], lines):
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]])
        assert np.all(np.abs((after - a) @ n) < 0.1)  # on the edge
        assert np.all(np.abs((after - before) @ d) < 0.05)  # moved across it only
    for s in on_edge:  # the std that matters is across the edge: the real photos' floor and the image's claim
        assert snap.LINE_MODEL_SIGMA_PX < s.sigma_px < snap.LINE_MODEL_SIGMA_PX + 0.05 < s.result.sigma_px
    data = core.project_to_dict(snapped)
    entry = next(sh for sh in data["shapes"] if sh["id"] == "edges")
    assert set(entry[MARK_COV_FIELD]["photo"]) == {s.label for s in on_edge}
    again = core.parse_project(json.loads(json.dumps(data)))
    assert again.warnings == [] and again.shape("edges").extra[MARK_COV_FIELD] == entry[MARK_COV_FIELD]
    weights = solve_full(again).bundle.line_w
    # known to about LINE_MODEL_SIGMA_PX against 1 px clicks (1.2-2 px off their edges: the snap outweighs them)
    assert weights is not None and np.all(weights > 1.0 / (snap.LINE_MODEL_SIGMA_PX + 0.05))


def test_the_reader_refuses_a_line_covariance_for_a_point_not_marked(views):
    doc, face = _box_project(views[0])
    doc, _ = _with_lines(doc, views[0], face)
    doc["shapes"][-1][MARK_COV_FIELD] = {"photo": {"3.1": [0.01, 0.0, 1.0]}}
    with pytest.raises(core.ProjectFormatError, match="not one of the shape's marks"):
        core.parse_project(doc)


def test_set_mark_moves_a_point_of_a_marked_line():
    ls = Lines(id="l", marks={"p": [np.zeros((2, 2)), np.zeros((3, 2))]})
    set_mark(ls, "p", "2.3", (5.0, 6.0))
    labels, points = ls.marked_points("p")
    assert labels[-1] == "2.3" and points[-1].tolist() == [5.0, 6.0] and np.count_nonzero(points) == 2


# --------------------------------------------------------------------------- the command line


def test_cli_snaps_a_project_and_prints_each_move(views, tmp_path, capsys):
    view = views[0]
    doc, _ = _box_project(view, tmp_path)
    src = tmp_path / "p.json"
    src.write_text(json.dumps(doc))
    text_before = src.read_text()
    out = tmp_path / "snapped.json"
    assert main(["snap", str(src), "-o", str(out)]) == 0
    assert src.read_text() == text_before
    snapped = core.load_project(str(out))
    for lab, uv in view.corners.items():
        assert np.hypot(*(snapped.shape("box").marks["photo"][lab] - uv)) < 0.3
    printed = capsys.readouterr()
    header, *rows = printed.out.splitlines()
    assert header.split() == ["photo", "shape", "mark", "moved", "px", "sigma", "px"]
    assert len(rows) == len(view.corners) + 4 and all("kept" not in row for row in rows)
    assert f"{len(view.corners) + 4} of {len(view.corners) + 4} marks snapped" in printed.err
    # the snapped project solves, nearer the true focal length than the clicks
    f_clicks = core.solve(core.parse_project(view.project_dict({lab: doc["shapes"][0]["marks"]["photo"][lab]
                                                                for lab in view.corners})), uncertainty=False)
    f_snapped = core.solve(snapped, uncertainty=False)
    assert abs(f_snapped.photos["photo"].K[0, 0] - 700) < abs(f_clicks.photos["photo"].K[0, 0] - 700)


def test_a_snapped_project_written_in_another_folder_still_finds_its_photos(views, tmp_path):
    """The photos' image paths are relative to the project file: written elsewhere, they are re-expressed
    from there (they used to stay as they were, and the snapped project had lost its photos)."""
    doc, _ = _box_project(views[0], tmp_path)
    src = tmp_path / "p.json"
    src.write_text(json.dumps(doc))
    for out in (tmp_path / "deeper" / "snapped.json", tmp_path.parent / f"{tmp_path.name}-snapped.json"):
        out.parent.mkdir(exist_ok=True)
        assert main(["snap", str(src), "-o", str(out)]) == 0
        written = json.loads(out.read_text())["photos"][0]["image"]
        assert not os.path.isabs(written) and "\\" not in written
        snapped = core.load_project(str(out))
        assert os.path.samefile(snapped.image_path(snapped.photos[0]), tmp_path / doc["photos"][0]["image"])


def _unusable_image(doc, tmp_path, case):
    """Make `doc`'s first photo's image unusable in one of the ways `trapeze snap` names."""
    if case == "no image":
        del doc["photos"][0]["image"]
    elif case == "missing file":
        doc["photos"][0]["image"] = "nowhere.png"
    elif case == "unreadable":
        (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n this is not a PNG")
        doc["photos"][0]["image"] = "bad.png"
    elif case == "huge":
        # a small file whose header claims 60000 x 60000 pixels (a decompression bomb)
        import struct
        import zlib

        def chunk(kind, body):
            return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

        data = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 60000, 60000, 8, 0, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b""))
        (tmp_path / "huge.png").write_bytes(data)
        doc["photos"][0]["image"] = "huge.png"
    else:
        from PIL import Image

        Image.fromarray(np.zeros((48, 64), np.uint8)).save(tmp_path / "small.png")
        doc["photos"][0]["image"] = "small.png"


UNUSABLE = [
    ("no image", "the photo has no image to snap to"),
    ("missing file", "does not exist"),
    ("unreadable", "cannot be read"),
    ("huge", "cannot be read (DecompressionBombError"),
    ("other size", "the image is 64 x 48 px but the photo's size is 640 x 480"),
]


@pytest.mark.parametrize("case, note", UNUSABLE)
def test_cli_refuses_when_no_photo_has_a_usable_image_and_writes_nothing(views, tmp_path, capsys, case, note):
    """Nothing can be snapped: the command refuses (exit status 2) in one line that says why for the photo, and
    writes nothing."""
    doc, _ = _box_project(views[0], tmp_path)
    _unusable_image(doc, tmp_path, case)
    src, out = tmp_path / "p.json", tmp_path / "s.json"
    src.write_text(json.dumps(doc))
    assert main(["snap", str(src), "-o", str(out)]) == 2
    printed = capsys.readouterr()
    err = printed.err.strip().splitlines()
    assert len(err) == 1 and "nothing snapped" in err[0] and "'photo'" in err[0] and note in err[0], err
    assert printed.out == "" and not out.exists()


@pytest.mark.parametrize("case, note", UNUSABLE)
def test_cli_says_once_for_a_photo_without_a_usable_image_that_nothing_was_snapped_there(views, tmp_path, capsys,
                                                                                         case, note):
    """Two photos, one with an image that cannot be used: that photo gets one line saying nothing was snapped in it
    and why (not one a mark), its marks stay, the other photo's marks snap, and the project is written (exit 0)."""
    view = views[0]
    doc, _ = _box_project(view, tmp_path)
    doc["photos"].append(dict(doc["photos"][0], id="other"))  # the same photo again, with its image
    for shape in doc["shapes"]:
        shape["marks"]["other"] = json.loads(json.dumps(shape["marks"]["photo"]))
    _unusable_image(doc, tmp_path, case)  # the first photo's
    src, out = tmp_path / "p.json", tmp_path / "s.json"
    src.write_text(json.dumps(doc))
    assert main(["snap", str(src), "-o", str(out)]) == 0
    printed = capsys.readouterr()
    rows = printed.out.splitlines()[1:]
    n = len(view.corners) + 4
    photo_rows = [row for row in rows if row.split()[0] == "photo"]
    assert len(photo_rows) == 1 and "nothing snapped in this photo" in photo_rows[0] and note in photo_rows[0]
    assert f"{n} marks" in photo_rows[0]
    assert len(rows) == 1 + n and all("kept" not in row for row in rows if row.split()[0] == "other")
    assert f"{n} of {2 * n} marks snapped" in printed.err and "nothing snapped in 1 photo" in printed.err
    written = core.project_to_dict(core.load_project(str(out)))["shapes"]
    assert [s["marks"]["photo"] for s in written] == [s["marks"]["photo"] for s in doc["shapes"]]
    assert all("photo" not in s.get(MARK_COV_FIELD, {}) for s in written)


def test_cli_refuses_to_overwrite_the_project_or_write_into_a_folder(views, tmp_path, capsys):
    doc, _ = _box_project(views[0], tmp_path)
    src = tmp_path / "p.json"
    src.write_text(json.dumps(doc))
    before = src.read_text()
    assert main(["snap", str(src), "-o", str(src)]) == 2
    assert "would overwrite the project" in capsys.readouterr().err
    assert src.read_text() == before
    assert main(["snap", str(src), "-o", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err


def test_cli_refuses_an_unreadable_project_and_writes_nothing(tmp_path, capsys):
    src, out = tmp_path / "p.json", tmp_path / "s.json"
    src.write_text("{not json")
    assert main(["snap", str(src), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("trapeze: error:")
    assert not out.exists()


def test_cli_table_into_a_closed_pipe_still_writes_the_project(views, tmp_path):
    """`trapeze snap P -o S | head -1`: the reader leaves early; the project is written, exit status 0."""
    import subprocess
    import sys

    doc, _ = _box_project(views[0], tmp_path)
    src, out = tmp_path / "p.json", tmp_path / "s.json"
    src.write_text(json.dumps(doc))
    proc = subprocess.Popen([sys.executable, "-m", "trapeze", "snap", str(src), "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    proc.stdout.close()  # nobody reads the table
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert b"internal error" not in err
    assert core.load_project(str(out)).shape("box").marks["photo"]
