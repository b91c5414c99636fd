"""The scene's Trapeze data <-> a core.Project, and the one way operators change that data.

No geometry here: the camera maths is ``core.camera.camera_conversion``, the camera
view maths ``core.tool.marking``. :func:`project_from_scene` builds a
:class:`core.Project` from ``scene.trapeze`` (written by the core's one
writer, ``core.project_to_dict``, and read back by its reader, so the scene is
validated as a file is); :func:`load_project_into_scene` puts a Project into
the scene. The scene-change API (:func:`add_shape`, :func:`remove_photo`,
:func:`set_marks`, :func:`invalidate`, :func:`unique_id`) is what every
operator uses to change photos, shapes and marks.
"""

from __future__ import annotations

import hashlib
import json
import os
import re

import bpy
import numpy as np
from mathutils import Matrix

from .. import core
from ..core.camera import camera_conversion as cc
from ..core.base import conventions
from ..core.tool import marking
from ..core.model.project_model import NO_DISTORTION, POINT_LABEL, Face, Frame, FrameReference, Lines, Point, corner_reference
from ..core.io.project_writer import distortion_to_file
from .properties import (
    BOX_PRIORS,
    PRESET_VALUES,
    TRAPEZE_PG_camera,
    TRAPEZE_PG_shape,
    TRAPEZIUM_PRESETS,
    get_exact,
    invalidate,
    json_get,
    preset_of,
    set_exact,
)

#: A photo's own camera body (one the file does not name) is "@photo:<photo id>".
IMPLICIT_PREFIX = conventions.IMPLICIT_BODY_PREFIX
TRAPEZIUM_LABELS = conventions.TRAPEZIUM_LABELS

# invalidate (imported above) belongs to the scene-change API too: it lives in properties because the
# priors' update callbacks there call it, and operators reach it as scene_io.invalidate.


# ----------------------------------------------------------------------------- scene -> project


def stored_json(pg, name: str, where: str, kind: type = dict, fix: str = ""):
    """A JSON-in-a-string property (unknown fields, a frame, a face's corners) as the ``kind`` it must hold
    (``''`` is the empty one). Anything else (not JSON, or JSON of another type: set from Python) is refused
    with one line naming it, rather than dropped or left to fail further on."""
    text = getattr(pg, name)
    if not text:
        return kind()
    try:
        value = json.loads(text)
    except (ValueError, RecursionError):
        value = _NOT_JSON
    if not isinstance(value, kind):
        shown = text if len(text) <= 40 else text[:37] + "..."
        what = "JSON" if value is _NOT_JSON else ("a JSON object" if kind is dict else "a JSON list")
        raise core.ProjectFormatError(
            f"scene: {where}: {shown!r} is not {what}: "
            + (fix or "set it to a JSON object of the fields (or '' for none)"), field=where)
    return value


_NOT_JSON = object()


def _extra(pg, where: str, name: str = "extra") -> dict:
    return stored_json(pg, name, f"{where}.{name}")


def _opt(pg, flag: str, name: str):
    return get_exact(pg, name) if getattr(pg, flag) else None


def _put_opt(pg, flag: str, name: str, value) -> None:
    """The inverse of `_opt`: a known value sets its flag and the exact value; None clears the flag."""
    setattr(pg, flag, value is not None)
    if value is not None:
        set_exact(pg, name, value)


def _body_from_scene(c) -> core.CameraBody:
    where = f"cameras[{c.name!r}]"
    pp = {
        "CENTER": "center",
        "FREE": None,
        "KNOWN": tuple(get_exact(c, "principal_point_px")) if c.principal_point == "KNOWN" else None,
    }[c.principal_point]
    return core.CameraBody(
        id=c.name, skew=_opt(c, "skew_known", "skew"), aspect=_opt(c, "aspect_known", "aspect"),
        principal_point=pp, focal_px=_opt(c, "focal_known", "focal_px"), implicit=bool(c.implicit),
        extra=_extra(c, where),
    )


def _is_default_body(b: core.CameraBody) -> bool:
    return b.skew == 0 and b.aspect == 1 and b.principal_point is None and b.focal_px is None and not b.extra


