"""Snapping in Blender: the photo's pixels for ``core.image.snap``, and whether to snap.

The marking tool snaps a click (or a dropped mark) to the corner near it,
and a line's point across onto the edge the line lies on, when the
sidebar's "Snap to corners" is on (``scene.trapeze.snap_marks``, the
default) and the photo's image is loaded in its camera's background; Alt
places a mark without snapping. The maths is ``core.image.snap``; this module
only turns a Blender image into the array it takes.
"""

from __future__ import annotations

import json

import numpy as np

from ..core.image import snap
from ..core.base.conventions import MARK_COV_FIELD
from ..core.image.snap_project import SHAPE_AWARE_KINDS, snap_shape_corner
from .pixels import image_pixels
from .properties import json_get
from .scene_io import parse_line_label

# Module state: the last images snapped on, read and prepared once each (core.image.snap.SnapImage),
# so that a drag (a snap every mouse move) reads an image once and not 60 times a
# second. Keyed by the image's name, checked against its size and file path (an
# image reloaded from another file, or resized, is read again).
_pixels: dict[str, tuple[tuple, snap.SnapImage]] = {}
_MAX_CACHED = 4


def photo_image(photo):
    """The image shown behind a photo's camera (what the tool marks on), or None."""
    ob = photo.object
    if ob is None or ob.type != "CAMERA" or not len(ob.data.background_images):
        return None
    return ob.data.background_images[0].image


def photo_pixels(photo) -> snap.SnapImage | None:
    """The photo's image ready for snapping (its pixels (H, W, 3), top row first, as image pixels), or None.

    None when the photo has no image, its image has no pixels (not found on
    disk), or its size is not the photo's (marks are in the photo's pixels).
    """
    image = photo_image(photo)
    if image is None:
        return None
    w, h = (int(x) for x in image.size)
    if (w, h) != (int(photo.size[0]), int(photo.size[1])) or image.channels < 1:
        return None
    key = (w, h, image.filepath, image.channels)
    cached = _pixels.get(image.name)
    if cached is not None and cached[0] == key:
        return cached[1]
    # top row first, sRGB-encoded whatever the file's format (a 16-bit photo snaps as its 8-bit export does).
    # Alpha is not an edge.
    arr = snap.as_image(np.ascontiguousarray(image_pixels(image)[..., :3]))
    if len(_pixels) >= _MAX_CACHED:
        _pixels.pop(next(iter(_pixels)))
    _pixels[image.name] = (key, arr)
    return arr


def snapped(scene, photo, uv, free: bool = False, shape=None, photo_id: str = "",
            label: str = "") -> snap.SnapResult | None:
    """`uv` snapped to the photo's corner near it, or None when snapping is off, `free` (Alt), or impossible.

    With the corner's `shape`, `photo_id` and `label` (a mark being moved), the shape's other marks there say where
    the corner's edges go, and it snaps along them (core.image.snap.snap_corner's ``neighbours``); without them, or
    when none of its neighbours is marked there, by the window round it alone.
    """
    if free or not scene.trapeze.snap_marks:
        return None
    pixels = photo_pixels(photo)
    if pixels is None:
        return None
    if shape is not None and label:
        marks = {m.label: (m.co[0], m.co[1]) for m in shape.marks_in(photo_id) if m.label != label}
        result = snap_shape_corner(pixels, shape.kind.lower(), label, uv, marks)
    else:
        result = snap.snap_corner(pixels, uv)
    return result if result.ok else None


def snapped_shape(scene, photo, kind: str, clicks: dict, free=()) -> dict | None:
    """A just-marked shape's corners snapped as ``trapeze snap`` snaps a whole shape: each clicked corner
    (`clicks`, label -> (u, v), the clicks where the mouse was) along its edges toward the others' clicks where
    the kind snaps along its edges (a box). {label: SnapResult} of those that snapped; None when snapping is off,
    the photo has no pixels, or `kind` is not snapped along its edges (the clicks' own snaps stand). Labels in
    `free` (placed with Alt) are left out, and so are corners whose edges are unclear: they stay clicked."""
    if not scene.trapeze.snap_marks or kind not in SHAPE_AWARE_KINDS:
        return None
    pixels = photo_pixels(photo)
    if pixels is None:
        return None
    out = {}
    for label, uv in clicks.items():
        if label not in free:
            result = snap_shape_corner(pixels, kind, label, uv, clicks)
            if result.ok:
                out[label] = result
    return out


def snapped_on_line(scene, photo, points, index: int, free: bool = False) -> snap.SnapResult | None:
    """Point `index` of a marked line through `points` (image pixels, in order) snapped across onto the edge the line
    lies on (never to a corner: it moves along the line's normal only), or None as :func:`snapped`."""
    if free or not scene.trapeze.snap_marks:
        return None
    pixels = photo_pixels(photo)
    if pixels is None:
        return None
    result = snap.snap_line_point(pixels, points, index)
    return result if result.ok else None


def record_covariance(shape, photo_id: str, label: str, cov) -> None:
    """Keep a mark's snap covariance (2 x 2, px^2) in the shape's file field ``mark_cov_px2``, or drop it (None).

    The field describes marks as snapped (docs/project-format.md): a mark the
    tool places or moves without a snap loses its entry.
    """
    extra = json_get(shape, "extra")
    covs = extra.get(MARK_COV_FIELD, {}) if isinstance(extra, dict) else None
    per_photo = covs.get(photo_id, {}) if isinstance(covs, dict) else None
    if not isinstance(per_photo, dict):  # fields a script broke: left for Solve to name, not overwritten here
        return
    if cov is None:
        per_photo.pop(label, None)
    else:
        per_photo[label] = [float(cov[0][0]), float(cov[0][1]), float(cov[1][1])]
    put_photo_covariances(shape, photo_id, per_photo)


def put_photo_covariances(shape, photo_id: str, per_photo: dict) -> None:
    """The shape's covariances in one photo ({label: [xx, xy, yy]}) replaced; none: the photo's entry (and the
    field, when it was the last) goes."""
    extra = json_get(shape, "extra")
    covs = extra.get(MARK_COV_FIELD)
    covs = covs if isinstance(covs, dict) else {}
    if per_photo:
        covs[photo_id] = per_photo
    else:
        covs.pop(photo_id, None)
    if covs:
        extra[MARK_COV_FIELD] = covs
    else:
        extra.pop(MARK_COV_FIELD, None)
    shape.extra = json.dumps(extra) if extra else ""


def shift_covariances(shape, photo_id: str, line: int, from_point: int) -> None:
    """A point was put into line `line` at number `from_point`: the covariances of the points numbered from there
    on follow their points' new labels (one number up), as ``scene_io.add_line_point`` renumbers them."""
    extra = json_get(shape, "extra")
    covs = extra.get(MARK_COV_FIELD) if isinstance(extra, dict) else None
    per_photo = covs.get(photo_id) if isinstance(covs, dict) else None
    if not per_photo or not isinstance(per_photo, dict):
        return
    moved = {}
    for lab in list(per_photo):
        numbers = parse_line_label(lab)
        if numbers is not None and numbers[0] == line and numbers[1] >= from_point:
            moved[f"{line}.{numbers[1] + 1}"] = per_photo.pop(lab)
    per_photo.update(moved)
    shape.extra = json.dumps(extra)
