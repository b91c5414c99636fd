"""Trapeze's data in the .blend: PropertyGroups on the scene (``scene.trapeze``) and on objects.

Numbers that come from a project file are kept exactly: Blender stores a
``FloatProperty`` in single precision, so every group also keeps the file's
double in a JSON string ``exact`` and :func:`get_exact` returns it while the
property still holds that double's float32 (the user has not edited it);
otherwise it returns the edited value rounded to the 7 significant digits a
float32 holds (so a typed 1480.2 reads back as 1480.2).
"""

from __future__ import annotations

import json

import bpy
import numpy as np
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    IntVectorProperty,
    PointerProperty,
    StringProperty,
)
from bpy.types import PropertyGroup

from ..core.model.project_model import BOX_QUADS, box_face_title
from . import camera_view

# ----------------------------------------------------------------------------- exact numbers


def _f32(x: float) -> float:
    return float(np.float32(x))


def _exact_dict(pg) -> dict:
    try:
        d = json.loads(pg.exact) if pg.exact else {}
    except ValueError:
        d = {}
    return d if isinstance(d, dict) else {}


def set_exact(pg, name: str, value) -> None:
    """Set a float (or float vector) property and remember the exact double(s)."""
    d = _exact_dict(pg)
    setattr(pg, name, value)
    d[name] = list(map(float, value)) if isinstance(value, (list, tuple)) else float(value)
    pg.exact = json.dumps(d)


def _round7(v: float) -> float:
    return float(f"{v:.7g}")


def get_exact(pg, name: str):
    """The property's value as a double: the file's exact value while unedited."""
    v = getattr(pg, name)
    ex = _exact_dict(pg).get(name)
    if isinstance(v, float):
        if isinstance(ex, (int, float)) and _f32(ex) == v:
            return float(ex)
        return _round7(v)
    vals = [float(x) for x in v]
    if isinstance(ex, list) and len(ex) == len(vals) and all(_f32(a) == b for a, b in zip(ex, vals)):
        return [float(a) for a in ex]
    return [_round7(x) for x in vals]


def json_get(pg, name: str, default=None):
    """A JSON-in-a-string property (``extra`` fields of the project file)."""
    text = getattr(pg, name)
    if not text:
        return {} if default is None else default
    try:
        return json.loads(text)
    except ValueError:
        return {} if default is None else default


# ----------------------------------------------------------------------------- groups


def _mark_changed(self, _context):
    """A mark moved or relabelled (the marking tool, or a script)."""
    invalidate(self.id_data.trapeze)


class TRAPEZE_PG_mark(PropertyGroup):
    """One marked point of a shape in one photo, in the photo's pixels (the project file's)."""

    photo: StringProperty(name="Photo", description="Id of the photo this mark is in", update=_mark_changed)
    label: StringProperty(name="Corner", description="X1..X4 (trapezium), 000..111 (box) or i.j (lines set: line i, point j)",
                          update=_mark_changed)
    co: FloatVectorProperty(
        name="Position", size=2, description="Image pixels from the top-left corner (u right, v down)",
        update=_mark_changed,
    )
    exact: StringProperty(options={"HIDDEN"})


SHAPE_KINDS = [
    ("TRAPEZIUM", "Trapezium", "Four corners, two opposite sides parallel (rectangles and their presets too)"),
    ("PARALLELEPIPED", "Box", "A parallelepiped: corners O + i a + j b + k c"),
    ("LINES", "Lines", "Parallel 3D lines: segments (or points along them) marked in photos"),
    ("POINT", "Point", "A point of the scene: marked once in each photo that shows it"),
    ("FACE", "Face", "A polygon through points and box corners, in order (no marks of its own)"),
]

