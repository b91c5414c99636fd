"""The marking tool's operator (``trapeze.mark``): a modal operator in the 3D view's camera view.

It translates and nothing else: Blender's events into the tool's
``ToolEvent`` (the keymap below: which key is which action; the mouse in
the region's pixels), ``invoke``/``modal``/``cancel`` into
``addon.mark_tool``'s ``start``, ``handle`` and ``finish``. The tool's
states (MARK, IDLE, DRAG, SEGMENT), its undo steps and its snapping (Alt:
none) are described and kept there; what each action does to the scene is
``addon.mark_edits``, its maths ``core.tool.marking``.
"""

from __future__ import annotations

import bpy
from bpy.props import EnumProperty, StringProperty

from ..addon import camera_view, mark_edits, mark_tool
from ..addon.mark_tool import BACK, CANCEL, FINISH, MOVE, NEW, PRESS, RELEASE, SKIP, ToolEvent
from ..addon.properties import LINE_DIRECTIONS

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

#: Events that move the view: always handed on to Blender (the user's own keys).
NAVIGATION = {
    "MIDDLEMOUSE", "WHEELUPMOUSE", "WHEELDOWNMOUSE", "WHEELINMOUSE", "WHEELOUTMOUSE",
    "TRACKPADPAN", "TRACKPADZOOM", "MOUSEROTATE", "MOUSESMARTZOOM",
    "NUMPAD_PLUS", "NUMPAD_MINUS", "NUMPAD_PERIOD", "HOME",
    "NUMPAD_0", "NUMPAD_1", "NUMPAD_2", "NUMPAD_3", "NUMPAD_4", "NUMPAD_5", "NUMPAD_6",
    "NUMPAD_7", "NUMPAD_8", "NUMPAD_9",
    "TIMER", "TIMER_REPORT", "TIMERREGION", "WINDOW_DEACTIVATE",
}

#: Blender's (event type, value) -> the tool's action; an event not here is none (it keeps the last message).
KEYMAP = {
    ("LEFTMOUSE", "PRESS"): PRESS, ("LEFTMOUSE", "RELEASE"): RELEASE,
    ("ESC", "PRESS"): CANCEL, ("RIGHTMOUSE", "PRESS"): CANCEL,
    ("RET", "PRESS"): FINISH, ("NUMPAD_ENTER", "PRESS"): FINISH,
    ("S", "PRESS"): SKIP, ("BACK_SPACE", "PRESS"): BACK, ("N", "PRESS"): NEW,
}
#: Mouse moves, whatever their value.
MOVES = {"MOUSEMOVE", "INBETWEEN_MOUSEMOVE"}


def _event_xy(event, region):
    """Mouse position in ``region``'s pixels, whichever region the event came through."""
    if hasattr(event, "mouse_x") and hasattr(region, "x"):
        return float(event.mouse_x - region.x), float(event.mouse_y - region.y)
    return float(event.mouse_region_x), float(event.mouse_region_y)


def tool_event(event, region) -> ToolEvent:
    """Blender's ``event`` as the tool takes it, the mouse in ``region``'s pixels."""
    action = MOVE if event.type in MOVES else KEYMAP.get((event.type, event.value), "")
    return ToolEvent(action, _event_xy(event, region), shift=bool(event.shift), ctrl=bool(getattr(event, "ctrl", False)),
                     alt=bool(getattr(event, "alt", False)), button=event.type in {"LEFTMOUSE", "RIGHTMOUSE"})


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

    # Written for a stand-in `self` too (tests pass an object with the properties and `report`): no other method
    # of the class is called on it.
    def invoke(self, context, event) -> set[str]:
        refused = mark_tool.refusal(context, self.shape)
        if refused is not None:
            self.report({"ERROR"}, refused)
            return {"CANCELLED"}
        self._session = mark_tool.start(context, self.shape_type, self.shape, getattr(self, "line_direction", "X"))
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event) -> set[str]:
        if event.type in NAVIGATION or event.type.startswith("NDOF_"):
            return {"PASS_THROUGH"}
        session = self._session
        event = tool_event(event, mark_edits.tool_region(context, session))
        return mark_tool.handle(context, session, event, getattr(self, "report", None))

    def cancel(self, context) -> None:
        mark_tool.finish(context, getattr(self, "_session", None))


CLASSES = (TRAPEZE_OT_mark,)

# Each module registers its own classes (in order; unregistered in reverse).
register, unregister = bpy.utils.register_classes_factory(CLASSES)
