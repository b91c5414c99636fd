"""UI scenario: a photo's lines found with the sidebar's Detect Lines, one detected segment dropped with a
click and put back with Ctrl+Z, then Solve and Build Scene, every step through simulated events.

    tools/blender_tier.py ui tests/blender_ui/detect.py --zip build

The photo is the shipped example's first Cycles render (``examples/synthetic/``, ``left``: 640 x 480, f 672,
principal point (332.8, 232.8), two boxes on a chequered floor); its ``truth.json`` gives the camera.

1. Installs the extension, adds the photo (``trapeze.add_photo``), camera view, sidebar, Home (as
   marking.py does); the photo's camera body gets the truth's principal point as a known prior (what a
   user who knows it sets in the Camera Bodies panel; the focal length stays free).
2. Clicks the sidebar's **Detect Lines: This Photo** button: the operator runs modal (the log says
   whether it was seen among the window's modal operators: a photo this small may be done before the first
   look) until it adds the detected sets; the scenario waits for the modal run's end. There must be an
   x, a y and a z set marked "detected", each drawn in its axis colour, and each set's lines must run
   towards the truth's vanishing point of one world axis (median angle under 1 degree: a 30 px segment
   whose ends are 0.3 px off turns by 0.8 degrees), z towards the vertical's, x and y towards different
   ones. Their points are drawn unlabelled. Screenshot ``detect-lines.png``.
3. Starts the Lines tool (the sidebar's **Lines: X**) and clicks, without moving, on the middle of the
   longest detected x segment that no other segment and no point comes within twice the grab radius of
   (with the mouse over it, it is the tool's hovered segment: screenshot ``detect-hover.png``): the
   segment is dropped (its set has one line fewer, the others unchanged; the header says "dropped
   segment ..."). Esc leaves the tool; Ctrl+Z puts the segment back.
4. Clicks **Solve**: the focal length within 0.5 % of the truth's (issue 24: detection alone on the
   example's renders, the principal point known). Screenshot ``detect-solved.png``.
5. Clicks **Build Scene**: the ``Trapeze`` collection holds the photo's camera, named after the photo,
   with the solved focal length (lines sets make no mesh: the builder reports 0 shapes, 1 camera).

``out/ui/detect-layout.json`` says where the viewport and the sidebar are on the screenshots (``make
screenshots`` crops the README's from it).
"""

import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bpy  # noqa: E402
import numpy as np  # noqa: E402

from harness import check, parse_args, run, until  # noqa: E402
from trapeze_ui import (EXAMPLE, MODULE, ViewMap, ext, image_of, layout_rects, leave_tool, lines_of, open_photo,  # noqa: E402
                        rendered_project, session, solved_result, start_tool, tz, undo)

ARGS = parse_args()
PHOTO = "left"
#: Issue 24: the focal length from detection alone on the example's renders.
FOCAL_TOLERANCE = 0.005
#: The median angle between a detected set's lines and the lines to its vanishing point (see the docstring).
DIRECTION_TOLERANCE_DEG = 1.0


def off_vanishing_point_deg(line, vp):
    """The angle (degrees) between a segment and the line from its middle to the vanishing point ``vp``
    (homogeneous image coordinates)."""
    p, q = np.asarray(line[0], float), np.asarray(line[-1], float)
    towards = vp[:2] - (p + q) / 2 * vp[2]
    c = abs((q - p) @ towards) / (np.linalg.norm(q - p) * np.linalg.norm(towards))
    return math.degrees(math.acos(min(1.0, c)))


def detected_sets():
    is_detected = ext("addon.detection").is_detected
    return {s.name: s for s in tz().shapes if is_detected(s)}


def modal_running(idname="TRAPEZE_OT_detect_lines"):
    return any(op.bl_idname == idname for op in bpy.context.window.modal_operators)


