"""The solve's result <-> the scene: the stored result (typed, cached) and the photo cameras it sets.

``scene.trapeze.result`` holds the last solve as a trapeze.result JSON
document; :func:`stored_result` is the one reader of it (the panel, the
overlay, the operators and the scene builder all use it), parsing it once per
change of the stored text. :func:`apply_result` checks a whole result before
it moves any camera; :func:`solve_scene` is the whole round (the Solve
operator's and the marking tool's live solve).
"""

from __future__ import annotations

import json
import os

import bpy
import numpy as np
from mathutils import Matrix

from .. import core
from ..core.camera import camera_conversion as cc
from ..core.base.repeats import collapse_repeats
from . import scene_io
from .camera_view import activate_photo, camera_missing, set_render_for_photo
from .scene_io import new_photo_object

#: Blender's largest pixel aspect (``RenderSettings.pixel_aspect_x``): fv / fu must lie within its inverse and it.
MAX_PIXEL_ASPECT = 200.0

# The last stored text read and its Result: the sidebar and the overlay ask on
# every redraw, and parsing (with its checks) is too slow for that. Keyed on the
# text itself, so any change (a solve, undo, a reloaded file) is a new parse.
_CACHE = {"text": None, "result": None, "warnings": []}


def stored_result(scene):
    """The scene's last core.Result, or None (none stored, or one this version cannot read)."""
    text = scene.trapeze.result
    if text != _CACHE["text"]:
        result = None
        if text:
            try:
                result = core.result_from_dict(json.loads(text), source="scene result")
            except (ValueError, RecursionError, core.TrapezeError):
                result = None
        warnings = collapse_repeats(result.warnings) if result is not None else []
        _CACHE["text"], _CACHE["result"], _CACHE["warnings"] = text, result, warnings
    return _CACHE["result"]


def stored_warnings(scene) -> list:
    """The stored result's warnings as the sidebar lists them: repeats of one kind in one line with a count."""
    stored_result(scene)
    return _CACHE["warnings"]


def check_result_fits(scene, result, source: str | None = None) -> None:
    """Raise a TrapezeError unless the whole result can be applied to this scene.

    The result must name only the scene's photos and hold, for each, a camera
    Blender can show: finite numbers, R a rotation (orthonormal, det +1, to
    1e-6), K upper triangular with K[2][2] = 1 and positive focal lengths
    within Blender's range; every shape's corners finite. A photo whose camera
    object was deleted is not refused: :func:`apply_result` makes it again.
    """
    # a result file (Load Result) or the solver's own answer (Solve, Build Scene)
    fix = "solve the project again" if source else "check the priors (focal, aspect, lens) and the marks, and solve again"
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
            X = sr.points()
        except (TypeError, ValueError):
            X = np.array([np.nan])
        # a point has one "corner" (its position), a face one per vertex
        want = {"parallelepiped": (8, 3), "point": (1, 3), "face": (max(len(sr.corners), 3), 3)}.get(sr.kind, (4, 3))
        if X.shape != want or not _finite32(X):
            raise core.ProjectFormatError(f"{where}: expected {want[0]} 3D points, finite in Blender's single "
                                          f"precision (under 3.4e38): {fix}")


