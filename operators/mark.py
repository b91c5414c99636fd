"""The marking tool (``trapeze.mark``): a modal operator in the 3D view's camera view.

Everything here is plain logic on the scene's data, driven by events; the
maths (camera view <-> image pixels, hit testing, which corner next, box
guide) is ``core.tool.marking`` and the drawing is ``addon.overlay`` /
``addon.draw_gpu``. The operator's ``invoke``/``modal``/``cancel`` only call
:func:`start`, :func:`handle` and :func:`finish`, which take the operator
(or any object with its properties), the context and the event, so tests
drive the tool with stand-in objects.

States: ``MARK`` (clicking the corners of one shape), ``IDLE`` (the tool is
on; drag marks, N for another shape, Esc to leave), ``DRAG`` (a mark
follows the mouse; Shift slows it down for precision) and, for the Lines
tool, ``SEGMENT`` (a segment being drawn: pressed at one end, released at
the other). Each finished shape, segment, added point and drag is one undo
step (``ed.undo_push``); the operator itself has no UNDO flag so that a
session of several edits is not one step.

Snapping (``addon.snapping``, on by default when the photo's image is
loaded): a click, and a dragged mark when it is dropped, moves onto the
photo's corner near it; Alt places it where it is. The magnifier shows the
snapped position while dragging. Snapping is an undo step of its own after
the clicks' (or the drop's), so Ctrl+Z puts back where the mouse was.
A Lines segment's end points, a point added to a line and a dragged point
of a line snap across onto the edge the line lies on (along its normal
only: never to a corner), as their own undo step too; Alt places them where
the mouse is.
"""

from __future__ import annotations

import bpy
import numpy as np
from bpy.props import EnumProperty, StringProperty

from .. import core
from ..addon import camera_view, overlay, scene_io, snapping
from ..addon.preferences import get_prefs
from ..addon.properties import LINE_DIRECTIONS, get_exact, set_exact
from ..core.tool import marking
from ..core.model.project_model import POINT_LABEL
from .solve import solve_scene

#: Shape types the tool creates; EDIT only drags existing marks.
TOOL_TYPES = [
    ("BOX", "Box", "Mark a new box (parallelepiped) by its visible corners"),
    ("TRAPEZIUM", "Trapezium", "Mark a new trapezium: four corners in order round the shape"),
    ("RECTANGLE", "Rectangle", "Mark a new rectangle: four corners in order round it"),
    ("PARALLELOGRAM", "Parallelogram", "Mark a new parallelogram"),
    ("RHOMBUS", "Rhombus", "Mark a new rhombus"),
    ("SQUARE", "Square", "Mark a new square"),
    ("LINES", "Lines", "Mark parallel lines: drag along an edge for a segment (the direction in the tool's settings)"),
    ("POINT", "Point", "Mark points: click one in a photo, then in others (its epipolar line there guides the click)"),
    ("FACE", "Face", "Join points and box corners into a face: click their marks in order, Enter to close"),
    ("EDIT", "Edit Marks", "Only drag existing marks"),
]

#: The directions the Lines tool marks (an edge-tied set is made in the sidebar, then marked with this tool).
LINE_TOOL_DIRECTIONS = [item for item in LINE_DIRECTIONS if item[0] != "EDGE"]
#: A segment shorter than this (region pixels) is a click, not a segment: nothing is marked.
MIN_SEGMENT_PX = 4.0

#: Events that move the view: always handed on to Blender (the user's own keys).
NAVIGATION = {
    "MIDDLEMOUSE", "WHEELUPMOUSE", "WHEELDOWNMOUSE", "WHEELINMOUSE", "WHEELOUTMOUSE",
    "TRACKPADPAN", "TRACKPADZOOM", "MOUSEROTATE", "MOUSESMARTZOOM",
    "NUMPAD_PLUS", "NUMPAD_MINUS", "NUMPAD_PERIOD", "HOME",
    "NUMPAD_0", "NUMPAD_1", "NUMPAD_2", "NUMPAD_3", "NUMPAD_4", "NUMPAD_5", "NUMPAD_6",
    "NUMPAD_7", "NUMPAD_8", "NUMPAD_9",
    "TIMER", "TIMER_REPORT", "TIMERREGION", "WINDOW_DEACTIVATE",
}

