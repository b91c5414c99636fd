"""Blender's own lens model, set up by Build Scene, undistorts a photo as Trapeze does.

Build Scene gives each photo solved with lens distortion a movie clip whose
tracking camera has the solved lens (``addon/movie_clips.py``), so that a
user who tracks with it, or undistorts in the compositor, gets the solve's
lens. Here the lens goes through Blender's code, not through our reading of
it: a photo of Gaussian dots (sigma 1.2 px) is drawn at the distorted
positions of a regular grid of ideal pinhole pixels, loaded as a movie clip,
given its tracking camera by ``movie_clips.lens_clip`` (a known K, k1, k2),
and undistorted by the compositor's Movie Distortion node in a headless
render. The dots of Blender's image are located (intensity centroids in the
same windows) and compared with the dots of ``core.image.undistort_image``'s copy
of the same photo, and the other direction too: Blender's "Distort" of that
copy must give back the photo.

What is compared. A dot at photo pixel q lands where the lens mapping sends
it, so each dot's displacement between the two images measures the two
mappings' difference there. It is fitted, by least squares over the 220 to
270 dots, as ``d_i = s + S_i delta``: a translation s of the whole image plus
a principal point error delta, S_i being the mapping's derivative with
respect to the principal point at dot i (I - U_i for an undistortion of
Jacobian U_i: zero at the principal point, largest at the corners, so s and
delta are told apart; the fit's own precision is about 0.003 px).

- |delta| must be under 0.15 px. A mismatch in the pixel-centre convention (a
  mapping evaluated at pixel indices where ours uses centres at
  core.base.conventions.PIXEL_CENTRE, 0.5) is exactly a principal point error of
  half a pixel each way (0.71 px), and a principal point measured from the
  other edge (Blender's y is up, the project's v down) an error of
  2 (v0 - H / 2), 16 to 17 px here. Measured: under 0.04 px against
  core.image.undistort_image, under 0.07 px against the positions the lens predicts
  (the dots' own centroids move a little with the warp's change of scale).
- s must be a multiple of half a pixel (within 0.02 px): it is where
  Blender's compositor puts the node's output on the render canvas, not a
  property of the lens. The node's output is the input enlarged or shrunk by
  the distortion's bounds, rounded to whole pixels
  (``BKE_tracking_distortion_bounds_deltas``), and each version places that
  canvas its own way. Measured: 4.2 places it exactly (s = 0); 4.5 and 5.0
  shift it by whole pixels, depending on the lens ((5, -2) for the barrel
  lens undistorted, (-3, 2) distorted, (-2, 2) for the pincushion lens
  distorted; (-1, 1) for the barrel lens with the principal point at the
  centre); 5.3 by half a pixel or none ((0, 0.5), (-0.5, 0)). A user who lays the node's output over a render of
  the same size sees that shift; the tracker itself (markers, solve) never
  sees it. Measured off the half-pixel grid: at most 0.003 px.
- What remains, the residual, must be under 0.05 px on average and 0.15 px
  at any dot. Why that small: both images resample the same smooth content
  (dots wider than a pixel) through the same mapping, and the centroid of a
  dot under a resampling with a symmetric filter (Blender's, scipy's cubic
  spline) moves exactly with the mapping where the mapping is locally a
  translation; what is left comes from the mapping's change of scale across
  a dot (up to 1.5x at the corners here) with the filters' interpolation
  error on a dot of sigma 1.2 px: 0.006 px (mean, 0.015 max) for the spline
  against the ideal grid. Float32 coordinates in Blender add 1e-4 px.
  Measured, Blender against core, in 4.2, 4.5, 5.0 and 5.3: mean 0.013 to
  0.024 px, max 0.031 to 0.062 px.

Each wrong reading of the lens must fail those criteria: k1 of the other
sign (residual 5 to 10 px), normalising by half the image width instead of
the focal length (3.5 to 18 px), the principal point's v not flipped (delta
16 px), pixel centres at integers (delta 0.7 px), and Distort in place of
Undistort (5 to 10 px). Those are checked on Blender's own dots against the
positions each wrong lens predicts.

Non-square pixels (fv != fu) are a case of their own
(:func:`test_non_square_pixels_in_the_compositor`): the clip's pixel aspect
fv / fu is applied as we do by 4.2's compositor only.

The compositor's Python API differs by version: 4.2 and 4.5
``scene.use_nodes`` + ``scene.node_tree`` ending in a Composite node; 5.0
``scene.compositing_node_group`` (a node group ending in a Group Output);
5.3, where that is deprecated, ``scene.compositor_effects`` holding the node
group. The Movie Distortion node's direction is a property in 4.x and a menu
socket from 5.0. Each branch is chosen by what the scene has, not by version.
"""

