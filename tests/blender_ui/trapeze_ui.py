"""What the Trapeze scenarios of the UI tier share (marking.py, detect.py, tools.py).

A rendered photo with its truth, the add-on's state as a scenario reads it
(the installed extension's own modules), an independent map between image
pixels and the 3D view's pixels (:class:`ViewMap`, from Blender's camera
frame, not from the add-on's maths), and the steps every scenario starts
with (:func:`open_photo`) or repeats (:func:`start_tool`, :func:`leave_tool`,
:func:`undo`).
"""

from __future__ import annotations

import importlib
import json
import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
if os.path.join(REPO, "tests", "blender_background") not in sys.path:
    sys.path.insert(1, os.path.join(REPO, "tests", "blender_background"))

import bpy  # noqa: E402
from bpy_extras.view3d_utils import location_3d_to_region_2d  # noqa: E402

import truth as truth_file  # noqa: E402
from harness import check, until  # noqa: E402

MODULE = "bl_ext.user_default.trapeze"
#: The shipped example (issue 4): three Cycles renders of two boxes, 640 x 480, and their truth.
EXAMPLE = os.path.join(REPO, "examples", "synthetic")


def ext(name):
    """A module of the installed extension (its own copy of the core)."""
    return importlib.import_module(f"{MODULE}.{name}")


# -- the photo and its truth ---------------------------------------------------------

def rendered_project(*folders):
    """(folder, project document, truth) of the first folder holding project.json and truth.json."""
    folder = next((f for f in folders if f and all(os.path.exists(os.path.join(f, n))
                                                   for n in ("project.json", "truth.json"))), None)
    check(folder, f"no rendered synthetic project in {[f for f in folders if f]} (project.json and truth.json; "
                  "tools/blender_tier.py runs tests/blender_background/render.py)")
    with open(os.path.join(folder, "project.json"), encoding="utf-8") as f:
        doc = json.load(f)
    return folder, doc, truth_file.load(os.path.join(folder, "truth.json"))


def image_of(folder, doc, photo_id):
    photo = next(p for p in doc["photos"] if p["id"] == photo_id)
    image = os.path.join(folder, photo["image"])
    check(os.path.isfile(image), f"no photo {image}")
    return image


# -- an independent map: image pixels <-> region pixels -----------------------------

class ViewMap:
    """From Blender's own camera frame in the region (``view_frame`` projected
    with ``location_3d_to_region_2d``), not from the add-on's maths."""

    def __init__(self, ui, area, region, size):
        scene = bpy.context.scene
        cam = scene.camera
        rv3d = ui.region_3d(area)
        pts = [location_3d_to_region_2d(region, rv3d, cam.matrix_world @ v)
               for v in cam.data.view_frame(scene=scene)]
        xs, ys = [p.x for p in pts], [p.y for p in pts]
        self.W, self.H = size
        self.x0, self.x1, self.y0, self.y1 = min(xs), max(xs), min(ys), max(ys)
        self.sx, self.sy = (self.x1 - self.x0) / self.W, (self.y1 - self.y0) / self.H  # region px per image px
        self.region = region
        check(self.x0 >= 0 and self.x1 <= region.width and self.y0 >= 0 and self.y1 <= region.height,
              "the photo does not fit the viewport")
        ui.log(f"camera frame in the region: x {self.x0:.2f}..{self.x1:.2f}, y {self.y0:.2f}..{self.y1:.2f}; "
               f"{self.sx:.4f} region px per image px")

    def to_region(self, uv):
        return self.x0 + uv[0] * self.sx, self.y1 - uv[1] * self.sy

    def to_image(self, xy):
        return (xy[0] - self.x0) / self.sx, (self.y1 - xy[1]) / self.sy

    def window_pixel(self, uv):
        """The window pixel a user would click for image point ``uv``, and the
        image point that pixel is."""
        x, y = self.to_region(uv)
        wx, wy = self.region.x + round(x), self.region.y + round(y)
        return (wx, wy), self.to_image((wx - self.region.x, wy - self.region.y))

    def image_at(self, window_xy):
        """The image point under window pixel ``window_xy``."""
        return self.to_image((window_xy[0] - self.region.x, window_xy[1] - self.region.y))


# -- reading the add-on's state --------------------------------------------------------

def tz():
    return bpy.context.scene.trapeze


def session():
    return ext("addon.overlay").current_session()


def marks_of(shape_id, photo):
    """{label: (u, v)} of a shape's marks in a photo (the exact doubles)."""
    get_exact = ext("addon.properties").get_exact
    s = tz().shapes.get(shape_id)
    if s is None:
        return {}
    return {m.label: tuple(get_exact(m, "co")) for m in s.marks if m.photo == photo}


