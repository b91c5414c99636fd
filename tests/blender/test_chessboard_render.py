"""The shipped chessboard example (raw photos, raw corners, the lens estimated) builds into a scene whose
renders line up with the photos, and whose remaining difference is the photos' own exposure.

``examples/chessboard/``: four of OpenCV's photos with their barrel distortion (k1 about -0.29), the raw
corners as marks, three rectangles and the rows and columns as lines, ``distortion`` null. The build writes
undistorted copies of the photos and textures each rectangle from one of them; a render from each solved
camera is compared with that photo's undistorted copy (``batch.render_side_by_side``).

Alignment bound. A texture from photo Y lands in X's render where the solved geometry puts it: off by the
difference of the two photos' reprojection errors. Each is about the corner residual RMS ``rms`` per axis
(the solve's own), so the difference has ``sqrt(2) rms`` per axis and its length a Rayleigh distribution:
median ``1.18 sqrt(2) rms``, 95th percentile ``2.45 sqrt(2) rms``. On these photos the solve's std of f is
2.3 times too small (docs/bench/real.md: the corners' errors are not independent pixel noise), so the
bound takes three times those: with rms 0.12 px, median under 0.6 px and 95 % under 1.3 px.

Photometric floor, from the example's own files: each pixel of X's view that the build textures from Y is
given Y's undistorted pixel through the board-plane homography fitted to the two photos' marks (undistorted
with the solved lens): the best any geometry can do with those textures. Each render's MAD must be within
1/255 of its floor. Why so little room: where the photometric difference r dominates, a misalignment adds
e = d . gradient to it, and |r + e| - |r| averages e sign(r), which has no preferred sign (the texture's
edges go both ways), so a sub-pixel d moves the MAD far less than its first-order size mean |e|; what is
left is resampling (the render samples the texture through Blender's projection, the floor through the
homography). The control that the comparison can see a misalignment: the same floor with the textures
moved by 1.5 px (about the 95 % alignment bound) must rise by more than the 1/255 (checked where textures
from other photos are most of the view).
"""

from __future__ import annotations

import importlib
import os

import numpy as np
import pytest
from scipy import ndimage

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PROJECT = os.path.join(REPO, "examples", "chessboard", "project.json")
STD_OPTIMISM = 3.0  # docs/bench/real.md measures 2.3
MARGIN = 1.0  # /255, see the module docstring
CONTROL_PX = 1.5  # about the 95 % alignment bound


@pytest.fixture(scope="module")
def built(ext, tmp_path_factory):
    base = "bl_ext.user_default.trapeze"
    mods = {n: importlib.import_module(f"{base}.{n}") for n in ("addon.batch", "addon.scene_render", "core",
                                                                  "core.scene", "core.camera.distortion")}
    out = tmp_path_factory.mktemp("chessboard")
    report = mods["addon.batch"].build_project(PROJECT, str(out / "chessboard.blend"), render_dir=str(out))
    return mods, report


def test_the_raw_chessboard_renders_line_up_with_the_photos(built):
    _mods, report = built
    rms = report.result.rms_px
    lens = next(iter(report.result.photos.values())).distortion
    assert lens is not None and lens.k1 < -0.25  # the barrel was estimated (OpenCV: -0.28)
    median_bound = STD_OPTIMISM * 1.18 * np.sqrt(2) * rms
    p95_bound = STD_OPTIMISM * 2.45 * np.sqrt(2) * rms
    assert p95_bound < 1.5  # the bound itself says "well under a pixel or so", not anything goes
    measured = [c for c in report.renders if c.align_tiles]
    # every photo but the one that textures most of the board sees textures from the others
    assert len(measured) >= len(report.renders) - 1, [(c.photo, c.align_tiles) for c in report.renders]
    for c in measured:
        assert c.align_tiles >= 15, c
        assert c.align_median_px < median_bound, (c, median_bound)
        assert c.align_p95_px < p95_bound, (c, p95_bound)


def _homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The 3 x 3 H with dst ~ H src (direct linear transform on Hartley-normalised points)."""
    def normaliser(p):
        c = p.mean(axis=0)
        s = np.sqrt(2) / np.mean(np.linalg.norm(p - c, axis=1))
        return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1]])

    Ts, Td = normaliser(src), normaliser(dst)
    a = np.c_[src, np.ones(len(src))] @ Ts.T
    b = np.c_[dst, np.ones(len(dst))] @ Td.T
    rows = []
    for (x, y, w), (u, v, _) in zip(a, b):
        rows.append([0, 0, 0, -x, -y, -w, v * x, v * y, v * w])
        rows.append([x, y, w, 0, 0, 0, -u * x, -u * y, -u * w])
    H = np.linalg.svd(np.array(rows))[2][-1].reshape(3, 3)
    return np.linalg.inv(Td) @ H @ Ts


def _marks(project, pid):
    """All of photo pid's marks (rectangle corners, then line points) in one fixed order, (n, 2)."""
    return np.vstack([np.asarray(s.marked_points(pid)[1], float) for s in project.shapes])


def test_each_render_sits_at_the_photometric_floor_of_its_textures(built):
    import bpy

    mods, report = built
    core, tx, rn, dist = mods["core"], mods["core.scene"], mods["addon.scene_render"], mods["core.camera.distortion"]
    result = report.result
    project = core.load_project(PROJECT)
    meshes = tx.meshes_from_result(result)
    views = {v.id: v for v in tx.views_from_result(result, project)}
    assignment = tx.assign_faces(meshes, list(views.values()))
    assert {k: list(v) for k, v in assignment.photos.items()} == report.face_photos  # the build's choice
    scene = bpy.context.scene
    und = {pid: rn.photo_pixels(scene.trapeze.photos[pid])[..., :3].mean(axis=2) for pid in result.photos}
    marks = {}
    for pid, ph in result.photos.items():
        marks[pid] = dist.undistort_pixels(_marks(project, pid), ph.K, ph.distortion.k1, ph.distortion.k2)
    lines = []
    for check in report.renders:
        x = check.photo
        made_of = tx.texturing_map(views[x], meshes, assignment)
        mask = tx.erode(~np.isin(made_of, ["", None]), 2)
        H, W = mask.shape
        v, u = np.mgrid[0:H, 0:W] + 0.5
        composite = {"floor": und[x].copy(), "control": und[x].copy()}
        for y in set(made_of[mask]) - {x}:
            Hxy = _homography(marks[x], marks[y])
            q = np.stack([u, v, np.ones_like(u)], axis=-1) @ Hxy.T
            uy, vy = q[..., 0] / q[..., 2], q[..., 1] / q[..., 2]
            sel = made_of == y
            for name, off in (("floor", 0.0), ("control", CONTROL_PX)):
                warped = ndimage.map_coordinates(und[y], [vy - 0.5, uy - 0.5 + off], order=1, mode="nearest")
                composite[name][sel] = warped[sel]
        floor, control = (255 * float(np.abs(composite[k] - und[x])[mask].mean()) for k in ("floor", "control"))
        lines.append(f"{x}: render {check.mad_255:.2f}, floor {floor:.2f}, {CONTROL_PX} px off {control:.2f} /255")
        assert abs(check.mad_255 - floor) <= MARGIN, lines[-1]
        others = np.isin(made_of[mask], [x], invert=True).mean()
        if others > 0.5:  # the control moves the textures from other photos: where they are most of the view
            assert control - floor > MARGIN, lines[-1]
    print("; ".join(lines))