#: What a point is constrained to (the file's `on`: absent / {"shape", "face"} / {"shape"} / {"point", "direction"}).
POINT_ON = [
    ("NONE", "Free", "No constraint: triangulated from two photos or more (or a known position)"),
    ("BOX_FACE", "Face of a box", "On the plane of one face of a box (the plane goes on past the face's edges)"),
    ("PLANE", "Trapezium's plane", "On the plane of a trapezium"),
    ("AXIS", "Along an axis", "On the line through another point along a world axis (a height from one photo)"),
]
#: The six faces of a box as the build names them (core's BOX_QUADS: k0 is the face ab at the origin,
#: the ground of a box standing on it).
BOX_FACE_ITEMS = [
    (name, name, f"Face {box_face_title(name)}, " + ("through the box's origin" if name[1] == "0" else f"opposite {name[0]}0"))
    for name in BOX_QUADS
]
POINT_AXIS_ITEMS = [
    ("x", "x", "Along the world's x axis from the other point"),
    ("y", "y", "Along the world's y axis from the other point"),
    ("z", "z", "Along the world's z axis (up, for a box standing on the ground)"),
]

#: A lines set's direction (the file's "x" / "y" / "z" / {"shape", "edge"} / null).
LINE_DIRECTIONS = [
    ("X", "X", "Parallel to the world's x axis (drawn red, as Blender's)"),
    ("Y", "Y", "Parallel to the world's y axis (drawn green)"),
    ("Z", "Z", "Parallel to the world's z axis (drawn blue)"),
    ("EDGE", "Edge of a shape", "Parallel to an edge of another shape (a box's a, b, c; a trapezium's X1X2, X1X3)"),
    ("FREE", "Free", "A direction of its own, unknown, solved"),
]
#: The edges a lines set may follow (which ones a shape has: core's LINE_EDGES, checked when solving).
LINE_EDGE_ITEMS = [
    ("a", "a", "Edge a of a box (X1X2 of a cohemline)"),
    ("b", "b", "Edge b of a box"),
    ("c", "c", "Edge c of a box"),
    ("X1X2", "X1X2", "A trapezium's parallel sides"),
    ("X1X3", "X1X3", "A trapezium's leg X1X3"),
]

TRAPEZIUM_PRESETS = [
    ("NONE", "Trapezium", "Only the ratio r of the parallel sides is known"),
    ("RECTANGLE", "Rectangle", "r = 1, angle 90"),
    ("PARALLELOGRAM", "Parallelogram", "r = 1"),
    ("RHOMBUS", "Rhombus", "r = 1, t = 1"),
    ("SQUARE", "Square", "r = 1, t = 1, angle 90"),
]

#: What each preset sets: (r, angle or None, t or None).
PRESET_VALUES = {
    "RECTANGLE": (1.0, 90.0, None),
    "PARALLELOGRAM": (1.0, None, None),
    "RHOMBUS": (1.0, None, 1.0),
    "SQUARE": (1.0, 90.0, 1.0),
}


def invalidate(tz) -> None:
    """Marks or priors changed: the stored solve no longer answers the project (it is kept, marked stale)."""
    if tz.result and not tz.result_stale:
        tz.result_stale = True


def _prior_changed(self, _context):
    """Any prior edited (or a photo given another body)."""
    invalidate(self.id_data.trapeze)


def _apply_preset(self, _context):
    vals = PRESET_VALUES.get(self.preset)
    if vals is None:
        return
    r, angle, t = vals
    self.use_r, self.r = True, r
    self.use_angle = angle is not None
    if angle is not None:
        self.angle_deg = angle
    self.use_t = t is not None
    if t is not None:
        self.t = t
    self.isosceles = False


def preset_of(shape) -> str:
    """Which preset the shape's priors amount to ('NONE' when none does)."""
    for key, (r, angle, t) in PRESET_VALUES.items():
        if (
            shape.use_r
            and abs(shape.r - r) < 1e-6
            and shape.use_angle == (angle is not None)
            and (angle is None or abs(shape.angle_deg - angle) < 1e-6)
            and shape.use_t == (t is not None)
            and (t is None or abs(shape.t - t) < 1e-6)
            and not shape.isosceles
        ):
            return key
    return "NONE"


