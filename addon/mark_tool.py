"""The marking tool's states and what each action does in each (the ``trapeze.mark`` operator's logic).

The operator (``operators/mark.py``) only translates: Blender's events into
a :class:`ToolEvent` (its keymap: which key is which action, the mouse in the
region's pixels), and ``invoke``/``modal``/``cancel`` into :func:`start`,
:func:`handle` and :func:`finish`. These take the context and the tool's
:class:`Session`, so tests drive the tool with stand-in objects. What an
action does to the scene (marks, undo steps, snaps, a live solve) is
``addon.mark_edits``; the maths (camera view <-> image pixels, hit testing,
which corner next, box guide) is ``core.tool.marking``, and the drawing is
``addon.overlay`` / ``addon.draw_gpu``.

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

Detected lines (Detect Lines' sets) in the Lines tool: a click (press and
release within ``core.tool.segments.CLICK_PX``) on a detected segment drops
it, Shift+click moves it to the detected set of the next direction (x, y, z,
free, x), each one undo step; a press on one that is then dragged draws a
hand segment, and a press on one of its points drags the point. A hand
segment drawn on a detected one (within 2 px and 2 degrees) is not added: the
detected one is kept as it is (drawn with the Lines tool of its set's
direction, or free/edge: nothing changes), or moved, points and covariances,
to the detected set of the tool's axis (one undo step). With Alt the segment
goes in as drawn and the detected one leaves its set (the edge counted once),
as an undo step of its own after the segment's. Hand segments always go to a
hand-marked set.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..core.tool import marking, segments
from . import camera_view, mark_edits, overlay, scene_io
from .detection import is_detected

#: The actions a :class:`ToolEvent` carries (the operator's keymap names them).
MOVE, PRESS, RELEASE, CANCEL, FINISH, SKIP, BACK, NEW = (
    "MOVE", "PRESS", "RELEASE", "CANCEL", "FINISH", "SKIP", "BACK", "NEW")


@dataclass(frozen=True)
class ToolEvent:
    """One of Blender's events as the tool sees it."""

    action: str  # MOVE, PRESS (left button), RELEASE (left button), CANCEL, FINISH, SKIP, BACK, NEW; "" for none
    xy: tuple  # the mouse in the tool region's pixels
    shift: bool = False  # precision while dragging
    ctrl: bool = False  # the Lines tool: a click adds a point to a marked line
    alt: bool = False  # place where the mouse is: no snapping
    button: bool = False  # a mouse button (left or right): outside the region it is Blender's (the sidebar's...)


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
        self.hover_segment = None  # the Lines tool: (set name, line number) of the detected segment under the mouse
        self.detected_here = False  # the Lines tool: the photo has detected segments (the header says what to do)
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
        else:
            text = self._idle_header()
        if self.message:
            text = f"{self.message} | {text}"
        if self.live_error:
            text = f"{text} | live solve: {self.live_error}"
        return text

    def _idle_header(self) -> str:
        if self.tool_type == "LINES":
            into = f"'{self.lines_set}'" if self.lines_set else "a new set"
            detected = ("click a detected segment to drop it, Shift+click to change its direction (x, y, z, free); "
                        if self.detected_here else "")
            return (
                f"Lines {self.line_direction.lower()} into {into}, photo '{self.photo_id}': drag along an edge to mark "
                "a segment (Shift: precision); Ctrl+click a marked line to add a point on it; drag a point to move "
                f"it; {detected}N new set; Esc/right-click leave"
            )
        if self.tool_type == "FACE":
            return (
                f"Face, photo '{self.photo_id}': click the marks of points and box corners in order round the face "
                f"({len(self.face_refs)} so far); Enter or a click on the first closes it (three or more); "
                "Backspace takes back the last; Esc cancels, again leaves"
            )
        if self.tool_type == "POINT":
            into = f"point '{self.point_id}'" if self.point_id else "a new point"
            return (
                f"Point, photo '{self.photo_id}': click to mark {into} (on its epipolar line when it is marked in a "
                "solved photo; Alt: no snapping); drag a mark to move it; N new point; Esc/right-click leave"
            )
        return (
            f"Trapeze, photo '{self.photo_id}': drag a mark to move it (Shift: precision); "
            f"N new {self.tool_type.lower() if self.tool_type != 'EDIT' else 'shape'}; Esc/right-click leave"
        )


