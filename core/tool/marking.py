"""The marking tool's maths: camera view <-> image pixels, hit testing, which corner next,
the box wireframe guide. numpy only (the Blender tool calls these; tests call them directly).

Image pixels are the project file's (:mod:`trapeze.core.base.conventions`). Region pixels are
Blender's (origin at the region's bottom-left corner, y up), as in
``event.mouse_region_x / mouse_region_y``.

Where the camera frame sits in the 3D view's camera view is Blender's
``view3d_camera_border`` (``view3d_draw.cc``): the camera's view plane for the
render size, placed inside the region's view plane, which Blender computes for
the camera view from the camera itself zoomed by
``BKE_screen_view3d_zoom_to_fac(rv3d.view_camera_zoom)`` and offset by
``rv3d.view_camera_offset`` (``BKE_camera_params_from_view3d``).
:func:`camera_border` repeats exactly that computation. Blender 5.3 changed
the region's view plane: the sensor maps to the render frame fitted inside
the region (the render aspect overrides the region's), not to the region's
width or height; ``fit_render_aspect`` selects that rule (the add-on's
``addon.compat`` says which one the running Blender uses).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..camera.camera_conversion import BlenderCamera, ViewWindow
from ..base.conventions import BOX_LABELS, TRAPEZIUM_CYCLIC_LABELS, TRAPEZIUM_LABELS
from ..camera.distortion import distort_pixels, undistort_pixels
from ..base.geometry import dlt
from ..model.project_model import BOX_FACES, labelled, trapezium_from_cyclic

#: The twelve edges of a box, as pairs of corner labels.
BOX_EDGES = tuple(
    (a, b) for a in BOX_LABELS for b in BOX_LABELS if a < b and sum(x != y for x, y in zip(a, b)) == 1
)
#: Which edge direction (a, b or c) each box edge runs along.
BOX_EDGE_AXIS = {e: "abc"[[x != y for x, y in zip(*e)].index(True)] for e in BOX_EDGES}

#: The order the tool asks for a box's corners: the corner where the three
#: edges a, b, c meet, the ends of those three edges, then the rest (each of
#: which may be skipped when hidden).
BOX_CLICK_ORDER = ("000", "100", "010", "001", "110", "101", "011", "111")
BOX_REQUIRED = 4  # the first four cannot be skipped: they fix the guide

_BOX_HINTS = {
    "000": "a bottom corner where three edges meet",
    "100": "the other end of one bottom edge from 000 (edge a)",
    "010": "the other end of the other bottom edge from 000 (edge b)",
    "001": "the top of the vertical edge above 000 (edge c)",
    "110": "the bottom corner across from 000 (a + b)",
    "101": "the top corner above 100 (a + c)",
    "011": "the top corner above 010 (b + c)",
    "111": "the top corner across from 001 (a + b + c)",
}

_TRAPEZIUM_HINTS = (
    "any corner",
    "the next corner along one of the two parallel sides",
    "the next corner going round",
    "the last corner (its side back to the first corner is a leg)",
)


# --------------------------------------------------------------------------- camera view


def zoom_to_fac(camzoom: float) -> float:
    """``BKE_screen_view3d_zoom_to_fac``."""
    return (math.sqrt(2.0) + camzoom / 50.0) ** 2 / 4.0


#: The camera view depends on a Blender camera and the scene's render settings:
#: :class:`~.camera_conversion.BlenderCamera` without its pose (the name the add-on uses).
CameraSettings = BlenderCamera


def render_aspect(cam: BlenderCamera) -> float:
    """Height / width of the rendered frame, pixel aspect included (Blender 5.3's ``aspect_override``)."""
    return (cam.resolution_y * cam.pixel_aspect_y) / (cam.resolution_x * cam.pixel_aspect_x)


def camera_border(cam: BlenderCamera, region_size, camzoom: float = 0.0, camoffset=(0.0, 0.0),
                  fit_render_aspect: bool = False):
    """The camera frame in region pixels: ``(xmin, ymin, xmax, ymax)``.

    ``region_size`` is ``(region.width, region.height)``; ``camzoom`` and
    ``camoffset`` are ``rv3d.view_camera_zoom`` and ``rv3d.view_camera_offset``.
    ``fit_render_aspect``: Blender 5.3's rule (at zoom factor 1 the frame fits
    the region), else the rule of 4.2 to 5.2.
    """
    winx, winy = float(region_size[0]), float(region_size[1])
    # The region's view plane in camera view (BKE_camera_params_from_view3d, RV3D_CAMOB): square pixels.
    vx0, vx1, vy0, vy1 = cam.viewplane(ViewWindow(
        winx, winy, zoom_fac=zoom_to_fac(camzoom), offset=(camoffset[0], camoffset[1]),
        frame_aspect=render_aspect(cam) if fit_render_aspect else None,
    ))
    # The camera's own view plane for the render size.
    cx0, cx1, cy0, cy1 = cam.viewplane()
    sx, sy = vx1 - vx0, vy1 - vy0
    return (
        (cx0 - vx0) / sx * winx,
        (cy0 - vy0) / sy * winy,
        (cx1 - vx0) / sx * winx,
        (cy1 - vy0) / sy * winy,
    )


@dataclass(frozen=True)
class ShownLens:
    """The lens distortion between the photo and the image the camera view shows.

    When the camera's background is a build's undistorted copy (same size and
    K, the distortion removed), a mark at photo pixel ``uv`` shows at
    ``undistort(uv)``; a click on the copy lands on the photo at ``distort``
    of it. Marks stay in the photo's pixels (the file's).
    """

    K: np.ndarray  # 3x3, project pixels (the marks')
    k1: float
    k2: float

    def photo_to_shown(self, uv) -> np.ndarray:
        # NaN (not an error) past the model's fold: the draw callback must never raise
        return undistort_pixels(np.asarray(uv, dtype=float), self.K, self.k1, self.k2, beyond_fold="nan")

    def shown_to_photo(self, uv) -> np.ndarray:
        return distort_pixels(np.asarray(uv, dtype=float), self.K, self.k1, self.k2)


@dataclass
class ImageRegionMap:
    """Photo pixels <-> region pixels for one camera frame (an axis-aligned rectangle).

    The frame shows the camera background: the photo itself, or, with ``lens``,
    its undistorted copy, through which both directions go so that marks are
    drawn and clicked where the shown image has them.
    """

    border: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax in region pixels
    image_size: tuple[int, int]  # W, H of the photo (project-file pixels)
    lens: ShownLens | None = None

    @property
    def scale(self) -> tuple[float, float]:
        """Region pixels per pixel of the shown image, along u and v."""
        x0, y0, x1, y1 = self.border
        return (x1 - x0) / self.image_size[0], (y1 - y0) / self.image_size[1]

    @property
    def frame(self) -> "ImageRegionMap":
        """The shown image's pixels <-> region pixels (no lens): straight in the pinhole view stays straight."""
        return ImageRegionMap(border=self.border, image_size=self.image_size)

    def shown(self, uv) -> np.ndarray:
        """Where photo pixel ``uv`` is in the image the frame shows (the magnifier samples there)."""
        return np.asarray(uv, dtype=float) if self.lens is None else self.lens.photo_to_shown(uv)

    def image_to_region(self, uv) -> np.ndarray:
        uv = self.shown(uv)
        x0, y0, x1, y1 = self.border
        W, H = self.image_size
        x = x0 + uv[..., 0] / W * (x1 - x0)
        y = y1 - uv[..., 1] / H * (y1 - y0)
        return np.stack([x, y], axis=-1)

    def region_to_image(self, xy) -> np.ndarray:
        xy = np.asarray(xy, dtype=float)
        x0, y0, x1, y1 = self.border
        W, H = self.image_size
        u = (xy[..., 0] - x0) / (x1 - x0) * W
        v = (y1 - xy[..., 1]) / (y1 - y0) * H
        uv = np.stack([u, v], axis=-1)
        return uv if self.lens is None else self.lens.shown_to_photo(uv)

    def dragged(self, uv, last_xy, xy, precision: bool, factor: float = 0.1) -> np.ndarray:
        """Where a mark at photo pixel ``uv`` goes when the mouse moves from ``last_xy`` to ``xy``: it moves
        with the mouse on the shown image (slowed by ``factor`` with precision), so it stays under the cursor
        on an undistorted copy too."""
        if self.lens is None:
            return drag_position(uv, last_xy, xy, self.scale, precision, factor)
        k = factor if precision else 1.0
        at = self.image_to_region(uv)
        return self.region_to_image(at + k * (np.asarray(xy, dtype=float) - np.asarray(last_xy, dtype=float)))

    def inside_image(self, uv) -> bool:
        u, v = float(uv[0]), float(uv[1])
        return 0.0 <= u <= self.image_size[0] and 0.0 <= v <= self.image_size[1]

    def clamp(self, uv) -> np.ndarray:
        return np.clip(np.asarray(uv, dtype=float), [0.0, 0.0], [float(self.image_size[0]), float(self.image_size[1])])


def nearest_within(points_xy, xy, radius: float):
    """Index of the point nearest ``xy`` if it is within ``radius`` region pixels, else None."""
    pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    if len(pts) == 0:
        return None
    d = np.hypot(pts[:, 0] - xy[0], pts[:, 1] - xy[1])
    i = int(np.argmin(d))
    return i if d[i] <= radius else None


def drag_position(start_uv, start_xy, xy, scale, precision: bool, factor: float = 0.1) -> np.ndarray:
    """Where a dragged mark goes: the mouse's motion in image pixels, slowed by ``factor`` with precision."""
    du = (float(xy[0]) - float(start_xy[0])) / scale[0]
    dv = -(float(xy[1]) - float(start_xy[1])) / scale[1]
    k = factor if precision else 1.0
    return np.asarray(start_uv, dtype=float) + k * np.array([du, dv])


def magnifier_source(uv, image_size, half_width_px: float):
    """The image sub-rectangle (u0, v0, u1, v1) the magnifier shows around ``uv``, kept inside the image."""
    W, H = image_size
    hw = min(half_width_px, W / 2.0, H / 2.0)
    u = min(max(float(uv[0]), hw), W - hw)
    v = min(max(float(uv[1]), hw), H - hw)
    return u - hw, v - hw, u + hw, v + hw


# --------------------------------------------------------------------------- which corner next


@dataclass
class ShapeMarking:
    """The corners clicked so far for one shape in one photo, and what comes next.

    ``kind`` is ``"trapezium"`` (clicked in cyclic order, any trapezium,
    rectangle or preset) or ``"parallelepiped"`` (clicked in BOX_CLICK_ORDER,
    hidden corners skipped).
    """

    kind: str
    name: str = "shape"
    photo: str = "photo"
    existing: bool = False  # the shape is already marked in another photo
    other_photo_has_six: bool = False  # a box: some other photo already shows six corners
    cyclic: list = field(default_factory=list)  # trapezium: clicked points in order
    corners: dict = field(default_factory=dict)  # box: label -> (u, v)
    skipped: list = field(default_factory=list)  # box: labels skipped as hidden

    def __post_init__(self):
        if self.kind not in ("trapezium", "parallelepiped"):
            raise ValueError(f"unknown shape kind {self.kind!r}")

    # which corner
    def next_corner(self):
        """The label of the next corner to click, or None when every corner is given."""
        if self.kind == "trapezium":
            n = len(self.cyclic)
            return TRAPEZIUM_CYCLIC_LABELS[n] if n < 4 else None
        for lab in BOX_CLICK_ORDER:
            if lab not in self.corners and lab not in self.skipped:
                return lab
        return None

    def can_skip(self) -> bool:
        if self.kind != "parallelepiped":
            return False
        lab = self.next_corner()
        return lab is not None and BOX_CLICK_ORDER.index(lab) >= BOX_REQUIRED

    def can_finish(self) -> bool:
        if self.kind == "trapezium":
            return len(self.cyclic) == 4
        n = len(self.corners)
        if n >= 6:
            return True
        full_face = any(all(lab in self.corners for lab in face) for face in BOX_FACES.values())
        return full_face and self.other_photo_has_six

    def is_complete(self) -> bool:
        """Every corner given or skipped (the tool then finishes by itself)."""
        return self.next_corner() is None and self.can_finish()

    # editing
    def click(self, uv) -> str:
        lab = self.next_corner()
        if lab is None:
            raise ValueError("every corner is already marked")
        p = (float(uv[0]), float(uv[1]))
        if self.kind == "trapezium":
            self.cyclic.append(p)
        else:
            self.corners[lab] = p
        return lab

    def skip(self) -> str | None:
        if not self.can_skip():
            return None
        lab = self.next_corner()
        self.skipped.append(lab)
        return lab

    def undo_last(self) -> bool:
        """Take back the last click or skip; False when nothing was given."""
        if self.kind == "trapezium":
            if self.cyclic:
                self.cyclic.pop()
                return True
            return False
        order = [lab for lab in BOX_CLICK_ORDER if lab in self.corners or lab in self.skipped]
        if not order:
            return False
        lab = order[-1]
        if lab in self.corners:
            del self.corners[lab]
        else:
            self.skipped.remove(lab)
        return True

    def placed(self) -> list:
        """``[(label, (u, v)), ...]`` of what is clicked so far (for drawing)."""
        if self.kind == "trapezium":
            return list(zip(TRAPEZIUM_CYCLIC_LABELS, self.cyclic))
        return [(lab, self.corners[lab]) for lab in BOX_CLICK_ORDER if lab in self.corners]

    def result(self):
        """The marks in project form, {label: (u, v)} in label order (a trapezium's X1..X4)."""
        if not self.can_finish():
            raise ValueError("not enough corners yet")
        if self.kind == "trapezium":
            return labelled(TRAPEZIUM_LABELS, trapezium_from_cyclic(self.cyclic))
        return {lab: np.asarray(self.corners[lab], dtype=float) for lab in BOX_LABELS if lab in self.corners}

    # the header
    def prompt(self) -> str:
        what = f"{'Box' if self.kind == 'parallelepiped' else 'Trapezium'} '{self.name}' in '{self.photo}'"
        lab = self.next_corner()
        keys = []
        if lab is None:
            msg = "all corners given"
        elif self.kind == "trapezium":
            n = len(self.cyclic)
            hint = _TRAPEZIUM_HINTS[n]
            if self.existing:
                hint = f"corner {lab}, the one you clicked {('first', 'second', 'third', 'fourth')[n]} in the other photo"
            msg = f"click corner {n + 1} of 4: {hint}"
        else:
            msg = f"click corner {lab}: {_BOX_HINTS[lab]}"
            if self.can_skip():
                keys.append("S skip (hidden)")
        if self.can_finish() and lab is not None:
            keys.append("Enter finish")
        if (self.cyclic if self.kind == "trapezium" else (self.corners or self.skipped)):
            keys.append("Backspace undo corner")
        keys.append("Esc/right-click cancel shape")
        return f"{what}: {msg} | " + ", ".join(keys)


# --------------------------------------------------------------------------- guides


def _dlt_cube(labels, uv):
    """3x4 projective map from canonical cube coordinates (i, j, k) to the image, or None."""
    ijk = np.array([[float(c) for c in lab] for lab in labels])
    P, s = dlt(ijk, uv)
    if len(s) < 12 or s[-2] < 1e-9 * s[0]:  # fewer than six corners, or all on one plane
        return None
    return P


def box_guide(corners: dict) -> dict:
    """All eight corners of a box from those marked so far (label -> (u, v)).

    With six or more marked corners the guide is the exact projective image of
    the box (a perspective view of a parallelepiped is a projective map of the
    unit cube, fitted by a DLT); with fewer it completes parallelograms (an
    affine guess that the next click corrects). Needs 000, 100, 010 and 001,
    or returns only what is marked.
    """
    pts = {lab: np.asarray(p, dtype=float) for lab, p in corners.items()}
    if len(pts) >= 6:
        labels = list(pts)
        uv = np.array([pts[lab] for lab in labels])
        c = uv.mean(axis=0)
        s = max(float(np.abs(uv - c).max()), 1.0)
        P = _dlt_cube(labels, (uv - c) / s)
        if P is not None:
            out = dict(pts)
            for lab in BOX_LABELS:
                if lab not in out:
                    x = P @ [float(lab[0]), float(lab[1]), float(lab[2]), 1.0]
                    if abs(x[2]) > 1e-12:
                        out[lab] = x[:2] / x[2] * s + c
            if len(out) == 8:
                return out
    if not all(lab in pts for lab in ("000", "100", "010", "001")):
        return dict(pts)
    o = pts["000"]
    axes = [pts["100"] - o, pts["010"] - o, pts["001"] - o]
    out = dict(pts)
    for lab in BOX_LABELS:
        if lab in out:
            continue
        # Prefer completing from a marked neighbour: X_lab = X_nb + (edge vector of that axis).
        guess = o + sum(int(ch) * ax for ch, ax in zip(lab, axes))
        for n in range(3):
            if lab[n] == "1":
                nb = lab[:n] + "0" + lab[n + 1 :]
                if nb in pts and nb != "000":
                    guess = pts[nb] + axes[n]
                    break
        out[lab] = guess
    return out


def trapezium_sides(points_paper):
    """Sides of a trapezium (X1..X4) for drawing: ``[(p, q, kind)]`` with kind
    ``"parallel"`` for X1X2 and X3X4, ``"leg"`` for X1X3 and X2X4."""
    X = np.asarray(points_paper, dtype=float).reshape(4, 2)
    return [
        (X[0], X[1], "parallel"),
        (X[2], X[3], "parallel"),
        (X[0], X[2], "leg"),
        (X[1], X[3], "leg"),
    ]


def residual_colour(residual_px: float, good: float = 0.5, bad: float = 3.0):
    """RGBA for a mark's reprojection error: green below ``good``, red above ``bad``, yellow between."""
    r = float(residual_px)
    if not math.isfinite(r):
        return (1.0, 0.0, 1.0, 1.0)
    if r <= good:
        return (0.2, 0.9, 0.2, 1.0)
    if r >= bad:
        return (1.0, 0.15, 0.1, 1.0)
    x = (r - good) / (bad - good)
    return (1.0, 0.9 * (1.0 - x) + 0.15 * x, 0.1, 1.0)


# --------------------------------------------------------------------------- lines


def clip_segment(p, q, rect):
    """The part of segment p-q inside ``rect`` = (xmin, ymin, xmax, ymax), as (p', q'), or None (Liang-Barsky)."""
    p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
    d = q - p
    t0, t1 = 0.0, 1.0
    for delta, lo, hi, x in ((d[0], rect[0], rect[2], p[0]), (d[1], rect[1], rect[3], p[1])):
        if delta == 0.0:
            if not lo <= x <= hi:
                return None
            continue
        a, b = (lo - x) / delta, (hi - x) / delta
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
        if t0 > t1:
            return None
    return p + t0 * d, p + t1 * d


def line_extension(points, vanishing_point, image_direction, rect):
    """Where a solved image line runs on towards its vanishing point, clipped to ``rect`` (xmin, ymin, xmax, ymax).

    ``points`` are points of the solved line (the marks moved onto it). With a
    vanishing point: from the point nearest it to the vanishing point. At
    infinity (``vanishing_point`` None): the whole line through the points
    along ``image_direction``, to the rectangle's edges both ways. Returns
    (p, q) or None when nothing of it is inside.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if vanishing_point is not None:
        v = np.asarray(vanishing_point, dtype=float)
        near = pts[int(np.argmin(np.hypot(*(pts - v).T)))]
        return clip_segment(near, v, rect)
    d = np.asarray(image_direction, dtype=float)
    d = d / np.linalg.norm(d)
    c = pts.mean(axis=0)
    reach = np.hypot(rect[2] - rect[0], rect[3] - rect[1]) + float(np.hypot(*(c - (np.add(rect[:2], rect[2:]) / 2))))
    return clip_segment(c - reach * d, c + reach * d, rect)


def nearest_segment_within(segments, xy, radius: float):
    """Index of the segment ``(p, q)`` nearest ``xy`` if its distance is within ``radius``, else None."""
    best, best_d = None, radius
    x = np.asarray(xy, dtype=float)
    for i, (p, q) in enumerate(segments):
        p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
        d = q - p
        s = 0.0 if not d.any() else float(np.clip((x - p) @ d / (d @ d), 0.0, 1.0))
        dist = float(np.hypot(*(p + s * d - x)))
        if dist <= best_d:
            best, best_d = i, dist
    return best


def insert_along(points, new) -> int:
    """Where a new point goes among a line's points (n x 2, in order from its first to its last) so they stay
    in order along the line: the index it takes. The first-to-last order is kept, so is the set's sign (the
    format's rule: its first line's first point towards its last)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    d = pts[-1] - pts[0]
    s = (pts - pts[0]) @ d
    return int(np.searchsorted(s, (np.asarray(new, dtype=float) - pts[0]) @ d))


