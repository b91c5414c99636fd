"""A camera body's lens from its photos' detected lines: one body, `distortion: null`, solved once.

A per-photo pinhole solve of hundreds of detected lines is biased by a lens (York's barrel, k1 about -0.08,
moves the per-photo median focal error from 1.6 to 2.3 %): the lines' sub-pixel points resolve the bend
that a pinhole cannot hold. Several photos of one body fix the lens together; then each photo is detected
again with it known (`detect_lines(lens=...)`: the grouping on the undistorted segments).

Here every photo's long segments (at least MIN_LENGTH_PX: a short one shows no bend and costs solve time)
are grouped (pinhole: the bend is small in the middle, where most members are), each direction's collinear
pieces joined into one line (`chains`), and all photos solved in one project, one body, `distortion: null`,
the principal point as given (core.solve's robust mode drops the lines that do not fit).
"""

from __future__ import annotations

import numpy as np

from ...base.errors import NoStructure
from ...io import parse_project
from ...solving.solver import solve
from .chains import chains, merged_points
from .project_sets import lines_sets
from .segments_model import Segments
from .vanishing import CameraPrior, NoDirections, find_directions

#: Segments shorter than this (full-resolution px) are left out of the lens solve.
MIN_LENGTH_PX = 30.0
#: A body needs this many photos for its lens to be solved first (measured on York: bench/detect.py) ...
LENS_MIN_PHOTOS = 3
#: ... and the lens is solved from at most this many of them (every k-th: `lens_photos`).
LENS_MAX_PHOTOS = 9
#: Points a segment hands on for the lens (`detect_lines(points=...)`): enough to show its bend.
LENS_POINTS = 6


def lens_photos(photo_ids: list) -> list:
    """The photos the lens is solved from: every k-th (in the order given), at most LENS_MAX_PHOTOS of them."""
    k = max(1, -(-len(photo_ids) // LENS_MAX_PHOTOS))
    return list(photo_ids)[::k]


def _joined(segments: Segments, directions) -> tuple[Segments, object]:
    """The segments of each direction's chains joined into one line each; the directions' members renumbered."""
    p0, p1, pts, var = [], [], [], []
    for d in directions.directions:
        members = []
        for chain in chains(segments, d.members):
            p, v = merged_points(segments, chain)
            if len(p) < 2:
                continue
            members.append(len(pts))
            pts.append(p), var.append(v), p0.append(p[0]), p1.append(p[-1])
        d.members = np.array(members, int)
    joined = Segments(np.array(p0).reshape(-1, 2), np.array(p1).reshape(-1, 2), pts, var, None, segments.size,
                      segments.factor)
    return joined, directions


def _photo_sets(photo_id: str, segments: Segments, principal_point) -> list:
    """The photo's long segments grouped (pinhole), joined, as lines sets; [] without two directions."""
    long = segments.subset(segments.length >= MIN_LENGTH_PX)
    try:
        dirs = find_directions(long, CameraPrior(long.size, tuple(map(float, principal_point))
                                                 if principal_point is not None else None))
    except NoDirections:
        return []
    joined, dirs = _joined(long, dirs)
    return lines_sets(joined, dirs, photo_id, scale=1.0, prefix="lens")


def lens_from_detections(detections, size, principal_point=None) -> dict:
    """The lens of one camera body from its photos' detections (`detect_lines(..., points=LENS_POINTS)`: a
    segment's points show its bend): {"K": 3x3, "k1", "k2", "std": {"fu", "k1", "k2", ...}, "photos": how many
    fixed it}, for
    `detect_lines(lens=...)`. `size`: (W, H) of the photos (one body: one size). `principal_point`: (u, v)
    known, or None (solved with the rest). Raises NoStructure when the photos fix no lens."""
    pp = None if principal_point is None else [float(x) for x in principal_point]
    photos, shapes = [], []
    for d in detections:
        sets = _photo_sets(d.photo_id, d.segments, pp)
        if sets:
            photos.append({"id": d.photo_id, "size": list(size), "camera": "lens"})
            shapes += sets
    if not photos:
        raise NoStructure("found no two vanishing directions in the lens photos: give the lens, or mark lines by hand")
    doc = {"format": "trapeze.project", "version": 1, "units": "m", "photos": photos, "shapes": shapes,
           "cameras": [{"id": "lens", "skew": 0, "aspect": 1.0, "principal_point": pp, "focal_px": None,
                        "distortion": None}]}
    result = solve(parse_project(doc))
    ph = result.photos[photos[0]["id"]]
    k1, k2 = (0.0, 0.0) if ph.distortion is None else (ph.distortion.k1, ph.distortion.k2)
    return {"K": np.asarray(ph.K, float), "k1": float(k1), "k2": float(k2), "std": dict(ph.std),
            "photos": len(photos)}
