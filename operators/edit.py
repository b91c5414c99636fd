"""Add, remove and activate photos; add and remove camera bodies and shapes."""

from __future__ import annotations

import os

import bpy
from bpy.props import EnumProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from .. import core
from ..addon import camera_view, result_io, scene_io
from ..addon.properties import SHAPE_KINDS, TRAPEZIUM_PRESETS
from .common import (
    absolute_path, camera_or_active, fail, photo_or_active, poll_requires, reports_errors, shape_or_active, tz_of,
)

IMAGE_EXTS = "*.jpg;*.jpeg;*.png;*.tif;*.tiff;*.bmp;*.webp;*.exr;*.hdr;*.tga"


# ----------------------------------------------------------------------------- photos


class TRAPEZE_OT_add_photo(bpy.types.Operator, ImportHelper):
    """Add a photo: a camera object showing the image, with the photo's resolution and aspect"""

    bl_idname = "trapeze.add_photo"
    bl_label = "Add Photo"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default=IMAGE_EXTS, options={"HIDDEN"})
    photo_id: StringProperty(name="Id", description="Id of the new photo (default: the file's name)")
    camera: StringProperty(
        name="Camera body", description="Existing camera body to share (default: a new body for this photo)"
    )

    @reports_errors
    def execute(self, context) -> set[str]:
        tz = tz_of(context)
        path = absolute_path(self.filepath, "a photo (an image file)")
        if not os.path.isfile(path):
            fail(f"{path}: no such image file: pick a photo")
        if self.camera and tz.cameras.get(self.camera) is None:
            fail(f"no camera body {self.camera!r}: add it first or leave the field empty")
        wanted = self.photo_id or os.path.splitext(os.path.basename(path))[0]
        if wanted.startswith("@"):  # reserved, as for camera bodies (a photo's own body is "@photo:<id>")
            fail(f"photo id {wanted!r}: ids starting with '@' are reserved: give the photo another id")
        scene_io.check_project_size("the scene", len(tz.photos) + 1, 0)
        try:
            img = bpy.data.images.load(path, check_existing=False)
        except RuntimeError:
            fail(f"{path}: Blender cannot read this image: use a JPEG, PNG or TIFF")
        w, h = (int(x) for x in img.size)
        if w <= 0 or h <= 0:
            bpy.data.images.remove(img)
            fail(f"{path}: Blender cannot read this image (no pixels: not a picture, or a format it does not know): use a JPEG, PNG or TIFF")
        try:
            scene_io.check_photo_size(path, (w, h))  # Blender would clamp its render size, and the export be refused
        except core.TrapezeError:
            bpy.data.images.remove(img)
            raise
        body = tz.cameras.get(self.camera) if self.camera else None
        if body is not None:
            sizes = {tuple(p.size) for p in tz.photos if p.camera == body.name}
            if sizes and (w, h) not in sizes:
                bpy.data.images.remove(img)
                fail(
                    f"camera body {body.name!r} is used by photos of size "
                    f"{'x'.join(map(str, next(iter(sizes))))}, this photo is {w}x{h}: give it its own body"
                )
        pid = scene_io.unique_id(wanted, {p.name for p in tz.photos})
        if body is None:
            body = tz.cameras.add()
            body.name = scene_io.unique_id(pid, {c.name for c in tz.cameras if c != body})
        if not tz.project_dir:
            tz.project_dir = os.path.dirname(path)
        p = tz.photos.add()
        p.name = pid
        try:
            p.image = os.path.relpath(path, tz.project_dir).replace(os.sep, "/")
        except ValueError:
            p.image = path
        p.filepath = path
        p.size = (w, h)
        p.camera = body.name
        ob, warning = scene_io.new_photo_object(context.scene, pid, (w, h), None)
        ob.data.background_images[0].image = img
        p.object = ob
        if warning:
            self.report({"WARNING"}, warning)
        tz.active_photo = len(tz.photos) - 1
        scene_io.invalidate(tz_of(context))
        self.report({"INFO"}, f"added photo {pid!r} ({w}x{h})")
        return {"FINISHED"}