from __future__ import annotations

import os
import types

import numpy as np
import pytest

from trapeze.core.camera.distortion import distort_pixels, undistort_pixels
from trapeze.core.image.undistort_image import undistort_image

SIZE = (400, 300)
SIGMA = 1.2  # dots' radius (px): smooth enough for any interpolation to keep their centroids
SPACING = 20.0  # between dots (px)
WINDOW = 7  # centroid window half-size (px): 5.8 sigma, 3.9 sigma where the undistortion stretches dots 1.5x

#: The lenses: barrel with an off-centre principal point (not at a pixel centre either), and pincushion.
LENSES = {
    "barrel": (np.array([[360.0, 0.0, 212.3], [0.0, 360.0, 141.4], [0.0, 0.0, 1.0]]), -0.25, 0.05),
    "pincushion": (np.array([[330.0, 0.0, 191.7], [0.0, 330.0, 158.2], [0.0, 0.0, 1.0]]), 0.12, 0.0),
}

MEAN_RESIDUAL = 0.05  # px
MAX_RESIDUAL = 0.15  # px
PRINCIPAL_POINT = 0.15  # px
HALF_PIXEL_GRID = 0.02  # px: how far s may be from a multiple of 0.5


# ---------------------------------------------------------------- images


def grid_points(size, K, k1, k2, spacing=SPACING, margin=16.0):
    """Ideal pinhole pixels on a regular grid (offset from pixel centres on purpose), kept where both they
    and their distorted positions are `margin` px inside the image: room for a whole centroid window even
    when Blender's compositor shifts its output by a few pixels."""
    w, h = size
    u, v = np.meshgrid(np.arange(margin, w - margin, spacing) + 0.37, np.arange(margin, h - margin, spacing) + 0.61)
    ideal = np.stack([u.ravel(), v.ravel()], axis=-1)
    shown = distort_pixels(ideal, K, k1, k2)
    inside = np.all((shown >= margin) & (shown <= np.array([w, h]) - margin), axis=-1)
    return ideal[inside]


def dots_image(points, size, sigma=SIGMA):
    """A float image (H, W) with a unit Gaussian dot at each point (project pixels, centres at +0.5)."""
    w, h = size
    u = np.arange(w) + 0.5
    v = np.arange(h) + 0.5
    image = np.zeros((h, w))
    for a, b in points:
        image += np.exp(-((v[:, None] - b) ** 2) / (2 * sigma**2)) * np.exp(-((u[None, :] - a) ** 2) / (2 * sigma**2))
    return image


def centroids(image, near, half=WINDOW, rounds=4):
    """Each dot's intensity centroid (project pixels), starting from `near` (within `half` px of the dot).

    The window is re-centred on the pixel nearest the last estimate: a window off-centre cuts one side of
    the dot and pulls the centroid toward the window's centre, so every dot is finally measured in a
    window centred on it to half a pixel, in whichever image.
    """
    out = []
    rows, cols = np.mgrid[-half : half + 1, -half : half + 1] + 0.5
    for a, b in near:
        for _ in range(rounds):
            i0, j0 = int(np.floor(b)), int(np.floor(a))
            patch = image[i0 - half : i0 + half + 1, j0 - half : j0 + half + 1]
            a, b = j0 + (patch * cols).sum() / patch.sum(), i0 + (patch * rows).sum() / patch.sum()
        out.append((a, b))
    return np.array(out)


