"""The sidebar: View3D > Sidebar > Trapeze."""

from __future__ import annotations

import bpy
from bpy.types import Panel, UIList

from ..core.camera.camera_conversion import focal_mm
from ..core.io.summary import describe_sigma, distortion_text, lines_counts, lines_direction, lines_heading, plus_minus
from . import result_io, scene_io


class TrapezePanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Trapeze"


def _pm(value, std, fmt=".1f"):
    """A value and its std as the command line writes them (core.io.summary), narrower lines for the sidebar."""
    return plus_minus(value, std, fmt, ".2g")


class TRAPEZE_UL_photos(UIList):
    def draw_item(self, context, layout, _data, item, _icon, _active_data, _active_prop, _index=0):
        row = layout.row(align=True)
        row.label(text=item.name, icon="OUTLINER_OB_CAMERA" if item.object else "ERROR")
        row.label(text=f"{item.size[0]}x{item.size[1]}")
        row.label(text="", icon="CHECKMARK" if item.solved else "BLANK1")


class TRAPEZE_UL_cameras(UIList):
    def draw_item(self, context, layout, _data, item, _icon, _active_data, _active_prop, _index=0):
        users = sum(1 for p in context.scene.trapeze.photos if p.camera == item.name)
        name = item.name
        if item.implicit:
            name = f"{name[len('@photo:'):]} (own camera)"
        layout.label(text=f"{name}  [{users} photo{'s' if users != 1 else ''}]", icon="CAMERA_DATA")


#: The sidebar's icon of each shape kind.
SHAPE_ICONS = {"PARALLELEPIPED": "MESH_CUBE", "TRAPEZIUM": "MESH_PLANE", "LINES": "IPO_LINEAR", "POINT": "EMPTY_AXIS",
               "FACE": "FACESEL"}


class TRAPEZE_UL_shapes(UIList):
    def draw_item(self, context, layout, _data, item, _icon, _active_data, _active_prop, _index=0):
        icon = SHAPE_ICONS[item.kind]
        photos = item.photos_marked()
        active = context.scene.trapeze.active()
        row = layout.row(align=True)
        row.label(text=item.name, icon=icon)
        here = active is not None and active.name in photos
        row.label(text=f"{len(photos)} photo{'s' if len(photos) != 1 else ''}", icon="CHECKMARK" if here else "BLANK1")


def _prior(layout, pg, flag, prop, text=None):
    """A value the user may give: its checkbox, then the value, greyed out while the box is unticked."""
    row = layout.row(align=True)
    row.prop(pg, flag, text="")
    sub = row.row()
    sub.enabled = getattr(pg, flag)
    sub.prop(pg, prop, text=text) if text else sub.prop(pg, prop)


def _list_with_buttons(layout, tz, list_type: str, collection: str, active: str, rows: int):
    """A scene collection's list with, at its right, the column that takes its add and remove buttons."""
    row = layout.row()
    row.template_list(list_type, "", tz, collection, tz, active, rows=rows)
    return row.column(align=True)


class TRAPEZE_PT_photos(TrapezePanel, Panel):
    bl_label = "Photos"
    bl_idname = "TRAPEZE_PT_photos"

    def draw(self, context):
        layout = self.layout
        tz = context.scene.trapeze
        col = _list_with_buttons(layout, tz, "TRAPEZE_UL_photos", "photos", "active_photo", rows=3)
        col.operator("trapeze.add_photo", icon="ADD", text="")
        col.operator("trapeze.remove_photo", icon="REMOVE", text="")
        p = tz.active()
        if p is None:
            layout.label(text="Add a photo or import a project", icon="INFO")
            row = layout.row(align=True)
            row.operator("trapeze.import_project", icon="IMPORT")
            return
        op = layout.operator("trapeze.activate_photo", text="Look Through Photo", icon="VIEW_CAMERA")
        op.photo_id = p.name
        if p.object is None or not p.object.users_scene:  # the user deleted the photo's camera
            op = layout.operator("trapeze.restore_photo_camera", icon="OUTLINER_OB_CAMERA")
            op.photo_id = p.name
        layout.prop_search(p, "camera", tz, "cameras", text="Body")
        if not p.filepath:
            layout.label(text="No image file", icon="ERROR")
        layout.label(text="Mark on this photo:")
        grid = layout.grid_flow(columns=3, align=True)
        for t, icon in (("BOX", "MESH_CUBE"), ("RECTANGLE", "MESH_PLANE"), ("TRAPEZIUM", "MOD_LATTICE"),
                        ("SQUARE", "MESH_PLANE"), ("PARALLELOGRAM", "MOD_LATTICE"), ("EDIT", "HAND")):
            op = grid.operator("trapeze.mark", text=t.title(), icon=icon)
            op.shape_type = t
        layout.prop(tz, "snap_marks", icon="SNAP_ON" if tz.snap_marks else "SNAP_OFF")
        row = layout.row(align=True)
        row.label(text="Lines:", icon=SHAPE_ICONS["LINES"])
        for direction in ("X", "Y", "Z", "FREE"):
            op = row.operator("trapeze.mark", text=direction.title())
            op.shape_type, op.line_direction = "LINES", direction
        row = layout.row(align=True)
        for t in ("POINT", "FACE"):
            op = row.operator("trapeze.mark", text=t.title(), icon=SHAPE_ICONS[t])
            op.shape_type = t
        row = layout.row(align=True)
        row.label(text="Detect Lines:", icon="VIEWZOOM")
        for scope, text in (("ACTIVE", "This Photo"), ("ALL", "All Photos")):
            row.operator("trapeze.detect_lines", text=text).scope = scope
        row.operator("trapeze.clear_detected", text="", icon="X").scope = "ALL"


