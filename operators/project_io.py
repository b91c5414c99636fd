"""Import and export Trapeze project files; load a result file solved elsewhere."""

from __future__ import annotations

import os

import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from .. import core
from ..addon import result_io, scene_io
from ..core.io.jsonio import decode_json, read_text_file
from .common import absolute_path, check_input_file, fail, poll_requires, reading_input, report_warnings, reports_errors


class TrapezeJsonFile:
    """The file browser of a Trapeze project or result file: .json, the others hidden."""

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})


class TRAPEZE_OT_import_project(TrapezeJsonFile, bpy.types.Operator, ImportHelper):
    """Read a Trapeze project file: photos become cameras with their images, shapes and priors their data"""

    bl_idname = "trapeze.import_project"
    bl_label = "Import Trapeze Project"
    bl_options = {"REGISTER", "UNDO"}

    @reports_errors
    def execute(self, context) -> set[str]:
        path = absolute_path(self.filepath)
        check_input_file(path)
        # Everything that can fail runs before the scene changes: reading, the
        # core's validation, and what Blender itself cannot hold.
        with reading_input(path):
            doc = decode_json(read_text_file(path, "project"), path)
            scene_io.check_document_size(doc, path)  # a project too large for Blender: refused before validating it
            project = core.parse_project(doc, source=path, base_dir=os.path.dirname(os.path.abspath(path)))
            prepared = scene_io.prepare_project_for_scene(project, source=path)
        warnings = scene_io.load_project_into_scene(context.scene, project, prepared)
        report_warnings(self, warnings)
        tz = context.scene.trapeze
        self.report(
            {"INFO"},
            f"imported {os.path.basename(path)}: {len(tz.photos)} photos, {len(tz.shapes)} shapes",
        )
        return {"FINISHED"}


class TRAPEZE_OT_export_project(TrapezeJsonFile, bpy.types.Operator, ExportHelper):
    """Write the scene's photos, camera bodies, shapes, priors and marks as a Trapeze project file"""

    bl_idname = "trapeze.export_project"
    bl_label = "Export Trapeze Project"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        return poll_requires(cls, (len(context.scene.trapeze.photos), "The scene has no Trapeze photos to export"))

    @reports_errors
    def execute(self, context) -> set[str]:
        path = absolute_path(self.filepath, "the project file's name")
        if os.path.isdir(path):
            fail(f"{path}: not a file name: give the project file's name")
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder):
            fail(f"{folder}: no such folder: create it or pick another")
        # Validated by the core's reader and the add-on's own import checks: the file written is one both accept.
        _project, doc = scene_io.project_and_document(context.scene, export_dir=folder)
        try:
            core.write_json_atomic(path, doc)
        except OSError as e:  # its message names the hidden temporary file beside the target: name the target
            fail(f"{path}: cannot be written ({e.strerror or e}): pick a folder you can write to")
        report_warnings(self, [f"face {s.name!r} has no corners yet: not written (make it with the Face tool)"
                               for s in context.scene.trapeze.shapes if scene_io.is_unmarked_face(s)])
        self.report({"INFO"}, f"wrote {path}")
        return {"FINISHED"}


class TRAPEZE_OT_load_result(TrapezeJsonFile, bpy.types.Operator, ImportHelper):
    """Apply a Trapeze result file (from the command line) to this scene's photo cameras"""

    bl_idname = "trapeze.load_result"
    bl_label = "Load Trapeze Result"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_requires(
            cls, (len(context.scene.trapeze.photos), "Import the project first: the result is applied to its photos"))

    @reports_errors
    def execute(self, context) -> set[str]:
        path = absolute_path(self.filepath)
        check_input_file(path)
        with reading_input(path):
            result = core.load_result(path)  # size cap, nesting depth, numbers, K, R: all checked there
        # The whole result is checked before any camera moves: applied all or nothing, and only to the project
        # it answers (its photos and shapes are the scene's).
        project, doc = scene_io.project_and_document(context.scene)
        result_io.check_result_fits(context.scene, result, source=path)
        result_io.check_result_answers(result, project, source=path)
        restored = result_io.apply_result(context.scene, result, fingerprint=scene_io.fingerprint(doc))
        report_warnings(self, [result_io.restored_warning(pid) for pid in restored])
        self.report({"INFO"}, f"applied {os.path.basename(path)}: {len(result.photos)} cameras")
        return {"FINISHED"}


def menu_import(self, _context):
    self.layout.operator(TRAPEZE_OT_import_project.bl_idname, text="Trapeze Project (.json)")


def menu_export(self, _context):
    self.layout.operator(TRAPEZE_OT_export_project.bl_idname, text="Trapeze Project (.json)")


CLASSES = (TRAPEZE_OT_import_project, TRAPEZE_OT_export_project, TRAPEZE_OT_load_result)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register():
    _register_classes()
    bpy.types.TOPBAR_MT_file_import.append(menu_import)
    bpy.types.TOPBAR_MT_file_export.append(menu_export)


def unregister():
    bpy.types.TOPBAR_MT_file_export.remove(menu_export)
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    _unregister_classes()