def project_model_from_scene(scene, export_dir: str | None = None) -> core.Project:
    """The scene's Trapeze data as a :class:`core.Project`, not yet validated (see :func:`project_from_scene`).

    ``export_dir``: the folder the project will be written to; image paths are
    made relative to it (they stay as imported when it is the project's folder).
    A photo's own camera ("@photo:<id>") at defaults stays implicit (the file
    names no camera for the photo); given priors, it becomes a body of its own.
    """
    tz = scene.trapeze
    body_ids = {c.name for c in tz.cameras}
    cameras = []
    renamed = {}
    for c in tz.cameras:
        body = _body_from_scene(c)
        if body.implicit:
            if not _is_default_body(body):
                # A photo's own camera that the user gave priors: written as a body of its own.
                new_id = c.name[len(IMPLICIT_PREFIX):] + "-camera"
                while new_id in body_ids:
                    new_id += "_"
                body_ids.add(new_id)
                renamed[c.name] = new_id
                body.id, body.implicit = new_id, False
        cameras.append(body)
    implicit = {b.id for b in cameras if b.implicit}
    photos = []
    for p in tz.photos:
        where = f"photos[{p.name!r}]"
        cam = renamed.get(p.camera, p.camera)
        if not cam or (cam.startswith(IMPLICIT_PREFIX) and cam not in implicit):
            # no body (or a lost implicit one): the photo's own camera at defaults, as the reader makes it
            cam = cam or IMPLICIT_PREFIX + p.name
            cameras.append(core.CameraBody(id=cam, implicit=True))
            implicit.add(cam)
        photos.append(core.Photo(
            id=p.name, size=(int(p.size[0]), int(p.size[1])), camera=cam,
            image=_image_for_export(p, tz.project_dir, export_dir), extra=_extra(p, where),
            frame=_frame_from_file(p, where),
        ))
    # a face not yet given its corners is an unmarked shape: it does not change the result, nor is it written
    shapes = [_shape_from_scene(s) for s in tz.shapes if not is_unmarked_face(s)]
    # marking_sigma_px rides in the project's extra fields (see _prepare), in the place it always had
    return core.Project(photos=photos, cameras=cameras, shapes=shapes, units=tz.units or "m",
                        extra=stored_json(tz, "extra", "scene.trapeze.extra"), base_dir=tz.project_dir or None)


def project_dict_from_scene(scene, export_dir: str | None = None) -> dict:
    """The scene's Trapeze data as a project-file document, written by the core's one writer."""
    return core.project_to_dict(project_model_from_scene(scene, export_dir))


def fingerprint(doc: dict) -> str:
    """What a result answers, in a few bytes: a hash of the project document but for where the photos' images
    are (a moved image changes no camera). Kept with the stored result (``result_project``) and compared
    with the scene's at Build (``result_io.result_is_current``)."""
    photos = [{k: v for k, v in p.items() if k != "image"} for p in doc.get("photos", ())]
    text = json.dumps(dict(doc, photos=photos), sort_keys=True)
    return hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()


def _image_for_export(p, project_dir: str, export_dir: str | None):
    if not p.image and not p.filepath:
        return None
    if export_dir is None or (project_dir and os.path.normpath(project_dir) == os.path.normpath(export_dir)):
        return p.image or bpy.path.abspath(p.filepath)
    path = bpy.path.abspath(p.filepath) if p.filepath else p.image
    if not os.path.isabs(path):
        return path
    try:
        return os.path.relpath(path, export_dir).replace(os.sep, "/")
    except ValueError:  # another drive on Windows
        return path


_FRAME_FIX = ("set it to '' (no frame) or to the file's form, {\"origin\": [u, v], \"reference\": ...}, or import "
              "the project again")


def _frame_from_file(p, where: str):
    """A photo's frame from its file form as the scene keeps it (import writes it with core's writer; a script
    may have set anything). Only its shape is checked here: core's reader checks the values when the project
    is read back."""
    d = stored_json(p, "frame", f"{where}.frame", fix=_FRAME_FIX)
    if not d:
        return None

    def points(value, shape):
        a = np.array(value, float)
        if a.shape != shape:
            raise ValueError(value)
        return a

    try:
        ref = d.get("reference")
        return Frame(
            origin=points(d["origin"], (2,)),
            reference=None if ref is None else FrameReference(
                axis=str(ref["axis"]), anchor=points(ref["anchor"], (2,)), handles=points(ref["handles"], (2, 2)),
                distance=float(ref["distance"])),
            extra={k: v for k, v in d.items() if k not in ("origin", "reference")},
        )
    except (KeyError, TypeError, ValueError, AttributeError):
        raise core.ProjectFormatError(
            f"scene: {where}.frame: {p.frame[:40]!r} is not a frame: {_FRAME_FIX}", field=f"{where}.frame") from None


#: A lines set's direction in the scene <-> in the file (an edge: {"shape", "edge"}; free: null).
_AXIS_OF_DIRECTION = {"X": "x", "Y": "y", "Z": "z"}


def _line_direction(s):
    if s.line_direction == "EDGE":
        return {"shape": s.line_edge_shape, "edge": s.line_edge}
    return _AXIS_OF_DIRECTION.get(s.line_direction)  # FREE: None


def line_label(line: int, point: int) -> str:
    """The label of point ``point`` of line ``line`` (both from 1), as core's ``Lines.marked_points`` names them."""
    return f"{line}.{point}"


_LINE_LABEL = re.compile(r"([1-9][0-9]*)\.([1-9][0-9]*)")


def parse_line_label(label: str) -> tuple[int, int] | None:
    """(line, point) of an "i.j" label (both from 1), or None for any other label (a corner's, say, of a box whose
    kind a script switched to Lines: :func:`check_mark_labels` refuses it in a solve; drawing and the marking
    tool pass it by)."""
    m = _LINE_LABEL.fullmatch(label)
    return (int(m.group(1)), int(m.group(2))) if m else None