def lines_of(shape_id, photo):
    """{line number: [(u, v), ...] in point order} of a lines set in a photo (the exact doubles)."""
    parse = ext("addon.scene_io").parse_line_label
    out = {}
    for lab, uv in marks_of(shape_id, photo).items():
        line, point = parse(lab)
        out.setdefault(line, {})[point] = uv
    return {line: [pts[j] for j in sorted(pts)] for line, pts in sorted(out.items())}


def solved_result():
    """The stored result, as the core reads it."""
    return ext("core").result_from_dict(json.loads(tz().result))


def dist(a, b):
    return math.hypot(a[0] - b[0], a[1] - b[1])


# -- steps -------------------------------------------------------------------------------

def open_photo(ui, zip_path, image, snapping=True):
    """The extension installed, Region Overlap off (the sidebar then takes its
    own room, so the photo is not under it), the startup scene's objects
    removed, ``image`` added with ``trapeze.add_photo``; the camera view
    (numpad 0), the sidebar's Trapeze tab, the camera framed (Home).
    ``snapping=False`` turns off snapping (on by default once the photo is
    loaded), for scenarios that measure where a click lands.
    ``area, region, sidebar = yield from open_photo(...)``."""
    check(zip_path, "this scenario needs --zip (the extension)")
    yield from ui.close_splash()
    bpy.context.preferences.system.use_region_overlap = False
    ui.install_extension(zip_path)
    area, region = ui.view3d()
    for ob in list(bpy.data.objects):  # the default cube, light and camera
        bpy.data.objects.remove(ob)
    with ui.override(area):
        check(bpy.ops.trapeze.add_photo(filepath=image) == {"FINISHED"}, "add_photo failed")
    photo = tz().active()
    check(photo is not None and bpy.context.scene.camera == photo.object,
          f"no active photo whose camera is the scene camera after add_photo({image!r})")
    check(tz().snap_marks, "snapping is not on by default with the photo loaded")
    if not snapping:
        tz().snap_marks = False
    yield from ui.press("NUMPAD_0", at=ui.center(region))
    yield until(lambda: ui.region_3d(area).view_perspective == "CAMERA", what="camera view")
    sidebar = yield from ui.sidebar(area, "Trapeze")
    yield 0.3
    region = ui.region(area)  # without region overlap the sidebar narrowed the viewport
    zoom0 = ui.region_3d(area).view_camera_zoom
    yield from ui.press("HOME", at=ui.center(region))
    yield until(lambda: ui.region_3d(area).view_camera_zoom != zoom0, what="the camera framed (Home)")
    yield 0.2
    return area, region, sidebar


def start_tool(ui, area, sidebar, command, columns, state="IDLE", tool_type=None):
    """Click the sidebar's button whose command holds ``command`` (scanning
    ``columns`` first, see ``find_button``) and wait for the Mark tool."""
    yield from ui.click_button(area, sidebar, command, columns=columns)
    yield until(lambda: session() is not None and session().state == state
                and (tool_type is None or session().tool_type == tool_type), what=f"the tool of {command}")


def leave_tool(ui, region):
    """Esc over the viewport, with nothing under way: the Mark tool ends."""
    yield from ui.press("ESC", at=ui.center(region))
    yield until(lambda: session() is None, what="the tool left")


def undo(ui, region, condition, what, redo=False):
    """Ctrl+Z (Ctrl+Shift+Z with ``redo``) over the viewport, then wait for ``condition``."""
    yield from ui.press("Z", ctrl=True, shift=redo, at=ui.center(region))
    yield until(condition, what=what)


def layout_rects(ui, area, region, sidebar):
    """Where the area, the viewport (with and without its headers) and the
    sidebar are on the screenshots (``save_layout``'s rectangles)."""
    header = ui.region(area, "HEADER")
    tool_header = [r for r in area.regions if r.type == "TOOL_HEADER" and r.height > 1]
    return dict(area=ui.screenshot_rect(area), viewport=ui.screenshot_rect(region),
                viewport_header=ui.screenshot_rect(region, header, *tool_header),
                sidebar=ui.screenshot_rect(sidebar))


def rect_around(layout, vm, uvs, margin=(70, 110, 70, 50)):
    """The screenshot rectangle (x, y, w, h) round image points ``uvs`` with a
    margin (left, right, top, bottom), clipped to the viewport."""
    xy = [vm.to_region(uv) for uv in uvs]
    vx, vy, vw, vh = layout["viewport"]
    left, right, top, bottom = margin
    x0 = max(vx, int(vx + min(x for x, _ in xy)) - left)
    x1 = min(vx + vw, int(vx + max(x for x, _ in xy)) + right)
    y0 = max(vy, int(vy + vh - max(y for _, y in xy)) - top)
    y1 = min(vy + vh, int(vy + vh - min(y for _, y in xy)) + bottom)
    return x0, y0, x1 - x0, y1 - y0