def push_undo(message: str) -> None:
    """One undo step (a finished shape or drag)."""
    try:
        bpy.ops.ed.undo_push(message=message)
    except RuntimeError:  # no window (a test's stand-in context): nothing to push to
        pass


class Session:
    """The tool's state between events."""

    def __init__(self, scene, photo_id: str, tool_type: str):
        self.scene_name = scene.name
        self.photo_id = photo_id
        self.tool_type = tool_type  # the kind of new shape N makes
        self.state = "IDLE"
        self.marking: marking.ShapeMarking | None = None
        self.shape_id = ""  # the existing shape being marked ('' for a new one)
        self.drag: dict | None = None
        self.clicks: dict = {}  # label -> where a corner of the shape being marked was clicked, when it snapped
        self.covs: dict = {}  # label -> that snap's covariance
        self.free: set = set()  # labels of the shape being marked placed with Alt (never snapped)
        self.hover = None  # (shape id, mark index)
        self.mouse = (0.0, 0.0)
        self.message = ""
        self.edits = 0
        self.live_error = ""
        self.region = None  # the 3D view's WINDOW region, where marks are
        self.line_direction = "X"  # the Lines tool: the direction of the sets it marks
        self.lines_set = ""  # the Lines tool: the set new segments go to ('' : a new one at the next segment)
        self.segment: dict | None = None  # the segment being drawn: {"start": uv, "uv": uv, "last_xy": xy}
        self.point_id = ""  # the Point tool: the point a click marks when it is not yet marked in this photo
        self.face_refs: list = []  # the Face tool: the corners clicked so far (point ids, "box:ijk")

    # what the overlay and tests look at
    def header(self) -> str:
        if self.state == "MARK" and self.marking is not None:
            text = self.marking.prompt()
        elif self.state == "DRAG":
            text = f"Moving {self.drag['label']} of '{self.drag['shape']}': Shift precision, release to drop, Esc/right-click put back"
        elif self.state == "SEGMENT":
            text = "Segment: release at the other end of the edge (Shift: precision), Esc/right-click cancel"
        elif self.tool_type == "LINES":
            into = f"'{self.lines_set}'" if self.lines_set else "a new set"
            text = (
                f"Lines {self.line_direction.lower()} into {into}, photo '{self.photo_id}': drag along an edge to mark "
                "a segment (Shift: precision); Ctrl+click a marked line to add a point on it; drag a point to move "
                "it; N new set; Esc/right-click leave"
            )
        elif self.tool_type == "FACE":
            text = (
                f"Face, photo '{self.photo_id}': click the marks of points and box corners in order round the face "
                f"({len(self.face_refs)} so far); Enter or a click on the first closes it (three or more); "
                "Backspace takes back the last; Esc cancels, again leaves"
            )
        elif self.tool_type == "POINT":
            into = f"point '{self.point_id}'" if self.point_id else "a new point"
            text = (
                f"Point, photo '{self.photo_id}': click to mark {into} (on its epipolar line when it is marked in a "
                "solved photo; Alt: no snapping); drag a mark to move it; N new point; Esc/right-click leave"
            )
        else:
            text = (
                f"Trapeze, photo '{self.photo_id}': drag a mark to move it (Shift: precision); "
                f"N new {self.tool_type.lower() if self.tool_type != 'EDIT' else 'shape'}; Esc/right-click leave"
            )
        if self.message:
            text = f"{self.message} | {text}"
        if self.live_error:
            text = f"{text} | live solve: {self.live_error}"
        return text


def _scene(context):
    return context.scene


def _photo(context, session):
    return _scene(context).trapeze.photos.get(session.photo_id)


def region_map(context, session) -> marking.ImageRegionMap:
    region = session.region or context.region
    return camera_view.image_region_map(_scene(context), region, context.space_data.region_3d, _photo(context, session))


def _main_region(context):
    """The 3D view's WINDOW region (the tool may be started from the sidebar, another region)."""
    region = context.region
    if getattr(region, "type", "WINDOW") == "WINDOW":
        return region
    for r in context.area.regions:
        if r.type == "WINDOW":
            return r
    return region


