"""UI scenario: mark a box on a rendered synthetic photo with simulated clicks,
drag, cancel, undo/redo, solve from the sidebar, compare with the truth.

    tools/blender_tier.py ui tests/blender_ui/marking.py --zip build

The photo is a Cycles render of a synthetic scene with known cameras and
corners: the shipped example's (``examples/synthetic/``, issue 4) when the
checkout has one, else the tier's own (``--synthetic DIR``, made by
``tests/blender_background/render.py``). The first photo of its project is
used, and the box with the most marked corners in it. The truth
(``truth.json``, read by ``tests/blender_background/truth.py``) gives every
corner's image position.

1. Installs the extension zip in the real UI, turns Region Overlap off (the
   sidebar then takes its own room, so the photo is not under it), removes
   the startup scene's objects and adds the photo with ``trapeze.add_photo``;
   when the truth's principal point is not the image centre, the photo's
   camera body gets a free principal point (the prior a user sets in the
   sidebar).
2. Enters the camera view with numpad 0, opens the sidebar's Trapeze tab,
   frames the camera with Home, and starts the Mark tool with the sidebar's
   **Box** button (found by hovering, clicked with the mouse).
3. Clicks the box's visible corners in the tool's order (S skips the hidden
   one) at the window pixels nearest to where the photo shows them, computed
   independently of the add-on (Blender's own ``view_frame`` projected into
   the region, so through the view's real zoom); after the first four, with
   the mouse near the next corner, the live wireframe guide is on screen
   (screenshot) and in the overlay's items. Every mark must be within 0.5
   image px of its click; the "marked" message must outlast the last click's
   release.
4. Drags one mark (it follows the mouse 1:1), then with Shift (slowed down by
   the preference's precision factor), taking a screenshot of the magnifier
   while the button is down; starts a new box, clicks two corners and cancels
   it with Esc (no shape added, and "cancelled 'box.001'" stays in the
   header after Esc's release and a mouse move: screenshot); leaves the tool
   with Esc.
5. Ctrl+Z twice (both drags undone), Ctrl+Shift+Z (the first drag redone),
   Ctrl+Z (undone again): the marks are back where they were clicked.
6. Clicks the sidebar's **Solve** button; the solved focal length, principal
   point and pose must match the truth (the marks are the truth quantised to
   the view's pixels) and the RMS be under 1.5 px.

``out/ui/marking-layout.json`` says where the viewport and the sidebar are
on them (``make screenshots`` crops the README's from it). Screenshots in ``out/ui/``: ``marking-guide.png`` (the box half placed, its
wireframe guide), ``marking-marks.png`` (camera view, photo and marks),
``marking-magnifier.png`` (a Shift-drag), ``marking-cancelled.png`` (the
header after Esc), ``marking-solved.png`` (the overlay with residuals after
the solve), ``marking-sidebar.png`` (the sidebar scrolled to the results).
"""

import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bpy  # noqa: E402
import numpy as np  # noqa: E402

from harness import check, parse_args, run, until  # noqa: E402
from trapeze_ui import (EXAMPLE, MODULE, ViewMap, dist, ext, image_of, layout_rects, leave_tool, marks_of, open_photo,  # noqa: E402
                        rect_around, rendered_project, session, solved_result, start_tool, tz, undo)

ARGS = parse_args(synthetic=dict(default=None, help="render.py's output folder (used without examples/synthetic)"))


def photo_set():
    """(folder, project document, truth, photo id, box id, image path)."""
    folder, doc, truth = rendered_project(EXAMPLE, ARGS.synthetic)
    photo = doc["photos"][0]
    boxes = [s for s in doc["shapes"] if s["kind"] == "parallelepiped" and photo["id"] in s["marks"]]
    check(boxes, f"no box is marked in photo {photo['id']} of {folder}")
    box = max(boxes, key=lambda s: len(s["marks"][photo["id"]]))
    return folder, doc, truth, photo["id"], box["id"], image_of(folder, doc, photo["id"])


