"""The lens's std from its photos' spread: a jackknife over the photos it is solved from.

The solve's covariance counts every point of a detected segment as an independent measurement. They are not:
on the OpenCV chessboards (the points against the straight lines through OpenCV's own corners, undistorted by
its lens) the mean offset of a segment's 6 points scatters 0.21 px where independent points would give 0.07 px:
each segment's points share one edge's error (its blur, its polarity's shift), so the solve's std of k1 and the
focal length is several times too small (k1 -0.3294 +- 0.0026 where the regrouping passes alone move it by 0.02).
The photos are independent (their segments, their grouping), so the spread of the lens solved without each one
in turn measures what the points' scatter does not.

    std_jk(theta)^2 = (n - 1) / n sum_i (theta_(i) - mean theta_(.))^2      (theta_(i): the lens without photo i)

Reported: the larger of the solve's std and the jackknife's for k1, k2 and the principal point; the jackknife's
for the focal length (the solve's fu std carries the scene's direction error per photo, core.solving.robust,
which for a flat scene with two directions a photo and the principal point free fixes no focal in any one photo
and comes out 10 % for the chessboards, whose lens misses OpenCV's focal by under 1 %). With fewer than
MIN_PHOTOS photos the solve's std stands.
"""

from __future__ import annotations

import numpy as np

from ...base.errors import TrapezeError

#: A jackknife needs at least this many photos solved without one (fewer: the solve's std stands).
MIN_PHOTOS = 3


def _without(doc: dict, pid: str) -> dict:
    """`doc` without photo `pid` and its sets."""
    return {**doc, "photos": [p for p in doc["photos"] if p["id"] != pid],
            "shapes": [s for s in doc["shapes"] if pid not in s["marks"]]}


def _params(lens: dict) -> dict:
    K = lens["K"]
    return {"fu": K[0, 0], "fv": K[1, 1], "u0": K[0, 2], "v0": K[1, 2], "k1": lens["k1"], "k2": lens["k2"]}


def jackknife_std(doc: dict, lens: dict, solved) -> dict:
    """The lens's std (see the module docstring) from its project `doc` and `solved(doc) -> lens` (the solve)."""
    std = dict(lens["std"])
    runs = []
    for p in doc["photos"]:
        try:
            runs.append(_params(solved(_without(doc, p["id"]))))
        except TrapezeError:  # a photo the lens cannot do without: its spread is not measured
            continue
    n = len(runs)
    if n < MIN_PHOTOS:
        return std
    for key in runs[0]:
        v = np.array([r[key] for r in runs])
        jk = float(np.sqrt((n - 1) / n * np.sum((v - v.mean()) ** 2)))
        own = std.get(key)
        if own is None and jk == 0.0:  # held (a known principal point): nothing to report
            continue
        std[key] = jk if key in ("fu", "fv") or own is None else max(float(own), jk)
    std["jackknife_photos"] = n
    return std
