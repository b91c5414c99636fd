"""Build Scene gives each photo solved with lens distortion a movie clip whose tracking camera has the lens."""

from __future__ import annotations

import numpy as np
import pytest

from test_mark_lens import LENS, lensed  # noqa: F401 (lensed: the fixture of a scene built through a barrel lens)

PROP = "trapeze_build"


def test_each_lensed_photo_gets_a_clip_with_the_solved_lens(bscene, lensed):
    import bpy

    _, result = lensed
    for p in bscene.trapeze.photos:
        pr = result.photos[p.name]
        clip = next(c for c in bpy.data.movieclips if c.get(PROP) == f"clip:{p.name}")
        assert bpy.path.abspath(clip.filepath) == bpy.path.abspath(p.filepath)  # the photo, as it was taken
        cam = clip.tracking.camera
        W, H = p.size
        assert cam.distortion_model == "POLYNOMIAL" and cam.k3 == 0.0
        assert (cam.k1, cam.k2) == pytest.approx((pr.distortion.k1, pr.distortion.k2), rel=1e-6)
        assert abs(pr.distortion.k1 - LENS[0]) < 1e-5  # the lens the photos went through
        assert cam.focal_length_pixels == pytest.approx(pr.K[0, 0], rel=1e-6)
        # Blender's own conversions: millimetres on the camera's sensor, the principal point in the clip's
        # pixels (origin bottom-left, y up: the project's v flipped)
        assert cam.sensor_width == pytest.approx(p.object.data.sensor_width, rel=1e-6)
        assert cam.focal_length == pytest.approx(pr.K[0, 0] * p.object.data.sensor_width / W, rel=1e-6)
        np.testing.assert_allclose(cam.principal_point_pixels, (pr.K[0, 2], H - pr.K[1, 2]), atol=1e-3)
        assert cam.pixel_aspect == pytest.approx(pr.K[1, 1] / pr.K[0, 0], rel=1e-6)
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}  # a second build updates the clips in place
    assert sum(1 for c in bpy.data.movieclips if str(c.get(PROP, "")).startswith("clip:")) == 2


def test_photos_without_lens_get_no_clip(bscene, tmp_path):
    import bpy
    import scenes

    path, _, _ = scenes.write_project(str(tmp_path), scenes.box_scene(photos=("land", "port")), images=True)
    assert bpy.ops.trapeze.import_project(filepath=path) == {"FINISHED"}
    assert bpy.ops.trapeze.build_scene() == {"FINISHED"}
    assert not any(str(c.get(PROP, "")).startswith("clip:") for c in bpy.data.movieclips)


def test_clips_of_photos_no_longer_lensed_are_removed(bscene, extmod, lensed):
    import bpy

    clips = extmod("addon.movie_clips")
    bpy.data.movieclips.load(bpy.path.abspath(bscene.trapeze.photos["land"].filepath))  # the user's own clip
    clips.remove_stale_clips({"clip:port"})  # as a build where only 'port' has a lens
    tags = [c.get(PROP) for c in bpy.data.movieclips]
    assert sorted(tags, key=str) == sorted(["clip:port", None], key=str)


def test_non_square_pixels_warn_where_blenders_compositor_reads_them_otherwise(extmod):
    """From Blender 4.5 the Movie Distortion node reads a clip's pixel aspect otherwise than the solve
    (test_movie_clip_lens.test_non_square_pixels_in_the_compositor): the build says so for such a photo only."""
    import bpy

    caveat = extmod("addon.movie_clips").compositor_caveat
    square = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    tall = np.array([[500.0, 0, 320], [0, 550.0, 240], [0, 0, 1]])
    assert caveat("p", square) is None
    warning = caveat("p", tall)
    if bpy.app.version < (4, 5, 0):
        assert warning is None
    else:
        assert warning.startswith("photo 'p': its pixels are not square (fv/fu 1.1000)") and "compositor" in warning