def lines_of_labels(labels) -> dict:
    """{line number: [label, ...] in point order}, lines in order, of a lines set's "i.j" labels in one photo
    (labels that are not "i.j" left out)."""
    out: dict = {}
    for lab in sorted((lab for lab in labels if parse_line_label(lab)), key=parse_line_label):
        out.setdefault(parse_line_label(lab)[0], []).append(lab)
    return out


def lines_from_marks(marks: dict) -> list:
    """{"i.j": uv} of one photo -> the lines in order, each an (n, 2) array of its points in order.

    The labels' numbers order lines and points; gaps (a line whose points were
    all removed) close up, so the file's lists are always dense.
    """
    return [np.array([marks[lab] for lab in labels], float).reshape(-1, 2) for labels in lines_of_labels(marks).values()]


_FACE_FIX = 'set it to a JSON list of point ids and box corners in order round the face, as \'["p1", "house:011", "p2"]\''


def face_points(s) -> list:
    """A face's point ids and "box:ijk" corners, in order, as the sidebar shows them (never raises: a malformed
    list, set from a script, shows as none; :func:`checked_face_points` refuses it in a solve)."""
    refs = json_get(s, "face_points", [])
    return [r for r in refs if isinstance(r, str)] if isinstance(refs, list) else []


def checked_face_points(s) -> list:
    """A face's corners for the project: a JSON list of strings, or a one-line refusal naming the face."""
    where = f"shapes[{s.name!r}].face_points"
    refs = stored_json(s, "face_points", where, list, _FACE_FIX)
    if not all(isinstance(r, str) for r in refs):
        raise core.ProjectFormatError(f"scene: {where}: {s.face_points[:40]!r} holds a corner that is not a string: "
                                      + _FACE_FIX, field=where)
    return refs


def is_unmarked_face(s) -> bool:
    """A face given no corners yet (Add Shape makes one): left out of the solve and the file, as an unmarked
    shape does not change the result."""
    return s.kind == "FACE" and s.face_points in ("", "[]") and not len(s.marks)  # marks: a kind a script switched


def set_face_points(s, refs) -> None:
    s.face_points = json.dumps([str(r) for r in refs])


def face_ref_mark(tz, ref: str, photo_id: str):
    """Where a face's corner ``ref`` (a point id or "box:ijk") is marked in a photo, (u, v), or None."""
    corner = corner_reference(ref)
    sid, label = corner if corner else (ref, POINT_LABEL)
    s = tz.shapes.get(sid)
    mk = next((m for m in s.marks if m.photo == photo_id and m.label == label), None) if s is not None else None
    return None if mk is None else (mk.co[0], mk.co[1])


def _point_on(s):
    """A point's `on` in its file form (None: free)."""
    if s.point_on == "BOX_FACE":
        return {"shape": s.point_on_shape, "face": s.point_on_face}
    if s.point_on == "PLANE":
        return {"shape": s.point_on_shape}
    if s.point_on == "AXIS":
        return {"point": s.point_on_point, "direction": s.point_on_direction}
    return None


def _set_point_on(s, on) -> None:
    if on is None:
        s.point_on = "NONE"
    elif "point" in on:
        s.point_on, s.point_on_point, s.point_on_direction = "AXIS", on["point"], on["direction"]
    elif "face" in on:
        s.point_on, s.point_on_shape, s.point_on_face = "BOX_FACE", on["shape"], on["face"]
    else:
        s.point_on, s.point_on_shape = "PLANE", on["shape"]


#: The labels a mark of each kind may have (a lines set's: "i.j", checked by parse_line_label), and how to say so.
_KIND_LABELS = {
    "TRAPEZIUM": (set(TRAPEZIUM_LABELS), "a trapezium's corners are X1 to X4"),
    "PARALLELEPIPED": (set(core.BOX_LABELS), "a box's corners are 000 to 111"),
    "POINT": ({POINT_LABEL}, f"a point's one mark is {POINT_LABEL}"),
    "LINES": (None, "a lines set's points are 'line.point', as 1.2"),
}


def check_mark_labels(s) -> None:
    """Refuse a mark the shape's kind cannot use (a label '' or 'zzz', a box whose kind was switched to Lines,
    two marks of one corner in a photo, a face with marks), which the project would otherwise drop in silence."""
    where = f"shapes[{s.name!r}]"
    if s.kind == "FACE":
        if len(s.marks):
            raise core.ProjectFormatError(
                f"scene: {where}: a face has no marks of its own (its corners are points' and boxes'), but it has "
                f"{len(s.marks)} (was its kind changed?): set its kind back, or remove the shape and make the face "
                "again", field=f"{where}.marks")
        return
    labels, rule = _KIND_LABELS[s.kind]
    seen = set()
    for m in s.marks:
        ok = parse_line_label(m.label) is not None if labels is None else m.label in labels
        if not ok:
            raise core.ProjectFormatError(
                f"scene: {where}.marks[{m.photo!r}]: a mark is labelled {m.label!r}, but {rule} (was the shape's kind "
                "changed, or the label set from a script?): give the mark a valid label, set the kind back, or clear "
                "the shape's marks in that photo", field=f"{where}.marks")
        if (m.photo, m.label) in seen:
            raise core.ProjectFormatError(
                f"scene: {where}.marks[{m.photo!r}]: {m.label} is marked twice: remove one of the two marks",
                field=f"{where}.marks")
        seen.add((m.photo, m.label))