def _finite32(a) -> bool:
    """Finite as Blender keeps it: in single precision (1e300 is a double, but infinite in a float32)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return bool(np.all(np.isfinite(np.asarray(a, float).astype(np.float32))))


#: The kind a scene's shape has in a result (a lines set's result is in ``result.lines``).
_RESULT_KIND = {"TRAPEZIUM": "trapezium", "PARALLELEPIPED": "parallelepiped", "POINT": "point", "FACE": "face",
                "LINES": "lines"}


def check_result_answers(result, project, source: str) -> None:
    """Raise a TrapezeError unless ``result`` (a file: Load Result) is a solve of the scene's ``project``.

    It must place a photo, and every shape and lines set it solved must be
    the scene's, of the same kind, marked in each solved photo with the same
    labels as the result measured (where it has residuals): a result of
    another project that shares a photo id is refused, naming what differs (it would leave the other photos
    unsolved, and Build would make meshes for shapes the scene does not have).
    """
    fix = "load the result of this scene's project, or import the project it was solved from first"
    if not result.photos:
        raise core.ProjectFormatError(f"{source}: the result places no photo, so it has nothing to apply: solve the "
                                      "project again")
    ours = {s.id: s for s in project.shapes}
    solved = {sid: (sr.kind, sr.residuals_px) for sid, sr in result.shapes.items()}
    solved.update({sid: ("lines", lr.residuals_px) for sid, lr in result.lines.items()})
    for sid, (kind, residuals) in solved.items():
        s = ours.get(sid)
        if s is None:
            raise core.ProjectFormatError(f"{source}: the result solved shape {sid!r}, which this scene does not "
                                          f"have: {fix}")
        if s.kind != kind:
            raise core.ProjectFormatError(f"{source}: the result's shape {sid!r} is a {kind}, this scene's is a "
                                          f"{s.kind}: {fix}")
        if not residuals:  # a result written by hand (no residuals) gives nothing to compare the marks with
            continue
        for pid in sorted(set(residuals) | {p for p in s.marks if p in result.photos}):
            theirs = sorted(residuals.get(pid, {}))
            mine = sorted(s.marked_points(pid)[0]) if pid in s.marks else []
            if theirs != mine:
                raise core.ProjectFormatError(
                    f"{source}: shape {sid!r} in photo {pid!r}: the result measured {_labels(theirs)}, this scene "
                    f"marks {_labels(mine)}: {fix}")


def _labels(labels) -> str:
    return (" ".join(labels[:8]) + (" ..." if len(labels) > 8 else "")) if labels else "no marks"


def _matrix(where: str, value, shape, fix: str) -> np.ndarray:
    try:
        a = np.array(value, float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != shape:
        raise core.ProjectFormatError(f"{where}: expected {'x'.join(map(str, shape))} numbers: {fix}")
    if not np.all(np.isfinite(a)):
        raise core.ProjectFormatError(f"{where}: holds a number that is not finite: {fix}")
    if not _finite32(a):
        raise core.ProjectFormatError(f"{where}: holds a number beyond Blender's single precision (3.4e38), where "
                                      f"the camera would be at infinity: {fix}")
    return a


def _check_photo_result(where: str, pr, size, fix: str) -> None:
    K = _matrix(f"{where}.K", pr.K, (3, 3), fix)
    R = _matrix(f"{where}.R", pr.R, (3, 3), fix)
    t = _matrix(f"{where}.t", pr.t, (3,), fix)
    if not np.isfinite(pr.rms_px) or pr.rms_px < 0:
        raise core.ProjectFormatError(f"{where}.rms_px: is {pr.rms_px}: {fix}")
    for k, v in pr.std.items():  # shown in the sidebar: a std is a finite number >= 0, or null (unknown)
        if v is not None and not (np.isfinite(v) and v >= 0):
            raise core.ProjectFormatError(f"{where}.std.{k}: is {v}: {fix}")
    if not _finite32(R.T @ t):
        raise core.ProjectFormatError(f"{where}.t: the camera's position is beyond Blender's single precision "
                                      f"(3.4e38): {fix}")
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
            f"{MAX_PIXEL_ASPECT:g}): {fix}"
        )
    # Blender's lens is at least 1 mm: with the 36 mm sensor that is fu >= W / 36 (a view over 173 degrees wide)
    if fu * cc.DEFAULT_SENSOR_WIDTH / size[0] < 1.0:
        raise core.ProjectFormatError(
            f"{where}.K: fu = {fu:g} px is a view wider than a Blender camera shows (at least {size[0] / 36:.3g} "
            f"px for this {size[0]} px wide photo): {fix}"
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


def restored_warning(pid: str) -> str:
    """What Solve, Load Result and Build say of a photo whose deleted camera object they made again."""
    return f"photo {pid!r}: its camera object was missing and was made again"


def result_is_current(scene, doc: dict | None = None) -> bool:
    """Whether the stored result answers the scene's project as it is now (``doc``: its document, when at hand).

    Not only the ``result_stale`` flag, which the properties' update callbacks
    set (a sidebar edit, the marking tool): a script can rename a shape, add
    or remove marks, resize a photo, none of which calls back. So the result
    also keeps the fingerprint of the project it answers
    (``scene_io.fingerprint``), compared here with the scene's own.
    """
    tz = scene.trapeze
    if not tz.result or tz.result_stale or not tz.result_project:
        return False
    return tz.result_project == scene_io.fingerprint(doc if doc is not None else scene_io.project_dict_from_scene(scene))


def apply_result(scene, result, *, store: bool = True, fingerprint: str | None = None) -> list:
    """Set each solved photo's camera (lens, sensor, shift, pose) and pixel aspect from the result.

    Checks the whole result first (:func:`check_result_fits`), so a bad one
    moves no camera. A solved photo whose camera object was deleted gets a new
    one; returns the ids of those photos. Never touches the scene's units.
    ``store``: keep the result in the scene, with ``fingerprint`` (of the
    project it answers; default: the scene's project now).
    """
    check_result_fits(scene, result)
    if store and fingerprint is None:  # before anything changes (it reads the whole project, which can refuse)
        fingerprint = scene_io.fingerprint(scene_io.project_dict_from_scene(scene))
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
        tz.result_project = fingerprint
        tz.result = json.dumps(core.result_to_dict(result))
        tz.result_stale = False
    active = tz.active()
    if active is not None:
        set_render_for_photo(scene, active)
    return restored


def solve_scene(scene, *, refine: bool = True, uncertainty: bool = True, warm: bool = False):
    """Solve the scene's project and apply the result; returns (result, the ids of the photos whose deleted
    camera object was made again). Raises core.TrapezeError before changing anything when the project cannot
    be solved."""
    project, doc = scene_io.project_and_document(scene)
    warm_start = stored_result(scene) if warm else None
    result = core.solve(project, refine=refine, uncertainty=uncertainty, warm_start=warm_start)
    check_result_fits(scene, result)
    restored = apply_result(scene, result, fingerprint=scene_io.fingerprint(doc))
    return result, restored