class TRAPEZE_OT_remove_photo(bpy.types.Operator):
    """Remove a photo, its camera object and its marks"""

    bl_idname = "trapeze.remove_photo"
    bl_label = "Remove Photo"
    bl_options = {"REGISTER", "UNDO"}

    photo_id: StringProperty(name="Photo", description="Id of the photo (default: the active one)")

    @classmethod
    def poll(cls, context):
        return poll_requires(cls, (len(context.scene.trapeze.photos), "There is no photo to remove"))

    @reports_errors
    def execute(self, context) -> set[str]:
        tz = tz_of(context)
        scene_io.remove_photo(tz, photo_or_active(context, self.photo_id))
        return {"FINISHED"}


class TRAPEZE_OT_activate_photo(bpy.types.Operator):
    """Work on this photo: its camera becomes the scene camera, the render size its size"""

    bl_idname = "trapeze.activate_photo"
    bl_label = "Activate Photo"
    bl_options = {"REGISTER", "UNDO"}

    photo_id: StringProperty(name="Photo", description="Id of the photo")
    view: bpy.props.BoolProperty(name="Look through it", default=True, description="Switch the 3D view to camera view")

    @reports_errors
    def execute(self, context) -> set[str]:
        tz = tz_of(context)
        p = photo_or_active(context, self.photo_id)
        tz.active_photo = list(tz.photos).index(p)
        camera_view.activate_photo(context.scene, tz.active_photo)  # also when the index did not change
        space = getattr(context, "space_data", None)
        if self.view and space is not None and getattr(space, "type", "") == "VIEW_3D":
            space.region_3d.view_perspective = "CAMERA"
        return {"FINISHED"}


class TRAPEZE_OT_restore_photo_camera(bpy.types.Operator):
    """Make the photo's camera object again (after it was deleted): its image, and its solved camera if any.
    Marks, priors and the solve are kept"""

    bl_idname = "trapeze.restore_photo_camera"
    bl_label = "Restore Photo Camera"
    bl_options = {"REGISTER", "UNDO"}

    photo_id: StringProperty(name="Photo", description="Id of the photo (default: the active one)")

    @reports_errors
    def execute(self, context) -> set[str]:
        p = photo_or_active(context, self.photo_id)
        if not camera_view.camera_missing(p):
            fail(f"photo {p.name!r} has its camera object {p.object.name!r}: nothing to restore")
        ob, warning = result_io.restore_photo_camera(context.scene, p)
        if warning:
            self.report({"WARNING"}, warning)
        solved = result_io.stored_result_photo(context.scene, p.name) is not None
        self.report({"INFO"}, f"photo {p.name!r}: camera {ob.name!r} "
                    + ("restored with its solved camera" if solved else "restored (not solved yet)"))
        return {"FINISHED"}


# ----------------------------------------------------------------------------- camera bodies


class TRAPEZE_OT_add_camera(bpy.types.Operator):
    """Add a camera body: intrinsics that the photos naming it share"""

    bl_idname = "trapeze.add_camera"
    bl_label = "Add Camera Body"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Id", default="camera")
    assign: bpy.props.BoolProperty(name="Use for the active photo", default=False)

    @reports_errors
    def execute(self, context) -> set[str]:
        tz = tz_of(context)
        if self.name.strip().startswith("@"):  # reserved, as the core's reader says ("@photo:<id>" is a photo's own)
            fail(f"camera id {self.name!r}: ids starting with '@' are reserved: pick another id")
        active = tz.active() if self.assign else None
        if self.assign and active is None:
            fail("no active photo to assign the body to: pick a photo first")
        c = tz.cameras.add()
        c.name = scene_io.unique_id(self.name.strip() or "camera", {x.name for x in tz.cameras if x != c})
        tz.active_camera = len(tz.cameras) - 1
        if active is not None:
            active.camera = c.name
        scene_io.invalidate(tz_of(context))
        return {"FINISHED"}