def check_directions(ui, truth_photo):
    """Each axis set's lines run towards one world axis's vanishing point; z's is the vertical's."""
    K, R = truth_photo["K"], truth_photo["R"]
    vps = {axis: K @ R[:, i] for i, axis in enumerate("XYZ")}
    matched = {}
    for name, s in detected_sets().items():
        if s.line_direction not in vps:
            continue
        lines = list(lines_of(name, PHOTO).values())
        medians = {axis: float(np.median([off_vanishing_point_deg(ln, vp) for ln in lines]))
                   for axis, vp in vps.items()}
        best = min(medians, key=medians.get)
        ui.log(f"set {name!r} ({s.line_direction}, {len(lines)} lines): median angle to the truth's vanishing "
               "points " + ", ".join(f"{a} {m:.3f}" for a, m in medians.items()) + " deg")
        check(medians[best] < DIRECTION_TOLERANCE_DEG,
              f"set {name!r}: its lines miss every vanishing point of the truth (best {best}, {medians[best]:.2f} deg)")
        matched[s.line_direction] = best
    check(set(matched) == set("XYZ"), f"detected axis sets {sorted(matched)}, not x, y and z")
    check(matched["Z"] == "Z" and {matched["X"], matched["Y"]} == {"X", "Y"},
          f"the detected axes run towards the truth's {matched}")


def check_drawing(ui, area, region):
    """Every line of each axis set drawn in that axis's colour, its two ends drawn small, none labelled (the
    photo only has detected sets: hundreds of labels and squares would hide it)."""
    overlay = ext("addon.overlay")
    items = overlay.overlay_items(bpy.context.scene, region, ui.region_3d(area), session())
    n_ends = sum(2 for name in detected_sets() for _ in lines_of(name, PHOTO).values())
    check(len(items["points"]) == n_ends and not items["labels"],
          f"{len(items['points'])} points drawn for {n_ends} ends, {len(items['labels'])} labels (none wanted)")
    check(all(size == overlay.DETECTED_END_PX for _, _, size in items["points"]), "detected ends drawn large")
    for name, s in detected_sets().items():
        col = overlay.LINES_AXIS_COL.get(s.line_direction)
        if col is None:
            continue
        drawn = sum(1 for ln in items["lines"] if ln[2] == col)
        want = len(lines_of(name, PHOTO))
        check(drawn == want, f"{drawn} lines drawn in the {s.line_direction} colour, set {name!r} has {want}")


def segment_to_drop(ui, vm, set_name):
    """(line number, its points, window pixel of its middle) of the longest segment of ``set_name`` whose
    middle has no other segment (of any set) and no mark within twice the grab radius (region px)."""
    radius = bpy.context.preferences.addons[MODULE].preferences.hit_radius_px
    marking = ext("core.tool.marking")
    segments, points = [], []
    for name in detected_sets():
        for line, pts in lines_of(name, PHOTO).items():
            xy = [vm.to_region(uv) for uv in pts]
            segments.append(((name, line), pts, np.array(xy)))
            points += xy
    points = np.array(points)
    best = None
    for key, pts, xy in segments:
        if key[0] != set_name:
            continue
        middle = (xy[0] + xy[-1]) / 2
        length = float(np.linalg.norm(xy[-1] - xy[0]))
        others = [s_xy[[0, -1]] for k, _, s_xy in segments if k != key]
        near_segment = marking.nearest_segment_within(others, middle, 2 * radius) is not None
        near_point = float(np.min(np.linalg.norm(points - middle, axis=1))) < 2 * radius
        if not near_segment and not near_point and (best is None or length > best[0]):
            best = (length, key[1], pts, middle)
    check(best is not None, f"no segment of {set_name!r} stands clear of the others")
    length, line, pts, middle = best
    pix = vm.region.x + round(middle[0]), vm.region.y + round(middle[1])
    ui.log(f"dropping line {line} of {set_name!r}: {pts[0]} -> {pts[-1]} ({length:.0f} region px), click at {pix}")
    return line, pts, pix


def same_lines(a, b, tol=1e-6):
    """Whether two {line: points} hold the same segments (whatever their numbers)."""
    key = sorted(tuple(round(c / tol) for p in pts for c in p) for pts in a.values())
    return key == sorted(tuple(round(c / tol) for p in pts for c in p) for pts in b.values())


