"""UI scenario: mark a box on a synthetic photo with simulated clicks, drag,
cancel, undo/redo, solve from the sidebar, compare with the truth.

    tools/blender_tier.py ui tests/blender_ui/marking.py --zip build

1. Installs the extension zip in the real UI; builds a one-photo, one-box
   synthetic scene with the extension's own ``core.synthetic`` (a 2 x 1.5 x 1
   cuboid seen by a 1100 px camera, 1024 x 768) and draws the photo (the
   visible faces filled, so its corners are known exactly); adds it with
   ``trapeze.add_photo``.
2. Enters the camera view with numpad 0, opens the sidebar's Trapeze tab and
   starts the Mark tool with the sidebar's **Box** button (found by hovering,
   clicked with the mouse).
3. Clicks the box's visible corners in the tool's order (S skips the hidden
   one) at the window pixels nearest to where the photo shows them, computed
   independently of the add-on (Blender's own ``view_frame`` projected into
   the region, so through the view's real zoom). Every mark must be within
   0.5 image px of its click.
4. Drags one mark (it follows the mouse 1:1), then with Shift (slowed down by
   the preference's precision factor), taking a screenshot of the magnifier
   while the button is down; starts a new box, clicks two corners and cancels
   it with Esc (no shape added); leaves the tool with Esc.
5. Ctrl+Z twice (both drags undone), Ctrl+Shift+Z (the first drag redone),
   Ctrl+Z (undone again): the marks are back where they were clicked.
6. Clicks the sidebar's **Solve** button; the solved focal length and pose
   must match the truth (the marks are the truth quantised to the view's
   pixels) and every corner reproject within 1.5 px.

Screenshots in ``out/ui/``: ``marking-marks.png`` (camera view, photo and
marks), ``marking-magnifier.png`` (a Shift-drag), ``marking-solved.png``
(the overlay with residuals after the solve), ``marking-sidebar.png`` (the
sidebar scrolled to the solve's results).
"""

import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bpy  # noqa: E402
import numpy as np  # noqa: E402
from bpy_extras.view3d_utils import location_3d_to_region_2d  # noqa: E402

from harness import check, parse_args, run, until  # noqa: E402

ARGS = parse_args()
MODULE = "bl_ext.user_default.trapeze"
W, H = 1024, 768
F_TRUE = 1100.0
PHOTO = "synthetic"  # the photo's id: add_photo names it after the file


def ext(name):
    """A module of the installed extension (its own copy of the core)."""
    import importlib

    return importlib.import_module(f"{MODULE}.{name}")


# -- the synthetic photo ---------------------------------------------------------

def make_scene():
    syn = ext("core.synthetic")
    sc = syn.Scene()
    sc.add_body("body", syn.K_matrix(F_TRUE, u0=W / 2, v0=H / 2), (W, H), principal_point="center")
    R, t = syn.look_at((-2.5, -5.5, 3.0), (1.0, 0.75, 0.5))
    sc.add_photo(PHOTO, "body", R, t)
    sc.add_box("house", (2.0, 1.5, 1.0),
               known={"angles_deg": {"ab": 90, "bc": 90, "ca": 90}, "lengths": {"a": 2.0}})
    project, truth = sc.project(noise_px=0.0)
    return project, truth


def project_corners(truth, shape="house", photo=PHOTO):
    """label -> (u, v) of all eight corners, and the camera centre (format frame)."""
    labels = ext("core.project").BOX_LABELS
    K, R, t = truth.K[photo], truth.R[photo], truth.t[photo]
    X = np.asarray(truth.corners[shape], float)
    x = (K @ (R @ X.T + t.reshape(3, 1))).T
    uv = x[:, :2] / x[:, 2:3]
    return dict(zip(labels, map(tuple, uv))), dict(zip(labels, X)), -R.T @ t


