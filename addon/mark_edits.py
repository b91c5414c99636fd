"""What each action of the marking tool does to the scene: its marks, its undo steps, its snaps, its live solve.

``addon.mark_tool`` decides, from the tool's state and the action, which of
these runs; each takes the context, the tool's session and what the action
carries (a point in the 3D view's region pixels, Shift's precision, Alt's
"no snap"). The maths (camera view <-> image pixels, hit testing, which
corner next) is ``core.tool.marking``; the scene's data changes go through
``addon.scene_io`` and the snaps through ``addon.snapping``.

Undo: each finished shape, segment, added point, face and drag is one step
(:func:`push_undo`), and a snap that moved what was placed is a step of its
own after it, so that Ctrl+Z puts back where the mouse was.
"""

from __future__ import annotations

import bpy
import numpy as np

from .. import core
from ..core.model.project_model import POINT_LABEL
from ..core.tool import marking
from . import camera_view, detected_sets, result_io, scene_io, snapping
from .detection import is_detected
from .preferences import get_prefs
from .properties import get_exact, set_exact

#: A segment shorter than this (region pixels) is a click, not a segment: nothing is marked.
MIN_SEGMENT_PX = 4.0


def push_undo(message: str) -> None:
    """One undo step (a finished shape or drag)."""
    try:
        bpy.ops.ed.undo_push(message=message)
    except RuntimeError:  # no window (a test's stand-in context): nothing to push to
        pass


def _scene(context):
    return context.scene


def session_photo(context, session):
    """The session's photo in the scene, or None when it was removed (undo, a script)."""
    return _scene(context).trapeze.photos.get(session.photo_id)


def tool_region(context, session):
    """The 3D view's WINDOW region the tool's marks are in."""
    return session.region or context.region


def region_map(context, session) -> marking.ImageRegionMap:
    return camera_view.image_region_map(_scene(context), tool_region(context, session),
                                        context.space_data.region_3d, session_photo(context, session))


def _live_solve(context, session) -> None:
    try:
        result_io.solve_scene(_scene(context), refine=True, uncertainty=False, warm=True)
        session.live_error = ""
    except core.TrapezeError as err:
        session.live_error = str(err)


def _photo_uv(context, session, xy):
    """The photo pixel under a click at region point ``xy``, or None (and the session says so) outside the photo."""
    m = region_map(context, session)
    uv = m.region_to_image(xy)
    if not m.inside_image(uv):
        session.message = "click inside the photo"
        return None
    return uv


# ----------------------------------------------------------------------------- a shape's corners


def click(context, session, xy, free: bool = False) -> None:
    """A click in MARK: the next corner of the shape being marked, snapped to the photo's corner near it (not
    with Alt); the shape is made when its last corner is clicked."""
    uv = _photo_uv(context, session, xy)
    if uv is None:
        return
    snap = snapping.snapped(_scene(context), session_photo(context, session), uv, free)
    label = session.marking.click(snap.uv if snap is not None else uv)
    if snap is not None:
        session.clicks[label] = (float(uv[0]), float(uv[1]))
        session.covs[label] = snap.cov
    else:
        session.clicks.pop(label, None)
        session.covs.pop(label, None)
    if free:
        session.free.add(label)
    else:
        session.free.discard(label)
    if session.marking.is_complete():
        commit_shape(context, session)