def _event_xy(event, region):
    """Mouse position in ``region``'s pixels, whichever region the event came through."""
    if hasattr(event, "mouse_x") and hasattr(region, "x"):
        return float(event.mouse_x - region.x), float(event.mouse_y - region.y)
    return float(event.mouse_region_x), float(event.mouse_region_y)


def _kind_of(tool_type: str) -> str:
    return "parallelepiped" if tool_type == "BOX" else "trapezium"


def _new_marking(context, session, tool_type: str, shape_id: str = ""):
    tz = _scene(context).trapeze
    if shape_id:
        s = tz.shapes[shape_id]
        kind = "parallelepiped" if s.kind == "PARALLELEPIPED" else "trapezium"
        others = [p for p in s.photos_marked() if p != session.photo_id]
        six = any(len(s.marks_in(p)) >= 6 for p in others)
        session.marking = marking.ShapeMarking(
            kind=kind, name=shape_id, photo=session.photo_id, existing=bool(others), other_photo_has_six=six
        )
    else:
        base = "box" if tool_type == "BOX" else tool_type.lower()
        session.marking = marking.ShapeMarking(
            kind=_kind_of(tool_type), name=scene_io.unique_id(base, {s.name for s in tz.shapes}), photo=session.photo_id
        )
    session.shape_id = shape_id
    session.state = "MARK"


def _set_header(context, session) -> None:
    area = getattr(context, "area", None)
    if area is not None:
        area.header_text_set(session.header())
        area.tag_redraw()


# ----------------------------------------------------------------------------- entry points


def start(op, context, event) -> set[str]:
    area = getattr(context, "area", None)
    if area is None or area.type != "VIEW_3D" or context.region is None:
        op.report({"ERROR"}, "the Mark tool works in a 3D view: run it from the 3D view's Trapeze sidebar")
        return {"CANCELLED"}
    scene = _scene(context)
    tz = scene.trapeze
    p = tz.active()
    if p is None:
        op.report({"ERROR"}, "no active photo: add a photo or pick one in the Trapeze sidebar")
        return {"CANCELLED"}
    if camera_view.camera_missing(p):
        op.report({"ERROR"}, _lost_camera(p))
        return {"CANCELLED"}
    if op.shape and tz.shapes.get(op.shape) is None:
        op.report({"ERROR"}, f"no shape {op.shape!r} to mark: pick one in the sidebar")
        return {"CANCELLED"}
    # Look through the photo's camera (the tool works in camera view).
    camera_view.activate_photo(scene, tz.active_photo)
    rv3d = context.space_data.region_3d
    if rv3d.view_perspective != "CAMERA":
        rv3d.view_perspective = "CAMERA"
    session = Session(scene, p.name, op.shape_type)
    session.region = _main_region(context)
    existing = tz.shapes.get(op.shape) if op.shape else None
    if existing is not None and existing.kind == "LINES":
        _start_lines(session, tz, existing.line_direction, existing.name)
    elif existing is not None and existing.kind == "POINT":
        _start_point(session, tz, existing.name)
    elif op.shape_type == "POINT":
        _start_point(session, tz)
    elif op.shape_type == "FACE":
        session.tool_type = "FACE"
    elif op.shape:
        _new_marking(context, session, op.shape_type, op.shape)
    elif op.shape_type == "LINES":
        _start_lines(session, tz, getattr(op, "line_direction", "X"))
    elif op.shape_type != "EDIT":
        _new_marking(context, session, op.shape_type)
    op._session = session
    overlay.begin_session(session)
    context.window_manager.modal_handler_add(op)
    _set_header(context, session)
    return {"RUNNING_MODAL"}


def _lost_camera(p) -> str:
    ob = p.object
    what = ("its camera object was deleted" if ob is None or (ob.type == "CAMERA" and not ob.users_scene)
            else f"it shows through {ob.name!r}, a {ob.type.lower()}, not a camera")
    return (f"photo {p.name!r}: {what}, so the Mark tool cannot map clicks onto it: press Restore Photo Camera in "
            "the Trapeze sidebar (or point the photo at its camera)")