def rotation_angle_deg(Ra, Rb):
    c = (np.trace(np.asarray(Ra) @ np.asarray(Rb).T) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def pose_in_box_frame(R, t, corners):
    """(rotation, camera centre / |a|) of a camera x = R X + t in a box's own
    frame: corner 000 at the origin, edge a along x, b in the xy plane."""
    X = {k: np.asarray(corners[k], float) for k in ("000", "100", "010")}
    a, b = X["100"] - X["000"], X["010"] - X["000"]
    e1 = a / np.linalg.norm(a)
    e2 = b - (b @ e1) * e1
    e2 /= np.linalg.norm(e2)
    F = np.column_stack([e1, e2, np.cross(e1, e2)])  # box frame -> world
    R = np.asarray(R, float)
    centre = -R.T @ np.asarray(t, float).reshape(3)
    return R @ F, F.T @ (centre - X["000"]) / np.linalg.norm(a)


def scenario(ui):
    folder, doc, truth, PHOTO, BOX, image = photo_set()
    tp, tb = truth["photos"][PHOTO], truth["shapes"][BOX]
    true_uv = tb["uv"][PHOTO]
    visible = set(next(s for s in doc["shapes"] if s["id"] == BOX)["marks"][PHOTO])
    W, H = tp["size"]
    K = tp["K"]
    ui.log(f"photo {image} ({W}x{H}, truth fu {K[0, 0]:g} fv {K[1, 1]:g} u0 {K[0, 2]:g} v0 {K[1, 2]:g}); "
           f"box {BOX!r}, visible corners {sorted(visible)}")

    # This scenario measures where a click lands through the real UI, so marks must stay where they
    # are clicked: snapping moves them onto the render's corners, and is tested headless in
    # tests/blender/test_mark_tool.py.
    area, region, sidebar = yield from open_photo(ui, ARGS.zip, image, snapping=False)
    check(tz().photos.get(PHOTO) is not None, f"no photo {PHOTO!r} after add_photo")
    pp_free = abs(K[0, 2] - W / 2) > 1e-6 or abs(K[1, 2] - H / 2) > 1e-6
    if pp_free:
        body = tz().cameras[tz().photos[PHOTO].camera]
        body.principal_point = "FREE"
        ui.log(f"camera body {body.name!r}: principal point free (the truth's is not the image centre)")
    # (The Box button is the first of a row of three: scan the left quarter.)
    yield from start_tool(ui, area, sidebar, "bpy.ops.trapeze.mark(shape_type='BOX')", (0.25, 0.12, 0.5),
                          state="MARK")

    # Where things are on the screenshots, for cropping them (make screenshots).
    layout = layout_rects(ui, area, region, sidebar)
    ui.save_layout("marking-layout.json", **layout)

    # Click the visible corners in the tool's order; S skips a hidden one.
    vm = ViewMap(ui, area, region, (W, H))
    clicked = {}
    shape_id = session().marking.name
    order = ext("core.tool.marking").BOX_CLICK_ORDER
    overlay = ext("addon.overlay")
    for n, lab in enumerate(order):
        check(session().marking is not None and session().marking.next_corner() == lab,
              f"the tool asks for {session().marking and session().marking.next_corner()}, expected {lab}")
        if n == 4:
            # Four corners fix the live wireframe guide: the rest are guessed, drawn thin,
            # and the next one is labelled. The mouse near it, as a user's would be.
            pix, _ = vm.window_pixel((true_uv[lab][0] + 8, true_uv[lab][1] - 8))
            yield from ui.move(*pix, steps=3)
            yield 0.3
            items = overlay.overlay_items(bpy.context.scene, region, ui.region_3d(area), session())
            guide = [ln for ln in items["lines"] if ln[2] == overlay.COL_GUIDE]
            ui.log(f"guide: {len(guide)} guessed edges, labels {[t for _, t, _ in items['labels'] if 'next' in t]}")
            check(len(guide) == 9 and any(f"next: {lab}" in t for _, t, _ in items["labels"]),
                  "no live wireframe guide after four corners")
            ui.screenshot("marking-guide.png")
        if lab in visible:
            pix, uv_click = vm.window_pixel(true_uv[lab])
            clicked[lab] = uv_click
            yield from ui.click(*pix)
        else:
            yield from ui.press("S")
        if lab != order[-1]:
            yield until(lambda: session().marking is None or session().marking.next_corner() != lab,
                        what=f"corner {lab} taken")
    yield until(lambda: session().state == "IDLE" and len(marks_of(shape_id, PHOTO)) == len(visible),
                what="the box committed")
    marks = marks_of(shape_id, PHOTO)
    errors = {lab: dist(marks[lab], clicked[lab]) for lab in clicked}
    ui.log("mark - click (image px): " + ", ".join(f"{k} {v:.3f}" for k, v in errors.items()))
    ui.log("mark - truth (image px): " + ", ".join(f"{k} {dist(marks[k], true_uv[k]):.3f}" for k in marks))
    check(max(errors.values()) < 0.5, f"a mark is {max(errors.values()):.3f} px from its click")
    # The box on the screenshots, with a margin for the labels ("marks" in the layout).
    layout["marks"] = rect_around(layout, vm, true_uv.values())
    ui.save_layout("marking-layout.json", **layout)
    yield 0.3
    check(session().message.startswith(f"marked '{shape_id}'"),
          f"the 'marked' message did not outlast the click's release: {session().header()!r}")
    ui.screenshot("marking-marks.png")

    # Drag 001 by (+24, +12) region px: it follows the mouse 1:1.
    lab = dragged = "001"
    before = marks[lab]
    (x, y), _ = vm.window_pixel(before)
    yield from ui.drag(x, y, x + 24, y + 12, steps=6)
    yield until(lambda: session().state == "IDLE", what="drag finished")
    after1 = marks_of(shape_id, PHOTO)[lab]
    expect = (before[0] + 24 / vm.sx, before[1] - 12 / vm.sy)
    ui.log(f"drag: {before} -> {after1}, expected {expect}")
    check(dist(after1, expect) < 0.5, f"the dragged mark is {dist(after1, expect):.3f} px off")

    # Shift-drag by 60 region px: slowed down by the precision factor.
    factor = bpy.context.preferences.addons[MODULE].preferences.precision_factor
    (x, y), _ = vm.window_pixel(after1)

    def magnifier():
        yield 0.3
        check(session().drag is not None, "no drag under way")
        ui.screenshot("marking-magnifier.png")

    yield from ui.drag(x, y, x + 60, y, steps=6, shift=True, hold=magnifier)
    yield until(lambda: session().state == "IDLE", what="shift-drag finished")
    after2 = marks_of(shape_id, PHOTO)[lab]
    moved = after2[0] - after1[0]
    ui.log(f"shift-drag: moved {moved:.3f} image px for {60 / vm.sx:.3f} (precision factor {factor})")
    check(abs(moved - 60 / vm.sx * factor) < 0.5 and abs(after2[1] - after1[1]) < 0.5,
          f"a Shift-drag of 60 region px moved the mark {moved:.3f} image px")

    # A new box, two corners, Esc: cancelled, nothing added, and the message stays.
    n_shapes = len(tz().shapes)
    yield from ui.press("N")
    yield until(lambda: session().state == "MARK", what="a new box")
    new_name = session().marking.name
    for lab in ("000", "100"):
        pix, _ = vm.window_pixel((true_uv[lab][0] + 30, true_uv[lab][1] + 30))
        yield from ui.click(*pix)
    yield until(lambda: len(session().marking.placed()) == 2, what="two corners of the new box")
    yield from ui.press("ESC")  # press and release
    yield until(lambda: session().state == "IDLE", what="the new box cancelled")
    check(len(tz().shapes) == n_shapes, "Esc did not cancel the new shape")
    yield from ui.move(*ui.center(region), steps=2)
    yield 0.3
    want = f"cancelled '{new_name}'"
    check(session().header().startswith(want + " | "),
          f"the header lost {want!r} after Esc's release and a move: {session().header()!r}")
    ui.log(f"header after Esc, its release and a move: {session().header()!r}")
    ui.screenshot("marking-cancelled.png")

    # Esc again leaves the tool.
    yield from leave_tool(ui, region)

    # Undo both drags, redo one, undo it again.
    for redo, want_uv, what in [
        (False, after1, "undo the Shift-drag"),
        (False, before, "undo the drag"),
        (True, after1, "redo the drag"),
        (False, before, "undo the drag again"),
    ]:
        yield from undo(ui, region, lambda: dragged in marks_of(shape_id, PHOTO)
                        and dist(marks_of(shape_id, PHOTO)[dragged], want_uv) < 1e-3, what, redo=redo)
    marks = marks_of(shape_id, PHOTO)
    check(max(dist(marks[k], clicked[k]) for k in clicked) < 0.5, "the marks are not back at the clicks")

    # Solve with the sidebar's button (the Solve panel is near the end: scroll there first).
    sidebar = ui.region(area, "UI")
    yield from ui.scroll(sidebar, 30)
    yield 0.2
    # (Solve may share its row with another button: scan the left quarter first.)
    yield from ui.click_button(area, sidebar, "bpy.ops.trapeze.solve(", columns=(0.25, 0.12, 0.5))
    yield until(lambda: bool(tz().result) and not tz().result_stale, what="a solve result", timeout=60)
    result = solved_result()
    ph = result.photos[PHOTO]
    fu, fv, u0, v0 = ph.K[0, 0], ph.K[1, 1], ph.K[0, 2], ph.K[1, 2]
    ui.log(f"solved: fu {fu:.2f} fv {fv:.2f} (truth {K[0, 0]:g}), principal point ({u0:.1f}, {v0:.1f}) "
           f"(truth ({K[0, 2]:g}, {K[1, 2]:g})), rms {ph.rms_px:.3f} px")
    # Within the solve's own uncertainty (3 sigma: the clicks are the truth
    # rounded to the view's pixels), and 3 %.
    sd = {k: ph.std.get(k) for k in ("fu", "u0", "v0")}
    ui.log("standard deviations: " + ", ".join(f"{k} {v:.2f} px" for k, v in sd.items() if v is not None))
    check(sd["fu"] is not None and abs(fu - K[0, 0]) < 3 * sd["fu"] and abs(fu - K[0, 0]) / K[0, 0] < 0.03,
          f"solved focal {fu:.1f} +- {sd['fu']} px, truth {K[0, 0]:g}")
    if pp_free:
        check(all(sd[k] is not None for k in ("u0", "v0")) and abs(u0 - K[0, 2]) < 3 * sd["u0"]
              and abs(v0 - K[1, 2]) < 3 * sd["v0"], f"solved principal point ({u0:.1f}, {v0:.1f}) +- "
              f"({sd['u0']}, {sd['v0']}), truth ({K[0, 2]:g}, {K[1, 2]:g})")
    # The box's shape: b / a and c / a against the truth's.
    sr = result.shapes[shape_id]
    T = {k: np.asarray(tb["corners"][k], float) for k in ("000", "100", "010", "001")}
    ta = np.linalg.norm(T["100"] - T["000"])
    for edge, lab in (("b", "010"), ("c", "001")):
        want_ratio = np.linalg.norm(T[lab] - T["000"]) / ta
        got, sdl = sr.lengths[edge] / sr.lengths["a"], (sr.std.get("lengths") or {}).get(edge)
        ui.log(f"box {edge}/a: solved {got:.4f} (+- {sdl}), truth {want_ratio:.4f}")
        check(abs(got - want_ratio) / want_ratio < 0.03, f"box {edge}/a {got:.4f}, truth {want_ratio:.4f}")
    # The pose, up to the scale (the tool's box has no known length) and the
    # frame (the truth's may be another shape's): in the box's own frame
    # (000 at the origin, a along x, b in the xy plane), the camera's rotation
    # and its distance to corner 000 in units of edge a.
    solved_pose = pose_in_box_frame(ph.R, ph.t, result.shapes[shape_id].corners)
    true_pose = pose_in_box_frame(tp["R"], tp["t"], tb["corners"])
    angle = rotation_angle_deg(solved_pose[0], true_pose[0])
    rel_solved, rel_true = np.linalg.norm(solved_pose[1]), np.linalg.norm(true_pose[1])
    ui.log(f"camera to corner 000 in edges a: solved {rel_solved:.4f}, truth {rel_true:.4f}; "
           f"rotation off by {angle:.3f} deg")
    check(abs(rel_solved - rel_true) / rel_true < 0.03, "the solved camera distance differs from the truth")
    check(angle < 1.0, f"the solved camera rotation is {angle:.2f} deg off")
    check(ph.rms_px < 1.5, f"RMS reprojection error {ph.rms_px:.3f} px")
    ui.redraw()
    yield 0.5
    ui.screenshot("marking-solved.png")
    # The sidebar's results, scrolled to the end.
    yield from ui.scroll(sidebar, 30)
    yield 0.5
    ui.screenshot("marking-sidebar.png")


run(scenario)
