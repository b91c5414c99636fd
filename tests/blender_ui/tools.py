"""UI scenario: the Lines, Point and Face tools driven by simulated events, as marking.py drives the box tool.

    tools/blender_tier.py ui tests/blender_ui/tools.py --zip build

The photo is the shipped example's first Cycles render (``examples/synthetic/``, ``left``, 640 x 480);
``truth.json`` gives every box corner's image position. Snapping is off, so that a mark lands where it
is clicked or dragged (snapping is tested headless, tests/blender/test_mark_tool.py and
test_lines_addon.py). Each tool is started with its sidebar button (found by hovering, clicked with the
mouse), and left with Esc; positions are compared in image pixels through Blender's own camera frame
(``trapeze_ui.ViewMap``), not the add-on's maths.

1. **Lines: X**: drags along two x edges of the box ``long`` (000-100, 001-101), each from a fifth of the
   way to four fifths: each segment's two points lie within 0.5 image px of where the drag pressed and
   released, and off the truth's edge by no more than the rounding to the view's pixels (half a pixel's
   diagonal: 0.64 image px at the 1.1 region px per image px Home gives here). Ctrl+click on the middle of the first line adds a
   point to it (its third, within 0.5 px of the click, put between the other two), and that point is
   dragged (it follows the mouse 1:1). Esc; Ctrl+Z puts the point back where it was added.
2. **Lines: Y**: two y edges (001-011, 101-111) into a set of their own; screenshot ``tools-lines.png``.
3. **Point**: clicks the four top corners of the box ``tall``: four points, each mark within 0.5 px of its
   click; screenshot ``tools-point.png``. Esc; Ctrl+Z takes back the fourth, Ctrl+Shift+Z redoes it.
4. **Face**: clicks the four points' marks in order round the top (screenshot ``tools-face.png``, the
   face drawn as it is clicked), Enter closes it: a face whose corners are those points, in that order.
   Esc; Ctrl+Z removes the face.

``out/ui/tools-layout.json`` says where the viewport, the sidebar and the boxes are on the screenshots
(``make screenshots`` crops the README's from it).
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

from harness import check, parse_args, run, until  # noqa: E402
from trapeze_ui import (EXAMPLE, ViewMap, dist, ext, image_of, layout_rects, leave_tool, lines_of, marks_of,  # noqa: E402
                        open_photo, rect_around, rendered_project, session, start_tool, tz, undo)

ARGS = parse_args()
PHOTO = "left"
#: Edges to mark with the Lines tool: direction -> [(box, corner, corner)], all visible in the photo.
LINE_EDGES = {"X": [("long", "000", "100"), ("long", "001", "101")],
              "Y": [("long", "001", "011"), ("long", "101", "111")]}
#: The Point tool's corners (the top face of the box `tall`, in order round it), then the Face tool's face.
POINT_CORNERS = ("tall", ["001", "101", "111", "011"])
#: Where a click or a drag lands (image px): the marks are where the mouse was, to the float storage's error.
PLACE_TOLERANCE_PX = 0.5


def shapes_of(kind):
    return [s.name for s in tz().shapes if s.kind == kind]


def off_line_px(uv, a, b):
    """The distance (image px) from ``uv`` to the straight line through ``a`` and ``b``."""
    a, b, uv = (np.asarray(x, float) for x in (a, b, uv))
    d = (b - a) / np.linalg.norm(b - a)
    return abs(d[0] * (uv - a)[1] - d[1] * (uv - a)[0])


def mark_segments(ui, vm, true_uv, direction):
    """Drag along each edge of LINE_EDGES[direction], a fifth in from each end; returns the set's name."""
    dragged = []
    for n, (box, c0, c1) in enumerate(LINE_EDGES[direction], start=1):
        a, b = np.asarray(true_uv[box][c0]), np.asarray(true_uv[box][c1])
        (x0, y0), uv0 = vm.window_pixel(a + 0.2 * (b - a))
        (x1, y1), uv1 = vm.window_pixel(a + 0.8 * (b - a))
        yield from ui.drag(x0, y0, x1, y1, steps=6)
        yield until(lambda: session().state == "IDLE" and session().lines_set
                    and len(lines_of(session().lines_set, PHOTO)) == n, what=f"segment {n} of {direction}")
        dragged.append(((uv0, uv1), (a, b)))
    name = session().lines_set
    lines = lines_of(name, PHOTO)
    check(tz().shapes[name].line_direction == direction, f"set {name!r} is not of direction {direction}")
    for (ends, edge), (line, pts) in zip(dragged, sorted(lines.items())):
        off_drag = max(dist(p, e) for p, e in zip(pts, ends))
        off_edge = max(off_line_px(p, *edge) for p in pts)
        # The drag's ends are the edge's points rounded to the view's pixels: up to half a pixel's diagonal off it.
        edge_tolerance = np.hypot(0.5 / vm.sx, 0.5 / vm.sy) + 1e-3
        ui.log(f"{name} line {line}: {pts}; {off_drag:.3f} px from the drag's ends, {off_edge:.3f} px off the edge")
        check(off_drag < PLACE_TOLERANCE_PX, f"{name} line {line} is {off_drag:.3f} px from where it was dragged")
        check(off_edge < edge_tolerance, f"{name} line {line} is {off_edge:.3f} px off the truth's edge")
    check(session().message.startswith(f"marked line {len(lines)} of '{name}'"), f"header: {session().header()!r}")
    return name