class TRAPEZE_PG_shape(PropertyGroup):
    """A marked shape: ``name`` is its id; priors; marks per photo; exact numbers and unknown fields."""

    kind: EnumProperty(name="Kind", items=SHAPE_KINDS, default="TRAPEZIUM", update=_prior_changed)
    preset: EnumProperty(
        name="Preset", items=TRAPEZIUM_PRESETS, default="NONE", update=_apply_preset,
        description="Set the trapezium's priors for a common shape",
    )
    # trapezium priors (X1X2 parallel to X3X4)
    use_r: BoolProperty(name="Ratio r known", default=True, update=_prior_changed)
    r: FloatProperty(name="r", description="|X3X4| / |X1X2| (1 for a parallelogram)", default=1.0, min=1e-6, update=_prior_changed)
    use_angle: BoolProperty(name="Angle known", default=False, update=_prior_changed)
    angle_deg: FloatProperty(name="Angle", description="Angle between X1->X3 and X1->X2, degrees", default=90.0, min=0.001, max=179.999, update=_prior_changed)
    use_t: BoolProperty(name="t known", default=False, update=_prior_changed)
    t: FloatProperty(name="t", description="|X1X3| / |X1X2|", default=1.0, min=1e-6, update=_prior_changed)
    isosceles: BoolProperty(name="Isosceles", description="|X1X3| = |X2X4|", default=False, update=_prior_changed)
    use_length: BoolProperty(name="Length known", default=False, update=_prior_changed)
    length: FloatProperty(name="Length X1X2", description="|X1X2| in the project's units (fixes the scale)", default=1.0, min=1e-9, update=_prior_changed)
    # box priors
    use_angle_ab: BoolProperty(name="ab known", default=False, update=_prior_changed)
    angle_ab: FloatProperty(name="Angle ab", default=90.0, min=0.001, max=179.999, update=_prior_changed)
    use_angle_bc: BoolProperty(name="bc known", default=False, update=_prior_changed)
    angle_bc: FloatProperty(name="Angle bc", default=90.0, min=0.001, max=179.999, update=_prior_changed)
    use_angle_ca: BoolProperty(name="ca known", default=False, update=_prior_changed)
    angle_ca: FloatProperty(name="Angle ca", default=90.0, min=0.001, max=179.999, update=_prior_changed)
    use_length_a: BoolProperty(name="a known", default=False, update=_prior_changed)
    length_a: FloatProperty(name="Length a", default=1.0, min=1e-9, update=_prior_changed)
    use_length_b: BoolProperty(name="b known", default=False, update=_prior_changed)
    length_b: FloatProperty(name="Length b", default=1.0, min=1e-9, update=_prior_changed)
    use_length_c: BoolProperty(name="c known", default=False, update=_prior_changed)
    length_c: FloatProperty(name="Length c", default=1.0, min=1e-9, update=_prior_changed)
    use_ratio_b_a: BoolProperty(name="b/a known", default=False, update=_prior_changed)
    ratio_b_a: FloatProperty(name="b/a", default=1.0, min=1e-9, update=_prior_changed)
    use_ratio_c_a: BoolProperty(name="c/a known", default=False, update=_prior_changed)
    ratio_c_a: FloatProperty(name="c/a", default=1.0, min=1e-9, update=_prior_changed)
    use_ratio_c_b: BoolProperty(name="c/b known", default=False, update=_prior_changed)
    ratio_c_b: FloatProperty(name="c/b", default=1.0, min=1e-9, update=_prior_changed)

    # lines set: its direction (marks labelled "i.j", line i, point j)
    line_direction: EnumProperty(name="Direction", items=LINE_DIRECTIONS, default="X", update=_prior_changed)
    line_edge_shape: StringProperty(name="Shape", description="The shape whose edge the lines follow", update=_prior_changed)
    line_edge: EnumProperty(name="Edge", items=LINE_EDGE_ITEMS, default="a", update=_prior_changed)
    # who placed the set's lines: the file's `source` ("" while the file has none: by hand, as before the field)
    line_source: StringProperty(
        name="Source", options={"HIDDEN"}, update=_prior_changed,
        description="Who placed the lines: 'detected' (Detect Lines), 'hand', or '' (by hand, no field in the file)",
    )

    # point (one mark labelled "P" per photo): its constraint and its known position (a control point)
    point_on: EnumProperty(name="On", items=POINT_ON, default="NONE", update=_prior_changed)
    point_on_shape: StringProperty(name="Shape", description="The box or trapezium the point lies on", update=_prior_changed)
    point_on_face: EnumProperty(name="Face", items=BOX_FACE_ITEMS, default="k0", update=_prior_changed)
    point_on_point: StringProperty(name="From point", description="The point the axis goes through", update=_prior_changed)
    point_on_direction: EnumProperty(name="Axis", items=POINT_AXIS_ITEMS, default="z", update=_prior_changed)
    use_position: BoolProperty(name="Position known", default=False, update=_prior_changed)
    position: FloatVectorProperty(name="Position", size=3, description="World position (the project's units)",
                                  update=_prior_changed)

    # face: its corners in order, point ids or "box:ijk" (a JSON list, since an id may hold any character)
    face_points: StringProperty(name="Points", description="The face's points and box corners in order (JSON list)",
                                update=_prior_changed)
    face_planar: BoolProperty(name="Planar", description="Constrain the face's points to one plane in the solve",
                              default=False, update=_prior_changed)

    marks: CollectionProperty(type=TRAPEZE_PG_mark)
    exact: StringProperty(options={"HIDDEN"})
    extra: StringProperty(options={"HIDDEN"}, description="Unknown fields of the shape (JSON), written back")
    known_extra: StringProperty(options={"HIDDEN"}, description="Unknown fields of 'known' (JSON), written back")

    def marks_in(self, photo_id: str):
        return [m for m in self.marks if m.photo == photo_id]

    def photos_marked(self) -> list:
        seen = []
        for m in self.marks:
            if m.photo not in seen:
                seen.append(m.photo)
        return seen


