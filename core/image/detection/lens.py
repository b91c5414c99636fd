"""A camera body's lens from its photos' detected lines: one body, `distortion: null`.

A per-photo pinhole solve of hundreds of detected lines is biased by a lens (York's barrel, k1 about -0.08,
moves the per-photo median focal error from 1.6 to 2.3 %): the lines' sub-pixel points resolve the bend
that a pinhole cannot hold. Several photos of one body fix the lens together; then each photo is detected
again with it known (`detect_lines(lens=...)`: the grouping on the undistorted segments).

Here every photo's long segments (at least MIN_LENGTH_PX: a short one shows no bend and costs solve time)
are grouped (pinhole: the bend is small in the middle, where most members are), each direction's collinear
pieces joined into one line (`chains`), and all photos solved in one project, one body, `distortion: null`,
the principal point as given (core.solve's robust mode drops the lines that do not fit). A flat scene's
weak third axis is left free (`_weak_axes_freed`), and the lens is solved again with every photo grouped
through the last one (REGROUP_PASSES): a strong barrel (the OpenCV chessboards, k1 -0.28) misleads the
pinhole grouping (there: f +42 % from it alone, +0.9 % after three passes; bench/detect.py). The photo's own
frame is left out (`frame_edges`: a capture's black band is straight in the pixels and says there is no bend at
the border: the chessboards' k1 +23 % of OpenCV's with it, +17 % without), and the lens's std is its photos'
jackknife where that is larger (`lens_std`: a segment's points are not independent measurements).
"""

from __future__ import annotations

import numpy as np

from ...base.errors import DistortionRangeError, NoStructure
from ...io import parse_project
from ...solving.solver import solve
from .chains import chains, merged_points
from .lens_std import jackknife_std
from .project_sets import lines_sets
from .segments_model import Segments
from .undistort import undistorted
from .vanishing import CameraPrior, NoDirections, find_directions

#: Segments shorter than this (full-resolution px) are left out of the lens solve.
MIN_LENGTH_PX = 30.0
#: A body needs this many photos for its lens to be solved first (measured on York: bench/detect.py) ...
LENS_MIN_PHOTOS = 3
#: ... and the lens is solved from at most this many of them (every k-th: `lens_photos`).
LENS_MAX_PHOTOS = 9
#: An axis with fewer segments than this fraction of the strongest axis's is left free (`_weak_axes_freed`).
WEAK_AXIS_FRACTION = 0.3
#: The lens solved again this many times, every photo grouped through the last one (`lens_from_detections`).
REGROUP_PASSES = 3
#: ... or fewer, once a pass moves the focal length by less than this fraction.
REGROUP_F_TOL = 0.005
#: Points a segment hands on for the lens (`detect_lines(points=...)`): enough to show its bend.
LENS_POINTS = 6
#: A segment whose two ends lie within FRAME_PX of one side of the image and within FRAME_PARALLEL_PX of the same
#: distance from it (px of the search copy: times its reduction factor) is the photo's frame (`frame_edges`), not
#: the scene: a capture's border is exactly along the side, a scene's edge near it hardly ever (York: of 13 long
#: segments within 8 px of a side in its 11 lens photos, one is within 1 px of parallel).
FRAME_PX = 8.0
FRAME_PARALLEL_PX = 1.0


