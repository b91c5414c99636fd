"""core.marking without Blender: box guide, corner order, image <-> region maps."""

import numpy as np
import pytest

from trapeze.core import BOX_LABELS, marking
from trapeze.core import synthetic as syn

pytestmark = pytest.mark.nobpy


def box_image():
    K = syn.K_matrix(900.0, u0=500, v0=380)
    R, t = syn.look_at((-3.0, -4.0, 2.5), (0.6, 0.5, 0.4))
    X = np.array([[int(c) for c in lab] for lab in BOX_LABELS], float) @ np.diag([1.2, 1.0, 0.8])
    x = X @ R.T + t
    uv = x @ K.T
    return dict(zip(BOX_LABELS, uv[:, :2] / uv[:, 2:3]))


def test_box_guide_exact_from_six_corners():
    uv = box_image()
    marked = {lab: uv[lab] for lab in ("000", "100", "010", "001", "110", "101")}
    guide = marking.box_guide(marked)
    for lab in BOX_LABELS:
        assert np.allclose(guide[lab], uv[lab], atol=1e-6), lab


def test_box_guide_affine_from_four():
    uv = box_image()
    guide = marking.box_guide({lab: uv[lab] for lab in ("000", "100", "010", "001")})
    assert set(guide) == set(BOX_LABELS)
    assert np.allclose(guide["110"], uv["100"] + uv["010"] - uv["000"])
    assert marking.box_guide({"000": uv["000"]}) == {"000": uv["000"]}


def test_box_marking_order_skip_finish():
    mk = marking.ShapeMarking("parallelepiped", name="b", photo="p")
    assert mk.next_corner() == "000" and not mk.can_skip()
    for lab in ("000", "100", "010", "001"):
        assert mk.click((1.0, 2.0)) == lab
    assert mk.can_skip() and not mk.can_finish()
    assert mk.skip() == "110"
    mk.click((3.0, 4.0))  # 101
    assert not mk.can_finish()
    mk.click((5.0, 6.0))  # 011
    assert mk.can_finish() and mk.next_corner() == "111" and not mk.is_complete()
    mk.skip()
    assert mk.is_complete() and set(mk.result()) == {"000", "100", "010", "001", "101", "011"}
    assert mk.undo_last() and mk.next_corner() == "111"


def test_trapezium_cyclic_to_paper_order():
    mk = marking.ShapeMarking("trapezium")
    for p in [(0, 0), (10, 0), (10, 5), (0, 5)]:
        mk.click(p)
    X = mk.result()
    assert X.tolist() == [[0, 0], [10, 0], [0, 5], [10, 5]]  # X3X4 runs the same way as X1X2
    assert "corner 1 of 4" in marking.ShapeMarking("trapezium").prompt()


def test_region_map_round_trip_and_zoom():
    m = marking.ImageRegionMap(border=(100.0, 50.0, 900.0, 650.0), image_size=(1600, 1200))
    uv = np.array([[0, 0], [1600, 1200], [123.4, 987.6]])
    xy = m.image_to_region(uv)
    assert xy[0].tolist() == [100.0, 650.0] and xy[1].tolist() == [900.0, 50.0]  # v down, y up
    assert np.allclose(m.region_to_image(xy), uv)
    for z in (-30, 0, 17.5, 300):
        assert marking.zoom_from_fac(marking.zoom_to_fac(z)) == pytest.approx(z)


def test_hit_and_drag():
    pts = [(10, 10), (50, 50)]
    assert marking.nearest_within(pts, (48, 53), 5) == 1
    assert marking.nearest_within(pts, (30, 30), 5) is None
    assert marking.drag_position((5, 5), (0, 0), (10, -20), (2.0, 2.0), False).tolist() == [10, 15]
    assert marking.drag_position((5, 5), (0, 0), (10, -20), (2.0, 2.0), True).tolist() == [5.5, 6.0]
    assert marking.residual_colour(0.1)[1] > 0.8 and marking.residual_colour(10)[0] == 1.0
