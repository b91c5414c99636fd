"""File > Import > fSpy project (.fspy): an fSpy project as the scene's Trapeze project.

The reading and the mapping are ``core.io.fspy``'s (what ``trapeze import-fspy``
uses); this operator decides where the photo embedded in the file goes and
loads the project through ``scene_io``'s one load path. The photo goes beside
the .blend when the .blend is saved (named after the .fspy; a different file
of that name is not overwritten: the photo gets a numbered name), else into a
new temporary folder, and is then packed into the .blend so that it is kept
when the file is saved. Everything that can fail runs before anything is
written or the scene changes: a refused file changes nothing.
"""

from __future__ import annotations

import os
import tempfile

import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ImportHelper

from .. import core
from ..addon import scene_io
from ..core.io import fspy
from ..core.io.jsonio import read_file_bytes, write_bytes_atomic
from .common import absolute_path, fail, reading_input, report_warnings, reports_errors


def photo_destination(blend_path: str, fspy_path: str, ext: str, image: bytes) -> tuple[str | None, str]:
    """Where the embedded photo is written: (folder, file name). Beside a saved .blend (a file of that name
    holding other bytes keeps them: the photo takes "name.2.ext", ...); folder None for an unsaved .blend: a
    new temporary folder, made once the file is accepted, and the photo packed."""
    stem = os.path.splitext(os.path.basename(fspy_path))[0] or "fspy"
    name = f"{stem}.{ext}"
    if not blend_path:
        return None, name
    folder = os.path.dirname(os.path.abspath(blend_path))
    n = 2
    while os.path.exists(os.path.join(folder, name)):
        if os.path.isfile(os.path.join(folder, name)) and _same_bytes(os.path.join(folder, name), image):
            break  # the photo of an earlier import: used again
        name, n = f"{stem}.{n}.{ext}", n + 1
    return folder, name


def _same_bytes(path: str, data: bytes) -> bool:
    if os.path.getsize(path) != len(data):
        return False
    with open(path, "rb") as f:
        return f.read() == data


class TRAPEZE_OT_import_fspy(bpy.types.Operator, ImportHelper):
    """Read an fSpy project (.fspy): its photo, vanishing lines, principal point, origin and reference distance
    become the scene's Trapeze project (solve it for fSpy's camera with standard deviations)"""

    bl_idname = "trapeze.import_fspy"
    bl_label = "Import fSpy Project"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".fspy"
    filter_glob: StringProperty(default="*.fspy", options={"HIDDEN"})

    @reports_errors
    def execute(self, context) -> set[str]:
        path = absolute_path(self.filepath, "an fSpy project (.fspy)")
        with reading_input(path):
            data = read_file_bytes(path, "fSpy project", max_bytes=fspy.MAX_FSPY_BYTES, hint="the .fspy file in it")
            parsed = fspy.read_fspy(data, path)
            if parsed.image_size is not None:  # before the mapping scales fSpy's points to a photo Blender cannot show
                if min(parsed.image_size) <= 0:
                    fail(f"{path}: the embedded photo is damaged (its header says "
                         f"{parsed.image_size[0]}x{parsed.image_size[1]} pixels): load the photo into the project in "
                         "fSpy again and save")
                scene_io.check_photo_size(f"{path}: the embedded photo", parsed.image_size)
            folder, name = (photo_destination(bpy.data.filepath, path, parsed.image_ext, parsed.image)
                            if parsed.image is not None else (os.path.dirname(os.path.abspath(path)), None))
            imported = fspy.import_fspy(parsed, path, name)
            project = core.parse_project(imported.document, source=path, base_dir=folder)
            prepared = scene_io.prepare_project_for_scene(project, source=path)
        packed = name is not None and folder is None
        image_path = None
        if name is not None:
            try:
                if packed:
                    project.base_dir = folder = tempfile.mkdtemp(prefix="trapeze-fspy-")
                image_path = os.path.join(folder, name)
                write_bytes_atomic(image_path, imported.image)
            except OSError as e:
                raise core.ProjectFormatError(
                    f"{image_path or 'a temporary folder'}: cannot write the photo of {os.path.basename(path)} ({e.strerror or e}): "
                    "save the .blend in a folder you can write to, or free some space"
                ) from None
        warnings = scene_io.load_project_into_scene(context.scene, project, prepared)
        if packed:
            for p in context.scene.trapeze.photos:
                bgs = p.object.data.background_images if p.object is not None else ()
                if len(bgs) and bgs[0].image is not None:
                    bgs[0].image.pack()
        report_warnings(self, [*imported.warnings, *warnings])
        for line in imported.description:
            self.report({"INFO"}, line)
        where = "" if image_path is None else (
            " (photo packed into the .blend)" if packed else f" (photo written to {image_path})")
        self.report({"INFO"}, f"imported {os.path.basename(path)}{where}: solve for the camera")
        return {"FINISHED"}


def menu_import(self, _context):
    self.layout.operator(TRAPEZE_OT_import_fspy.bl_idname, text="fSpy Project (.fspy)")


CLASSES = (TRAPEZE_OT_import_fspy,)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register():
    _register_classes()
    bpy.types.TOPBAR_MT_file_import.append(menu_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    _unregister_classes()