def _shape_from_scene(s):
    check_mark_labels(s)
    where = f"shapes[{s.name!r}]"
    extra = _extra(s, where)
    known_extra = _extra(s, where, "known_extra") if s.kind != "FACE" else {}
    marks: dict = {}
    for m in s.marks:
        marks.setdefault(m.photo, {})[m.label] = get_exact(m, "co")
    if s.kind == "FACE":
        return Face(id=s.name, points=checked_face_points(s), planar=bool(s.face_planar), extra=extra)
    if s.kind == "POINT":
        return Point(id=s.name, position=np.array(get_exact(s, "position"), float) if s.use_position else None,
                     on=_point_on(s),
                     marks={pid: {POINT_LABEL: np.array(pts[POINT_LABEL], float)}
                            for pid, pts in marks.items() if POINT_LABEL in pts},
                     extra=extra, known_extra=known_extra)
    if s.kind == "LINES":
        ls = Lines(id=s.name, direction=_line_direction(s), marks={pid: lines_from_marks(pts) for pid, pts in marks.items()},
                   extra=extra, known_extra=known_extra)
        ls.source = s.line_source or None  # the file's `source` (core's Lines.source, issue 24)
        return ls
    if s.kind == "TRAPEZIUM":
        return core.Trapezium(
            id=s.name, r=_opt(s, "use_r", "r"), angle_deg=_opt(s, "use_angle", "angle_deg"), t=_opt(s, "use_t", "t"),
            isosceles=bool(s.isosceles), length=_opt(s, "use_length", "length"),
            # a photo with fewer than four corners is not yet marked there
            marks={pid: {k: np.array(pts[k], float) for k in TRAPEZIUM_LABELS}
                   for pid, pts in marks.items() if all(k in pts for k in TRAPEZIUM_LABELS)},
            extra=extra, known_extra=known_extra,
        )
    box = core.Parallelepiped(id=s.name, extra=extra, known_extra=known_extra)
    for (group, key), (flag, prop) in BOX_PRIORS.items():
        if getattr(s, flag):
            getattr(box, group)[key] = get_exact(s, prop)
    box.marks = {pid: {lab: np.array(c[lab], float) for lab in core.BOX_LABELS if lab in c} for pid, c in marks.items()}
    return box


def project_from_scene(scene) -> core.Project:
    """A validated Project from the scene (raises core.TrapezeError with the field named)."""
    return project_and_document(scene)[0]


def project_and_document(scene, export_dir: str | None = None):
    """(validated Project, its project-file document) of the scene: what a solve takes and an export writes.

    Validated by core's reader as a file is, and by the add-on's own import
    checks (what Blender can hold), so whatever the add-on solves or exports
    it can import again. Raises core.TrapezeError naming the field.
    """
    tz = scene.trapeze
    if not len(tz.photos):
        raise core.ProjectFormatError("the scene has no Trapeze photos: add a photo or import a project first")
    doc = project_dict_from_scene(scene, export_dir)
    base = (tz.project_dir or None) if export_dir is None else export_dir
    # a JSON round trip: the document as a file holds it (tuples as lists), so the reader sees what it will read
    project = core.parse_project(json.loads(json.dumps(doc)), source="scene", base_dir=base)
    prepare_project_for_scene(project, source="scene")
    return project, doc


# ----------------------------------------------------------------------------- project -> scene


def clear_scene_data(scene) -> None:
    """Remove the scene's Trapeze data and the camera objects that showed its photos."""
    tz = scene.trapeze
    for p in tz.photos:
        _remove_photo_object(p)
    tz.photos.clear()
    tz.cameras.clear()
    tz.shapes.clear()
    tz.active_camera = -1
    tz.active_shape = -1
    tz["active_photo"] = -1  # no update callback: nothing to activate
    tz.result = ""
    tz.result_project = ""
    tz.result_stale = False
    tz.extra = ""


def _set_body(c, body: core.CameraBody, extra: str | None = None) -> None:
    _put_opt(c, "skew_known", "skew", body.skew)
    _put_opt(c, "aspect_known", "aspect", body.aspect)
    pp = body.principal_point
    if pp is None:
        c.principal_point = "FREE"
    elif pp == "center":
        c.principal_point = "CENTER"
    else:
        c.principal_point = "KNOWN"
        set_exact(c, "principal_point_px", (float(pp[0]), float(pp[1])))
    _put_opt(c, "focal_known", "focal_px", body.focal_px)
    c.implicit = bool(body.implicit)
    c.extra = _dumps_extra(_body_extra(body)) if extra is None else extra