#: Box prior property names: (file key, name) -> (use flag, value property).
BOX_PRIORS = {
    ("angles_deg", "ab"): ("use_angle_ab", "angle_ab"),
    ("angles_deg", "bc"): ("use_angle_bc", "angle_bc"),
    ("angles_deg", "ca"): ("use_angle_ca", "angle_ca"),
    ("lengths", "a"): ("use_length_a", "length_a"),
    ("lengths", "b"): ("use_length_b", "length_b"),
    ("lengths", "c"): ("use_length_c", "length_c"),
    ("ratios", "b/a"): ("use_ratio_b_a", "ratio_b_a"),
    ("ratios", "c/a"): ("use_ratio_c_a", "ratio_c_a"),
    ("ratios", "c/b"): ("use_ratio_c_b", "ratio_c_b"),
}

PRINCIPAL_POINT_MODES = [
    ("CENTER", "Centre", "The principal point is the image centre"),
    ("KNOWN", "Known", "The principal point is known (pixels)"),
    ("FREE", "Free", "The principal point is unknown, to be solved"),
]


class TRAPEZE_PG_camera(PropertyGroup):
    """A camera body (intrinsics shared by the photos naming it); ``name`` is its id."""

    skew_known: BoolProperty(name="Skew known", default=True, update=_prior_changed)
    skew: FloatProperty(name="Skew", description="K[0][1] in pixels (almost always 0)", default=0.0, update=_prior_changed)
    aspect_known: BoolProperty(name="Aspect known", default=True, update=_prior_changed)
    aspect: FloatProperty(name="Aspect fv/fu", description="Pixel aspect fv / fu (1: square pixels)", default=1.0, min=1e-6, update=_prior_changed)
    principal_point: EnumProperty(name="Principal point", items=PRINCIPAL_POINT_MODES, default="CENTER", update=_prior_changed)
    principal_point_px: FloatVectorProperty(name="Principal point", size=2, description="u0, v0 in pixels", update=_prior_changed)
    focal_known: BoolProperty(name="Focal known", default=False, update=_prior_changed)
    focal_px: FloatProperty(name="Focal (px)", description="fu in pixels", default=1000.0, min=1e-6, update=_prior_changed)
    implicit: BoolProperty(
        name="Photo's own camera", default=False,
        description="Made for a photo that names no camera body (not written to the file while at defaults)",
    )
    exact: StringProperty(options={"HIDDEN"})
    extra: StringProperty(options={"HIDDEN"})