def lens_photos(photo_ids: list) -> list:
    """The photos the lens is solved from: every k-th (in the order given), at most LENS_MAX_PHOTOS of them."""
    k = max(1, -(-len(photo_ids) // LENS_MAX_PHOTOS))
    return list(photo_ids)[::k]


def frame_edges(segments: Segments) -> np.ndarray:
    """(N,) bool: the segments along the image's own border (FRAME_PX, FRAME_PARALLEL_PX). A capture's
    black band (the OpenCV chessboards: rows 0-4 and the last row and column) is an edge straight in the pixels,
    which tells the lens solve there is no distortion at the border: with those three edges in, the chessboards'
    k1 came out -0.346 (+23 % of OpenCV's), k2 +0.36 (the corners' own lines: +0.12)."""
    W, H = segments.size
    scale = max(segments.factor, 1)
    ends = np.stack([segments.p0, segments.p1])  # (2, N, 2)
    out = np.zeros(len(segments), bool)
    for gap in (ends[..., 0], W - ends[..., 0], ends[..., 1], H - ends[..., 1]):  # each end's distance to a side
        out |= (gap <= FRAME_PX * scale).all(axis=0) & (np.abs(gap[0] - gap[1]) <= FRAME_PARALLEL_PX * scale)
    return out


def _joined(segments: Segments, directions, seen: Segments) -> tuple[Segments, object]:
    """The segments of each direction's chains (found on `seen`, the segments as the grouping saw them: through
    the lens, straight) joined into one line each; the directions' members renumbered."""
    p0, p1, pts, var = [], [], [], []
    for d in directions.directions:
        members = []
        for chain in chains(seen, d.members):
            p, v = merged_points(segments, chain)
            if len(p) < 2:
                continue
            members.append(len(pts))
            pts.append(p), var.append(v), p0.append(p[0]), p1.append(p[-1])
        d.members = np.array(members, int)
    joined = Segments(np.array(p0).reshape(-1, 2), np.array(p1).reshape(-1, 2), pts, var, None, segments.size,
                      segments.factor)
    return joined, directions


def _weak_axes_freed(directions) -> None:
    """An axis direction holding under WEAK_AXIS_FRACTION of the strongest axis's segments made a direction of
    its own (`direction: null`): a flat scene (a chessboard) has two orthogonal directions, and the grouping's
    third, fixed orthogonal to them, is then a few stray edges that would pull the focal length."""
    axes = sorted((d for d in directions.directions if d.axis is not None), key=lambda d: len(d.members))
    if len(axes) == 3 and len(axes[0].members) < WEAK_AXIS_FRACTION * len(axes[-1].members):
        axes[0].axis = None  # only the third: two axes stay, or the photo's rotation is not fixed


def _photo_sets(photo_id: str, segments: Segments, principal_point, lens=None) -> list:
    """The photo's long segments grouped (pinhole, or through `lens` {"K", "k1", "k2"}), joined, as lines sets
    (the photo's own points); [] without two directions."""
    long = segments.subset((segments.length >= MIN_LENGTH_PX) & ~frame_edges(segments))
    seen = long if lens is None else undistorted(long, lens["K"], lens["k1"], lens["k2"])
    try:
        dirs = find_directions(seen, CameraPrior(long.size, tuple(map(float, principal_point))
                                                 if principal_point is not None else None))
    except NoDirections:
        return []
    _weak_axes_freed(dirs)
    joined, dirs = _joined(long, dirs, seen)
    return lines_sets(joined, dirs, photo_id, scale=1.0, prefix="lens")


def lens_from_detections(detections, size, principal_point=None, passes=None) -> dict:
    """The lens of one camera body from its photos' detections (`detect_lines(..., points=LENS_POINTS)`: a
    segment's points show its bend), solved once (`_lens_doc`, `_solved`); then `passes` (default
    REGROUP_PASSES) more times with every photo grouped again through the lens the last solve found (a strong
    barrel misleads the pinhole grouping: its bent rows fit a wrong vanishing point, and the lens solved from
    them is biased). Its "std" is the photos' jackknife where that is larger (`lens_std.jackknife_std`: the
    solve's own counts a segment's points as independent, which they are not)."""
    doc = _lens_doc(detections, size, principal_point, None)
    lens = _solved(doc)
    for _ in range(REGROUP_PASSES if passes is None else passes):
        try:
            again_doc = _lens_doc(detections, size, principal_point, lens)
            again = _solved(again_doc)
        except (NoStructure, DistortionRangeError):  # the regrouping found less: the last lens stands
            break
        settled = abs(again["K"][0, 0] / lens["K"][0, 0] - 1) < REGROUP_F_TOL
        lens, doc = again, again_doc
        if settled:
            break
    lens["std"] = jackknife_std(doc, lens, _solved)
    return lens


def _lens_doc(detections, size, principal_point, through) -> dict:
    """The project one solve of the lens takes, every photo grouped pinhole (`through` None) or through the lens
    `through`: one body "lens", `distortion: null`. `size`: (W, H) of the photos (one body: one size).
    `principal_point`: (u, v) known, or None (solved with the rest). Raises NoStructure when no photo has two
    directions."""
    pp = None if principal_point is None else [float(x) for x in principal_point]
    photos, shapes = [], []
    for d in detections:
        sets = _photo_sets(d.photo_id, d.segments, pp, through)
        if sets:
            photos.append({"id": d.photo_id, "size": list(size), "camera": "lens"})
            shapes += sets
    if not photos:
        raise NoStructure("found no two vanishing directions in the lens photos: give the lens, or mark lines by hand")
    return {"format": "trapeze.project", "version": 1, "units": "m", "photos": photos, "shapes": shapes,
            "cameras": [{"id": "lens", "skew": 0, "aspect": 1.0, "principal_point": pp, "focal_px": None,
                         "distortion": None}]}


def _solved(doc) -> dict:
    """The lens `doc` (`_lens_doc`) solves: {"K": 3x3, "k1", "k2", "std": {"fu", "k1", "k2", ...}, "photos": how
    many fixed it}, for `detect_lines(lens=...)`."""
    result = solve(parse_project(doc))
    ph = result.photos[doc["photos"][0]["id"]]
    k1, k2 = (0.0, 0.0) if ph.distortion is None else (ph.distortion.k1, ph.distortion.k2)
    return {"K": np.asarray(ph.K, float), "k1": float(k1), "k2": float(k2), "std": dict(ph.std),
            "photos": len(doc["photos"])}