def _body_extra(body: core.CameraBody) -> dict:
    """The body's fields the sidebar does not edit. The scene has no distortion prior of its own yet
    (issue 13): it rides with the unknown fields, which the writer puts back in the file as they came,
    where the reader finds it again."""
    if body.distortion == NO_DISTORTION:
        return body.extra
    return dict(body.extra, distortion=distortion_to_file(body.distortion))


def set_shape_priors(s, shape) -> None:
    if shape.kind == "point":
        s.kind = "POINT"
        _set_point_on(s, shape.on)
        _put_opt(s, "use_position", "position", None if shape.position is None else [float(v) for v in shape.position])
    elif shape.kind == "face":
        s.kind = "FACE"
        set_face_points(s, shape.points)
        s.face_planar = bool(shape.planar)
    elif shape.kind == "lines":
        s.kind = "LINES"
        d = shape.direction
        if isinstance(d, dict):
            s.line_direction, s.line_edge_shape, s.line_edge = "EDGE", d["shape"], d["edge"]
        else:
            s.line_direction = {v: k for k, v in _AXIS_OF_DIRECTION.items()}.get(d, "FREE")
        s.line_source = shape.source or ""  # no source in the file: a hand set
    elif shape.kind == "trapezium":
        s.kind = "TRAPEZIUM"
        _put_opt(s, "use_r", "r", shape.r)
        _put_opt(s, "use_angle", "angle_deg", shape.angle_deg)
        _put_opt(s, "use_t", "t", shape.t)
        s.isosceles = bool(shape.isosceles)
        _put_opt(s, "use_length", "length", shape.length)
        s["preset"] = [k for k, *_ in TRAPEZIUM_PRESETS].index(preset_of(s))
    else:
        s.kind = "PARALLELEPIPED"
        for (group, key), (flag, prop) in BOX_PRIORS.items():
            _put_opt(s, flag, prop, getattr(shape, group).get(key))


def set_marks(s, photo_id: str, marks) -> None:
    """Replace the shape's marks in one photo ({label: uv}, as ``core`` shapes hold them)."""
    for i in reversed(range(len(s.marks))):
        if s.marks[i].photo == photo_id:
            s.marks.remove(i)
    for lab, uv in marks.items():
        m = s.marks.add()
        m.photo, m.label = photo_id, lab
        set_exact(m, "co", (float(uv[0]), float(uv[1])))


def line_of(mark) -> int | None:
    """The number of the line a lines set's mark is a point of (None: its label is not "i.j")."""
    n = parse_line_label(mark.label)
    return None if n is None else n[0]


def lines_in_photo(s, photo_id: str) -> dict:
    """{line number: [(u, v), ...] in point order} of a lines set's marks in one photo (the stored floats)."""
    marks = {m.label: (m.co[0], m.co[1]) for m in s.marks if m.photo == photo_id}
    return {line: [marks[lab] for lab in labels] for line, labels in lines_of_labels(marks).items()}


def _add_mark(s, photo_id: str, label: str, uv) -> None:
    m = s.marks.add()
    m.photo, m.label = photo_id, label
    set_exact(m, "co", (float(uv[0]), float(uv[1])))


def add_line(s, photo_id: str, points) -> int:
    """A new line of lines set ``s`` in one photo, through ``points`` in order; returns its number (from 1)."""
    numbers = (parse_line_label(m.label) for m in s.marks if m.photo == photo_id)
    line = 1 + max((n[0] for n in numbers if n), default=0)
    for j, uv in enumerate(points):
        _add_mark(s, photo_id, line_label(line, j + 1), uv)
    invalidate(s.id_data.trapeze)
    return line


def add_line_point(s, photo_id: str, line: int, uv) -> str:
    """One more point on line ``line`` of ``s`` in a photo, put in order along the line (so its first and last
    points, which give the set's sign, keep their order); the points after it are renumbered. Returns its label."""
    marks = sorted((m for m in s.marks if m.photo == photo_id and line_of(m) == line),
                   key=lambda m: parse_line_label(m.label)[1])
    at = marking.insert_along([get_exact(m, "co") for m in marks], uv)
    for j, m in enumerate(marks[at:], start=at + 2):  # relabelled in place: their exact doubles stay
        m.label = line_label(line, j)
    label = line_label(line, at + 1)
    _add_mark(s, photo_id, label, uv)
    invalidate(s.id_data.trapeze)
    return label


