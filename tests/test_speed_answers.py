"""The speed work on the solver (issue 24: 600 segments under 50 ms) leaves its answers as they were.

Fixed projects solved by the solver before that work (commit b09ebea) and now: a 600-segment photo (bench/speed.py's
case), and a detected render with its principal point given and free (the robust mode, the direction noise on the
focal std, the profile of a loose focal length). The recorded values are that solver's answers, not ground truth
(the accuracy tests hold those).

Why these tolerances, not bit-for-bit: the speed work reorders floating-point sums and may factorise the normal
equations in another order, so the optimiser (the sparse Gauss-Newton, least_squares and the profile's refit all
stop at xtol = ftol = 1e-10) stops at another point inside its own tolerance. Stopping when the cost falls by less
than ftol of itself leaves the answer up to sqrt(2 ftol cost / sigma^2) = sqrt(ftol dof) of its std from the
optimum (a cost excess of ftol cost in the quadratic form whose inverse is the covariance): 4e-4 std at this photo's
~1,500 residual degrees of freedom; Gauss-Newton, converging quadratically, ends well inside that. So every value
must equal the recorded one within STD_FRACTION (1e-4) of its own reported std, a change no user could see; and
every value, std and sigma within REL (1e-6, 1e4 times the optimiser's 1e-10: the stds and sigma are functions of
the answer, which moves 1e-4 std, i.e. at most ~1e-5 relative for the loosest focal here, times their relative
slope, well under 0.1 per std). A given value (std 0) must be exact. A real change fails: the direction noise at
1.26 degrees instead of 1.25 moves the detected render's focal std by 0.8 %; the a-priori marking noise weighed
as 1.01 residual degrees of freedom instead of 1 moves sigma and the stds by 1e-5 relative.
"""

import numpy as np
import pytest

from bench.speed import lines_photo
from devkit import line_renders as render
from trapeze import core

#: the tolerance of every value in units of its own reported std
STD_FRACTION = 1e-4
#: the relative tolerance of every value, std and sigma (1e4 times the optimiser's xtol = ftol = 1e-10)
REL = 1e-6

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


def answers_now(case, detected) -> np.ndarray:
    project, pid = _project(case, detected)
    r = core.solve(project)
    ph = r.photos[pid]
    return np.array([ph.K[0, 0], ph.K[0, 2], ph.K[1, 2], ph.std["fu"], ph.std["u0"], ph.std["v0"], r.sigma_px])


@pytest.mark.parametrize("case", list(BEFORE))
def test_answers_are_those_of_the_solver_before_the_speed_work(case, detected):
    now, before = answers_now(case, detected), np.array(BEFORE[case])
    moved, allowed = np.abs(now[:3] - before[:3]), STD_FRACTION * before[3:6]  # a given value (std 0): exact
    assert (moved <= allowed).all(), f"moved {moved} px, more than {STD_FRACTION} of the stds {before[3:6]}"
    np.testing.assert_allclose(now, before, rtol=REL, atol=0.0)
