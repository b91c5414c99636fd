"""What the camera-view overlay shows, computed without the GPU (testable headless).

:func:`overlay_items` turns the scene's marks (and the marking tool's state)
into lines, points and labels in region pixels; ``draw_gpu`` draws them. The
draw handler is added on register and removed on unregister; in background
mode it is never called.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..core.tool import marking
from . import camera_view, detection, result_io, scene_io

# Module state, as Blender's draw handlers need it: the handler is added once, on register(), and
# Blender calls it with no arguments of ours, so what it draws beyond the scene reaches it through
# this module (the idiom of Blender's own templates and add-ons). Two things: the handler's handle,
# to remove it on unregister, and the running marking tool's session (addon.mark_tool.Session), whose
# clicks and hover are drawn on top of the marks. The tool owns the session: begin_session when it
# starts, end_session when it ends; current_session() is how the draw callback reads it.
_handler = None
_session = None

COL_PARALLEL = (1.0, 0.55, 0.1, 1.0)
COL_LEG = (0.1, 0.8, 1.0, 0.9)
COL_GUIDE = (1.0, 1.0, 1.0, 0.5)
COL_ACTIVE = (1.0, 1.0, 0.2, 1.0)
COL_MARK = (1.0, 1.0, 1.0, 1.0)
COL_HOVER = (1.0, 0.3, 1.0, 1.0)
#: A detected segment's end point (pixels): small, as a photo holds hundreds of them.
DETECTED_END_PX = 3.0
COL_SNAP = (0.2, 1.0, 0.4, 1.0)  # where a dragged mark snaps to
AXIS_COL = {"a": (1.0, 0.3, 0.3, 0.9), "b": (0.4, 1.0, 0.4, 0.9), "c": (0.4, 0.6, 1.0, 0.9)}
#: Lines sets of the world axes in Blender's axis colours (x red, y green, z blue) ...
LINES_AXIS_COL = {"X": (1.0, 0.2, 0.25, 1.0), "Y": (0.45, 0.85, 0.1, 1.0), "Z": (0.2, 0.5, 1.0, 1.0)}
#: ... and the other sets (free, or along a shape's edge) in colours none of the axes has, one a set in turn.
LINES_OTHER_COLS = ((1.0, 0.6, 0.0, 1.0), (0.85, 0.35, 1.0, 1.0), (0.1, 0.9, 0.85, 1.0), (1.0, 0.95, 0.3, 1.0),
                    (1.0, 0.5, 0.7, 1.0))
#: How bright an extension towards a vanishing point is, against its line's own colour.
EXTENSION_ALPHA = 0.45
#: A point's epipolar line (where its marks in other solved photos say it is in this one).
COL_EPIPOLAR = (1.0, 0.4, 0.9, 0.8)


def begin_session(session) -> None:
    """Draw this marking tool's state (the one a modal tool started) until `end_session`."""
    global _session
    _session = session


def end_session(session) -> None:
    """Stop drawing `session` (a no-op when another tool's session has replaced it since)."""
    global _session
    if _session is session:
        _session = None


def current_session():
    """The running marking tool's session, or None."""
    return _session


def _residuals(scene) -> dict:
    """{(shape, photo, label): residual in px} from the stored result (empty when none), corners' and lines'
    points alike."""
    result = result_io.stored_result(scene)
    out = {}
    for sid, s in ([*result.shapes.items(), *result.lines.items()] if result is not None else ()):
        for pid, r in s.residuals_px.items():
            for lab, d in r.items():
                out[(sid, pid, lab)] = float((d[0] ** 2 + d[1] ** 2) ** 0.5)
    return out


def lines_colours(shapes) -> dict:
    """{lines set name: rgba}: an axis set in its axis's colour, the others in LINES_OTHER_COLS in turn."""
    out, n = {}, 0
    for s in shapes:
        if s.kind == "LINES":
            out[s.name] = LINES_AXIS_COL.get(s.line_direction)
            if out[s.name] is None:
                out[s.name], n = LINES_OTHER_COLS[n % len(LINES_OTHER_COLS)], n + 1
    return out


def _extensions(lr, photo_id, pts: dict, m, region, colour) -> list:
    """Each marked line's extension towards the set's vanishing point in the solve (region pixels, clipped)."""
    if photo_id not in lr.vanishing_points:
        return []
    # The vanishing point is the solved pinhole camera's, so the extension is straight in the shown image's
    # pixels (the photo's, or its undistorted copy's): draw it there.
    frame = m.frame
    corners = frame.region_to_image([(0.0, 0.0), (float(region.width), float(region.height))])
    rect = (*corners.min(axis=0), *corners.max(axis=0))  # the region in shown-image pixels
    res = lr.residuals_px.get(photo_id, {})
    vp, direction = lr.vanishing_points[photo_id], lr.image_directions.get(photo_id)
    col = (*colour[:3], EXTENSION_ALPHA)
    out = []
    for labels in scene_io.lines_of_labels(pts).values():
        if not all(lab in res for lab in labels) or (vp is None and direction is None):
            continue  # marked since the solve
        on_line = [np.add(pts[lab], res[lab]) for lab in labels]  # residual: from the mark to its solved line
        seg = marking.line_extension(list(m.shown(on_line)), vp, direction, rect)
        if seg is not None:
            out.append((frame.image_to_region(seg[0]), frame.image_to_region(seg[1]), col, 1.0))
    return out