def new_photo_object(scene, photo_id: str, size, image_path: str | None):
    """A camera object named after the photo, its image as a STRETCH background. Returns (object, warning)."""
    cam = bpy.data.cameras.new(photo_id)
    cam.sensor_fit = "HORIZONTAL"
    cam.sensor_width = cc.DEFAULT_SENSOR_WIDTH
    ob = bpy.data.objects.new(photo_id, cam)
    scene.collection.objects.link(ob)
    ob.trapeze.photo_id = photo_id
    warning = None
    if ob.name != photo_id:
        if bpy.data.objects.get(photo_id) is None:  # Blender cut the name (63 bytes before 5.0, 255 since)
            warning = f"photo {photo_id!r}: the id is longer than a Blender name, its camera is called {ob.name!r}"
        else:
            warning = f"photo {photo_id!r}: an object of that name exists, its camera is called {ob.name!r}"
    # A first guess until a solve: centre principal point, 50 mm-ish focal, at the origin looking along +Y.
    ob.matrix_world = Matrix(cc.matrix_world_from_pose(
        [[1, 0, 0], [0, 0, -1], [0, 1, 0]], [0, 0, 0]).tolist())
    cam.show_background_images = True
    bg = cam.background_images.new()
    bg.frame_method = "STRETCH"
    bg.alpha = 1.0
    bg.display_depth = "BACK"
    if image_path:
        try:
            bg.image = bpy.data.images.load(image_path, check_existing=True)
        except RuntimeError:
            warning = (
                f"photo {photo_id!r}: image {image_path} not found or unreadable: the photo is kept without its "
                "picture; fix the path and import again"
            )
    return ob, warning


# ----------------------------------------------------------------------------- what Blender can hold

#: Render resolution Blender accepts per side (``RenderSettings.resolution_x``'s hard range).
MIN_RESOLUTION, MAX_RESOLUTION = 4, 65536
#: Bytes of a file path Blender keeps (``FILE_MAX`` less the terminating NUL).
MAX_PATH_BYTES = 1023


def check_blender_text(where: str, text: str, fix: str) -> None:
    """Refuse a string Blender would fail on (a lone surrogate) or silently cut (a NUL): raises ProjectFormatError.

    Length is not refused: ids are kept whole in the Trapeze properties (which
    have no length limit); only an object named after one is cut to Blender's
    name limit (63 bytes before Blender 5.0, 255 since), with a warning.
    """
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise core.ProjectFormatError(
            f"{where}: {text!r} holds a lone surrogate (a \\ud800-\\udfff escape without its pair), which Blender "
            f"cannot store: {fix}",
            field=where,
        ) from None
    if "\x00" in text:
        raise core.ProjectFormatError(
            f"{where}: {text!r} contains a NUL character, at which Blender would cut it: {fix}", field=where
        )


#: How large a project the add-on takes in: each photo is a camera object with its image, each mark a
#: property group, and the sidebar lists them all. Measured (2 cores, bpy 5.0): 1,000 photos import in 0.7 s,
#: 8,000 in 5 s; 1,000 boxes (24,000 marks) in 4.3 s, mostly the project's validation. Beyond these, import is
#: refused once the JSON is read, before its validation (docs/project-format.md, "Limits of the Blender
#: add-on"); `trapeze solve` has no limit.
MAX_PHOTOS, MAX_SHAPES, MAX_MARKS = 1000, 1000, 50_000


def check_project_size(source: str | None, photos: int, shapes: int, marks: int | None = None) -> None:
    """Refuse a project larger than the add-on takes in (:data:`MAX_PHOTOS`, ...): one line naming the count
    (after ``source: `` when given)."""
    for n, limit, what in ((photos, MAX_PHOTOS, "photos"), (shapes, MAX_SHAPES, "shapes"),
                           (marks or 0, MAX_MARKS, "marked points")):
        if n > limit:
            raise core.ProjectFormatError(
                f"{source + ': ' if source else ''}{n:,} {what}, more than the {limit:,} the Blender add-on holds: "
                "split the project, or solve it with `trapeze solve` on the command line", field=what.split()[-1])


def check_document_size(doc, source: str) -> None:
    """:func:`check_project_size` on a project document as read, before its (slower) validation: its photos' and
    shapes' lists counted (anything else is left to the reader to refuse)."""
    if isinstance(doc, dict):
        count = [len(doc[k]) if isinstance(doc.get(k), list) else 0 for k in ("photos", "shapes")]
        check_project_size(source, *count)


def check_photo_size(where: str, size) -> None:
    """Refuse a photo size Blender cannot render (it would clamp the render size, and the camera with it)."""
    w, h = (int(x) for x in size)
    if not (MIN_RESOLUTION <= w <= MAX_RESOLUTION and MIN_RESOLUTION <= h <= MAX_RESOLUTION):
        raise core.ProjectFormatError(
            f"{where}: {w}x{h} is outside what Blender renders ({MIN_RESOLUTION} to {MAX_RESOLUTION} "
            "pixels a side): use a photo of that size (or check the photo's size)", field=where)


def _check_stored_number(where: str, group, prop: str, value: float) -> None:
    """A number kept in a (single precision) Blender property must fit its range, or Blender clamps it silently."""
    rna = group.bl_rna.properties[prop]
    lo, hi = rna.hard_min, rna.hard_max  # single-precision bounds, read back as doubles
    with np.errstate(over="ignore"):
        stored = float(np.float32(value))  # what the property would hold: the sidebar's own 179.999 is in range
    if not lo <= stored <= hi:
        raise core.ProjectFormatError(
            f"{where}: {value:.10g} is outside what the add-on can store ({lo:g} to {hi:g}): "
            + ("check the angle" if "angle" in prop else "check the value" if group.__name__ == "TRAPEZE_PG_camera"
               else "express the project in other units, or solve it with `trapeze solve` and load the result"),
            field=where,
        )