def add_and_drag_point(ui, vm, region, name):
    """Ctrl+click the middle of line 1 of ``name``: a third point there; drag it; Esc, and Ctrl+Z puts it back."""
    p, q = lines_of(name, PHOTO)[1]
    pix, uv_click = vm.window_pixel(((p[0] + q[0]) / 2, (p[1] + q[1]) / 2))
    yield from ui.click(*pix, ctrl=True)
    yield until(lambda: len(lines_of(name, PHOTO)[1]) == 3, what="Ctrl+click: a point added to line 1")
    added = lines_of(name, PHOTO)[1][1]  # in order along the line: between its ends
    ui.log(f"added point {added}, clicked {uv_click}: {dist(added, uv_click):.3f} px")
    check(dist(added, uv_click) < PLACE_TOLERANCE_PX, f"the added point is {dist(added, uv_click):.3f} px off")
    check(session().message.startswith(f"added point 1.2 to '{name}'"), f"header: {session().header()!r}")
    yield from ui.drag(*pix, pix[0] + 6, pix[1] + 18, steps=6)
    yield until(lambda: session().state == "IDLE", what="the point dragged")
    moved = lines_of(name, PHOTO)[1][1]
    expect = (added[0] + 6 / vm.sx, added[1] - 18 / vm.sy)
    ui.log(f"dragged point 1.2: {added} -> {moved}, expected {expect}")
    check(dist(moved, expect) < PLACE_TOLERANCE_PX, f"the dragged point is {dist(moved, expect):.3f} px off")
    yield from leave_tool(ui, region)
    yield from undo(ui, region, lambda: dist(lines_of(name, PHOTO)[1][1], added) < 1e-3,
                    "Ctrl+Z: the point back where it was added")


def mark_points(ui, vm, true_uv):
    """Click each corner of POINT_CORNERS: a new point a click, marked where clicked. Returns their names."""
    box, corners = POINT_CORNERS
    names = []
    for lab in corners:
        pix, uv_click = vm.window_pixel(true_uv[box][lab])
        yield from ui.click(*pix)
        yield until(lambda: len(shapes_of("POINT")) == len(names) + 1, what=f"a point at {box} {lab}")
        name = next(n for n in shapes_of("POINT") if n not in names)
        (uv,) = marks_of(name, PHOTO).values()
        ui.log(f"point {name!r} at {box} {lab}: {uv}, clicked {uv_click}: {dist(uv, uv_click):.3f} px")
        check(dist(uv, uv_click) < PLACE_TOLERANCE_PX, f"point {name!r} is {dist(uv, uv_click):.3f} px off its click")
        check(session().message.startswith(f"marked '{name}'"), f"header: {session().header()!r}")
        names.append(name)
    return names


