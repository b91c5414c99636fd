"""core.tool.marking without Blender: box guide, corner order, image <-> region maps."""

import numpy as np
import pytest

from trapeze.core import BOX_LABELS
from trapeze.core.tool import marking
from devkit import synthetic as syn
from devkit.oracles import zoom_from_fac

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
    assert {lab: uv.tolist() for lab, uv in X.items()} == {"X1": [0, 0], "X2": [10, 0], "X3": [0, 5], "X4": [10, 5]}  # X3X4 runs the same way as X1X2
    assert list(X) == ["X1", "X2", "X3", "X4"]
    assert "corner 1 of 4" in marking.ShapeMarking("trapezium").prompt()


def test_region_map_round_trip_and_zoom():
    m = marking.ImageRegionMap(border=(100.0, 50.0, 900.0, 650.0), image_size=(1600, 1200))
    uv = np.array([[0, 0], [1600, 1200], [123.4, 987.6]])
    xy = m.image_to_region(uv)
    assert xy[0].tolist() == [100.0, 650.0] and xy[1].tolist() == [900.0, 50.0]  # v down, y up
    assert np.allclose(m.region_to_image(xy), uv)
    for z in (-30, 0, 17.5, 300):
        assert zoom_from_fac(marking.zoom_to_fac(z)) == pytest.approx(z)


def test_hit_and_drag():
    pts = [(10, 10), (50, 50)]
    assert marking.nearest_within(pts, (48, 53), 5) == 1
    assert marking.nearest_within(pts, (30, 30), 5) is None
    assert marking.drag_position((5, 5), (0, 0), (10, -20), (2.0, 2.0), False).tolist() == [10, 15]
    assert marking.drag_position((5, 5), (0, 0), (10, -20), (2.0, 2.0), True).tolist() == [5.5, 6.0]
    assert marking.residual_colour(0.1)[1] > 0.8 and marking.residual_colour(10)[0] == 1.0


@pytest.mark.parametrize("fit", ["AUTO", "HORIZONTAL", "VERTICAL"])
@pytest.mark.parametrize("render, aspect", [((1024, 768), (1, 1)), ((768, 1024), (1, 1)), ((1024, 768), (1, 1.2)),
                                            ((1920, 800), (1, 1))])
@pytest.mark.parametrize("region", [(1574, 954), (700, 1100), (800, 800)])
def test_camera_border_blender_5_3_fits_the_render_frame(fit, render, aspect, region):
    """Blender 5.3's camera view: at zoom factor 1 the render frame (its aspect with the pixel
    aspect) is the largest that fits the region, centred; at factor f it is f times that."""
    cam = marking.CameraSettings(lens=35.0, sensor_width=36.0, sensor_height=24.0, sensor_fit=fit, shift_x=0.0,
                                 shift_y=0.0, resolution_x=render[0], resolution_y=render[1],
                                 pixel_aspect_x=aspect[0], pixel_aspect_y=aspect[1])
    a = render[1] * aspect[1] / (render[0] * aspect[0])
    w = min(region[0], region[1] / a)
    for f in (1.0, 0.6, 2.5):
        x0, y0, x1, y1 = marking.camera_border(cam, region, zoom_from_fac(f), (0, 0), fit_render_aspect=True)
        assert (x1 - x0, y1 - y0) == pytest.approx((f * w, f * w * a), rel=1e-12)
        assert ((x0 + x1) / 2, (y0 + y1) / 2) == pytest.approx((region[0] / 2, region[1] / 2), abs=1e-9)
    # 4.2 to 5.2: at factor 1 the sensor spans the region's width or height (by the fit), so a
    # frame whose aspect is not the region's fills it only where the two fits agree.
    x0, y0, x1, y1 = marking.camera_border(cam, region, zoom_from_fac(1.0), (0, 0))
    old_fit = fit if fit != "AUTO" else ("HORIZONTAL" if region[0] >= region[1] else "VERTICAL")
    cam_fit = fit if fit != "AUTO" else ("HORIZONTAL" if render[0] * aspect[0] >= render[1] * aspect[1] else "VERTICAL")
    if old_fit == cam_fit == "HORIZONTAL":
        assert x1 - x0 == pytest.approx(region[0], rel=1e-12)
    elif old_fit == cam_fit == "VERTICAL":
        assert y1 - y0 == pytest.approx(region[1], rel=1e-12)


def test_camera_border_offset_moves_the_frame_by_region_fractions():
    """view_camera_offset (camdx, camdy) shifts the region's view plane by 2 * offset * zoom factor of
    its own width and height (BKE_camera_params_from_view3d): the frame moves the opposite way, by
    that many region pixels, in both rules, and keeps its size."""
    cam = marking.CameraSettings(lens=50.0, sensor_width=36.0, sensor_height=24.0, sensor_fit="HORIZONTAL",
                                 shift_x=0.0, shift_y=0.0, resolution_x=768, resolution_y=1024)
    region, f, (dx, dy) = (1574, 954), 1.7, (0.05, -0.02)
    for fitted in (False, True):
        b0 = marking.camera_border(cam, region, zoom_from_fac(f), (0.0, 0.0), fitted)
        b1 = marking.camera_border(cam, region, zoom_from_fac(f), (dx, dy), fitted)
        mx, my = -2 * dx * f * region[0], -2 * dy * f * region[1]
        assert np.allclose(np.subtract(b1, b0), [mx, my, mx, my], rtol=0, atol=1e-9)