def _check_priors(project: core.Project) -> None:
    for body in project.cameras:
        where = f"cameras[{body.id!r}]"
        for prop, value in (("skew", body.skew), ("aspect", body.aspect), ("focal_px", body.focal_px)):
            if value is not None:
                _check_stored_number(f"{where}.{prop}", TRAPEZE_PG_camera, prop, value)
        if isinstance(body.principal_point, tuple):
            for x in body.principal_point:
                _check_stored_number(f"{where}.principal_point", TRAPEZE_PG_camera, "principal_point_px", x)
    for shape in project.shapes:
        where = f"shapes[{shape.id!r}].known"
        if shape.kind == "trapezium":
            for prop, value in (("r", shape.r), ("angle_deg", shape.angle_deg), ("t", shape.t),
                                ("length", shape.length)):
                if value is not None:
                    _check_stored_number(f"{where}.{prop}", TRAPEZE_PG_shape, prop, value)
        elif shape.kind == "parallelepiped":
            for (group, key), (_flag, prop) in BOX_PRIORS.items():
                value = getattr(shape, group).get(key)
                if value is not None:
                    _check_stored_number(f"{where}.{group}.{key}", TRAPEZE_PG_shape, prop, value)


def _dumps_extra(extra) -> str:
    return json.dumps(extra) if extra else ""


def prepare_project_for_scene(project: core.Project, source: str = "project") -> dict:
    """Everything of :func:`load_project_into_scene` that can fail, done before the scene changes.

    Raises core.ProjectFormatError (``source: field: problem: fix``); returns
    the serialised unknown fields (which can fail on their own: a deeply nested one).
    """
    try:
        return _prepare(project)
    except core.ProjectFormatError as e:
        err = core.ProjectFormatError(f"{source}: {e}", field=e.field)
        err.warnings = list(e.warnings)
        raise err from None


def _prepare(project: core.Project) -> dict:
    marks = sum(len(shape.marked_points(pid)[0]) for shape in project.shapes for pid in shape.marks)
    check_project_size(None, len(project.photos), len(project.shapes), marks)
    for shape in project.shapes:
        if shape.kind not in ("trapezium", "parallelepiped", "lines", "point", "face"):
            raise core.ProjectFormatError(
                f"shapes[{shape.id!r}].kind: {shape.kind!r} shapes cannot be edited in Blender yet: solve this "
                "project with `trapeze solve` and load the result, or remove the shape"
            )
    check_blender_text("units", project.units, "give a plain unit name such as \"m\"")
    for body in project.cameras:
        check_blender_text(f"cameras[{body.id!r}].id", body.id, "rename the camera body")
    for photo in project.photos:
        where = f"photos[{photo.id!r}]"
        check_blender_text(f"{where}.id", photo.id, "rename the photo (and its marks' keys)")
        check_photo_size(f"{where}.size", photo.size)
        if photo.image is not None:
            check_blender_text(f"{where}.image", photo.image, "fix the image path")
            path = project.image_path(photo) or ""
            check_blender_text(f"{where}.image", path, "move the project and its images to a plainer folder")
            if len(path.encode("utf-8")) > MAX_PATH_BYTES:
                raise core.ProjectFormatError(
                    f"{where}.image: the path {path[:40]}... is {len(path.encode('utf-8'))} bytes, longer than "
                    f"Blender's {MAX_PATH_BYTES}: move the project and its images to a shorter path",
                    field=f"{where}.image",
                )
    for shape in project.shapes:
        check_blender_text(f"shapes[{shape.id!r}].id", shape.id, "rename the shape")
    _check_priors(project)
    doc = core.project_to_dict(project)  # the photos' frames in their file form, kept so in the scene
    return {
        # Top-level fields the sidebar does not edit ride along with the unknown ones, so the add-on's
        # solve and export keep them (marking_sigma_px).
        "project": _dumps_extra(
            dict(project.extra, **({} if project.marking_sigma_px is None else {"marking_sigma_px": project.marking_sigma_px}))
        ),
        "photos": {p.id: _dumps_extra(p.extra) for p in project.photos},
        "frames": {p["id"]: json.dumps(p["frame"]) if "frame" in p else "" for p in doc["photos"]},
        "shapes": {s.id: (_dumps_extra(s.extra), _dumps_extra(getattr(s, "known_extra", {}))) for s in project.shapes},  # a face has no `known`
        "cameras": {c.id: _dumps_extra(_body_extra(c)) for c in project.cameras},
    }