def epipolar_lines(scene, photo, m, point_id: str) -> list:
    """The epipolar lines in ``photo`` of point ``point_id``'s marks in the other photos, as lines ``(p, q, rgba,
    width)`` in region pixels, clipped to the photo. The cameras are the stored solve's, stale or not: the
    point's first click is what makes it stale, and those cameras are still the best guess at hand. A straight
    line: where the solve has lens distortion it is the undistorted geometry's, off by the distortion."""
    result = result_io.stored_result(scene)
    s = scene.trapeze.shapes.get(point_id) if point_id else None
    if result is None or s is None or s.kind != "POINT" or photo.name not in result.photos:
        return []
    here = result.photos[photo.name]
    rect = (0.0, 0.0, float(photo.size[0]), float(photo.size[1]))
    out = []
    for mk in s.marks:
        there = result.photos.get(mk.photo)
        if mk.photo == photo.name or there is None:
            continue
        F = marking.fundamental_matrix(there.K, there.R, there.t, here.K, here.R, here.t)
        seg = marking.epipolar_segment(F, (mk.co[0], mk.co[1]), rect)
        if seg is not None:
            out.append((m.image_to_region(seg[0]), m.image_to_region(seg[1]), COL_EPIPOLAR, 1.5))
    return out


def _mark_items(out: dict, s, photo_id: str, pts: dict, xy: dict, res: dict, hover) -> None:
    """Shape ``s``'s marks in the photo as points (residual colours after a solve) and labels, into ``out``."""
    detected = detection.is_detected(s)
    # Hundreds of detected segments: only their ends drawn (what a drag takes), small, and no labels (the
    # Shapes panel names the sets); the points between are the detector's samples along the edge.
    ends = ({lab for labels in scene_io.lines_of_labels(pts).values() for lab in (labels[0], labels[-1])}
            if detected else None)
    for i, mk in enumerate(s.marks):
        if mk.photo != photo_id or (ends is not None and mk.label not in ends):
            continue
        p = xy[mk.label]
        r = res.get((s.name, photo_id, mk.label))
        col = marking.residual_colour(r) if r is not None else COL_MARK
        if hover == (s.name, i):
            col = COL_HOVER
        out["points"].append((p, col, 7.0 if not detected or hover == (s.name, i) else DETECTED_END_PX))
        if detected:
            continue
        text = f"{s.name} {mk.label}" if mk.label in ("000", "X1", "1.1") else mk.label
        text = s.name if s.kind == "POINT" else text
        if r is not None:
            text += f" {r:.2f}px"
        out["labels"].append(((p[0] + 6, p[1] + 6), text, col))