# --------------------------------------------------------------------------- points: the epipolar guide


def fundamental_matrix(K1, R1, t1, K2, R2, t2) -> np.ndarray:
    """F with x2^T F x1 = 0 for the images x1, x2 (homogeneous pixels) of one world point in two cameras
    x = K (R X + t). From camera 1's frame to camera 2's, R = R2 R1^T and t = t2 - R t1, so the essential
    matrix is [t]x R and F = K2^-T [t]x R K1^-1 (Hartley & Zisserman, 9.6), scaled to unit norm."""
    R = np.asarray(R2, float) @ np.asarray(R1, float).T
    t = np.asarray(t2, float) - R @ np.asarray(t1, float)
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    F = np.linalg.inv(np.asarray(K2, float)).T @ tx @ R @ np.linalg.inv(np.asarray(K1, float))
    return F / np.linalg.norm(F)


def epipolar_segment(F, uv1, rect):
    """The epipolar line in image 2 of pixel ``uv1`` of image 1 (l = F x1), clipped to ``rect`` (xmin, ymin,
    xmax, ymax) of image 2: (p, q) or None when it misses the rectangle (or the line is undefined: ``uv1``
    is the epipole, the two centres coincide)."""
    a, b, c = np.asarray(F, float) @ np.array([uv1[0], uv1[1], 1.0])
    n = float(np.hypot(a, b))
    if n == 0.0 or not np.isfinite(n):
        return None
    normal = np.array([a, b]) / n
    centre = np.array([(rect[0] + rect[2]) / 2, (rect[1] + rect[3]) / 2])
    foot = centre - (normal @ centre + c / n) * normal  # the line's point nearest the rectangle's centre
    reach = float(np.hypot(rect[2] - rect[0], rect[3] - rect[1]))
    d = np.array([-normal[1], normal[0]])
    return clip_segment(foot - reach * d, foot + reach * d, rect)
