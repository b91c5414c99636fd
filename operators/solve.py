"""Solve: gather marks and priors, call the core, set the photo cameras."""

from __future__ import annotations

import bpy

from ..addon import result_io
from ..addon.result_io import solve_scene  # the round lives in addon (the marking tool's live solve uses it too)
from .common import poll_requires, report_warnings, reports_errors


class TRAPEZE_OT_solve(bpy.types.Operator):
    """Solve cameras and shapes from the marks and priors, and set every solved photo's camera"""

    bl_idname = "trapeze.solve"
    bl_label = "Solve"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        tz = context.scene.trapeze
        return poll_requires(cls, (len(tz.photos), "Add a photo (or import a project) first"),
                             (any(len(s.marks) for s in tz.shapes), "Mark a shape in a photo first"))

    @reports_errors
    def execute(self, context) -> set[str]:
        result, restored = solve_scene(context.scene)
        report_warnings(self, [result_io.restored_warning(pid) for pid in restored]
                        + list(result.warnings))
        self.report(
            {"INFO"},
            f"solved {len(result.photos)} of {len(context.scene.trapeze.photos)} photos, RMS {result.rms_px:.3g} px",
        )
        return {"FINISHED"}


CLASSES = (TRAPEZE_OT_solve,)

# Each module registers its own classes (in order; unregistered in reverse).
register, unregister = bpy.utils.register_classes_factory(CLASSES)
