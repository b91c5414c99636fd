"""Blender state <-> trapeze.core: the translation the operators share.

No geometry here: the camera maths is ``core.camera_conversion``, the camera
view maths ``core.marking``. This module turns ``scene.trapeze`` into a
project-file document (and so a validated :class:`core.Project`), a Project
into scene data, and a :class:`core.Result` onto the photo cameras.
"""

from __future__ import annotations

import json
import os

import bpy
import numpy as np
from mathutils import Matrix

from .. import core
from ..addon import compat
from ..addon.properties import BOX_PRIORS, get_exact, json_get, preset_of, set_exact
from ..core import camera_conversion as cc
from ..core import marking

PROJECT_FORMAT = "trapeze.project"
IMPLICIT_PREFIX = "@photo:"


# ----------------------------------------------------------------------------- scene -> project


def _opt(pg, flag: str, name: str):
    return get_exact(pg, name) if getattr(pg, flag) else None


def project_dict_from_scene(scene, export_dir: str | None = None) -> dict:
    """The scene's Trapeze data as a project-file document (format version 1).

    ``export_dir``: the folder the document will be written to; image paths are
    made relative to it (they stay as imported when it is the project's folder).
    """
    tz = scene.trapeze
    body_ids = {c.name for c in tz.cameras}
    cameras = []
    implicit_written = {}
    for c in tz.cameras:
        d = {
            "id": c.name,
            "skew": _opt(c, "skew_known", "skew"),
            "aspect": _opt(c, "aspect_known", "aspect"),
            "principal_point": {
                "CENTER": "center",
                "FREE": None,
                "KNOWN": get_exact(c, "principal_point_px") if c.principal_point == "KNOWN" else None,
            }[c.principal_point],
            "focal_px": _opt(c, "focal_known", "focal_px"),
        }
        d.update(json_get(c, "extra"))
        if c.implicit:
            if _is_default_body(d):
                continue
            # A photo's own camera that the user gave priors: write it as a body of its own.
            new_id = c.name[len(IMPLICIT_PREFIX):] + "-camera"
            while new_id in body_ids:
                new_id += "_"
            body_ids.add(new_id)
            implicit_written[c.name] = new_id
            d["id"] = new_id
        cameras.append(d)
    photos = []
    for p in tz.photos:
        d = {"id": p.name}
        image = _image_for_export(p, tz.project_dir, export_dir)
        if image is not None:
            d["image"] = image
        d["size"] = [int(p.size[0]), int(p.size[1])]
        cam = p.camera
        if cam.startswith(IMPLICIT_PREFIX) and cam not in implicit_written:
            pass  # the photo's own camera at defaults: no "camera" field
        elif cam:
            d["camera"] = implicit_written.get(cam, cam)
        d.update(json_get(p, "extra"))
        photos.append(d)
    shapes = [_shape_dict(s) for s in tz.shapes]
    out = {"format": PROJECT_FORMAT, "version": 1, "units": tz.units or "m"}
    out.update({"photos": photos, "cameras": cameras, "shapes": shapes})
    out.update(json_get(tz, "extra"))
    return out


def _is_default_body(d: dict) -> bool:
    return (
        d.get("skew") == 0
        and d.get("aspect") == 1
        and d.get("principal_point") is None
        and d.get("focal_px") is None
        and set(d) == {"id", "skew", "aspect", "principal_point", "focal_px"}
    )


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


def mark_uv(m) -> list:
    return get_exact(m, "co")


def _shape_dict(s) -> dict:
    marks: dict = {}
    if s.kind == "TRAPEZIUM":
        known = {
            "r": _opt(s, "use_r", "r"),
            "angle_deg": _opt(s, "use_angle", "angle_deg"),
            "t": _opt(s, "use_t", "t"),
            "isosceles": bool(s.isosceles),
        }
        if s.use_length:
            known["length"] = get_exact(s, "length")
        by_photo: dict = {}
        for m in s.marks:
            by_photo.setdefault(m.photo, {})[m.label] = mark_uv(m)
        for pid, pts in by_photo.items():
            if all(k in pts for k in ("X1", "X2", "X3", "X4")):
                marks[pid] = [pts[k] for k in ("X1", "X2", "X3", "X4")]
        kind = "trapezium"
    else:
        known = {"angles_deg": {}, "lengths": {}, "ratios": {}}
        for (group, key), (flag, prop) in BOX_PRIORS.items():
            if getattr(s, flag):
                known[group][key] = get_exact(s, prop)
        for m in s.marks:
            marks.setdefault(m.photo, {})[m.label] = mark_uv(m)
        marks = {pid: {lab: c[lab] for lab in core.BOX_LABELS if lab in c} for pid, c in marks.items()}
        kind = "parallelepiped"
    known.update(json_get(s, "known_extra"))
    d = {"id": s.name, "kind": kind, "known": known, "marks": marks}
    d.update(json_get(s, "extra"))
    return d