def mark_face(ui, vm, points):
    """Click the points' marks in order, screenshot, Enter: a face of those points. Returns its name."""
    for n, name in enumerate(points, start=1):
        (uv,) = marks_of(name, PHOTO).values()
        pix, _ = vm.window_pixel(uv)
        yield from ui.click(*pix)
        yield until(lambda: len(session().face_refs) == n, what=f"face corner {n}")
    check(session().face_refs == points, f"the face's corners so far: {session().face_refs}, clicked {points}")
    yield 0.3
    ui.screenshot("tools-face.png")
    yield from ui.press("RET")
    yield until(lambda: shapes_of("FACE"), what="the face closed (Enter)")
    (face,) = shapes_of("FACE")
    refs = ext("addon.scene_io").face_points(tz().shapes[face])
    ui.log(f"face {face!r}: {refs}; header {session().header()!r}")
    check(refs == points, f"face {face!r} joins {refs}, not the points clicked {points}")
    check(session().message.startswith(f"made face '{face}' of {len(points)} corners"), f"header: {session().header()!r}")
    return face


def scenario(ui):
    folder, doc, truth = rendered_project(EXAMPLE)
    image = image_of(folder, doc, PHOTO)
    W, H = truth["photos"][PHOTO]["size"]
    true_uv = {box: s["uv"][PHOTO] for box, s in truth["shapes"].items()}
    area, region, sidebar = yield from open_photo(ui, ARGS.zip, image, snapping=False)
    vm = ViewMap(ui, area, region, (W, H))
    layout = layout_rects(ui, area, region, sidebar)
    layout["marks"] = rect_around(layout, vm, [uv for corners in true_uv.values() for uv in corners.values()],
                                  margin=(40, 60, 40, 40))
    ui.save_layout("tools-layout.json", **layout)

    # Lines x: two segments, a point added by Ctrl+click and dragged; Ctrl+Z takes the drag back.
    yield from start_tool(ui, area, sidebar, "line_direction='X'", (0.35, 0.3, 0.4), tool_type="LINES")
    x_set = yield from mark_segments(ui, vm, true_uv, "X")
    yield from add_and_drag_point(ui, vm, region, x_set)
    # Lines y, into a set of their own.
    yield from start_tool(ui, area, sidebar, "line_direction='Y'", (0.5, 0.45, 0.55), tool_type="LINES")
    y_set = yield from mark_segments(ui, vm, true_uv, "Y")
    check(y_set != x_set, "the y segments went into the x set")
    yield 0.3
    ui.screenshot("tools-lines.png")
    yield from leave_tool(ui, region)

    # Points at four corners; Ctrl+Z takes the last back, Ctrl+Shift+Z redoes it.
    yield from start_tool(ui, area, sidebar, "bpy.ops.trapeze.mark(shape_type='POINT')", (0.25, 0.12, 0.35),
                          tool_type="POINT")
    points = yield from mark_points(ui, vm, true_uv)
    yield 0.3
    ui.screenshot("tools-point.png")
    yield from leave_tool(ui, region)
    yield from undo(ui, region, lambda: shapes_of("POINT") == points[:-1], "Ctrl+Z: the last point taken back")
    yield from undo(ui, region, lambda: shapes_of("POINT") == points, "Ctrl+Shift+Z: the point back", redo=True)

    # A face of the four points; Ctrl+Z removes it.
    yield from start_tool(ui, area, sidebar, "bpy.ops.trapeze.mark(shape_type='FACE')", (0.75, 0.65, 0.88),
                          tool_type="FACE")
    yield from mark_face(ui, vm, points)
    yield from leave_tool(ui, region)
    yield from undo(ui, region, lambda: not shapes_of("FACE") and shapes_of("POINT") == points,
                    "Ctrl+Z: the face removed")


run(scenario)