class TRAPEZE_OT_remove_camera(bpy.types.Operator):
    """Remove a camera body that no photo uses"""

    bl_idname = "trapeze.remove_camera"
    bl_label = "Remove Camera Body"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Id", description="Id of the body (default: the active one)")

    @classmethod
    def poll(cls, context):
        return poll_requires(cls, (len(context.scene.trapeze.cameras), "There is no camera body to remove"))

    @reports_errors
    def execute(self, context) -> set[str]:
        tz = tz_of(context)
        c = camera_or_active(context, self.name)
        users = [p.name for p in tz.photos if p.camera == c.name]
        if users:
            fail(f"camera body {c.name!r} is used by photos {', '.join(users)}: give them another body first")
        tz.cameras.remove(list(tz.cameras).index(c))
        tz.active_camera = min(tz.active_camera, len(tz.cameras) - 1)
        return {"FINISHED"}


# ----------------------------------------------------------------------------- shapes


class TRAPEZE_OT_add_shape(bpy.types.Operator):
    """Add a shape (no marks yet: mark it with the Mark tool)"""

    bl_idname = "trapeze.add_shape"
    bl_label = "Add Shape"
    bl_options = {"REGISTER", "UNDO"}

    kind: EnumProperty(name="Kind", items=SHAPE_KINDS, default="PARALLELEPIPED")
    preset: EnumProperty(name="Preset", items=TRAPEZIUM_PRESETS, default="NONE")
    name: StringProperty(name="Id", default="")

    @reports_errors
    def execute(self, context) -> set[str]:
        tz = tz_of(context)
        scene_io.check_project_size("the scene", 0, len(tz.shapes) + 1)
        base = self.name.strip() or scene_io.default_shape_name(self.kind, self.preset)
        scene_io.add_shape(tz, self.kind, base, self.preset)
        return {"FINISHED"}


class TRAPEZE_OT_remove_shape(bpy.types.Operator):
    """Remove a shape and all its marks"""

    bl_idname = "trapeze.remove_shape"
    bl_label = "Remove Shape"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Id", description="Id of the shape (default: the active one)")

    @classmethod
    def poll(cls, context):
        return poll_requires(cls, (len(context.scene.trapeze.shapes), "There is no shape to remove"))

    @reports_errors
    def execute(self, context) -> set[str]:
        tz = tz_of(context)
        scene_io.remove_shape(tz, shape_or_active(context, self.name))
        return {"FINISHED"}


class TRAPEZE_OT_clear_marks(bpy.types.Operator):
    """Remove a shape's marks in one photo (the shape stays)"""

    bl_idname = "trapeze.clear_marks"
    bl_label = "Clear Marks in Photo"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Shape", description="Id of the shape (default: the active one)")
    photo_id: StringProperty(name="Photo", description="Id of the photo (default: the active one)")

    @reports_errors
    def execute(self, context) -> set[str]:
        s = shape_or_active(context, self.name)
        p = photo_or_active(context, self.photo_id)
        if not s.marks_in(p.name):
            fail(f"shape {s.name!r} has no marks in photo {p.name!r}: nothing to clear")
        scene_io.set_marks(s, p.name, {})
        scene_io.invalidate(tz_of(context))
        return {"FINISHED"}


CLASSES = (
    TRAPEZE_OT_add_photo,
    TRAPEZE_OT_remove_photo,
    TRAPEZE_OT_activate_photo,
    TRAPEZE_OT_restore_photo_camera,
    TRAPEZE_OT_add_camera,
    TRAPEZE_OT_remove_camera,
    TRAPEZE_OT_add_shape,
    TRAPEZE_OT_remove_shape,
    TRAPEZE_OT_clear_marks,
)

# Each module registers its own classes (in order; unregistered in reverse).
register, unregister = bpy.utils.register_classes_factory(CLASSES)