def commit_shape(context, session) -> None:
    """The shape being marked into the scene: the clicks as one undo step, then its snapped corners as another."""
    tz = _scene(context).trapeze
    mk = session.marking
    marks = mk.result()
    if session.shape_id:
        s = tz.shapes[session.shape_id]  # there: checked at each event
    else:
        kind = "PARALLELEPIPED" if session.tool_type == "BOX" else "TRAPEZIUM"
        s = scene_io.add_shape(tz, kind, mk.name, session.tool_type)
    # The clicks first, then (a step of its own, so that undo puts back the clicks) the snapped corners.
    clicked = {lab: session.clicks.get(lab, uv) for lab, uv in marks.items()}
    # A whole box is known now: its corners snap along its edges toward each other's clicks, as `trapeze snap`
    # snaps them, in place of each click's snap by its window alone.
    along = snapping.snapped_shape(_scene(context), session_photo(context, session), s.kind.lower(), clicked,
                                   session.free)
    if along is not None:
        for lab in clicked:
            if lab in along:
                marks[lab], session.clicks[lab], session.covs[lab] = along[lab].uv, clicked[lab], along[lab].cov
            elif lab in session.clicks:  # its edges are unclear from the whole shape: it stays where clicked
                marks[lab] = clicked[lab]
                session.clicks.pop(lab)
                session.covs.pop(lab, None)
    scene_io.set_marks(s, session.photo_id, clicked)
    for lab in marks:
        snapping.record_covariance(s, session.photo_id, lab, None)
    scene_io.invalidate(tz)
    push_undo(f"Trapeze: mark {s.name} in {session.photo_id}")
    if any(lab in session.clicks for lab in marks):
        scene_io.set_marks(s, session.photo_id, marks)
        for lab in marks:
            snapping.record_covariance(s, session.photo_id, lab, session.covs.get(lab))
        scene_io.invalidate(tz)
        push_undo(f"Trapeze: snap {s.name} to the corners in {session.photo_id}")
    session.clicks, session.covs, session.free = {}, {}, set()
    session.edits += 1
    session.message = f"marked '{s.name}' in '{session.photo_id}' (mark it in another photo to tie them)"
    session.marking, session.state, session.shape_id = None, "IDLE", ""


# ----------------------------------------------------------------------------- dragging


def marks_in_photo(context, session):
    """``[(shape id, mark index, (u, v))]`` of every mark in the session's photo."""
    out = []
    for s in _scene(context).trapeze.shapes:
        for i, m in enumerate(s.marks):
            if m.photo == session.photo_id:
                out.append((s.name, i, (m.co[0], m.co[1])))
    return out


def hit(context, session, xy):
    """``(shape id, mark index)`` of the mark under region point ``xy`` (within the hit radius), or None. A detected
    line's points between its ends (the detector's, every few pixels) are not grabbed: a press there is on the
    segment (a click drops it), its ends drag."""
    inner = detected_sets.inner_points(_scene(context).trapeze, session.photo_id)
    items = [it for it in marks_in_photo(context, session) if it[:2] not in inner]
    if not items:
        return None
    m = region_map(context, session)
    pts = m.image_to_region([uv for _, _, uv in items])
    i = marking.nearest_within(pts, xy, get_prefs(context).hit_radius_px)
    return None if i is None else items[i][:2]


def drag_start(context, session, hit, xy) -> None:
    shape_id, index = hit
    tz = _scene(context).trapeze
    mk = tz.shapes[shape_id].marks[index]
    session.drag = {
        "shape": shape_id,
        "index": index,
        "label": mk.label,
        "uv": list(get_exact(mk, "co")),
        "last_xy": xy,
        "orig_co": tuple(mk.co),
        "orig_exact": mk.exact,
        # moving the mark marks the result stale: put back with the mark, unless a live solve replaced the result
        "orig_stale": (tz.result_stale, tz.result_project),
        "snap": None,  # where a drop here would snap to (image pixels), or None
    }
    session.state = "DRAG"


def dragged_mark(context, session):
    """(shape, mark) being dragged, or None when a script or undo removed them since the drag started."""
    d = session.drag
    shape = _scene(context).trapeze.shapes.get(d["shape"])
    if shape is None or d["index"] >= len(shape.marks):
        return None
    mk = shape.marks[d["index"]]
    return (shape, mk) if (mk.photo, mk.label) == (session.photo_id, d["label"]) else None