def project_from_scene(scene) -> core.Project:
    """A validated Project from the scene (raises core.TrapezeError with the field named)."""
    tz = scene.trapeze
    if not len(tz.photos):
        raise core.ProjectFormatError("the scene has no Trapeze photos: add a photo or import a project first")
    return core.parse_project(project_dict_from_scene(scene), source="scene", base_dir=tz.project_dir or None)


# ----------------------------------------------------------------------------- project -> scene


def clear_scene_data(scene) -> None:
    """Remove the scene's Trapeze data and the camera objects that showed its photos."""
    tz = scene.trapeze
    for p in tz.photos:
        ob = p.object
        if ob is not None and ob.trapeze.photo_id == p.name:
            data = ob.data
            bpy.data.objects.remove(ob)
            if data is not None and data.users == 0:
                bpy.data.cameras.remove(data)
    tz.photos.clear()
    tz.cameras.clear()
    tz.shapes.clear()
    tz.active_camera = -1
    tz.active_shape = -1
    tz["active_photo"] = -1  # no update callback: nothing to activate
    tz.result = ""
    tz.result_stale = False
    tz.extra = ""


def _set_body(c, body: core.CameraBody, extra: str | None = None) -> None:
    c.skew_known = body.skew is not None
    if body.skew is not None:
        set_exact(c, "skew", body.skew)
    c.aspect_known = body.aspect is not None
    if body.aspect is not None:
        set_exact(c, "aspect", body.aspect)
    pp = body.principal_point
    if pp is None:
        c.principal_point = "FREE"
    elif pp == "center":
        c.principal_point = "CENTER"
    else:
        c.principal_point = "KNOWN"
        set_exact(c, "principal_point_px", (float(pp[0]), float(pp[1])))
    c.focal_known = body.focal_px is not None
    if body.focal_px is not None:
        set_exact(c, "focal_px", body.focal_px)
    c.implicit = bool(body.implicit)
    c.extra = _dumps_extra(body.extra) if extra is None else extra


def set_shape_priors(s, shape) -> None:
    if shape.kind == "trapezium":
        s.kind = "TRAPEZIUM"
        s.use_r = shape.r is not None
        if shape.r is not None:
            set_exact(s, "r", shape.r)
        s.use_angle = shape.angle_deg is not None
        if shape.angle_deg is not None:
            set_exact(s, "angle_deg", shape.angle_deg)
        s.use_t = shape.t is not None
        if shape.t is not None:
            set_exact(s, "t", shape.t)
        s.isosceles = bool(shape.isosceles)
        s.use_length = shape.length is not None
        if shape.length is not None:
            set_exact(s, "length", shape.length)
        s["preset"] = [k for k, *_ in _preset_items()].index(preset_of(s))
    else:
        s.kind = "PARALLELEPIPED"
        for (group, key), (flag, prop) in BOX_PRIORS.items():
            value = getattr(shape, group).get(key)
            setattr(s, flag, value is not None)
            if value is not None:
                set_exact(s, prop, value)


def _preset_items():
    from ..addon.properties import TRAPEZIUM_PRESETS

    return TRAPEZIUM_PRESETS


def set_marks(s, photo_id: str, marks) -> None:
    """Replace the shape's marks in one photo (trapezium: 4x2 X1..X4; box: {label: uv})."""
    for i in reversed(range(len(s.marks))):
        if s.marks[i].photo == photo_id:
            s.marks.remove(i)
    if isinstance(marks, dict):
        items = [(lab, marks[lab]) for lab in core.BOX_LABELS if lab in marks]
    else:
        items = list(zip(("X1", "X2", "X3", "X4"), marks))
    for lab, uv in items:
        m = s.marks.add()
        m.photo, m.label = photo_id, lab
        set_exact(m, "co", (float(uv[0]), float(uv[1])))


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
#: Blender's largest pixel aspect (``RenderSettings.pixel_aspect_x``): fv / fu must lie within its inverse and it.
MAX_PIXEL_ASPECT = 200.0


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