def _check_session(op, context, session) -> bool:
    """What a script or undo may have changed under the running tool, mended before the event is handled:
    the photo's camera gone (the tool stops, saying why), the dragged mark's shape or the shape being marked
    removed (that edit is dropped, saying so). False when the tool stopped."""
    photo = _photo(context, session)
    if photo is not None and camera_view.camera_missing(photo):
        report = getattr(op, "report", None)
        if report is not None:
            report({"WARNING"}, _lost_camera(photo))
        return False
    if session.drag is not None and _dragged_mark(context, session) is None:
        session.drag, session.state = None, "IDLE"
        session.message = "the dragged mark's shape was removed"
    if session.state == "MARK" and session.shape_id and _scene(context).trapeze.shapes.get(session.shape_id) is None:
        session.marking, session.state, session.shape_id = None, "IDLE", ""
        session.message = "the shape being marked was removed"
    return True


def finish(op, context) -> set[str]:
    session = getattr(op, "_session", None)
    if session is not None and session.drag is not None:
        _drag_cancel(context, session)
    if session is not None:
        session.segment = None
        overlay.end_session(session)
    area = getattr(context, "area", None)
    if area is not None:
        area.header_text_set(None)
        area.tag_redraw()
    return {"FINISHED"} if session is not None and session.edits else {"CANCELLED"}


def is_action(session, etype: str, value: str) -> bool:
    """Whether an event does something in the tool's current state (and so
    replaces its last message). A key's or button's own release (Esc's, after
    "cancelled 'box'"), a modifier, an unbound key or a mouse move do not:
    a message stays on screen until the next meaningful action."""
    if etype == "LEFTMOUSE":
        return value == "PRESS" or (value == "RELEASE" and session.state in ("DRAG", "SEGMENT"))
    if value != "PRESS":
        return False
    if etype in {"ESC", "RIGHTMOUSE", "RET", "NUMPAD_ENTER"}:
        return True
    if etype in {"S", "BACK_SPACE"}:
        return session.state == "MARK" or (etype == "BACK_SPACE" and session.tool_type == "FACE")
    if etype == "N":
        return session.state == "IDLE"
    return False


def handle(op, context, event) -> set[str]:
    session: Session = op._session
    etype, value = event.type, event.value
    if etype in NAVIGATION or etype.startswith("NDOF_"):
        return {"PASS_THROUGH"}
    if _photo(context, session) is None or not _check_session(op, context, session):  # removed (undo), or no camera
        return finish(op, context)
    region = session.region or context.region
    xy = _event_xy(event, region)
    inside = 0 <= xy[0] <= region.width and 0 <= xy[1] <= region.height
    session.mouse = xy
    if etype in {"MOUSEMOVE", "INBETWEEN_MOUSEMOVE"}:
        if session.state == "DRAG":
            _drag_move(context, session, xy, bool(event.shift), _free(event))
        elif session.state == "SEGMENT":
            _segment_move(context, session, xy, bool(event.shift))
        else:
            session.hover = _hit(context, session, xy) if session.state == "IDLE" else None
        _set_header(context, session)
        return {"RUNNING_MODAL"}
    if not inside and session.state not in ("DRAG", "SEGMENT") and etype in {"LEFTMOUSE", "RIGHTMOUSE"}:
        return {"PASS_THROUGH"}  # the sidebar, the header: Blender's
    if is_action(session, etype, value):
        session.message = ""  # the last message stays until the user does something
    if etype == "LEFTMOUSE":
        if value == "PRESS":
            if session.state == "MARK":
                _click(context, session, xy, _free(event))
            elif session.state == "IDLE" and session.tool_type == "FACE":
                _face_click(context, session, xy)
            elif session.state == "IDLE" and session.tool_type == "LINES" and getattr(event, "ctrl", False):
                _add_line_point(context, session, xy, _free(event))
            elif session.state == "IDLE":
                hit = _hit(context, session, xy)
                if hit is not None:
                    _drag_start(context, session, hit, xy)
                elif session.tool_type == "LINES":
                    _segment_start(context, session, xy)
                elif session.tool_type == "POINT":
                    _point_click(context, session, xy, _free(event))
        elif value == "RELEASE" and session.state == "DRAG":
            _drag_commit(context, session, _free(event))
        elif value == "RELEASE" and session.state == "SEGMENT":
            _segment_move(context, session, xy, bool(event.shift))
            _segment_commit(context, session, _free(event))
    elif value != "PRESS":
        pass
    elif etype in {"ESC", "RIGHTMOUSE"}:
        if session.state == "DRAG":
            _drag_cancel(context, session)
        elif session.state == "SEGMENT":
            session.segment, session.state = None, "IDLE"
            session.message = "cancelled the segment"
        elif session.state == "MARK":
            name = session.marking.name
            session.marking, session.state = None, "IDLE"
            session.message = f"cancelled '{name}'"
        elif session.face_refs:
            session.face_refs = []
            session.message = "cancelled the face"
        else:
            return finish(op, context)
    elif etype in {"RET", "NUMPAD_ENTER"}:
        if session.state == "MARK":
            if session.marking.can_finish():
                _commit_shape(context, session)
            else:
                session.message = "not enough corners yet"
        elif session.face_refs:
            _face_commit(context, session)
        elif session.state == "IDLE":
            return finish(op, context)
    elif etype == "S" and session.state == "MARK":
        if session.marking.skip() is None:
            session.message = "this corner cannot be skipped"
        elif session.marking.is_complete():
            _commit_shape(context, session)
    elif etype == "BACK_SPACE" and session.state == "MARK":
        session.marking.undo_last()
    elif etype == "BACK_SPACE" and session.tool_type == "FACE" and session.face_refs:
        session.face_refs.pop()
    elif etype == "N" and session.state == "IDLE" and session.tool_type == "POINT":
        session.point_id = ""
        session.message = "the next click marks a new point"
    elif etype == "N" and session.state == "IDLE" and session.tool_type == "LINES":
        session.lines_set = ""
        session.message = "the next segment starts a new set"
    elif etype == "N" and session.state == "IDLE":
        _new_marking(context, session, session.tool_type if session.tool_type != "EDIT" else "BOX")
    _set_header(context, session)
    return {"RUNNING_MODAL"}


