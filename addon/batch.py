"""``trapeze build`` inside bpy: project file -> solved, built scene -> .blend (and side-by-side PNGs).

One code path for the three ways in (all end in :func:`build_project`):

- ``trapeze build P.json -o S.blend`` with the ``bpy`` module (cli.py imports
  this module only when the subcommand runs);
- ``blender --background --python-expr "import bl_ext.user_default.trapeze.cli as t, sys;
  sys.exit(t.blender_main())" -- P.json -o S.blend`` with the extension installed;
- ``blender --background --python examples/blender_build.py -- P.json -o S.blend``.

The steps are the add-on's own: ``scene_io.load_project_into_scene`` (as File >
Import does), ``core.solve``, ``scene_builder.plan_build`` / ``apply_build``
(as the Build Scene button does), then the file is saved to a temporary
name in the destination folder and moved over the destination, so a failure
never leaves a half-written .blend. Progress goes to ``progress(stage, i, n,
name)``.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field

import bpy
import numpy as np

from .. import core
from ..core.image import alignment
from ..core import scene as tx
from . import result_io, scene_builder, scene_io, scene_render


@dataclass
class PhotoCheck:
    photo: str
    mad_255: float | None  # mean |render - photo| over the meshes' area (x 255), None without a photo
    coverage: float  # fraction of the image the meshes cover
    path: str
    # How far the render's texture sits from the photo, in pixels, blind to exposure (core.image.alignment): the
    # median and 95th percentile of the tiles' shifts, and how many textured tiles were measured (0: none,
    # then the two are None), over the pixels textured from OTHER photos when the build's plan is known (a
    # face textured from this photo gives its pixels back whatever the geometry: it would measure 0 px).
    # The MAD above also counts the exposure differences between the photos.
    align_median_px: float | None = None
    align_p95_px: float | None = None
    align_tiles: int = 0
    # (W, H) of the photo's pixels (None: its image is missing or unreadable) and of the render: the MAD and the
    # alignment are measured only where both exist and agree
    photo_size: tuple | None = None
    render_size: tuple | None = None


@dataclass
class BatchReport:
    project: str
    blend: str
    result: core.Result
    build: scene_builder.BuildReport
    warnings: list
    renders: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    face_photos: dict = field(default_factory=dict)  # shape id -> the photo texturing each face (None: neutral)


def ensure_registered() -> None:
    """Register the add-on's classes unless Blender already has them (the extension is enabled)."""
    if hasattr(bpy.types.Scene, "trapeze"):
        return
    # late import: the root's register() is the whole add-on's (operators too), as Blender enables it
    from .. import register

    register()


def _no_progress(*_a):
    pass


def build_project(project_path: str, blend_path: str, *, render_dir: str | None = None, bake: bool = False,
                  bake_size: int = 1024, render_prefix: str = "", progress=_no_progress,
                  fresh: bool = True) -> BatchReport:
    """Load, solve, build, save. Raises core.TrapezeError (nothing is written) on bad input."""
    t0 = time.perf_counter()
    project = core.load_project(project_path)
    ensure_registered()
    if fresh:
        with scene_render.quiet_stdout():
            bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    progress("loading", 1, 1, os.path.basename(project_path))
    loading = scene_io.load_project_into_scene(scene, project)
    t1 = time.perf_counter()
    progress("solving", 1, 1, "")
    result = core.solve(project)
    result_io.check_result_fits(scene, result)
    t2 = time.perf_counter()
    options = scene_builder.BuildOptions(bake=bake, bake_size=bake_size)
    plan = scene_builder.plan_build(scene, result, options, progress)
    report = scene_builder.apply_build(scene, plan, progress)
    warnings = _once_a_photo(loading, report.warnings) + list(result.warnings)
    warnings += [w for w in report.warnings if w not in warnings]
    t3 = time.perf_counter()
    progress("saving", 1, 1, blend_path)
    save_blend_atomic(blend_path)
    t4 = time.perf_counter()
    out = BatchReport(project_path, blend_path, result, report, warnings,
                      face_photos={sid: list(v) for sid, v in plan.assignment.photos.items()})
    if render_dir is not None:
        os.makedirs(render_dir, exist_ok=True)
        photos = [p for p in scene.trapeze.photos if p.name in result.photos]
        for i, p in enumerate(photos):
            progress("rendering", i + 1, len(photos), p.name)
            others = textured_by_others(plan.views[p.name], plan.meshes, plan.assignment) if p.name in plan.views else None
            out.renders.append(render_side_by_side(scene, p, os.path.join(render_dir, f"{render_prefix}{p.name}.png"),
                                                   compare_only=others))
    out.timings = {"load": t1 - t0, "solve": t2 - t1, "build": t3 - t2, "save": t4 - t3,
                   "render": time.perf_counter() - t4}
    return out


def _once_a_photo(loading: list, building: list) -> list:
    """The loader's warnings without those about a photo's image that the build warns about too (the build
    checks every photo's image again and says what a missing one means for the scene)."""
    told = {w.split(": image ", 1)[0] for w in building if w.startswith("photo ") and ": image " in w}
    return [w for w in loading if not (w.startswith("photo ") and w.split(": image ", 1)[0] in told)]


def save_blend_atomic(path: str) -> None:
    """Save the open file as ``path``: written beside it under a temporary name, then moved over it
    (over a symbolic link's target, as ``trapeze solve`` writes a result: the link stays)."""
    path = os.path.realpath(path)
    folder = os.path.dirname(path)
    fd, tmp = tempfile.mkstemp(prefix=".trapeze-", suffix=".blend", dir=folder)
    os.close(fd)
    try:
        with scene_render.quiet_stdout():
            bpy.ops.wm.save_as_mainfile(filepath=tmp, check_existing=False, copy=True, relative_remap=True)
        os.replace(tmp, path)
    finally:
        for leftover in (tmp, tmp + "1", tmp + "@"):
            if os.path.exists(leftover):
                try:
                    os.remove(leftover)
                except OSError:
                    pass


def textured_by_others(view, meshes, assignment) -> np.ndarray:
    """(H, W) bool, row 0 at the top: the pixels of ``view`` showing a face textured from another photo (what a
    render from that view can be checked against; its own photo's faces give its pixels back)."""
    return ~np.isin(tx.texturing_map(view, meshes, assignment), [view.id, "", None])


def render_side_by_side(scene, p, path: str, compare_only=None) -> PhotoCheck:
    """Render from photo ``p``'s camera; write the photo and the render side by side to ``path``.

    ``compare_only``: an (H, W) bool mask (row 0 at the top) the alignment is measured within, else the
    whole area the meshes cover; the MAD is always over that whole area."""
    render = scene_render.render_photo(scene, p.name)
    photo = scene_render.photo_pixels(p)
    cover = render[..., 3] > 0.5
    check = PhotoCheck(p.name, None, float(cover.mean()), path,
                       photo_size=None if photo is None else (photo.shape[1], photo.shape[0]),
                       render_size=(render.shape[1], render.shape[0]))
    if photo is not None and photo.shape[:2] == render.shape[:2]:
        m, n = tx.masked_mean_abs_diff(render[..., :3], photo[..., :3], cover, erode_px=2)
        check.mad_255 = m * 255 if n else None
        where = tx.erode(cover, 2) if compare_only is None else tx.erode(cover & compare_only, 2)
        a = alignment.measure_alignment(render[..., :3], photo[..., :3], where)
        if a.tiles:
            check.align_median_px, check.align_p95_px, check.align_tiles = a.median_px, a.p95_px, a.tiles
    scene_render.save_png(scene_render.side_by_side(photo, render), path)
    return check