def _check_stored_number(where: str, group, prop: str, value: float) -> None:
    """A number kept in a (single precision) Blender property must fit its range, or Blender clamps it silently."""
    rna = group.bl_rna.properties[prop]
    lo, hi = rna.hard_min, rna.hard_max
    if not lo <= value <= hi:
        raise core.ProjectFormatError(
            f"{where}: {value:g} is outside what the add-on can store ({lo:g} to {hi:g}): "
            + ("check the angle" if "angle" in prop else "check the value" if group.__name__ == "TRAPEZE_PG_camera"
               else "express the project in other units, or solve it with `trapeze solve` and load the result"),
            field=where,
        )


def _check_priors(project: core.Project) -> None:
    from ..addon.properties import TRAPEZE_PG_camera, TRAPEZE_PG_shape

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
        else:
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
        raise core.ProjectFormatError(f"{source}: {e}", field=e.field) from None


def _prepare(project: core.Project) -> dict:
    for shape in project.shapes:
        if shape.kind not in ("trapezium", "parallelepiped"):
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
        w, h = photo.size
        if not (MIN_RESOLUTION <= w <= MAX_RESOLUTION and MIN_RESOLUTION <= h <= MAX_RESOLUTION):
            raise core.ProjectFormatError(
                f"{where}.size: {w}x{h} is outside what Blender renders ({MIN_RESOLUTION} to {MAX_RESOLUTION} "
                "pixels a side): check the photo's size",
                field=f"{where}.size",
            )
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
    return {
        # Top-level fields the sidebar does not edit ride along with the unknown ones, so the add-on's
        # solve and export keep them (marking_sigma_px).
        "project": _dumps_extra(
            dict(project.extra, **({} if project.marking_sigma_px is None else {"marking_sigma_px": project.marking_sigma_px}))
        ),
        "photos": {p.id: _dumps_extra(p.extra) for p in project.photos},
        "shapes": {s.id: (_dumps_extra(s.extra), _dumps_extra(s.known_extra)) for s in project.shapes},
        "cameras": {c.id: _dumps_extra(c.extra) for c in project.cameras},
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
        if path and not os.path.isfile(path):
            warnings.append(f"photo {photo.id!r}: image {photo.image} not found (looked in {path}): kept without its picture")
            path = None
        ob, w = new_photo_object(scene, photo.id, photo.size, path)
        if w:
            warnings.append(w)
        p.object = ob
    for shape in project.shapes:
        s = tz.shapes.add()
        s.name = shape.id
        set_shape_priors(s, shape)
        for pid, marks in shape.marks.items():
            set_marks(s, pid, marks)
        s.extra, s.known_extra = prepared["shapes"][shape.id]
    tz.active_shape = 0 if len(tz.shapes) else -1
    tz.active_camera = 0 if len(tz.cameras) else -1
    tz.active_photo = 0
    return warnings


# ----------------------------------------------------------------------------- result -> scene


def stored_result(scene):
    """The scene's last core.Result, or None."""
    text = scene.trapeze.result
    if not text:
        return None
    try:
        return core.result_from_dict(json.loads(text), source="scene result")
    except (ValueError, core.TrapezeError):
        return None


def check_result_fits(scene, result, source: str | None = None) -> None:
    """Raise a TrapezeError unless the whole result can be applied to this scene.

    The result must name only the scene's photos and hold, for each, a camera
    Blender can show: finite numbers, R a rotation (orthonormal, det +1, to
    1e-6), K upper triangular with K[2][2] = 1 and positive focal lengths
    within Blender's range; every shape's corners finite. A photo whose camera
    object was deleted is not refused: :func:`apply_result` makes it again.
    """
    # a result file (Load Result) or the solver's own answer (Solve, Build Scene)
    fix = "solve the project again" if source else "check the priors and marks, and solve again"
    source = source or "the solution"
    tz = scene.trapeze
    missing = [pid for pid in result.photos if tz.photos.get(pid) is None]
    if missing:
        raise core.ProjectFormatError(
            f"{source}: the result names photos {', '.join(map(repr, missing))} that this scene does not have: "
            "import the project it was solved from first"
        )
    for pid, pr in result.photos.items():
        _check_photo_result(f"{source}: photos[{pid!r}]", pr, tuple(tz.photos[pid].size), fix)
    for sid, sr in result.shapes.items():
        where = f"{source}: shapes[{sid!r}].corners"
        try:
            X = np.array(list(sr.corners.values()) if isinstance(sr.corners, dict) else sr.corners, float)
        except (TypeError, ValueError):
            X = np.array([np.nan])
        want = (8, 3) if sr.kind == "parallelepiped" else (4, 3)
        if X.shape != want or not np.all(np.isfinite(X)):
            raise core.ProjectFormatError(f"{where}: expected {want[0]} finite 3D points: {fix}")


def _matrix(where: str, value, shape, fix: str) -> np.ndarray:
    try:
        a = np.array(value, float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != shape:
        raise core.ProjectFormatError(f"{where}: expected {'x'.join(map(str, shape))} numbers: {fix}")
    if not np.all(np.isfinite(a)):
        raise core.ProjectFormatError(f"{where}: holds a number that is not finite: {fix}")
    return a


def _check_photo_result(where: str, pr, size, fix: str) -> None:
    K = _matrix(f"{where}.K", pr.K, (3, 3), fix)
    R = _matrix(f"{where}.R", pr.R, (3, 3), fix)
    _matrix(f"{where}.t", pr.t, (3,), fix)
    if not np.isfinite(pr.rms_px) or pr.rms_px < 0:
        raise core.ProjectFormatError(f"{where}.rms_px: is {pr.rms_px}: {fix}")
    for k, v in pr.std.items():  # shown in the sidebar: a std is a finite number >= 0, or null (unknown)
        if v is not None and not (np.isfinite(v) and v >= 0):
            raise core.ProjectFormatError(f"{where}.std.{k}: is {v}: {fix}")
    # x_cam = R X + t needs a rotation: a reflection or a scale would mirror or shrink the scene
    off = float(np.max(np.abs(R @ R.T - np.eye(3))))
    det = float(np.linalg.det(R))
    if off > 1e-6 or abs(det - 1.0) > 1e-6:
        raise core.ProjectFormatError(
            f"{where}.R: not a rotation (|R R^T - I| = {off:.2g}, det {det:.6g}; "
            f"a rotation has 0 and 1 to 1e-6): {fix}"
        )
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or abs(K[2, 2] - 1.0) > 1e-9:
        raise core.ProjectFormatError(
            f"{where}.K: not [[fu, s, u0], [0, fv, v0], [0, 0, 1]]: {fix}"
        )
    fu, fv = K[0, 0], K[1, 1]
    if not (fu > 0 and fv > 0):
        raise core.ProjectFormatError(f"{where}.K: focal lengths fu = {fu:g}, fv = {fv:g} px must be positive: "
                                      f"{fix}")
    if not 1.0 / MAX_PIXEL_ASPECT <= fv / fu <= MAX_PIXEL_ASPECT:
        raise core.ProjectFormatError(
            f"{where}.K: fv / fu = {fv / fu:.4g} is beyond Blender's pixel aspect (1/{MAX_PIXEL_ASPECT:g} to "
            f"{MAX_PIXEL_ASPECT:g}): check the aspect prior and solve again"
        )
    # Blender's lens is at least 1 mm: with the 36 mm sensor that is fu >= W / 36 (a view over 173 degrees wide)
    if fu * cc.DEFAULT_SENSOR_WIDTH / size[0] < 1.0:
        raise core.ProjectFormatError(
            f"{where}.K: fu = {fu:g} px is a view wider than a Blender camera shows (at least {size[0] / 36:.3g} "
            f"px for this {size[0]} px wide photo): check the focal prior and solve again"
        )


def restore_photo_camera(scene, p):
    """Give photo ``p`` its camera object again (after the user deleted it): returns (object, warning).

    An object still held by the photo but in no scene (``object.delete`` keeps
    it while the photo refers to it) is linked back; otherwise a new one is
    made with the image and, when the scene's result solved the photo, its
    camera. Marks, priors and the result are untouched.
    """
    ob = p.object
    warning = None
    if ob is not None and ob.type == "CAMERA":
        if not ob.users_scene:
            scene.collection.objects.link(ob)
    else:
        pr = stored_result_photo(scene, p.name)
        if pr is not None:  # checked before anything is made (a .blend may hold a result of an older version)
            _check_photo_result(f"the stored solution: photos[{p.name!r}]", pr, tuple(p.size), "solve again")
        path = bpy.path.abspath(p.filepath) if p.filepath else None
        ob, warning = new_photo_object(scene, p.name, tuple(p.size), path if path and os.path.isfile(path) else None)
        p.object = ob
        if pr is not None:
            _set_camera(p, pr)
    if scene.trapeze.active() == p:
        activate_photo(scene, scene.trapeze.active_photo)
    return ob, warning


def stored_result_photo(scene, pid: str):
    res = stored_result(scene)
    return None if res is None else res.photos.get(pid)


def camera_missing(p) -> bool:
    ob = p.object
    return ob is None or ob.type != "CAMERA" or not ob.users_scene


def _set_camera(p, pr) -> None:
    ob = p.object
    bc = cc.blender_camera_from_opencv(pr.K, pr.R, pr.t, tuple(p.size), sensor_width=cc.DEFAULT_SENSOR_WIDTH)
    cam = ob.data
    cam.type = "PERSP"
    cam.sensor_fit = bc.sensor_fit
    cam.sensor_width = bc.sensor_width
    cam.lens_unit = "MILLIMETERS"
    cam.lens = bc.lens
    cam.shift_x = bc.shift_x
    cam.shift_y = bc.shift_y
    p.pixel_aspect = (bc.pixel_aspect_x, bc.pixel_aspect_y)
    ob.matrix_world = Matrix(bc.matrix_world.tolist())


def apply_result(scene, result, *, store: bool = True) -> list:
    """Set each solved photo's camera (lens, sensor, shift, pose) and pixel aspect from the result.

    Checks the whole result first (:func:`check_result_fits`), so a bad one
    moves no camera. A solved photo whose camera object was deleted gets a new
    one; returns the ids of those photos. Never touches the scene's units.
    """
    check_result_fits(scene, result)
    tz = scene.trapeze
    restored = []
    for p in tz.photos:
        if p.name in result.photos and camera_missing(p):
            restore_photo_camera(scene, p)
            restored.append(p.name)
    for p in tz.photos:
        pr = result.photos.get(p.name)
        p.solved = pr is not None
        if pr is not None:
            _set_camera(p, pr)
    if store:
        tz.result = json.dumps(core.result_to_dict(result))
        tz.result_stale = False
    active = tz.active()
    if active is not None:
        set_render_for_photo(scene, active)
    return restored


# ----------------------------------------------------------------------------- the active photo


def set_render_for_photo(scene, p) -> None:
    r = scene.render
    r.resolution_x, r.resolution_y = int(p.size[0]), int(p.size[1])
    r.resolution_percentage = 100
    r.pixel_aspect_x, r.pixel_aspect_y = float(p.pixel_aspect[0]), float(p.pixel_aspect[1])


def activate_photo(scene, index: int) -> None:
    """Make photo ``index`` current: scene camera, render resolution and pixel aspect follow it."""
    tz = scene.trapeze
    if not 0 <= index < len(tz.photos):
        return
    p = tz.photos[index]
    if not camera_missing(p):  # a deleted camera is not made the scene's (Restore Photo Camera brings it back)
        scene.camera = p.object
    set_render_for_photo(scene, p)


def photo_for_camera(scene, ob):
    if ob is None:
        return None
    return scene.trapeze.photos.get(ob.trapeze.photo_id) if ob.trapeze.photo_id else None


def camera_settings(scene, ob) -> marking.CameraSettings:
    cam = ob.data
    r = scene.render
    return marking.CameraSettings(
        lens=cam.lens,
        sensor_width=cam.sensor_width,
        sensor_height=cam.sensor_height,
        sensor_fit=cam.sensor_fit,
        shift_x=cam.shift_x,
        shift_y=cam.shift_y,
        resolution_x=r.resolution_x,
        resolution_y=r.resolution_y,
        pixel_aspect_x=r.pixel_aspect_x,
        pixel_aspect_y=r.pixel_aspect_y,
    )


def image_region_map(scene, region, rv3d, photo) -> marking.ImageRegionMap:
    """Image pixels <-> region pixels of ``photo`` in a camera view (the view's real zoom and offset)."""
    border = marking.camera_border(
        camera_settings(scene, photo.object),
        (region.width, region.height),
        rv3d.view_camera_zoom,
        tuple(rv3d.view_camera_offset),
        fit_render_aspect=compat.camera_view_fits_render_aspect(),
    )
    return marking.ImageRegionMap(border=border, image_size=(int(photo.size[0]), int(photo.size[1])))