def draw_photo(path, truth):
    """The photo: sky/ground background, the visible faces filled in three greys."""
    faces = ext("core.project").BOX_FACES
    uv, X, centre = project_corners(truth)
    centroid = np.mean(list(X.values()), axis=0)
    img = np.zeros((H, W, 3), np.float32)
    img[: H // 2] = (0.55, 0.65, 0.8)
    img[H // 2:] = (0.35, 0.4, 0.3)
    vv, uu = np.mgrid[0:H, 0:W] + 0.5  # pixel centres, v down
    shades = [0.85, 0.6, 0.4]
    visible = []
    for name, labs in faces.items():
        fc = np.mean([X[lab] for lab in labs], axis=0)
        if np.dot(fc - centroid, centre - fc) <= 0:
            continue  # faces away from the camera
        poly = np.array([uv[lab] for lab in labs])
        # Inside a convex polygon: the same side of every edge.
        sides = []
        for i in range(4):
            (u0, v0), (u1, v1) = poly[i], poly[(i + 1) % 4]
            sides.append((u1 - u0) * (vv - v0) - (v1 - v0) * (uu - u0))
        inside = np.all(np.array(sides) >= 0, axis=0) | np.all(np.array(sides) <= 0, axis=0)
        g = shades[len(visible) % 3]
        img[inside] = (g, g * 0.95, g * 0.9)
        visible.append(name)
    rgba = np.ones((H, W, 4), np.float32)
    rgba[..., :3] = img[::-1]  # Blender's rows go bottom-up
    im = bpy.data.images.new("trapeze-synthetic", W, H, alpha=False)
    im.pixels.foreach_set(rgba.ravel())
    im.filepath_raw = path
    im.file_format = "PNG"
    im.save()
    bpy.data.images.remove(im)
    return visible


# -- an independent map: image pixels <-> region pixels -----------------------------

class ViewMap:
    """From Blender's own camera frame in the region (``view_frame`` projected
    with ``location_3d_to_region_2d``), not from the add-on's maths."""

    def __init__(self, ui, area, region):
        scene = bpy.context.scene
        cam = scene.camera
        rv3d = ui.region_3d(area)
        pts = [location_3d_to_region_2d(region, rv3d, cam.matrix_world @ v)
               for v in cam.data.view_frame(scene=scene)]
        xs, ys = [p.x for p in pts], [p.y for p in pts]
        self.x0, self.x1, self.y0, self.y1 = min(xs), max(xs), min(ys), max(ys)
        self.sx, self.sy = (self.x1 - self.x0) / W, (self.y1 - self.y0) / H  # region px per image px
        self.region = region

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


# -- reading the add-on's state --------------------------------------------------------

def tz():
    return bpy.context.scene.trapeze


def session():
    return ext("addon.overlay").current_session()


def marks_of(shape_id, photo=PHOTO):
    get_exact = ext("addon.properties").get_exact
    s = tz().shapes.get(shape_id)
    if s is None:
        return {}
    return {m.label: tuple(get_exact(m, "co")) for m in s.marks if m.photo == photo}


def dist(a, b):
    return math.hypot(a[0] - b[0], a[1] - b[1])


def scenario(ui):
    check(ARGS.zip, "this scenario needs --zip (the extension)")
    yield from ui.close_splash()
    ui.install_extension(ARGS.zip)
    area, region = ui.view3d()
    for ob in list(bpy.data.objects):  # the default cube, light and camera
        bpy.data.objects.remove(ob)
    project, truth = make_scene()
    true_uv, _, _ = project_corners(truth)
    photo_path = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"{PHOTO}.png")
    faces = draw_photo(photo_path, truth)
    ui.log(f"photo {photo_path}: visible faces {faces}")

    with ui.override(area):
        check(bpy.ops.trapeze.add_photo(filepath=photo_path) == {"FINISHED"}, "add_photo failed")
    check(tz().photos.get(PHOTO) is not None, f"no photo {PHOTO!r} after add_photo")
    check(bpy.context.scene.camera == tz().photos[PHOTO].object, "the photo's camera is not the scene camera")

    # Camera view (numpad 0 over the viewport), then the Box button of the sidebar.
    yield from ui.press("NUMPAD_0", at=ui.center(region))
    yield until(lambda: ui.region_3d(area).view_perspective == "CAMERA", what="camera view")
    sidebar = yield from ui.sidebar(area, "Trapeze")
    yield 0.3
    # (The Box button is the first of a row of three: scan the left quarter.)
    yield from ui.click_button(area, sidebar, "bpy.ops.trapeze.mark(shape_type='BOX')", columns=(0.25, 0.12, 0.5))
    yield until(lambda: session() is not None and session().state == "MARK", what="the Mark tool")

    # Click the visible corners in the tool's order; S skips a hidden one.
    vm = ViewMap(ui, area, region)
    ui.log(f"camera frame in the region: x {vm.x0:.2f}..{vm.x1:.2f}, y {vm.y0:.2f}..{vm.y1:.2f}; "
           f"{vm.sx:.4f} region px per image px")
    visible = set(project.shapes[0].marks[PHOTO])
    clicked = {}
    shape_id = session().marking.name
    order = ext("core.marking").BOX_CLICK_ORDER
    for lab in order:
        check(session().marking is not None and session().marking.next_corner() == lab,
              f"the tool asks for {session().marking and session().marking.next_corner()}, expected {lab}")
        if lab in visible:
            pix, uv_click = vm.window_pixel(true_uv[lab])
            clicked[lab] = uv_click
            yield from ui.click(*pix)
        else:
            yield from ui.press("S")
        if lab != order[-1]:
            yield until(lambda: session().marking is None or session().marking.next_corner() != lab,
                        what=f"corner {lab} taken")
    yield until(lambda: session().state == "IDLE" and len(marks_of(shape_id)) == len(visible),
                what="the box committed")
    marks = marks_of(shape_id)
    errors = {lab: dist(marks[lab], clicked[lab]) for lab in clicked}
    ui.log("mark - click (image px): " + ", ".join(f"{k} {v:.3f}" for k, v in errors.items()))
    ui.log("mark - truth (image px): " + ", ".join(f"{k} {dist(marks[k], true_uv[k]):.3f}" for k in marks))
    check(max(errors.values()) < 0.5, f"a mark is {max(errors.values()):.3f} px from its click")
    yield 0.3
    ui.screenshot("marking-marks.png")

    # Drag 001 by (+24, +12) region px: it follows the mouse 1:1.
    lab = dragged = "001"
    before = marks[lab]
    (x, y), _ = vm.window_pixel(before)
    yield from ui.drag(x, y, x + 24, y + 12, steps=6)
    yield until(lambda: session().state == "IDLE", what="drag finished")
    after1 = marks_of(shape_id)[lab]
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
    after2 = marks_of(shape_id)[lab]
    moved = after2[0] - after1[0]
    ui.log(f"shift-drag: moved {moved:.3f} image px for {60 / vm.sx:.3f} (precision factor {factor})")
    check(abs(moved - 60 / vm.sx * factor) < 0.5 and abs(after2[1] - after1[1]) < 0.5,
          f"a Shift-drag of 60 region px moved the mark {moved:.3f} image px")

    # A new box, two corners, Esc: cancelled, nothing added.
    n_shapes = len(tz().shapes)
    yield from ui.press("N")
    yield until(lambda: session().state == "MARK", what="a new box")
    for lab in ("000", "100"):
        pix, _ = vm.window_pixel((true_uv[lab][0] + 30, true_uv[lab][1] + 30))
        yield from ui.click(*pix)
    yield until(lambda: len(session().marking.placed()) == 2, what="two corners of the new box")
    yield from ui.press("ESC")
    yield until(lambda: session().state == "IDLE", what="the new box cancelled")
    check(len(tz().shapes) == n_shapes, "Esc did not cancel the new shape")
    # (The tool's "cancelled" message is cleared by the next event, Esc's own
    # release included, so it is not checked here.)

    # Esc again leaves the tool.
    yield from ui.press("ESC")
    yield until(lambda: session() is None, what="the tool left")

    # Undo both drags, redo one, undo it again.
    at = ui.center(region)
    for key, shift, want, what in [
        ("Z", False, after1, "undo the Shift-drag"),
        ("Z", False, before, "undo the drag"),
        ("Z", True, after1, "redo the drag"),
        ("Z", False, before, "undo the drag again"),
    ]:
        yield from ui.press(key, ctrl=True, shift=shift, at=at)
        yield until(lambda: dragged in marks_of(shape_id) and dist(marks_of(shape_id)[dragged], want) < 1e-3,
                    what=what)
    marks = marks_of(shape_id)
    check(max(dist(marks[k], clicked[k]) for k in clicked) < 0.5, "the marks are not back at the clicks")

    # Solve with the sidebar's button.
    sidebar = ui.region(area, "UI")
    yield from ui.click_button(area, sidebar, "bpy.ops.trapeze.solve(")
    yield until(lambda: bool(tz().result) and not tz().result_stale, what="a solve result", timeout=60)
    core = ext("core")
    result = core.result_from_dict(json.loads(tz().result))
    ph = result.photos[PHOTO]
    fu, fv = ph.K[0, 0], ph.K[1, 1]
    ui.log(f"solved: fu {fu:.2f} fv {fv:.2f} (truth {F_TRUE}), rms {ph.rms_px:.3f} px")
    check(abs(fu - F_TRUE) / F_TRUE < 0.02, f"solved focal {fu:.1f} px, truth {F_TRUE}")
    # The pose, up to the format's frame and the scale (no length is known):
    # the camera's distance to corner 000 in units of edge a.
    corners = result.shapes[shape_id].corners
    X = {lab: np.asarray(corners[lab], float) for lab in ("000", "100")}
    R, t = np.asarray(ph.R), np.asarray(ph.t)
    rel_solved = np.linalg.norm(-R.T @ t - X["000"]) / np.linalg.norm(X["100"] - X["000"])
    Xt = np.asarray(truth.corners["house"], float)
    c_true = -truth.R[PHOTO].T @ truth.t[PHOTO]
    rel_true = np.linalg.norm(c_true - Xt[0]) / np.linalg.norm(Xt[4] - Xt[0])  # label order 000, 001, .., 100
    ui.log(f"camera to corner 000 in edges a: solved {rel_solved:.4f}, truth {rel_true:.4f}")
    check(abs(rel_solved - rel_true) / rel_true < 0.02, "the solved camera distance differs from the truth")
    check(ph.rms_px < 1.5, f"RMS reprojection error {ph.rms_px:.3f} px")
    ui.redraw()
    yield 0.5
    ui.screenshot("marking-solved.png")
    # The sidebar's results, scrolled to the end.
    yield from ui.scroll(sidebar, 30)
    yield 0.5
    ui.screenshot("marking-sidebar.png")


run(scenario)