def _moved(context, session, moving: dict, xy, precision: bool) -> None:
    """``moving`` (a drag's or a segment's ``uv`` and ``last_xy``) follows the mouse to ``xy``, inside the photo."""
    m = region_map(context, session)
    uv = m.dragged(moving["uv"], moving["last_xy"], xy, precision, get_prefs(context).precision_factor)
    uv = m.clamp(uv)
    moving["uv"], moving["last_xy"] = [float(uv[0]), float(uv[1])], xy


def drag_move(context, session, xy, precision: bool, free: bool = False) -> None:
    d = session.drag
    _moved(context, session, d, xy, precision)
    shape, mk = dragged_mark(context, session)  # there: checked at each event
    set_exact(mk, "co", (d["uv"][0], d["uv"][1]))
    # Where the mark would land if dropped here (the magnifier shows it); under 5 ms, so every move.
    snap = _drop_snap(context, session, shape, d, free)
    d["snap"] = None if snap is None else (float(snap.uv[0]), float(snap.uv[1]))
    if _scene(context).trapeze.live_solve:
        _live_solve(context, session)


def drag_commit(context, session, free: bool = False) -> None:
    d = session.drag
    shape, mk = dragged_mark(context, session)  # there: checked at each event
    session.drag, session.state = None, "IDLE"
    snapping.record_covariance(shape, session.photo_id, d["label"], None)
    scene_io.invalidate(_scene(context).trapeze)
    push_undo(f"Trapeze: move {d['label']} of {d['shape']}")
    # The drop first, then the snap as an undo step of its own (Ctrl+Z puts the mark back where it was dropped).
    snap = _drop_snap(context, session, shape, d, free)
    if snap is not None:
        set_exact(mk, "co", (float(snap.uv[0]), float(snap.uv[1])))
        snapping.record_covariance(shape, session.photo_id, d["label"], snap.cov)
        scene_io.invalidate(_scene(context).trapeze)
        onto = "the edge" if shape.kind == "LINES" else "the corner"
        push_undo(f"Trapeze: snap {d['label']} of {d['shape']} to {onto}")
    session.edits += 1


def _drop_snap(context, session, shape, d, free: bool):
    """Where the dragged mark `d` would snap if dropped now: a corner's onto the corner near it, a line's point
    across onto its line's edge (the line's direction from all its points, the dragged one where it is now)."""
    scene, photo = _scene(context), session_photo(context, session)
    if shape.kind != "LINES":  # along its edges toward the shape's other marks in the photo, when it has any
        return snapping.snapped(scene, photo, d["uv"], free, shape, session.photo_id, d["label"])
    numbers = scene_io.parse_line_label(d["label"])
    if numbers is None:  # not a line's point (a label a script set): Solve names it; no snap meanwhile
        return None
    line, point = numbers
    points = [list(p) for p in scene_io.lines_in_photo(shape, session.photo_id)[line]]
    points[point - 1] = d["uv"]
    return snapping.snapped_on_line(scene, photo, points, point - 1, free)


def drag_cancel(context, session) -> None:
    """The dragged mark back where the drag started (and the stored result's freshness with it)."""
    d = session.drag
    found = dragged_mark(context, session)
    session.drag, session.state = None, "IDLE"
    if found is None:  # removed meanwhile: nothing to put back
        return
    mk = found[1]
    mk.co = d["orig_co"]
    mk.exact = d["orig_exact"]
    tz = _scene(context).trapeze
    stale, answered = d["orig_stale"]
    if tz.result_project == answered:  # the mark is back where the stored result had it
        tz.result_stale = stale
    session.message = "put back"


# ----------------------------------------------------------------------------- lines


def _lines_set(context, session):
    """The set the next segment goes to, made now when there is none."""
    tz = _scene(context).trapeze
    s = tz.shapes.get(session.lines_set) if session.lines_set else None
    if s is None or s.kind != "LINES" or is_detected(s):  # hand segments never go into the detector's sets
        s = scene_io.add_shape(tz, "LINES", f"lines_{session.line_direction.lower()}", direction=session.line_direction)
        session.lines_set = s.name
    return s