# ----------------------------------------------------------------------------- marking


def _free(event) -> bool:
    """Alt held: place the mark where the mouse is, without snapping."""
    return bool(getattr(event, "alt", False))


def _photo_uv(context, session, xy):
    """The photo pixel under a click at region point ``xy``, or None (and the session says so) outside the photo."""
    m = region_map(context, session)
    uv = m.region_to_image(xy)
    if not m.inside_image(uv):
        session.message = "click inside the photo"
        return None
    return uv


def _click(context, session, xy, free: bool = False) -> None:
    uv = _photo_uv(context, session, xy)
    if uv is None:
        return
    snap = snapping.snapped(_scene(context), _photo(context, session), uv, free)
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
        _commit_shape(context, session)


def _commit_shape(context, session) -> None:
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
    along = snapping.snapped_shape(_scene(context), _photo(context, session), s.kind.lower(), clicked, session.free)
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


def _hit(context, session, xy):
    items = marks_in_photo(context, session)
    if not items:
        return None
    m = region_map(context, session)
    pts = m.image_to_region([uv for _, _, uv in items])
    i = marking.nearest_within(pts, xy, get_prefs(context).hit_radius_px)
    return None if i is None else items[i][:2]


def _drag_start(context, session, hit, xy) -> None:
    shape_id, index = hit
    mk = _scene(context).trapeze.shapes[shape_id].marks[index]
    session.drag = {
        "shape": shape_id,
        "index": index,
        "label": mk.label,
        "uv": list(get_exact(mk, "co")),
        "last_xy": xy,
        "orig_co": tuple(mk.co),
        "orig_exact": mk.exact,
        # moving the mark marks the result stale: put back with the mark, unless a live solve replaced the result
        "orig_stale": (_scene(context).trapeze.result_stale, _scene(context).trapeze.result_project),
        "snap": None,  # where a drop here would snap to (image pixels), or None
    }
    session.state = "DRAG"


def _dragged_mark(context, session):
    """(shape, mark) being dragged, or None when a script or undo removed them since the drag started."""
    d = session.drag
    shape = _scene(context).trapeze.shapes.get(d["shape"])
    if shape is None or d["index"] >= len(shape.marks):
        return None
    mk = shape.marks[d["index"]]
    return (shape, mk) if (mk.photo, mk.label) == (session.photo_id, d["label"]) else None