def load_project_into_scene(scene, project: core.Project, prepared: dict | None = None) -> list:
    """Put a validated project into the scene (replacing its Trapeze data). Returns warnings.

    Everything that can fail (:func:`prepare_project_for_scene`) runs before
    the old data is cleared, so a refusal leaves the scene as it was.
    """
    if prepared is None:
        prepared = prepare_project_for_scene(project)
    warnings = list(project.warnings)
    clear_scene_data(scene)
    tz = scene.trapeze
    tz.units = project.units
    tz.project_dir = project.base_dir or ""
    tz.extra = prepared["project"]
    for body in project.cameras:
        c = tz.cameras.add()
        c.name = body.id
        _set_body(c, body, prepared["cameras"][body.id])
    for photo in project.photos:
        p = tz.photos.add()
        p.name = photo.id
        p.image = photo.image or ""
        path = project.image_path(photo)
        p.filepath = path or ""
        p.size = photo.size
        p.camera = photo.camera
        p.extra = prepared["photos"][photo.id]
        p.frame = prepared["frames"][photo.id]
        if path and not os.path.isfile(path):
            warnings.append(f"photo {photo.id!r}: image {photo.image} not found (looked in {path}): kept without its picture")
            path = None
        ob, w = new_photo_object(scene, photo.id, photo.size, path)
        if w:
            warnings.append(w)
        p.object = ob
    for shape in project.shapes:
        add_project_shape(tz, shape, prepared["shapes"][shape.id])
    tz.active_shape = 0 if len(tz.shapes) else -1
    tz.active_camera = 0 if len(tz.cameras) else -1
    tz.active_photo = 0
    return warnings


def add_project_shape(tz, shape, extras: tuple[str, str]):
    """A shape of a read and prepared project (``prepared["shapes"][id]`` are its ``extras``) as a new scene
    shape: its priors, its marks, its unknown fields. Returns it."""
    s = tz.shapes.add()
    s.name = shape.id
    set_shape_priors(s, shape)
    for pid in shape.marks:
        labels, points = shape.marked_points(pid)  # every kind's marks as {label: uv} ("i.j" for lines)
        set_marks(s, pid, dict(zip(labels, points)))
    s.extra, s.known_extra = extras
    return s


# ----------------------------------------------------------------------------- the scene-change API


def unique_id(base: str, taken) -> str:
    """``base``, or ``base.2``, ``base.3``... the first not in ``taken``."""
    base = base or "item"
    if base not in taken:
        return base
    n = 2
    while f"{base}.{n}" in taken:
        n += 1
    return f"{base}.{n}"


def default_shape_name(kind: str, preset: str = "NONE") -> str:
    """The name Add Shape gives a new shape of ``kind``: what it is ("box", "point", "face", a trapezium's preset)."""
    names = {"PARALLELEPIPED": "box", "LINES": "lines", "POINT": "point", "FACE": "face"}
    return names.get(kind) or ("trapezium" if preset == "NONE" else preset.lower())


def add_shape(tz, kind: str, name: str, preset: str = "NONE", direction: str = "X"):
    """A new shape without marks ('TRAPEZIUM' | 'PARALLELEPIPED' | 'LINES'), made the active one.

    ``name`` is made unique; a box starts as a cuboid (its three angles known)
    unless the user says otherwise; a trapezium ``preset`` sets its priors; a
    lines set gets ``direction`` ('X' | 'Y' | 'Z' | 'EDGE' | 'FREE').
    A shape without marks does not change the result: nothing is invalidated.
    """
    s = tz.shapes.add()
    s.name = unique_id(name, {x.name for x in tz.shapes if x != s})
    s.kind = kind
    if kind == "LINES":
        s.line_direction = direction
    elif kind == "PARALLELEPIPED":
        s.use_angle_ab = s.use_angle_bc = s.use_angle_ca = True
    elif preset in PRESET_VALUES:
        s.preset = preset
    tz.active_shape = len(tz.shapes) - 1
    return s


def remove_shape(tz, s) -> None:
    """Remove shape ``s`` and its marks."""
    tz.shapes.remove(list(tz.shapes).index(s))
    tz.active_shape = min(tz.active_shape, len(tz.shapes) - 1)
    invalidate(tz)


def _remove_photo_object(p) -> None:
    # only the camera object that shows this photo (the user may have pointed the photo at another object)
    ob = p.object
    if ob is not None and ob.trapeze.photo_id == p.name:
        data = ob.data
        bpy.data.objects.remove(ob)
        if data is not None and data.users == 0:
            bpy.data.cameras.remove(data)


def remove_photo(tz, p) -> None:
    """Remove photo ``p``, its marks, its camera object and its own (implicit) camera body."""
    pid = p.name
    for s in tz.shapes:
        set_marks(s, pid, {})
    _remove_photo_object(p)
    body = p.camera
    index = list(tz.photos).index(p)
    tz.photos.remove(index)
    c = tz.cameras.get(body)
    if c is not None and c.implicit and not any(x.camera == body for x in tz.photos):
        tz.cameras.remove(list(tz.cameras).index(c))
        tz.active_camera = min(tz.active_camera, len(tz.cameras) - 1)
    tz.active_photo = min(index, len(tz.photos) - 1)
    invalidate(tz)