def segment_start(context, session, xy) -> None:
    m = region_map(context, session)
    uv = m.region_to_image(xy)
    if not m.inside_image(uv):
        session.message = "start the segment inside the photo"
        return
    session.segment = {"start": [float(uv[0]), float(uv[1])], "uv": [float(uv[0]), float(uv[1])], "last_xy": xy,
                       "press_xy": xy, "under": segment_at(context, session, xy)}
    session.state = "SEGMENT"


def segment_move(context, session, xy, precision: bool) -> None:
    _moved(context, session, session.segment, xy, precision)


def _after_lines_edit(context, session, message: str, undo: str) -> None:
    """A finished segment or added point: the solve is out of date, one undo step, a live solve when on."""
    tz = _scene(context).trapeze
    scene_io.invalidate(tz)
    push_undo(undo)
    session.edits += 1
    session.message = message
    if tz.live_solve:
        _live_solve(context, session)


def segment_commit(context, session, free: bool = False) -> None:
    seg = session.segment
    session.segment, session.state = None, "IDLE"
    m = region_map(context, session)
    a, b = m.image_to_region([seg["start"], seg["uv"]])
    if float(np.hypot(*(b - a))) < MIN_SEGMENT_PX:
        session.message = "drag from one end of the edge to the other to mark a segment"
        return
    tz = _scene(context).trapeze
    under = detected_sets.under_hand_segment(tz, session.photo_id, seg["start"], seg["uv"])
    if under is not None and not free:
        _drawn_over_detected(context, session, under)
        return
    s = _lines_set(context, session)
    line = scene_io.add_line(s, session.photo_id, [seg["start"], seg["uv"]])
    message = f"marked line {line} of '{s.name}' in '{session.photo_id}'"
    undo = f"Trapeze: line {line} of {s.name}"
    if under is None:
        _snap_line_points(context, session, s, line, [1, 2], free, message, undo)
        return
    # Alt over a detected segment: the hand segment as drawn replaces it (the user placed that edge by hand: counted
    # once), a step of its own after the segment's (Ctrl+Z puts the detected segment back).
    name = s.name
    scene_io.invalidate(tz)
    push_undo(undo)
    detected_sets.remove_line(tz, under[0], session.photo_id, under[1])
    _after_lines_edit(context, session, f"{message}: replaces detected segment {under[1]} of '{under[0]}'",
                      f"Trapeze: line {line} of {name} replaces detected segment")


def _drawn_over_detected(context, session, under) -> None:
    """A hand segment (no Alt) drawn over detected line ``under`` is not added: the edge is already measured, and
    taking it out of its detected set into a hand one changes how the solve weighs it (bench/detected_snap.py: every
    replacement measured worse on York). Drawn with another axis's Lines tool than the detected set's, the detected
    line moves, points and covariances, to the detected set of that axis (one undo step); else nothing changes."""
    name, line, _ = under
    tz = _scene(context).trapeze
    direction = session.line_direction
    if direction not in ("X", "Y", "Z") or direction == tz.shapes[name].line_direction:
        session.message = f"matches detected segment {line} of '{name}': kept (the edge is already measured)"
        return
    detected_sets.move_line(tz, name, session.photo_id, line, direction)
    d = direction.lower()
    _after_lines_edit(context, session, f"moved detected segment {line} of '{name}' to {d} (drawn over it with "
                                        f"Lines {d})", f"Move detected segment to {d}")


# ----------------------------------------------------------------------------- detected segments


def segment_at(context, session, xy):
    """(set name, line number, whether detected) of the marked line under region point ``xy`` (within the hit
    radius of a piece between its points), or None."""
    pieces = marked_lines_in_photo(context, session)
    if not pieces:
        return None
    m = region_map(context, session)
    i = marking.nearest_segment_within([m.image_to_region(pq) for _s, _l, pq in pieces], xy,
                                       get_prefs(context).hit_radius_px)
    if i is None:
        return None
    name, line, _ = pieces[i]
    return name, line, is_detected(_scene(context).trapeze.shapes[name])