def scenario(ui):
    folder, doc, truth = rendered_project(EXAMPLE)
    image = image_of(folder, doc, PHOTO)
    tp = truth["photos"][PHOTO]
    K = tp["K"]
    W, H = tp["size"]
    area, region, sidebar = yield from open_photo(ui, ARGS.zip, image)
    body = tz().cameras[tz().photos[PHOTO].camera]
    body.principal_point = "KNOWN"
    ext("addon.properties").set_exact(body, "principal_point_px", (float(K[0, 2]), float(K[1, 2])))
    ui.log(f"photo {image} ({W}x{H}); camera body {body.name!r}: principal point known, "
           f"({K[0, 2]:g}, {K[1, 2]:g}); truth f {K[0, 0]:g}")
    layout = layout_rects(ui, area, region, sidebar)
    ui.save_layout("detect-layout.json", **layout)

    # Detect Lines, This Photo (the first button after the row's label).
    yield from ui.click_button(area, sidebar, "bpy.ops.trapeze.detect_lines(scope='ACTIVE')",
                               columns=(0.45, 0.4, 0.5))
    yield until(lambda: modal_running() or detected_sets(), what="Detect Lines started")
    # (A photo this small may be done before the first look: the modal run is then not seen, only its end.)
    ui.log(f"Detect Lines running modal: {'seen' if modal_running() else 'already finished'}")
    yield until(lambda: not modal_running() and detected_sets(), timeout=60, what="Detect Lines finished")
    sets = detected_sets()
    ui.log("detected: " + ", ".join(f"{n} ({s.line_direction}, {len(lines_of(n, PHOTO))} lines)" for n, s in sets.items()))
    check_directions(ui, tp)
    vm = ViewMap(ui, area, region, (W, H))
    check_drawing(ui, area, region)
    ui.redraw()
    yield 0.5
    ui.screenshot("detect-lines.png")

    # The Lines tool: a click on a detected segment drops it (one undo step).
    x_set = next(n for n, s in sets.items() if s.line_direction == "X")
    before = lines_of(x_set, PHOTO)
    yield from start_tool(ui, area, sidebar, "line_direction='X'", (0.35, 0.3, 0.4), tool_type="LINES")
    line, pts, pix = segment_to_drop(ui, vm, x_set)
    yield from ui.move(*pix, steps=3)
    yield until(lambda: session().hover_segment == (x_set, line), what="the segment under the mouse lit up")
    yield 0.3
    ui.screenshot("detect-hover.png")
    yield from ui.click(*pix)
    yield until(lambda: len(lines_of(x_set, PHOTO)) == len(before) - 1, what="the segment dropped")
    after = lines_of(x_set, PHOTO)
    check(same_lines(after, {k: v for k, v in before.items() if k != line}),
          "the click changed other segments than the one under it")
    yield 0.3
    check(session().message.startswith("dropped segment"), f"the header after the drop: {session().header()!r}")
    ui.log(f"header after the drop: {session().header()!r}")
    yield from leave_tool(ui, region)
    yield from undo(ui, region, lambda: same_lines(lines_of(x_set, PHOTO), before), "Ctrl+Z: the segment back")

    # Solve (the Solve panel is near the end: scroll there; Solve shares its row with Build Scene).
    yield from ui.scroll(sidebar, 30)
    yield 0.2
    yield from ui.click_button(area, sidebar, "bpy.ops.trapeze.solve(", columns=(0.25, 0.12, 0.5))
    yield until(lambda: bool(tz().result) and not tz().result_stale, what="a solve result", timeout=60)
    ph = solved_result().photos[PHOTO]
    fu = ph.K[0, 0]
    ui.log(f"solved: f {fu:.2f} +- {ph.std.get('fu')} px (truth {K[0, 0]:g}: {100 * (fu / K[0, 0] - 1):+.2f} %), "
           f"rms {ph.rms_px:.3f} px")
    check(abs(fu / K[0, 0] - 1) < FOCAL_TOLERANCE, f"solved focal {fu:.1f} px, truth {K[0, 0]:g}")
    ui.redraw()
    yield 0.5
    ui.screenshot("detect-solved.png")

    # Build Scene: the photo's camera in the Trapeze collection, with the solved lens.
    yield from ui.click_button(area, sidebar, "bpy.ops.trapeze.build_scene(", columns=(0.75, 0.88, 0.6))
    coll_name = ext("addon.scene_builder").COLLECTION
    yield until(lambda: coll_name in bpy.data.collections and PHOTO in bpy.data.collections[coll_name].objects,
                what=f"the {coll_name!r} collection with the photo's camera", timeout=60)
    built = {ob.name: ob.type for ob in bpy.data.collections[coll_name].objects}
    ui.log(f"built in {coll_name!r}: {built}")
    check(built == {PHOTO: "CAMERA"}, f"Build Scene made {built}, not the photo's camera alone")
    cam = bpy.data.objects[PHOTO].data
    check(abs(cam.lens * W / cam.sensor_width / fu - 1) < 1e-5,
          f"the built camera's lens {cam.lens:.4f} mm is not the solved focal {fu:.2f} px")


run(scenario)
