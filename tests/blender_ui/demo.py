"""UI smoke test of the Blender 4.3 tier: the harness drives the real UI.

    tools/blender_tier.py ui tests/blender_ui/demo.py [--zip ZIP]

Closes the splash, enters the camera view with numpad 0, clicks on empty
space (nothing selected) and on the cube (the cube selected), grabs it with
G, types ``x1`` and Enter (moved to x = 1), undoes with Ctrl+Z (back to 0),
duplicates with Shift+D and cancels the move with Esc (4 objects),
box-selects both cubes with a drag (a screenshot while the button is down),
and saves a screenshot into ``--out`` (``out/ui/``). Each check is made on Blender's
data, so the events' coordinates, modifiers and typed characters are all
proved to arrive. With ``--zip`` it first installs the extension in the UI
and at the end opens the sidebar (N) on its Trapeze tab for a second
screenshot.
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bpy  # noqa: E402
from bpy_extras.view3d_utils import location_3d_to_region_2d  # noqa: E402

from harness import check, parse_args, run, until  # noqa: E402

ARGS = parse_args()


def selected_names():
    return sorted(o.name for o in bpy.context.scene.objects if o.select_get())


def scenario(ui):
    yield from ui.close_splash()
    ui.screenshot("demo-start.png")

    if ARGS.zip:
        ui.install_extension(ARGS.zip)
        yield 0.2
        panels = [c for c in bpy.types.Panel.__subclasses__() if getattr(c, "bl_category", "") == "Trapeze"]
        print(f"Trapeze sidebar panels: {[c.__name__ for c in panels]}")

    area, region = ui.view3d()
    # Numpad 0 over the viewport: the camera view.
    yield from ui.press("NUMPAD_0", at=ui.center(region))
    yield until(lambda: ui.region_3d(area).view_perspective == "CAMERA", what="camera view")
    yield 0.3

    # A click on empty space (near the region's bottom-left corner) deselects.
    yield from ui.click(*ui.to_window(region, 30, 30))
    yield until(lambda: selected_names() == [], what="nothing selected")

    # A click on the cube's projected centre selects it.
    cube = bpy.data.objects["Cube"]
    co = location_3d_to_region_2d(region, ui.region_3d(area), cube.matrix_world.translation)
    check(co is not None, "the cube is not in front of the camera")
    yield from ui.click(*ui.to_window(region, co.x, co.y))
    yield until(lambda: selected_names() == ["Cube"], what="the cube selected")
    check(bpy.context.view_layer.objects.active.name == "Cube", "the cube is not active")

    # Typing: G, x, 1, Enter moves it to x = 1.
    yield from ui.press("G", at=ui.to_window(region, co.x, co.y))
    yield 0.1
    yield from ui.type_text("x1")
    yield from ui.press("RET")
    yield until(lambda: abs(bpy.data.objects["Cube"].location.x - 1.0) < 1e-6, what="the cube at x = 1")

    # Ctrl: Ctrl+Z undoes the move (undo replaces the data: look it up again).
    yield from ui.press("Z", ctrl=True)
    yield until(lambda: abs(bpy.data.objects["Cube"].location.x) < 1e-6, what="the move undone")

    # Shift: Shift+D duplicates; Esc cancels the move, the copy stays.
    n = len(bpy.context.scene.objects)
    yield from ui.press("D", shift=True)
    yield 0.2
    yield from ui.press("ESC")
    yield until(lambda: len(bpy.context.scene.objects) == n + 1, what="a duplicate")

    # A drag from empty space draws a selection box: both cubes inside it.
    yield from ui.click(*ui.to_window(region, 30, 30))
    yield until(lambda: selected_names() == [], what="nothing selected again")

    def mid_drag():
        yield 0.2
        ui.screenshot("demo-drag.png")

    yield from ui.drag(*ui.to_window(region, co.x - 150, co.y - 150),
                       *ui.to_window(region, co.x + 150, co.y + 150), hold=mid_drag)
    # (The camera is selected too: in its own view, it is inside every box.)
    yield until(lambda: {"Cube", "Cube.001"} <= set(selected_names()), what="both cubes box-selected")

    yield 0.3
    ui.screenshot("demo-camera-view.png")
    ui.log(f"selected: {selected_names()}; objects: {sorted(o.name for o in bpy.context.scene.objects)}")

    if ARGS.zip:
        # N opens the sidebar; its Trapeze tab shows the add-on's panels.
        yield from ui.press("N", at=ui.center(region))
        yield until(lambda: area.spaces.active.show_region_ui, what="the sidebar")
        sidebar = ui.region(area, "UI")
        sidebar.active_panel_category = "Trapeze"
        ui.redraw()
        yield 0.5
        check(sidebar.active_panel_category == "Trapeze", "the Trapeze tab is not active")
        ui.screenshot("demo-sidebar.png")


run(scenario)