def _active_photo_changed(self, context):
    camera_view.activate_photo(context.scene if context else self.id_data, self.active_photo)


class TRAPEZE_PG_photo(PropertyGroup):
    """A photo: ``name`` is its id; ``object`` is the camera object that shows it."""

    object: PointerProperty(name="Camera object", type=bpy.types.Object)
    image: StringProperty(name="Image", description="Path as written in the project file (relative to it)")
    filepath: StringProperty(name="Image file", subtype="FILE_PATH", description="The image file, resolved")
    size: IntVectorProperty(name="Size", size=2, min=1, default=(1, 1), description="Width, height in pixels",
                            update=_prior_changed)
    camera: StringProperty(
        name="Camera body", description="Id of the camera body (intrinsics) of this photo", update=_prior_changed
    )
    pixel_aspect: FloatVectorProperty(
        name="Pixel aspect", size=2, default=(1.0, 1.0), min=1.0,
        description="Render pixel aspect x, y this photo's camera needs (set by a solve)",
    )
    solved: BoolProperty(name="Solved", default=False)
    extra: StringProperty(options={"HIDDEN"})
    frame: StringProperty(
        options={"HIDDEN"}, update=_prior_changed,
        description="The photo's frame (a lines-only group's origin and scale) in its file form (JSON), written back",
    )


class TRAPEZE_PG_scene(PropertyGroup):
    """Everything Trapeze keeps on a scene: ``scene.trapeze``."""

    photos: CollectionProperty(type=TRAPEZE_PG_photo)
    active_photo: IntProperty(
        name="Active photo", default=-1, update=_active_photo_changed,
        description="The photo being worked on: its camera becomes the scene camera",
    )
    cameras: CollectionProperty(type=TRAPEZE_PG_camera)
    active_camera: IntProperty(name="Active camera body", default=-1)
    shapes: CollectionProperty(type=TRAPEZE_PG_shape)
    active_shape: IntProperty(name="Active shape", default=-1)
    units: StringProperty(name="Units", default="m", description="The project's length unit (a label; scene units are untouched)")
    project_dir: StringProperty(name="Project folder", subtype="DIR_PATH", description="Image paths are relative to this")
    extra: StringProperty(options={"HIDDEN"})
    result: StringProperty(options={"HIDDEN"}, description="The last solve (a trapeze.result document, JSON)")
    result_stale: BoolProperty(name="Result out of date", default=False)
    result_project: StringProperty(
        options={"HIDDEN"}, description="Fingerprint of the project the stored result answers (scene_io.fingerprint)")
    live_solve: BoolProperty(name="Live solve", default=False, description="Solve again while a mark is dragged")
    snap_marks: BoolProperty(
        name="Snap to corners", default=True,
        description="The marking tool moves a click or a dropped mark onto the photo's corner near it "
                    "(at most 3 px; hold Alt to place a mark without snapping; Ctrl+Z puts back the click)",
    )
    show_overlay: BoolProperty(name="Show marks", default=True)
    show_residuals: BoolProperty(name="Show residuals", default=True)

    def photo(self, photo_id: str):
        return self.photos.get(photo_id)

    def active(self):
        i = self.active_photo
        return self.photos[i] if 0 <= i < len(self.photos) else None


class TRAPEZE_PG_object(PropertyGroup):
    """On each photo's camera object: ``object.trapeze``."""

    photo_id: StringProperty(name="Photo id", description="The Trapeze photo this camera shows ('' for none)")


CLASSES = (
    TRAPEZE_PG_mark,
    TRAPEZE_PG_shape,
    TRAPEZE_PG_camera,
    TRAPEZE_PG_photo,
    TRAPEZE_PG_scene,
    TRAPEZE_PG_object,
)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.trapeze = PointerProperty(type=TRAPEZE_PG_scene)
    bpy.types.Object.trapeze = PointerProperty(type=TRAPEZE_PG_object)


def unregister():
    del bpy.types.Object.trapeze
    del bpy.types.Scene.trapeze
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
