"""GPU drawing of the overlay (only this module touches ``gpu``/``blf``; background mode never runs it)."""

from __future__ import annotations

import blf
import gpu
from gpu_extras.batch import batch_for_shader

from ..core.tool import marking
from .preferences import get_prefs


def _lines(lines, region):
    if not lines:
        return
    shader = gpu.shader.from_builtin("POLYLINE_UNIFORM_COLOR")
    shader.uniform_float("viewportSize", (region.width, region.height))
    for p, q, col, width in lines:
        batch = batch_for_shader(shader, "LINES", {"pos": [(p[0], p[1]), (q[0], q[1])]})
        shader.uniform_float("lineWidth", width)
        shader.uniform_float("color", col)
        batch.draw(shader)


def _points(points):
    if not points:
        return
    shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    for p, col, size in points:
        gpu.state.point_size_set(size)
        batch = batch_for_shader(shader, "POINTS", {"pos": [(p[0], p[1])]})
        shader.uniform_float("color", col)
        batch.draw(shader)
    gpu.state.point_size_set(1.0)


def _labels(labels):
    font = 0
    blf.size(font, 12)
    # A dark shadow keeps the labels legible on any photo (blur level 3 exists
    # in every Blender from 4.2; the outline level 6 is newer).
    blf.enable(font, blf.SHADOW)
    blf.shadow(font, 3, 0.0, 0.0, 0.0, 0.9)
    blf.shadow_offset(font, 1, -1)
    for p, text, col in labels:
        blf.color(font, *col)
        blf.position(font, p[0], p[1], 0)
        blf.draw(font, text)
    blf.disable(font, blf.SHADOW)


def _magnifier(mag, region, photo_ob, photo_size):
    """A square around the mouse showing the photo's pixels under the dragged mark, enlarged."""
    bgs = photo_ob.data.background_images
    image = bgs[0].image if len(bgs) else None
    if image is None:
        return
    prefs = get_prefs()
    side = float(prefs.magnifier_px)
    half_src = side / (2.0 * prefs.magnifier_zoom)
    uv, mouse, snap = mag
    W, H = photo_size
    u0, v0, u1, v1 = marking.magnifier_source(uv, (W, H), half_src)
    x0, y0 = mouse[0] + 20, mouse[1] + 20
    tex = gpu.texture.from_image(image)
    shader = gpu.shader.from_builtin("IMAGE")
    # Texture coordinates have v up from the bottom; image pixels have v down from the top.
    coords = [(x0, y0), (x0 + side, y0), (x0 + side, y0 + side), (x0, y0 + side)]
    tc = [(u0 / W, 1 - v1 / H), (u1 / W, 1 - v1 / H), (u1 / W, 1 - v0 / H), (u0 / W, 1 - v0 / H)]
    batch = batch_for_shader(shader, "TRI_FAN", {"pos": coords, "texCoord": tc})
    shader.uniform_sampler("image", tex)
    batch.draw(shader)
    # Cross-hair where the mark is.
    cx = x0 + (uv[0] - u0) / (u1 - u0) * side
    cy = y0 + (v1 - uv[1]) / (v1 - v0) * side
    _lines([((cx - 8, cy), (cx + 8, cy), (1, 0.2, 0.2, 1), 1.5), ((cx, cy - 8), (cx, cy + 8), (1, 0.2, 0.2, 1), 1.5)],
           region)
    if snap is not None:  # where the mark goes when dropped: a green cross-hair
        sx = x0 + (snap[0] - u0) / (u1 - u0) * side
        sy = y0 + (v1 - snap[1]) / (v1 - v0) * side
        green = (0.2, 1.0, 0.4, 1.0)
        _lines([((sx - 8, sy), (sx + 8, sy), green, 1.5), ((sx, sy - 8), (sx, sy + 8), green, 1.5)], region)
    outline = [(coords[i], coords[(i + 1) % 4], (1, 1, 1, 1), 1.0) for i in range(4)]
    _lines(outline, region)


def draw(items, scene, region, _rv3d):
    gpu.state.blend_set("ALPHA")
    _lines(items["extensions"], region)  # under the marks: they run on from the marked lines
    _lines(items["epipolar"], region)  # the Point tool's guide, under the marks too
    _lines(items["lines"], region)
    _points(items["points"])
    _labels(items["labels"])
    if items["magnifier"] is not None:
        photo = scene.trapeze.active()
        _magnifier(items["magnifier"], region, photo.object, (int(photo.size[0]), int(photo.size[1])))
    gpu.state.blend_set("NONE")