# --------------------------------------------------------------------------- lines


def test_clip_segment_keeps_the_inside_part():
    rect = (0.0, 0.0, 100.0, 50.0)
    p, q = marking.clip_segment((-50.0, 25.0), (150.0, 25.0), rect)
    assert np.allclose(p, (0.0, 25.0)) and np.allclose(q, (100.0, 25.0))
    p, q = marking.clip_segment((10.0, 10.0), (20.0, 30.0), rect)  # inside: unchanged
    assert np.allclose(p, (10.0, 10.0)) and np.allclose(q, (20.0, 30.0))
    assert marking.clip_segment((-10.0, 60.0), (110.0, 60.0), rect) is None  # above it
    assert marking.clip_segment((-10.0, 40.0), (20.0, 80.0), rect) is None  # misses the corner
    p, q = marking.clip_segment((50.0, -10.0), (50.0, 1e12), rect)  # a far vanishing point
    assert np.allclose(p, (50.0, 0.0)) and np.allclose(q, (50.0, 50.0))


def test_line_extension_runs_to_the_vanishing_point_or_the_edge():
    rect = (0.0, 0.0, 1000.0, 800.0)
    vp = np.array([900.0, 100.0])
    pts = [vp + s * np.array([-3.0, 2.0]) for s in (150.0, 100.0)]  # a line through vp, its near end at s=100
    p, q = marking.line_extension(pts, vp, None, rect)
    assert np.allclose(p, pts[1]) and np.allclose(q, vp)
    far = np.array([2500.0, -700.0])  # off the rectangle: the extension stops at its edge, on the line to it
    pts = [far + s * np.array([-1.0, 0.6]) for s in (2200.0, 2000.0)]
    p, q = marking.line_extension(pts, far, None, rect)
    assert np.allclose(p, pts[1])
    a, b = q - far, pts[0] - far
    assert abs(a[0] * b[1] - a[1] * b[0]) < 1e-6 * np.linalg.norm(pts[0] - far) ** 2  # 2-D cross product
    assert min(abs(q[0] - rect[2]), abs(q[1] - rect[1])) < 1e-9
    # at infinity: the whole line through the points along the direction, edge to edge
    d = np.array([1.0, 0.0])
    p, q = marking.line_extension([(300.0, 200.0), (500.0, 200.0)], None, d, rect)
    assert np.allclose(sorted([p[0], q[0]]), [0.0, 1000.0]) and np.allclose([p[1], q[1]], 200.0)


def test_nearest_segment_and_insert_along():
    segs = [((0.0, 0.0), (100.0, 0.0)), ((0.0, 50.0), (100.0, 50.0))]
    assert marking.nearest_segment_within(segs, (50.0, 45.0), 8.0) == 1
    assert marking.nearest_segment_within(segs, (50.0, 25.0), 8.0) is None
    assert marking.nearest_segment_within(segs, (108.0, 1.0), 10.0) == 0  # past the end: its end point counts
    line = np.array([[0.0, 0.0], [100.0, 10.0]])
    assert marking.insert_along(line, (50.0, 5.0)) == 1
    assert marking.insert_along(line, (-20.0, -2.0)) == 0  # before the first: it becomes the first, same order
    assert marking.insert_along(line, (130.0, 13.0)) == 2


def test_region_map_through_a_shown_lens_round_trips_and_drags_with_the_cursor():
    """With an undistorted copy shown, photo pixels go through undistort to the region and back through distort."""
    from trapeze.core.camera.distortion import undistort_pixels

    K = syn.K_matrix(900.0, u0=810, v0=590)
    lens = marking.ShownLens(K=K, k1=-0.3, k2=0.08)
    m = marking.ImageRegionMap(border=(100.0, 50.0, 900.0, 650.0), image_size=(1600, 1200), lens=lens)
    plain = marking.ImageRegionMap(border=m.border, image_size=m.image_size)
    uv = np.array([[10.0, 20.0], [1590.0, 1180.0], [123.4, 987.6], [810.0, 590.0]])
    xy = m.image_to_region(uv)
    assert np.allclose(xy, plain.image_to_region(undistort_pixels(uv, K, -0.3, 0.08)), atol=1e-9)
    assert np.abs(xy - plain.image_to_region(uv)).max() > 20  # a corner moves visibly
    assert np.allclose(m.region_to_image(xy), uv, atol=1e-9)
    assert np.allclose(m.shown(uv), undistort_pixels(uv, K, -0.3, 0.08))
    moved = m.dragged(uv[2], xy[2], xy[2] + (30.0, -20.0), precision=False)
    assert np.allclose(m.image_to_region(moved), xy[2] + (30.0, -20.0), atol=1e-9)
    slow = m.dragged(uv[2], xy[2], xy[2] + (30.0, -20.0), precision=True, factor=0.1)
    assert np.allclose(m.image_to_region(slow), xy[2] + (3.0, -2.0), atol=1e-9)
    # without a lens, dragged is drag_position
    assert plain.dragged((5, 5), (0, 0), (10, -20), False).tolist() == marking.drag_position(
        (5, 5), (0, 0), (10, -20), plain.scale, False).tolist()
    assert plain.frame == plain and m.frame == plain  # the shown image's own map: no lens