class TRAPEZE_PT_cameras(TrapezePanel, Panel):
    bl_label = "Camera Bodies"
    bl_idname = "TRAPEZE_PT_cameras"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        tz = context.scene.trapeze
        col = _list_with_buttons(layout, tz, "TRAPEZE_UL_cameras", "cameras", "active_camera", rows=2)
        col.operator("trapeze.add_camera", icon="ADD", text="")
        col.operator("trapeze.remove_camera", icon="REMOVE", text="")
        if not 0 <= tz.active_camera < len(tz.cameras):
            return
        c = tz.cameras[tz.active_camera]
        col = layout.column()
        _prior(col, c, "focal_known", "focal_px")
        col.prop(c, "principal_point")
        if c.principal_point == "KNOWN":
            col.prop(c, "principal_point_px", text="")
        _prior(col, c, "aspect_known", "aspect")
        _prior(col, c, "skew_known", "skew")


class TRAPEZE_PT_shapes(TrapezePanel, Panel):
    bl_label = "Shapes"
    bl_idname = "TRAPEZE_PT_shapes"

    def draw(self, context):
        layout = self.layout
        tz = context.scene.trapeze
        col = _list_with_buttons(layout, tz, "TRAPEZE_UL_shapes", "shapes", "active_shape", rows=3)
        op = col.operator("trapeze.add_shape", icon="MESH_CUBE", text="")
        op.kind = "PARALLELEPIPED"
        op = col.operator("trapeze.add_shape", icon="MESH_PLANE", text="")
        op.kind, op.preset = "TRAPEZIUM", "RECTANGLE"
        op = col.operator("trapeze.add_shape", icon=SHAPE_ICONS["LINES"], text="")
        op.kind = "LINES"
        col.operator("trapeze.remove_shape", icon="REMOVE", text="")
        if not 0 <= tz.active_shape < len(tz.shapes):
            return
        s = tz.shapes[tz.active_shape]
        p = tz.active()
        if p is not None and s.kind != "FACE":  # a face has no marks: its corners are points' and boxes'
            row = layout.row(align=True)
            marked = bool(s.marks_in(p.name))
            text = ("Add Lines" if s.kind == "LINES" else "Mark Again") if marked else "Mark in This Photo"
            op = row.operator("trapeze.mark", text=text, icon="RESTRICT_SELECT_OFF")
            op.shape = s.name
            if marked:
                op = row.operator("trapeze.clear_marks", text="", icon="X")
                op.name, op.photo_id = s.name, p.name
        layout.label(text="Marked in: " + (", ".join(s.photos_marked()) or "no photo yet"))
        col = layout.column()
        if s.kind == "LINES":
            col.prop(s, "line_direction")
            if s.line_direction == "EDGE":
                col.prop_search(s, "line_edge_shape", tz, "shapes")
                col.prop(s, "line_edge")
            if p is not None:
                n = len({m.label.split(".")[0] for m in s.marks_in(p.name)})
                col.label(text=f"{n} line{'s' if n != 1 else ''} in this photo (Ctrl+click a line: one more point)")
        elif s.kind == "POINT":
            col.prop(s, "point_on")
            if s.point_on in ("BOX_FACE", "PLANE"):
                col.prop_search(s, "point_on_shape", tz, "shapes")
            if s.point_on == "BOX_FACE":
                col.prop(s, "point_on_face")
            if s.point_on == "AXIS":
                col.prop_search(s, "point_on_point", tz, "shapes")
                col.prop(s, "point_on_direction")
            _prior(col, s, "use_position", "position")
        elif s.kind == "FACE":
            col.label(text="Corners: " + ", ".join(scene_io.face_points(s)))
            col.prop(s, "face_planar")
        elif s.kind == "TRAPEZIUM":
            col.prop(s, "preset")
            _prior(col, s, "use_r", "r")
            _prior(col, s, "use_angle", "angle_deg")
            _prior(col, s, "use_t", "t")
            col.prop(s, "isosceles")
            _prior(col, s, "use_length", "length")
        else:
            col.label(text="Angles between edges (deg)")
            for k in ("ab", "bc", "ca"):
                _prior(col, s, f"use_angle_{k}", f"angle_{k}")
            col.label(text=f"Lengths ({tz.units})")
            for k in "abc":
                _prior(col, s, f"use_length_{k}", f"length_{k}")
            col.label(text="Ratios")
            for k in ("b_a", "c_a", "c_b"):
                _prior(col, s, f"use_ratio_{k}", f"ratio_{k}")


