"""The speed work on the solver (issue: 600 segments under 50 ms) leaves its answers as they were.

Fixed projects solved by the solver before that work (commit b09ebea) and now: every answer within 1e-9 relative
(the work reorders floating-point sums only: cross products for 3x3 products with a skew matrix, arrays stacked
at once instead of one at a time). The recorded values are that solver's answers, not ground truth (the accuracy
tests hold those): a 600-segment photo (bench/speed.py's case), and a detected render with its principal point
given and free (the robust mode, the direction noise on the focal std, the profile of a loose focal length).
"""

import numpy as np
import pytest

from bench.speed import lines_photo
from devkit import line_renders as render
from trapeze import core

REL = 1e-9

#: (fu, u0, v0, std fu, std u0, std v0, sigma px) as the solver of b09ebea gave them.
BEFORE = {
    "600 segments": (1001.0344569295809, 528.8932680280348, 369.8970261096408, 2.4392220592442335,
                     2.2063661382929647, 2.2643617626730745, 0.5051563461936351),
    "render, principal point given": (700.2986956841386, 330.0, 236.0, 17.02534367074918, 0.0, 0.0,
                                      1.2703877781542803),
    "render, principal point free": (699.3752393060207, 332.2045558189325, 236.94990270578174, 54.51988159278208,
                                     0.9358261681485603, 0.3237538584853897, 1.2294583556825969),
}


@pytest.fixture(scope="module")
def detected():
    K, R, t = render.camera()
    return core.detect_lines(render.render(K, R, t, noise=3.0, seed=2), "p", principal_point=K[:2, 2]), K


def _project(case, detected):
    if case == "600 segments":
        return lines_photo(0, 600), "p0"
    d, K = detected
    pp = [float(v) for v in K[:2, 2]] if case.endswith("given") else None
    return core.parse_project({
        "format": "trapeze.project", "version": 1, "photos": [{"id": "p", "size": [640, 480], "camera": "c"}],
        "cameras": [{"id": "c", "skew": 0, "aspect": 1.0, "principal_point": pp, "focal_px": None}],
        "shapes": d.sets}), "p"


@pytest.mark.parametrize("case", list(BEFORE))
def test_answers_are_those_of_the_solver_before_the_speed_work(case, detected):
    project, pid = _project(case, detected)
    r = core.solve(project)
    ph = r.photos[pid]
    now = (ph.K[0, 0], ph.K[0, 2], ph.K[1, 2], ph.std["fu"], ph.std["u0"], ph.std["v0"], r.sigma_px)
    np.testing.assert_allclose(now, BEFORE[case], rtol=REL, atol=0.0)