def write_exr(path, grey):
    """A linear float OpenEXR of `grey` (H, W, top row first), written by Blender (no colour transform)."""
    import bpy

    h, w = grey.shape
    im = bpy.data.images.new("trapeze-test-exr", w, h, float_buffer=True, alpha=True)
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = grey[::-1, :, None]  # Blender's rows go bottom-up
    im.pixels.foreach_set(rgba.ravel())
    im.filepath_raw = path
    im.file_format = "OPEN_EXR"
    im.save()
    bpy.data.images.remove(im)


def read_exr(path):
    import bpy

    im = bpy.data.images.load(path)
    w, h = im.size
    rgba = np.empty(w * h * 4, np.float32)
    im.pixels.foreach_get(rgba)
    bpy.data.images.remove(im)
    return rgba.reshape(h, w, 4)[::-1, :, 0].astype(float)


# ---------------------------------------------------------------- the compositor, per version


def compositor_tree(scene):
    """An empty compositing node tree the render uses, and the node type its output needs."""
    import bpy

    if hasattr(scene, "compositor_effects"):  # 5.3+: a stack of effects, each a node group
        tree = bpy.data.node_groups.new("Trapeze lens test", "CompositorNodeTree")
        scene.compositor_effects.new(name="Trapeze lens test").node_group = tree
    elif hasattr(scene, "compositing_node_group"):  # 5.0 to 5.2: the scene's node group
        tree = bpy.data.node_groups.new("Trapeze lens test", "CompositorNodeTree")
        scene.compositing_node_group = tree
    else:  # 4.2 to 4.5: the scene's own node tree
        scene.use_nodes = True
        tree = scene.node_tree
        tree.nodes.clear()
        return tree, tree.nodes.new("CompositorNodeComposite")
    tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
    return tree, tree.nodes.new("NodeGroupOutput")


def set_direction(node, undistort: bool):
    if "Type" in node.inputs:  # 5.0+: a menu socket
        node.inputs["Type"].default_value = "Undistort" if undistort else "Distort"
    else:
        node.distortion_type = "UNDISTORT" if undistort else "DISTORT"


def movie_distortion(scene, clip, folder, undistort: bool, image_path=None):
    """Blender's Movie Distortion of the clip's own frame (or of the image file), rendered headless."""
    import bpy

    tree, output = compositor_tree(scene)
    if image_path is None:
        source = tree.nodes.new("CompositorNodeMovieClip")
        source.clip = clip
    else:
        source = tree.nodes.new("CompositorNodeImage")
        source.image = bpy.data.images.load(image_path)
    node = tree.nodes.new("CompositorNodeMovieDistortion")
    node.clip = clip
    set_direction(node, undistort)
    tree.links.new(source.outputs["Image"], node.inputs["Image"])
    tree.links.new(node.outputs["Image"], output.inputs[0])
    render = scene.render
    render.engine = "CYCLES"  # the scene is empty: the render is only the compositor's
    scene.cycles.samples = 1
    render.resolution_x, render.resolution_y = clip.size
    render.resolution_percentage = 100
    render.dither_intensity = 0.0
    render.image_settings.file_format = "OPEN_EXR"
    render.image_settings.color_depth = "32"
    scene.view_settings.view_transform = "Standard"
    render.filepath = os.path.join(folder, f"blender-{'undistort' if undistort else 'distort'}.exr")
    bpy.ops.render.render(write_still=True)
    return read_exr(render.filepath)


# ---------------------------------------------------------------- comparing two mappings


def principal_point_sensitivity(mapping, points, K, eps=1e-3):
    """d mapping(points; K) / d (u0, v0): (N, 2, 2), by central differences (the mapping is smooth)."""
    columns = []
    for axis in (0, 1):
        plus, minus = K.copy(), K.copy()
        plus[axis, 2] += eps
        minus[axis, 2] -= eps
        columns.append((mapping(points, plus) - mapping(points, minus)) / (2 * eps))
    return np.stack(columns, axis=-1)


