"""Build Scene: the Trapeze collection of photo cameras, shape meshes and projected photo textures."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, IntProperty

from .. import core
from ..addon import scene_builder
from ..addon import result_io, scene_io
from .common import poll_requires, report_warnings, reports_errors


def build_from_scene(scene, *, solve: bool = False, options=None, progress=None):
    """Solve when asked (or when the scene has no up-to-date result), then build.

    Everything that can fail runs before the scene changes: the solve, the
    result's fit to the scene, the images, the geometry. Returns the
    :class:`scene_builder.BuildReport` and whether a solve ran.
    """
    progress = progress or scene_builder.no_progress
    project, doc = scene_io.project_and_document(scene)
    # the stored result only while it answers the project as it is now (a script's edits included)
    result = None if solve or not result_io.result_is_current(scene, doc) else result_io.stored_result(scene)
    solved = result is None
    if solved:
        progress("solving", 1, 1, "")
        result = core.solve(project)
    plan = scene_builder.plan_build(scene, result, options, progress, project=project)
    report = scene_builder.apply_build(scene, plan, progress)
    if solved:
        report.warnings[:0] = list(result.warnings)
    return report, solved


class TRAPEZE_OT_build_scene(bpy.types.Operator):
    """Build the Trapeze collection: photo cameras, a mesh per solved shape, the photos projected onto them"""

    bl_idname = "trapeze.build_scene"
    bl_label = "Build Scene"
    bl_options = {"REGISTER", "UNDO"}

    solve: BoolProperty(
        name="Solve first",
        description="Solve again before building (a scene without an up-to-date solution is always solved first)",
        default=False,
    )
    bake: BoolProperty(
        name="Bake textures",
        description="Bake the projected photos into one image per object with ordinary UVs (for glTF/FBX export)",
        default=False,
    )
    bake_size: IntProperty(  # the UI's range; a script's value outside it is refused, not clamped (plan_build)
        name="Bake size", description="Side of each object's baked image (pixels)",
        default=1024, soft_min=scene_builder.MIN_BAKE_SIZE, soft_max=scene_builder.MAX_BAKE_SIZE, subtype="PIXEL",
    )

    @classmethod
    def poll(cls, context):
        tz = context.scene.trapeze
        return poll_requires(cls, (len(tz.photos), "Add a photo (or import a project) first"),
                             (tz.result or any(len(s.marks) for s in tz.shapes), "Mark a shape and solve first"))

    @reports_errors
    def execute(self, context) -> set[str]:
        wm = context.window_manager
        wm.progress_begin(0, 100)
        stages = {"checking images": 0, "solving": 5, "choosing the photo for each face": 20, "reading photos": 30, "baking": 40,
                  "cameras": 70, "materials": 80, "shapes": 90}

        def progress(stage, i, n, _name):
            wm.progress_update(stages.get(stage, 0) + int(10 * i / max(n, 1)))

        try:
            options = scene_builder.BuildOptions(bake=self.bake, bake_size=self.bake_size)
            report, solved = build_from_scene(context.scene, solve=self.solve, options=options, progress=progress)
        finally:
            wm.progress_end()
        report_warnings(self, report.warnings)
        n_neutral = sum(len(v) for v in report.neutral_faces.values())
        self.report(
            {"INFO"},
            f"{'solved and ' if solved else ''}built {len(report.objects)} shapes and {len(report.cameras)} cameras"
            f" in collection {scene_builder.COLLECTION!r}"
            + (f"; {n_neutral} faces no photo sees are neutral" if n_neutral else ""),
        )
        return {"FINISHED"}


CLASSES = (TRAPEZE_OT_build_scene,)

# Each module registers its own classes (in order; unregistered in reverse).
register, unregister = bpy.utils.register_classes_factory(CLASSES)
