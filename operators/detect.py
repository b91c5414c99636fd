"""Detect Lines and Clear Detected: the photos' own edges as lines sets (addon.detection), then the live solve.

Detect Lines from the sidebar is modal: a timer detects photo by photo in a
worker thread (``addon.detection.DetectionRun``), the header and the window
manager's progress show how far it is, Esc cancels and leaves the scene as it
was. The sets are added once every photo is done, so the whole run is one
undo step. From a script (``execute``) it runs to the end at once. A photo that
fails (no structure, an image too small or missing) is one line; with other
photos detected it is a WARNING, alone an ERROR.
"""

from __future__ import annotations

import bpy
from bpy.props import EnumProperty

from .. import core
from ..addon import detection
from .common import fail, poll_requires, report_warnings, reports_errors, tz_of
from .solve import solve_scene

#: Seconds between the modal operator's looks at the worker.
TICK_S = 0.05


def _scene(context):
    return context.scene


def _report_run(op, context, run) -> set[str]:
    """The finished run into the scene, its report and the live solve: FINISHED, or CANCELLED with one ERROR and
    the scene unchanged."""
    failures = list(run.failures.values())
    if not run.detections:
        if len(failures) == 1:
            fail(failures[0])
        report_warnings(op, failures)
        fail(f"no lines detected in any of the {run.total} photos (each line above says why): mark lines by hand")
    names = detection.add_detected(_scene(context), run.detections)
    report_warnings(op, failures)
    for det in run.detections.values():
        op.report({"INFO"}, det.summary())
    tz = tz_of(context)
    if tz.live_solve:
        try:
            result, _ = solve_scene(_scene(context))
            report_warnings(op, list(result.warnings))
        except core.TrapezeError as err:  # the sets stay, to be edited: the solve's refusal is a warning
            op.report({"WARNING"}, f"detected lines added; the solve refused: {err}")
    op.report({"INFO"}, f"detected {len(names)} lines sets in {len(run.detections)} of {run.total} photos")
    return {"FINISHED"}


@reports_errors
def execute(op, context) -> set[str]:
    run = detection.DetectionRun(_scene(context), detection.photos_to_detect(tz_of(context), op.scope))
    run.run(_scene(context))
    return _report_run(op, context, run)


@reports_errors
def start(op, context, _event) -> set[str]:
    run = detection.DetectionRun(_scene(context), detection.photos_to_detect(tz_of(context), op.scope))
    wm = context.window_manager
    op._run = run
    op._timer = wm.event_timer_add(TICK_S, window=context.window)
    wm.progress_begin(0, 100)
    wm.modal_handler_add(op)
    _show(context, run)
    return {"RUNNING_MODAL"}


def _show(context, run) -> None:
    context.window_manager.progress_update(int(100 * run.progress()))
    if context.area is not None:
        context.area.header_text_set(run.status())
        context.area.tag_redraw()


def finish(op, context) -> None:
    """The modal run's window parts removed (timer, progress, header); a worker still running is told to stop."""
    run = getattr(op, "_run", None)
    if run is None:
        return
    run.cancel()  # a worker still searching ends at its next progress call; its answer is dropped
    wm = context.window_manager
    wm.event_timer_remove(op._timer)
    wm.progress_end()
    if context.area is not None:
        context.area.header_text_set(None)
        context.area.tag_redraw()
    op._run = None


def handle(op, context, event) -> set[str]:
    run = op._run
    if event.type == "ESC":
        finish(op, context)
        op.report({"INFO"}, "line detection cancelled: nothing was changed")
        return {"CANCELLED"}
    if event.type != "TIMER":
        return {"PASS_THROUGH"}
    try:
        ended = run.poll(_scene(context))
    except BaseException:
        finish(op, context)
        raise
    if not ended:
        _show(context, run)
        return {"RUNNING_MODAL"}
    finish(op, context)
    return _finished(op, context, run)


@reports_errors
def _finished(op, context, run) -> set[str]:
    return _report_run(op, context, run)


class TRAPEZE_OT_detect_lines(bpy.types.Operator):
    """Find the photo's straight edges and group them into lines sets along the axes (and directions of their own);
    Esc cancels"""

    bl_idname = "trapeze.detect_lines"
    bl_label = "Detect Lines"
    bl_options = {"REGISTER", "UNDO"}

    scope: EnumProperty(name="Photos", items=detection.SCOPES, default="ACTIVE")

    @classmethod
    def poll(cls, context):
        return poll_requires(cls, (len(context.scene.trapeze.photos), "Add a photo (or import a project) first"))

    def execute(self, context) -> set[str]:
        return execute(self, context)

    def invoke(self, context, event) -> set[str]:
        return start(self, context, event)

    def modal(self, context, event) -> set[str]:
        return handle(self, context, event)

    def cancel(self, context) -> None:
        finish(self, context)


class TRAPEZE_OT_clear_detected(bpy.types.Operator):
    """Remove the detected lines (hand-marked lines and every other shape stay)"""

    bl_idname = "trapeze.clear_detected"
    bl_label = "Clear Detected"
    bl_options = {"REGISTER", "UNDO"}

    scope: EnumProperty(name="Photos", default="ALL", items=[
        ("ALL", "All Photos", "Remove every photo's detected lines"),
        ("ACTIVE", "Active Photo", "Remove the active photo's detected lines (a set marked in other photos keeps those)"),
    ])

    @classmethod
    def poll(cls, context):
        return poll_requires(cls, (any(detection.is_detected(s) for s in context.scene.trapeze.shapes),
                                   "No detected lines in this scene"))

    @reports_errors
    def execute(self, context) -> set[str]:
        tz = tz_of(context)
        photos = set(detection.photos_to_detect(tz, "ACTIVE")) if self.scope == "ACTIVE" else None
        if not any(detection.is_detected(s) and (photos is None or photos & set(s.photos_marked())) for s in tz.shapes):
            fail("no detected lines to clear" + (f" in photo {min(photos)!r}" if photos else "") + ": Detect Lines adds them")
        removed = detection.clear_detected(tz, photos)
        self.report({"INFO"}, f"removed {removed} detected lines sets")
        return {"FINISHED"}


CLASSES = (TRAPEZE_OT_detect_lines, TRAPEZE_OT_clear_detected)

# Each module registers its own classes (in order; unregistered in reverse).
register, unregister = bpy.utils.register_classes_factory(CLASSES)