def fit_mismatch(measured, expected, sensitivity):
    """Displacements measured - expected (N, 2) as a translation s plus a principal point error delta.

    Returns (s, delta, residual lengths (N,)). The model is ``measured_i - expected_i = s + S_i delta``
    with S_i = `sensitivity`, the mapping's derivative with respect to the principal point at dot i:
    a mapping whose principal point is off by delta moves dot i by S_i delta. S_i varies over the image
    (for an undistortion, I - U_i: zero at the principal point), so s and delta are told apart.
    """
    n = len(measured)
    design = np.zeros((n, 2, 4))
    design[:, :, :2] = np.eye(2)
    design[:, :, 2:] = sensitivity
    design = design.reshape(-1, 4)
    d = (measured - expected).reshape(-1)
    params, *_ = np.linalg.lstsq(design, d, rcond=None)
    residual = (d - design @ params).reshape(n, 2)
    return params[:2], params[2:], np.hypot(*residual.T)


def verdict(measured, expected, sensitivity):
    """(agrees, message): the criteria of the module's docstring."""
    s, delta, residual = fit_mismatch(measured, expected, sensitivity)
    off_grid = np.abs(s - np.round(2 * s) / 2).max()
    ok = (
        residual.mean() < MEAN_RESIDUAL
        and residual.max() < MAX_RESIDUAL
        and np.hypot(*delta) < PRINCIPAL_POINT
        and off_grid < HALF_PIXEL_GRID
    )
    message = (
        f"translation s = ({s[0]:+.3f}, {s[1]:+.3f}) px ({off_grid:.3f} px from a half-pixel grid), principal point "
        f"error ({delta[0]:+.4f}, {delta[1]:+.4f}) px, residual mean {residual.mean():.4f} max {residual.max():.4f} px"
    )
    return ok, message


def undistorting(k1, k2):
    return lambda q, K: undistort_pixels(q, K, k1, k2)


def distorting(k1, k2):
    return lambda g, K: distort_pixels(g, K, k1, k2)


# ---------------------------------------------------------------- the tests


def photo_with_clip(extmod, folder, K, k1, k2):
    """(ideal grid, photo, clip): a photo of dots through the lens, its clip's camera set by the add-on."""
    ideal = grid_points(SIZE, K, k1, k2)
    photo = dots_image(distort_pixels(ideal, K, k1, k2), SIZE)
    path = os.path.join(folder, "photo.exr")
    write_exr(path, photo)
    clip = extmod("addon.movie_clips").lens_clip(
        "photo",
        types.SimpleNamespace(filepath=path, size=SIZE),
        types.SimpleNamespace(K=K, distortion=types.SimpleNamespace(k1=k1, k2=k2)),
        36.0,
    )
    assert tuple(clip.size) == SIZE and len(ideal) > 150
    return ideal, photo, clip


@pytest.fixture(params=sorted(LENSES))
def lens_photo(request, bscene, extmod, tmp_path):
    """(name, K, k1, k2, ideal grid, photo, clip) for each of LENSES."""
    K, k1, k2 = LENSES[request.param]
    return (request.param, K, k1, k2, *photo_with_clip(extmod, str(tmp_path), K, k1, k2))


def test_blender_undistorts_the_photo_as_trapeze_does(bscene, lens_photo, tmp_path):
    name, K, k1, k2, ideal, photo, clip = lens_photo
    ours = undistort_image(photo, K, k1, k2)
    blender = movie_distortion(bscene, clip, str(tmp_path), undistort=True)
    dots_ours, dots_blender = centroids(ours, ideal), centroids(blender, ideal)
    # the photo's dots are where the lens put them: our copy has them back on the ideal grid
    assert np.hypot(*(dots_ours - ideal).T).max() < 0.05
    photo_dots = centroids(photo, distort_pixels(ideal, K, k1, k2))
    sensitivity = principal_point_sensitivity(undistorting(k1, k2), photo_dots, K)
    ok, message = verdict(dots_blender, dots_ours, sensitivity)
    assert ok, f"{name}: Blender's Undistort against core.image.undistort_image: {message}"


def test_blender_distorts_the_undistorted_copy_back_to_the_photo(bscene, lens_photo, tmp_path):
    name, K, k1, k2, ideal, photo, clip = lens_photo
    copy = str(tmp_path / "undistorted.exr")
    write_exr(copy, undistort_image(photo, K, k1, k2))
    blender = movie_distortion(bscene, clip, str(tmp_path), undistort=False, image_path=copy)
    photo_dots = centroids(photo, distort_pixels(ideal, K, k1, k2))
    dots_blender = centroids(blender, photo_dots)
    sensitivity = principal_point_sensitivity(distorting(k1, k2), ideal, K)
    ok, message = verdict(dots_blender, photo_dots, sensitivity)
    assert ok, f"{name}: Blender's Distort of the undistorted copy against the photo: {message}"