def detected_in_photo(context, session) -> bool:
    """Whether the session's photo has detected lines (the header then says how to edit them)."""
    return session_photo(context, session) is not None and detected_sets.has_detected(_scene(context).trapeze,
                                                                                      session.photo_id)


def _still_there(context, session, name: str, line: int) -> bool:
    s = _scene(context).trapeze.shapes.get(name)
    return s is not None and is_detected(s) and line in scene_io.lines_in_photo(s, session.photo_id)


def drop_segment(context, session, name: str, line: int) -> None:
    """A click on a detected segment: it leaves its set (the set too when it has no lines left), one undo step."""
    if not _still_there(context, session, name, line):
        session.message = "that detected segment is gone"
        return
    gone = detected_sets.remove_line(_scene(context).trapeze, name, session.photo_id, line)
    _after_lines_edit(context, session, f"dropped segment {line} of '{name}'" + (" (its set, now empty, removed)"
                                                                                 if gone else ""),
                      "Drop detected segment")


def move_segment(context, session, name: str, line: int) -> None:
    """A Shift+click on a detected segment: it moves to the detected set of the next direction (x, y, z, free, x),
    one undo step."""
    if not _still_there(context, session, name, line):
        session.message = "that detected segment is gone"
        return
    to, new_line, direction = detected_sets.move_line(_scene(context).trapeze, name, session.photo_id, line)
    d = direction.lower()
    _after_lines_edit(context, session, f"moved segment {line} of '{name}' to {d}: line {new_line} of '{to}'",
                      f"Move detected segment to {d}")


def _snap_line_points(context, session, s, line: int, numbers, free: bool, message: str, undo: str) -> None:
    """Finish a lines edit: the points `numbers` of line `line` of `s` snapped across onto the line's edge, as an
    undo step after the edit's own (Ctrl+Z puts them back where they were placed); each from the line as placed."""
    points = scene_io.lines_in_photo(s, session.photo_id)[line]
    snaps = {j: snapping.snapped_on_line(_scene(context), session_photo(context, session), points, j - 1, free)
             for j in numbers}
    snaps = {j: r for j, r in snaps.items() if r is not None}
    if not snaps:
        _after_lines_edit(context, session, message, undo)
        return
    scene_io.invalidate(_scene(context).trapeze)
    push_undo(undo)
    for mk in s.marks:
        if mk.photo == session.photo_id and scene_io.line_of(mk) == line:
            r = snaps.get(scene_io.parse_line_label(mk.label)[1])
            if r is not None:
                set_exact(mk, "co", (float(r.uv[0]), float(r.uv[1])))
                snapping.record_covariance(s, session.photo_id, mk.label, r.cov)
    _after_lines_edit(context, session, message + " (snapped onto the edge)",
                      f"Trapeze: snap line {line} of {s.name} onto the edge")


def marked_lines_in_photo(context, session):
    """``[(set name, line number, (p, q) in image pixels)]``: every piece between consecutive points of every marked
    line in the session's photo."""
    out = []
    for s in _scene(context).trapeze.shapes:
        if s.kind != "LINES":
            continue
        for line, pts in scene_io.lines_in_photo(s, session.photo_id).items():
            out += [(s.name, line, (p, q)) for p, q in zip(pts, pts[1:])]
    return out


def add_line_point(context, session, xy, free: bool = False) -> None:
    pieces = marked_lines_in_photo(context, session)
    m = region_map(context, session)
    i = marking.nearest_segment_within([m.image_to_region(pq) for _s, _l, pq in pieces], xy,
                                       get_prefs(context).hit_radius_px)
    if i is None:
        session.message = "Ctrl+click on a marked line to add a point to it"
        return
    name, line, _ = pieces[i]
    s = _scene(context).trapeze.shapes[name]
    label = scene_io.add_line_point(s, session.photo_id, line, m.region_to_image(xy))
    point = scene_io.parse_line_label(label)[1]
    snapping.shift_covariances(s, session.photo_id, line, point)  # the points after it were renumbered
    _snap_line_points(context, session, s, line, [point], free, f"added point {label} to '{name}'",
                      f"Trapeze: point {label} of {name}")