def _drag_move(context, session, xy, precision: bool, free: bool = False) -> None:
    d = session.drag
    m = region_map(context, session)
    uv = m.dragged(d["uv"], d["last_xy"], xy, precision, get_prefs(context).precision_factor)
    uv = m.clamp(uv)
    d["uv"], d["last_xy"] = [float(uv[0]), float(uv[1])], xy
    shape, mk = _dragged_mark(context, session)  # there: checked at each event
    set_exact(mk, "co", (d["uv"][0], d["uv"][1]))
    # Where the mark would land if dropped here (the magnifier shows it); under 5 ms, so every move.
    snap = _drop_snap(context, session, shape, d, free)
    d["snap"] = None if snap is None else (float(snap.uv[0]), float(snap.uv[1]))
    tz = _scene(context).trapeze
    if tz.live_solve:
        _live_solve(context, session)


def _live_solve(context, session) -> None:
    try:
        solve_scene(_scene(context), refine=True, uncertainty=False, warm=True)
        session.live_error = ""
    except core.TrapezeError as err:
        session.live_error = str(err)


def _drag_commit(context, session, free: bool = False) -> None:
    d = session.drag
    shape, mk = _dragged_mark(context, session)  # there: checked at each event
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
    scene, photo = _scene(context), _photo(context, session)
    if shape.kind != "LINES":  # along its edges toward the shape's other marks in the photo, when it has any
        return snapping.snapped(scene, photo, d["uv"], free, shape, session.photo_id, d["label"])
    numbers = scene_io.parse_line_label(d["label"])
    if numbers is None:  # not a line's point (a label a script set): Solve names it; no snap meanwhile
        return None
    line, point = numbers
    points = [list(p) for p in scene_io.lines_in_photo(shape, session.photo_id)[line]]
    points[point - 1] = d["uv"]
    return snapping.snapped_on_line(scene, photo, points, point - 1, free)


def _drag_cancel(context, session) -> None:
    d = session.drag
    found = _dragged_mark(context, session)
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


def _start_lines(session, tz, direction: str, set_name: str = "") -> None:
    """The Lines tool: segments go to ``set_name``, else to the first set of ``direction`` (an axis), else to a
    new one made at the first segment (a free direction: always a new set, as each free set is its own)."""
    session.tool_type, session.line_direction = "LINES", direction
    if not set_name and direction not in ("FREE", "EDGE"):
        set_name = next((s.name for s in tz.shapes if s.kind == "LINES" and s.line_direction == direction), "")
    session.lines_set = set_name


def _lines_set(context, session):
    """The set the next segment goes to, made now when there is none."""
    tz = _scene(context).trapeze
    s = tz.shapes.get(session.lines_set) if session.lines_set else None
    if s is None or s.kind != "LINES":
        s = scene_io.add_shape(tz, "LINES", f"lines_{session.line_direction.lower()}", direction=session.line_direction)
        session.lines_set = s.name
    return s


def _segment_start(context, session, xy) -> None:
    m = region_map(context, session)
    uv = m.region_to_image(xy)
    if not m.inside_image(uv):
        session.message = "start the segment inside the photo"
        return
    session.segment = {"start": [float(uv[0]), float(uv[1])], "uv": [float(uv[0]), float(uv[1])], "last_xy": xy}
    session.state = "SEGMENT"


def _segment_move(context, session, xy, precision: bool) -> None:
    seg = session.segment
    m = region_map(context, session)
    uv = m.dragged(seg["uv"], seg["last_xy"], xy, precision, get_prefs(context).precision_factor)
    uv = m.clamp(uv)
    seg["uv"], seg["last_xy"] = [float(uv[0]), float(uv[1])], xy


def _after_lines_edit(context, session, message: str, undo: str) -> None:
    """A finished segment or added point: the solve is out of date, one undo step, a live solve when on."""
    tz = _scene(context).trapeze
    scene_io.invalidate(tz)
    push_undo(undo)
    session.edits += 1
    session.message = message
    if tz.live_solve:
        _live_solve(context, session)


def _segment_commit(context, session, free: bool = False) -> None:
    seg = session.segment
    session.segment, session.state = None, "IDLE"
    m = region_map(context, session)
    a, b = m.image_to_region([seg["start"], seg["uv"]])
    if float(np.hypot(*(b - a))) < MIN_SEGMENT_PX:
        session.message = "drag from one end of the edge to the other to mark a segment"
        return
    s = _lines_set(context, session)
    line = scene_io.add_line(s, session.photo_id, [seg["start"], seg["uv"]])
    message = f"marked line {line} of '{s.name}' in '{session.photo_id}'"
    _snap_line_points(context, session, s, line, [1, 2], free, message, f"Trapeze: line {line} of {s.name}")