def _set_header(context, session) -> None:
    if session.tool_type == "LINES":
        session.detected_here = mark_edits.detected_in_photo(context, session)
    area = getattr(context, "area", None)
    if area is not None:
        area.header_text_set(session.header())
        area.tag_redraw()


def _kind_of(tool_type: str) -> str:
    return "parallelepiped" if tool_type == "BOX" else "trapezium"


def _new_marking(context, session, tool_type: str, shape_id: str = ""):
    tz = context.scene.trapeze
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


def _start_lines(session, tz, direction: str, set_name: str = "") -> None:
    """The Lines tool: segments go to ``set_name``, else to the first hand-marked set of ``direction`` (an axis),
    else to a new one made at the first segment (a free direction: always a new set, as each free set is its own).
    A detected set is the detector's: started on one, the tool marks its direction into a hand-marked set."""
    session.tool_type, session.line_direction = "LINES", direction
    hand = [s for s in tz.shapes if s.kind == "LINES" and not is_detected(s)]
    if set_name not in {s.name for s in hand}:
        set_name = ""
    if not set_name and direction not in ("FREE", "EDGE"):
        set_name = next((s.name for s in hand if s.line_direction == direction), "")
    session.lines_set = set_name


def _start_point(session, tz, point_id: str = "") -> None:
    """The Point tool: a click marks ``point_id``, else the active point when it is marked in other photos but
    not in this one (its second photo, guided by its epipolar line), else a new point."""
    session.tool_type = "POINT"
    if not point_id and 0 <= tz.active_shape < len(tz.shapes):
        point_id = tz.shapes[tz.active_shape].name
    session.point_id = point_id if mark_edits.point_to_mark(tz, session, point_id) is not None else ""


# ----------------------------------------------------------------------------- entry points


def _main_region(context):
    """The 3D view's WINDOW region (the tool may be started from the sidebar, another region)."""
    region = context.region
    if getattr(region, "type", "WINDOW") == "WINDOW":
        return region
    for r in context.area.regions:
        if r.type == "WINDOW":
            return r
    return region


def lost_camera(p) -> str:
    """Why the tool cannot work on photo ``p`` whose camera is gone, and what to press."""
    ob = p.object
    what = ("its camera object was deleted" if ob is None or (ob.type == "CAMERA" and not ob.users_scene)
            else f"it shows through {ob.name!r}, a {ob.type.lower()}, not a camera")
    return (f"photo {p.name!r}: {what}, so the Mark tool cannot map clicks onto it: press Restore Photo Camera in "
            "the Trapeze sidebar (or point the photo at its camera)")


def refusal(context, shape: str) -> str | None:
    """Why the tool cannot start here (a one-line message naming the fix), or None when it can."""
    area = getattr(context, "area", None)
    if area is None or area.type != "VIEW_3D" or context.region is None:
        return "the Mark tool works in a 3D view: run it from the 3D view's Trapeze sidebar"
    tz = context.scene.trapeze
    p = tz.active()
    if p is None:
        return "no active photo: add a photo or pick one in the Trapeze sidebar"
    if camera_view.camera_missing(p):
        return lost_camera(p)
    if shape and tz.shapes.get(shape) is None:
        return f"no shape {shape!r} to mark: pick one in the sidebar"
    return None


def start(context, shape_type: str, shape: str = "", line_direction: str = "X") -> Session:
    """The tool started on the active photo (:func:`refusal` said it can): the camera view, the session, its
    overlay and header. ``shape`` marks an existing shape; else ``shape_type`` says what N and a click make."""
    scene = context.scene
    tz = scene.trapeze
    p = tz.active()
    # Look through the photo's camera (the tool works in camera view).
    camera_view.activate_photo(scene, tz.active_photo)
    rv3d = context.space_data.region_3d
    if rv3d.view_perspective != "CAMERA":
        rv3d.view_perspective = "CAMERA"
    session = Session(scene, p.name, shape_type)
    session.region = _main_region(context)
    existing = tz.shapes.get(shape) if shape else None
    if existing is not None and existing.kind == "LINES":
        _start_lines(session, tz, existing.line_direction, existing.name)
    elif existing is not None and existing.kind == "POINT":
        _start_point(session, tz, existing.name)
    elif shape_type == "POINT":
        _start_point(session, tz)
    elif shape_type == "FACE":
        session.tool_type = "FACE"
    elif shape:
        _new_marking(context, session, shape_type, shape)
    elif shape_type == "LINES":
        _start_lines(session, tz, line_direction)
    elif shape_type != "EDIT":
        _new_marking(context, session, shape_type)
    overlay.begin_session(session)
    _set_header(context, session)
    return session


