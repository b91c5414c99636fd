"""A photo's detected lines sets: segments found, grouped into vanishing directions, the outliers left out.

    detection = detect_lines(image, "front")        # -> Detection: .sets (the format's lines sets), .summary()
    project["shapes"] += detection.sets             # then core.solve (its robust mode takes detected sets)

A photo without two vanishing directions raises NoStructure with one line naming the photo, and nothing
is returned: never an invented camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...base.errors import DetectionCancelled, NoStructure
from .inliers import vp_inliers
from .project_sets import lines_sets
from .segments import detect_segments
from .undistort import undistorted
from .vanishing import CameraPrior, Directions, NoDirections, find_directions


@dataclass
class Detection:
    """One photo's detection: `sets` (project-format lines sets, `source: "detected"`), the segments found,
    how many of them the sets keep (`inliers`), the focal length their grouping implies (`focal_px`)."""

    photo_id: str
    sets: list
    segments_found: int
    inliers: int
    focal_px: float
    segments: object = None  # the detector's Segments (ends, points, variances across)
    directions: Directions | None = None  # the grouping, after the inlier test
    scale: float = 1.0  # the inliers' noise in units of the detector's own std across

    def summary(self) -> str:
        counts = ", ".join(f"{d.axis or 'own'} {len(d.members)}" for d in self.directions.directions)
        return (f"photo {self.photo_id!r}: {self.segments_found} segments, {len(self.sets)} directions ({counts}), "
                f"{self.inliers} inliers, f {self.focal_px:.1f} px")


def _ticker(progress):
    """progress(fraction) -> bool as a tick that raises DetectionCancelled when it returns False."""
    def tick(fraction: float) -> None:
        if progress is not None and progress(min(max(float(fraction), 0.0), 1.0)) is False:
            raise DetectionCancelled("line detection cancelled: nothing was changed")
    return tick


#: A known lens whose body's focal length is unknown: the grouping through it is repeated (the lens's K from
#: the focal the last grouping found) until the focal moves by less than this fraction, at most LENS_PASSES
#: times (measured on renders through k1 = -0.08: the second pass moves f by under 0.1 %).
LENS_F_TOL = 0.002
LENS_PASSES = 3


def _lens_K(f: float, prior: CameraPrior) -> np.ndarray:
    c = prior.centre()
    return np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]])


def _through_lens(segs, prior: CameraPrior, lens: dict):
    """(undistorted segments, their grouping) through a known lens. The format's k1, k2 act on coordinates
    normalised by the focal length, so a lens given without its K needs f: the body's, or else the pinhole
    grouping's first and then each grouping's through the lens (a barrel makes the pinhole's f too long, which
    undistorts too little: the passes close on the f the lens and the lines agree on)."""
    if "K" in lens:
        seen = undistorted(segs, lens["K"], lens["k1"], lens["k2"])
        return seen, find_directions(seen, prior)
    f = prior.focal_px
    if f is not None:
        seen = undistorted(segs, _lens_K(f, prior), lens["k1"], lens["k2"])
        return seen, find_directions(seen, prior)
    dirs = find_directions(segs, prior)
    for _ in range(LENS_PASSES):
        f = float(dirs.focal_px)
        seen = undistorted(segs, _lens_K(f, prior), lens["k1"], lens["k2"])
        dirs = find_directions(seen, prior)
        if abs(dirs.focal_px / f - 1) < LENS_F_TOL:
            break
    return seen, dirs


def detect_lines(image, photo_id: str, *, principal_point=None, focal_px=None, lens=None, points: int = 2,
                 progress=None) -> Detection:
    """The detected lines sets of one photo.

    image: (H, W) or (H, W, C) array, any real dtype (uint8, uint16, float 0..1), row 0 at the top.
    principal_point: (u, v) px or None (the centre stands in for it). focal_px: a known focal length or None.
    lens: a known lens {"k1", "k2"} (the format's radial model, on coordinates normalised by the focal length)
    and optionally its "K": the grouping sees the undistorted segments, the sets keep the photo's own points.
    Without "K" it is built from the principal point (or the centre) and `focal_px`, or, when the focal is
    unknown too, from the focal length the grouping itself finds (`_through_lens`). points: points a segment
    hands on (2 for a camera; `lens.LENS_POINTS` for a lens, whose bend only points along a line show). progress: None or callable(fraction 0..1) -> bool; False cancels (DetectionCancelled).
    Raises ImageRejected (too small, over 100 MP, not an image) and NoStructure (no two directions).
    """
    tick = _ticker(progress)
    tick(0.0)
    segs = detect_segments(image, points=points, tick=tick)
    prior = CameraPrior(segs.size, "center" if principal_point is None else tuple(map(float, principal_point)),
                        None if focal_px is None else float(focal_px))
    try:
        seen, dirs = (segs, find_directions(segs, prior)) if lens is None else _through_lens(segs, prior, lens)
    except NoDirections:
        raise NoStructure(f"found no two vanishing directions in photo {photo_id!r}: mark lines by hand") from None
    tick(0.95)
    dirs, scale = vp_inliers(seen, dirs)
    if sum(1 for d in dirs.directions if d.axis is not None) < 2:
        raise NoStructure(f"found no two vanishing directions in photo {photo_id!r}: mark lines by hand")
    sets = lines_sets(segs, dirs, photo_id, scale=scale)
    tick(1.0)
    inliers = sum(len(s["marks"][photo_id]) for s in sets)
    return Detection(photo_id, sets, len(segs), inliers, float(dirs.focal_px), segs, dirs, scale)