class TRAPEZE_PT_solve(TrapezePanel, Panel):
    bl_label = "Solve"
    bl_idname = "TRAPEZE_PT_solve"

    def draw(self, context):
        layout = self.layout
        tz = context.scene.trapeze
        row = layout.row(align=True)
        row.scale_y = 1.4
        row.operator("trapeze.solve", icon="PLAY")
        row.operator("trapeze.build_scene", icon="SCENE_DATA")
        row = layout.row(align=True)
        row.prop(tz, "live_solve", toggle=True)
        row.prop(tz, "show_overlay", toggle=True)
        row.prop(tz, "show_residuals", toggle=True)
        data = result_io.stored_result(context.scene)
        if data is None:
            layout.label(text="Not solved yet")
            return
        if tz.result_stale:
            layout.label(text="Marks changed since this solve", icon="ERROR")
        layout.label(text=f"RMS {data.rms_px:.3f} px")
        # The dof and the noise behind every ± below; too few dof also add a warning at the end.
        layout.label(text=describe_sigma(data))
        box = layout.box()
        for pid, ph in data.photos.items():
            p = tz.photos.get(pid)
            K = ph.K
            std = ph.std or {}
            col = box.column(align=True)
            col.label(text=f"{pid}: RMS {ph.rms_px:.3f} px", icon="OUTLINER_OB_CAMERA")
            col.label(text=f"  focal {_pm(K[0][0], std.get('fu'))} px")
            if p is not None:
                w = int(p.size[0])
                fstd = std.get("fu")
                col.label(text=f"  = {_pm(focal_mm(K[0][0], w), focal_mm(fstd, w) if fstd else None, '.2f')} mm (36 mm sensor)")
            if abs(K[1][1] - K[0][0]) > 1e-9 * K[0][0]:
                col.label(text=f"  fv {_pm(K[1][1], std.get('fv'))} px")
            col.label(text=f"  principal point {_pm(K[0][2], std.get('u0'))}, {_pm(K[1][2], std.get('v0'))}")
            if ph.distortion is not None:
                col.label(text=f"  lens {distortion_text(ph)}")
        shapes = data.shapes
        if shapes:
            box = layout.box()
            for sid, s in shapes.items():
                col = box.column(align=True)
                col.label(text=sid, icon="MESH_CUBE" if s.kind == "parallelepiped" else "MESH_PLANE")
                sstd = s.std or {}
                for k, v in s.lengths.items():
                    col.label(text=f"  {k} = {_pm(v, (sstd.get('lengths') or {}).get(k), '.4g')} {tz.units}")
                for k, v in s.angles_deg.items():
                    col.label(text=f"  angle {k} = {_pm(v, (sstd.get('angles_deg') or {}).get(k), '.2f')}°")
        if data.lines:
            box = layout.box()
            for sid, lr in data.lines.items():
                col = box.column(align=True)
                col.label(text=lines_heading(sid, lr), icon=SHAPE_ICONS["LINES"])
                col.label(text=f"  {lines_direction(lr)}")
                col.label(text=f"  {lines_counts(lr)}")
        for w in result_io.stored_warnings(context.scene):
            layout.label(text=w, icon="ERROR")


class TRAPEZE_PT_file(TrapezePanel, Panel):
    bl_label = "Project File"
    bl_idname = "TRAPEZE_PT_file"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        col = self.layout.column(align=True)
        col.operator("trapeze.import_project", icon="IMPORT")
        col.operator("trapeze.export_project", icon="EXPORT")
        col.operator("trapeze.load_result", icon="FILE_TICK")


CLASSES = (
    TRAPEZE_UL_photos,
    TRAPEZE_UL_cameras,
    TRAPEZE_UL_shapes,
    TRAPEZE_PT_photos,
    TRAPEZE_PT_cameras,
    TRAPEZE_PT_shapes,
    TRAPEZE_PT_solve,
    TRAPEZE_PT_file,
)

# Each module registers its own classes (in order; unregistered in reverse).
register, unregister = bpy.utils.register_classes_factory(CLASSES)