def _check_session(context, session, report) -> bool:
    """What a script or undo may have changed under the running tool, mended before the event is handled:
    the photo's camera gone (the tool stops, saying why), the dragged mark's shape or the shape being marked
    removed (that edit is dropped, saying so). False when the tool stopped."""
    photo = mark_edits.session_photo(context, session)
    if photo is not None and camera_view.camera_missing(photo):
        if report is not None:
            report({"WARNING"}, lost_camera(photo))
        return False
    if session.drag is not None and mark_edits.dragged_mark(context, session) is None:
        session.drag, session.state = None, "IDLE"
        session.message = "the dragged mark's shape was removed"
    if session.state == "MARK" and session.shape_id and context.scene.trapeze.shapes.get(session.shape_id) is None:
        session.marking, session.state, session.shape_id = None, "IDLE", ""
        session.message = "the shape being marked was removed"
    return True


def finish(context, session) -> set[str]:
    """The tool ends (Esc, Enter in IDLE, Blender cancelling it): a drag put back, the overlay and header gone.
    FINISHED when the session edited the scene, else CANCELLED."""
    if session is not None and session.drag is not None:
        mark_edits.drag_cancel(context, session)
    if session is not None:
        session.segment = None
        overlay.end_session(session)
    area = getattr(context, "area", None)
    if area is not None:
        area.header_text_set(None)
        area.tag_redraw()
    return {"FINISHED"} if session is not None and session.edits else {"CANCELLED"}


# ----------------------------------------------------------------------------- events


def is_action(session, action: str) -> bool:
    """Whether an action does something in the tool's current state (and so
    replaces its last message). A key's or button's own release (Esc's, after
    "cancelled 'box'"), a modifier, an unbound key or a mouse move do not:
    a message stays on screen until the next meaningful action."""
    if action == RELEASE:
        return session.state in ("DRAG", "SEGMENT")
    if action in (PRESS, CANCEL, FINISH):
        return True
    if action == SKIP:
        return session.state == "MARK"
    if action == BACK:
        return session.state == "MARK" or session.tool_type == "FACE"
    if action == NEW:
        return session.state == "IDLE"
    return False


def handle(context, session, event: ToolEvent, report=None) -> set[str]:
    """One event of the running tool; returns what the operator's ``modal`` returns. ``report`` is the
    operator's (a warning when the tool must stop)."""
    if mark_edits.session_photo(context, session) is None or not _check_session(context, session, report):
        return finish(context, session)  # the photo removed (undo), or its camera gone
    region = mark_edits.tool_region(context, session)
    xy = event.xy
    inside = 0 <= xy[0] <= region.width and 0 <= xy[1] <= region.height
    session.mouse = xy
    if event.action == MOVE:
        _on_move(context, session, event)
        _set_header(context, session)
        return {"RUNNING_MODAL"}
    if not inside and session.state not in ("DRAG", "SEGMENT") and event.button:
        return {"PASS_THROUGH"}  # the sidebar, the header: Blender's
    if is_action(session, event.action):
        session.message = ""  # the last message stays until the user does something
    on_action = _ACTIONS.get(event.action)
    ended = on_action(context, session, event) if on_action is not None else None
    if ended is not None:
        return ended
    _set_header(context, session)
    return {"RUNNING_MODAL"}


def _on_move(context, session, event: ToolEvent) -> None:
    if session.state == "DRAG":
        mark_edits.drag_move(context, session, event.xy, event.shift, event.alt)
    elif session.state == "SEGMENT":
        mark_edits.segment_move(context, session, event.xy, event.shift)
    else:
        session.hover = mark_edits.hit(context, session, event.xy) if session.state == "IDLE" else None
        session.hover_segment = None
        if session.hover is None and session.state == "IDLE" and session.tool_type == "LINES" and not event.ctrl:
            under = mark_edits.segment_at(context, session, event.xy)
            session.hover_segment = under[:2] if under is not None and under[2] else None  # what a click drops