# ----------------------------------------------------------------------------- points


def point_to_mark(tz, session, point_id: str):
    """The point ``point_id`` when a click in the session's photo should mark it (a point not marked there)."""
    s = tz.shapes.get(point_id) if point_id else None
    if s is None or s.kind != "POINT" or s.marks_in(session.photo_id):
        return None
    return s


def point_click(context, session, xy, free: bool = False) -> None:
    uv = _photo_uv(context, session, xy)
    if uv is None:
        return
    tz = _scene(context).trapeze
    s = point_to_mark(tz, session, session.point_id)
    if s is None:
        s = scene_io.add_shape(tz, "POINT", "point")
    else:
        tz.active_shape = list(tz.shapes).index(s)
    session.point_id = s.name
    label = POINT_LABEL
    # The click first, then (a step of its own, so that undo puts back the click) the snapped position.
    scene_io.set_marks(s, session.photo_id, {label: (float(uv[0]), float(uv[1]))})
    snapping.record_covariance(s, session.photo_id, label, None)
    scene_io.invalidate(tz)
    push_undo(f"Trapeze: mark {s.name} in {session.photo_id}")
    snap = snapping.snapped(_scene(context), session_photo(context, session), uv, free)
    if snap is not None:
        scene_io.set_marks(s, session.photo_id, {label: (float(snap.uv[0]), float(snap.uv[1]))})
        snapping.record_covariance(s, session.photo_id, label, snap.cov)
        scene_io.invalidate(tz)
        push_undo(f"Trapeze: snap {s.name} to the corner in {session.photo_id}")
    session.edits += 1
    n = len(s.photos_marked())
    session.message = (f"marked '{s.name}' in '{session.photo_id}' ({n} photo{'s' if n != 1 else ''}"
                       + ("; mark it in another photo, or put it on a face in the sidebar)" if n == 1 else ")"))
    if tz.live_solve:
        _live_solve(context, session)


# ----------------------------------------------------------------------------- faces


def face_ref_of_mark(shape, label: str) -> str | None:
    """What a face names a clicked mark by: a point's id, a box corner's "box:ijk"; None for other marks."""
    if shape.kind == "POINT":
        return shape.name
    if shape.kind == "PARALLELEPIPED":
        return f"{shape.name}:{label}"
    return None


def face_click(context, session, xy) -> None:
    found = hit(context, session, xy)
    if found is None:
        session.message = "click the mark of a point or of a box corner"
        return
    s = _scene(context).trapeze.shapes[found[0]]
    ref = face_ref_of_mark(s, s.marks[found[1]].label)
    if ref is None:
        session.message = f"'{s.name}' is a {s.kind.lower()}: a face joins points and box corners"
    elif len(session.face_refs) >= 3 and ref == session.face_refs[0]:
        face_commit(context, session)  # back at the first corner: the face is closed
    elif ref in session.face_refs:
        session.message = f"{ref} is in the face already"
    else:
        session.face_refs.append(ref)


def face_commit(context, session) -> None:
    refs = session.face_refs
    if len(refs) < 3:
        session.message = f"a face needs three corners or more ({len(refs)} so far)"
        return
    tz = _scene(context).trapeze
    s = scene_io.add_shape(tz, "FACE", "face")
    scene_io.set_face_points(s, refs)
    scene_io.invalidate(tz)
    push_undo(f"Trapeze: face {s.name}")
    session.face_refs = []
    session.edits += 1
    session.message = f"made face '{s.name}' of {len(refs)} corners (Build Scene makes it a mesh)"
    if tz.live_solve:
        _live_solve(context, session)