def _snap_line_points(context, session, s, line: int, numbers, free: bool, message: str, undo: str) -> None:
    """Finish a lines edit: the points `numbers` of line `line` of `s` snapped across onto the line's edge, as an
    undo step after the edit's own (Ctrl+Z puts them back where they were placed); each from the line as placed."""
    points = scene_io.lines_in_photo(s, session.photo_id)[line]
    snaps = {j: snapping.snapped_on_line(_scene(context), _photo(context, session), points, j - 1, free)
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


def _add_line_point(context, session, xy, free: bool = False) -> None:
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


def _start_point(session, tz, point_id: str = "") -> None:
    """The Point tool: a click marks ``point_id``, else the active point when it is marked in other photos but
    not in this one (its second photo, guided by its epipolar line), else a new point."""
    session.tool_type = "POINT"
    if not point_id and 0 <= tz.active_shape < len(tz.shapes):
        point_id = tz.shapes[tz.active_shape].name
    session.point_id = point_id if _point_to_mark(tz, session, point_id) is not None else ""


def _point_to_mark(tz, session, point_id: str):
    """The point ``point_id`` when a click in the session's photo should mark it (a point not marked there)."""
    s = tz.shapes.get(point_id) if point_id else None
    if s is None or s.kind != "POINT" or s.marks_in(session.photo_id):
        return None
    return s


def _point_click(context, session, xy, free: bool = False) -> None:
    uv = _photo_uv(context, session, xy)
    if uv is None:
        return
    tz = _scene(context).trapeze
    s = _point_to_mark(tz, session, session.point_id)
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
    snap = snapping.snapped(_scene(context), _photo(context, session), uv, free)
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


def _face_click(context, session, xy) -> None:
    hit = _hit(context, session, xy)
    if hit is None:
        session.message = "click the mark of a point or of a box corner"
        return
    s = _scene(context).trapeze.shapes[hit[0]]
    ref = face_ref_of_mark(s, s.marks[hit[1]].label)
    if ref is None:
        session.message = f"'{s.name}' is a {s.kind.lower()}: a face joins points and box corners"
    elif len(session.face_refs) >= 3 and ref == session.face_refs[0]:
        _face_commit(context, session)  # back at the first corner: the face is closed
    elif ref in session.face_refs:
        session.message = f"{ref} is in the face already"
    else:
        session.face_refs.append(ref)


def _face_commit(context, session) -> None:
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


# ----------------------------------------------------------------------------- the operator


class TRAPEZE_OT_mark(bpy.types.Operator):
    """Mark shapes on the active photo in camera view: click corners, drag marks (Shift: precision)"""

    bl_idname = "trapeze.mark"
    bl_label = "Mark"
    bl_options = {"REGISTER", "BLOCKING"}

    shape_type: EnumProperty(name="New shape", items=TOOL_TYPES, default="BOX")
    shape: StringProperty(name="Existing shape", description="Mark this existing shape in the active photo")
    line_direction: EnumProperty(name="Direction", items=LINE_TOOL_DIRECTIONS, default="X",
                                 description="The Lines tool: the direction of the lines it marks")

    @classmethod
    def poll(cls, context):
        area = context.area
        if area is None or area.type != "VIEW_3D":
            cls.poll_message_set("Works in a 3D view")
            return False
        p = context.scene.trapeze.active()
        if p is None:
            cls.poll_message_set("Add a photo or pick one first")
            return False
        if camera_view.camera_missing(p):
            cls.poll_message_set("The photo has lost its camera: press Restore Photo Camera first")
            return False
        return True

    def invoke(self, context, event) -> set[str]:
        return start(self, context, event)

    def modal(self, context, event) -> set[str]:
        return handle(self, context, event)

    def cancel(self, context) -> None:
        finish(self, context)


CLASSES = (TRAPEZE_OT_mark,)

# Each module registers its own classes (in order; unregistered in reverse).
register, unregister = bpy.utils.register_classes_factory(CLASSES)