def _on_press(context, session, event: ToolEvent) -> None:
    xy, free = event.xy, event.alt
    if session.state == "MARK":
        mark_edits.click(context, session, xy, free)
    elif session.state == "IDLE" and session.tool_type == "FACE":
        mark_edits.face_click(context, session, xy)
    elif session.state == "IDLE" and session.tool_type == "LINES" and event.ctrl:
        mark_edits.add_line_point(context, session, xy, free)
    elif session.state == "IDLE":
        hit = mark_edits.hit(context, session, xy)
        if hit is not None:
            mark_edits.drag_start(context, session, hit, xy)
        elif session.tool_type == "LINES":
            mark_edits.segment_start(context, session, xy)
        elif session.tool_type == "POINT":
            mark_edits.point_click(context, session, xy, free)


def _on_release(context, session, event: ToolEvent) -> None:
    if session.state == "DRAG":
        mark_edits.drag_commit(context, session, event.alt)
    elif session.state == "SEGMENT":
        mark_edits.segment_move(context, session, event.xy, event.shift)
        if not _on_segment_click(context, session, event):
            mark_edits.segment_commit(context, session, event.alt)


def _on_segment_click(context, session, event: ToolEvent) -> bool:
    """A press and release in one place on a marked segment: a detected one is dropped (Shift: moved to the next
    direction); a hand-marked one is the user's and stays, the header saying how to edit it. False when the
    release ends a drawn segment instead."""
    seg = session.segment
    if seg["under"] is None or not segments.is_click(seg["press_xy"], event.xy):
        return False
    session.segment, session.state = None, "IDLE"
    name, line, detected = seg["under"]
    if not detected:
        session.message = f"line {line} of '{name}' is hand-marked: Ctrl+click adds a point; drag a point to move it"
    elif event.shift:
        mark_edits.move_segment(context, session, name, line)
    else:
        mark_edits.drop_segment(context, session, name, line)
    session.hover_segment = None
    return True


def _on_cancel(context, session, event: ToolEvent):
    """Esc / right-click: put back what is under way (a drag, a segment, a shape, a face), else leave."""
    if session.state == "DRAG":
        mark_edits.drag_cancel(context, session)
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
        return finish(context, session)
    return None


def _on_finish(context, session, event: ToolEvent):
    """Enter: finish the shape or the face, else leave."""
    if session.state == "MARK":
        if session.marking.can_finish():
            mark_edits.commit_shape(context, session)
        else:
            session.message = "not enough corners yet"
    elif session.face_refs:
        mark_edits.face_commit(context, session)
    elif session.state == "IDLE":
        return finish(context, session)
    return None


def _on_skip(context, session, event: ToolEvent) -> None:
    """S: the box corner asked for is hidden."""
    if session.state != "MARK":
        return
    if session.marking.skip() is None:
        session.message = "this corner cannot be skipped"
    elif session.marking.is_complete():
        mark_edits.commit_shape(context, session)


def _on_back(context, session, event: ToolEvent) -> None:
    """Backspace: take back the last corner clicked."""
    if session.state == "MARK":
        session.marking.undo_last()
    elif session.tool_type == "FACE" and session.face_refs:
        session.face_refs.pop()


def _on_new(context, session, event: ToolEvent) -> None:
    """N: a new shape, point or lines set (in IDLE)."""
    if session.state != "IDLE":
        return
    if session.tool_type == "POINT":
        session.point_id = ""
        session.message = "the next click marks a new point"
    elif session.tool_type == "LINES":
        session.lines_set = ""
        session.message = "the next segment starts a new set"
    else:
        _new_marking(context, session, session.tool_type if session.tool_type != "EDIT" else "BOX")


_ACTIONS = {PRESS: _on_press, RELEASE: _on_release, CANCEL: _on_cancel, FINISH: _on_finish, SKIP: _on_skip,
            BACK: _on_back, NEW: _on_new}