def test_a_wrong_reading_of_the_lens_fails_the_comparison(bscene, lens_photo, tmp_path):
    """Blender's dots against where each wrong lens would put them: every one must be refused."""
    name, K, k1, k2, ideal, photo, clip = lens_photo
    W, H = SIZE
    blender = centroids(movie_distortion(bscene, clip, str(tmp_path), undistort=True), ideal)
    photo_dots = centroids(photo, distort_pixels(ideal, K, k1, k2))
    half_width = K.copy()
    half_width[0, 0] = half_width[1, 1] = W / 2
    unflipped = K.copy()
    unflipped[1, 2] = H - K[1, 2]
    half_pixel = K.copy()
    half_pixel[:2, 2] += 0.5
    wrong = {
        "k1 of the other sign": (undistorting(-k1, k2), K),
        "normalised by half the width": (undistorting(k1, k2), half_width),
        "v0 not flipped": (undistorting(k1, k2), unflipped),
        "pixel centres at integers": (undistorting(k1, k2), half_pixel),
        "Distort for Undistort": (distorting(k1, k2), K),
    }
    right = undistorting(k1, k2)
    ok, message = verdict(blender, right(photo_dots, K), principal_point_sensitivity(right, photo_dots, K))
    assert ok, f"{name}, the right lens: {message}"
    for what, (mapping, K_wrong) in wrong.items():
        expected = mapping(photo_dots, K_wrong)
        ok, message = verdict(blender, expected, principal_point_sensitivity(mapping, photo_dots, K_wrong))
        assert not ok, f"{name}: {what} passed the comparison: {message}"


def test_non_square_pixels_in_the_compositor(bscene, extmod, tmp_path):
    """fv = 1.1 fu: the clip's pixel aspect is fv / fu, which Blender 4.2's compositor applies as we do.

    From 4.5 on (measured in 4.5, 5.0 and 5.3) the Movie Distortion node normalises y by the focal
    length alone and divides the principal point's y (from the bottom) by the pixel aspect, so no
    tracking camera undistorts a photo with non-square pixels as the solve does in the compositor
    (one focal length serves both axes). Measured, Blender follows that model to 0.015 px rms, and is
    up to 1.6 px from ours. The test fails when a Blender changes either, so the docs can follow.
    """
    import bpy

    K = np.array([[340.0, 0.0, 205.6], [0.0, 374.0, 144.9], [0.0, 0.0, 1.0]])
    k1, k2 = -0.2, 0.03
    W, H = SIZE
    ideal, photo, clip = photo_with_clip(extmod, str(tmp_path), K, k1, k2)
    assert clip.tracking.camera.pixel_aspect == pytest.approx(1.1, rel=1e-6)
    blender = centroids(movie_distortion(bscene, clip, str(tmp_path), undistort=True), ideal)
    photo_dots = centroids(photo, distort_pixels(ideal, K, k1, k2))
    mapping = undistorting(k1, k2)

    def check(lens):
        return verdict(blender, mapping(photo_dots, lens), principal_point_sensitivity(mapping, photo_dots, lens))

    if bpy.app.version < (4, 5, 0):
        ok, message = check(K)
        assert ok, f"Blender {bpy.app.version_string}, fv = 1.1 fu, the solve's lens: {message}"
    else:
        compositor = K.copy()
        compositor[1, 1] = K[0, 0]
        compositor[1, 2] = H - (H - K[1, 2]) * K[0, 0] / K[1, 1]
        ok, message = check(compositor)
        assert ok, f"Blender {bpy.app.version_string}, fv = 1.1 fu, the model of its compositor: {message}"
        ok, message = check(K)
        assert not ok, f"Blender {bpy.app.version_string}, fv = 1.1 fu, now undistorts as the solve: {message}"