def overlay_items(scene, region, rv3d, session=None) -> dict:
    """Lines ``(p, q, rgba, width)``, points ``(p, rgba, size)`` and labels ``(p, text, rgba)``
    in region pixels for the active photo, plus the magnifier ``(mark uv, mouse xy, snapped uv or None)``
    (uv in the pixels of the image the camera view shows)
    while dragging (the snapped uv: where the mark goes when dropped, if snapping moves it)."""
    tz = scene.trapeze
    photo = tz.active()
    out = {"lines": [], "extensions": [], "epipolar": [], "points": [], "labels": [], "magnifier": None, "photo": None}
    if (photo is None or camera_view.camera_missing(photo) or scene.camera != photo.object
            or rv3d.view_perspective != "CAMERA"):  # a photo pointed at a mesh (a script) has no camera view
        return out
    out["photo"] = photo.name
    m = camera_view.image_region_map(scene, region, rv3d, photo)
    result = result_io.stored_result(scene) if not tz.result_stale else None
    res = _residuals(scene) if result is not None and tz.show_residuals else {}
    active_shape = tz.shapes[tz.active_shape].name if 0 <= tz.active_shape < len(tz.shapes) else ""
    hover = session.hover if session is not None else None
    hover_segment = getattr(session, "hover_segment", None)
    line_cols = lines_colours(tz.shapes)
    for s in tz.shapes:
        pts = {mk.label: (mk.co[0], mk.co[1]) for mk in s.marks if mk.photo == photo.name}
        if not pts:
            continue
        xy = {lab: m.image_to_region(uv) for lab, uv in pts.items()}
        width = 2.5 if s.name == active_shape else 1.5
        if s.kind == "TRAPEZIUM" and all(k in xy for k in scene_io.TRAPEZIUM_LABELS):  # (a label a script broke)
            for p, q, kind in marking.trapezium_sides([xy[k] for k in scene_io.TRAPEZIUM_LABELS]):
                out["lines"].append((p, q, COL_PARALLEL if kind == "parallel" else COL_LEG, width))
        elif s.kind == "PARALLELEPIPED":
            for a, b in marking.BOX_EDGES:
                if a in xy and b in xy:
                    out["lines"].append((xy[a], xy[b], AXIS_COL[marking.BOX_EDGE_AXIS[(a, b)]], width))
        elif s.kind == "LINES":
            for line, labels in scene_io.lines_of_labels(pts).items():
                hovered = hover_segment == (s.name, line)  # the detected segment a click would drop
                for a, b in zip(labels, labels[1:]):
                    out["lines"].append((xy[a], xy[b], COL_HOVER if hovered else line_cols[s.name],
                                         width + 2.0 if hovered else width))
            if result is not None and s.name in result.lines:
                out["extensions"] += _extensions(result.lines[s.name], photo.name, pts, m, region, line_cols[s.name])
        _mark_items(out, s, photo.name, pts, xy, res, hover)
    point_id = getattr(session, "point_id", "") or active_shape  # the Point tool's point, else the active one
    out["epipolar"] = epipolar_lines(scene, photo, m, point_id)
    if session is not None and session.state == "MARK" and session.marking is not None:
        mk = session.marking
        placed = mk.placed()
        pxy = {lab: m.image_to_region(uv) for lab, uv in placed}
        if mk.kind == "trapezium":
            seq = [pxy[lab] for lab, _ in placed] + [m.image_to_region(m.region_to_image(session.mouse))]
            for p, q in zip(seq, seq[1:]):
                out["lines"].append((p, q, COL_ACTIVE, 2.0))
        else:
            guide = marking.box_guide(dict(placed))
            gxy = {lab: m.image_to_region(uv) for lab, uv in guide.items()}
            for a, b in marking.BOX_EDGES:
                if a in gxy and b in gxy:
                    solid = a in pxy and b in pxy
                    out["lines"].append((gxy[a], gxy[b], COL_ACTIVE if solid else COL_GUIDE, 2.0 if solid else 1.0))
            nxt = mk.next_corner()
            if nxt in gxy:
                out["labels"].append(((gxy[nxt][0] + 6, gxy[nxt][1] - 14), f"next: {nxt}?", COL_GUIDE))
        for lab, p in pxy.items():
            out["points"].append((p, COL_ACTIVE, 8.0))
            out["labels"].append(((p[0] + 6, p[1] + 6), lab, COL_ACTIVE))
    if session is not None and session.segment is not None:  # the Lines tool: the segment being drawn
        seg = session.segment
        a, b = m.image_to_region([seg["start"], seg["uv"]])
        out["lines"].append((a, b, LINES_AXIS_COL.get(session.line_direction, COL_ACTIVE), 2.5))
        out["points"] += [(a, COL_ACTIVE, 8.0), (b, COL_ACTIVE, 8.0)]
    if session is not None and getattr(session, "face_refs", None):  # the Face tool: the corners clicked so far
        at = [scene_io.face_ref_mark(tz, ref, photo.name) for ref in session.face_refs]
        seq = [m.image_to_region(uv) for uv in at if uv is not None]
        seq.append(m.image_to_region(m.region_to_image(session.mouse)))
        out["lines"] += [(p, q, COL_ACTIVE, 2.0) for p, q in zip(seq, seq[1:])]
        out["points"] += [(p, COL_ACTIVE, 8.0) for p in seq[:-1]]
    moving = session.drag or session.segment if session is not None else None
    if moving is not None:
        snap = moving.get("snap")
        # the magnifier samples the shown image (an undistorted copy, or the photo): its pixels, not the photo's
        out["magnifier"] = (tuple(m.shown(moving["uv"])), session.mouse, None if snap is None else tuple(m.shown(snap)))
        if snap is not None:
            out["points"].append((m.image_to_region(snap), COL_SNAP, 9.0))
    return out


def _draw_callback():
    ctx = bpy.context
    scene, region = ctx.scene, ctx.region
    space = ctx.space_data
    if scene is None or region is None or space is None or not hasattr(scene, "trapeze"):
        return
    if not scene.trapeze.show_overlay:
        return
    # late import: gpu and blf draw; background Blender (the bpy module of `trapeze build`) never gets here
    from . import draw_gpu

    items = overlay_items(scene, region, space.region_3d, current_session())
    if items["photo"] is not None:
        draw_gpu.draw(items, scene, region, space.region_3d)


def register():
    global _handler
    _handler = bpy.types.SpaceView3D.draw_handler_add(_draw_callback, (), "WINDOW", "POST_PIXEL")


def unregister():
    global _handler, _session
    if _handler is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handler, "WINDOW")
        _handler = None
    _session = None
