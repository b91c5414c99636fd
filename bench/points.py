"""Section 10: points and faces (kinds "point" and "face"): exact, honest, and what one photo gives.

The scene is `devkit.synthetic.house_scene`: a 6 x 4 x 3 cuboid house (a = 6 known, right angles), its
gable roof's two ridge points 1.5 above the top seen in three photos (ridge_e triangulated, ridge_w in the
planar south roof's plane through the eaves and ridge_e), four window corners on the front wall (on face
j0) and a pole 4 high on the ground in front (foot on face k0's plane, top along z above it), those seen
in the first photo only. 1024 x 768, f = 1024 px, principal point at the centre, cameras 14 to 17 units
away within about 60 degrees of each other. Each trial draws new cameras and new noise.

Per point and per free axis (an axis its constraint fixes has std 0 and no error): the RMS error, the
RMS reported std, RMS z = RMS(error / std) (1 when the std is honest) and the fraction within 2 std
(95 % for a Gaussian).

The gable roof: the same house with both roof slopes planar. They share the ridge: ridge_e spans both
planes, ridge_w lies on the line where they meet (one unknown, its place along the ridge), so both
slopes are exactly planar and the ridge is in both.
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.stats

from trapeze import core
from devkit import synthetic as syn

from .common import Config, Report, fmt, median

NOISE_PX = 0.5
#: (point, axes reported, what it is)
ROWS = [
    ("ridge_e", (0, 1, 2), "ridge point, triangulated from 3 photos"),
    ("ridge_w", (0, 1, 2), "ridge point in the planar roof's plane, 3 photos"),
    ("window3", (0, 2), "window corner on the wall (face j0), 1 photo"),
    ("pole_foot", (0, 1), "pole's foot on the ground (face k0), 1 photo"),
    ("pole_top", (2,), "pole's top along z above its foot (its height), 1 photo"),
]


#: the gable roof's ridge: (point, axes reported, what it is)
GABLE_ROWS = [
    ("ridge_e", (0, 1, 2), "ridge point spanning both slopes, 3 photos"),
    ("ridge_w", (0,), "ridge point on the slopes' crease (along the ridge), 3 photos"),
]


def _trials(n: int, rows, **scene) -> tuple[list, list[float], list[float], int, float]:
    """(table rows, RMS z per point, solve times, dof, median sigma) over n noisy houses."""
    errors = {sid: [] for sid, _, _ in rows}
    stds = {sid: [] for sid, _, _ in rows}
    times, sigmas, dof = [], [], None
    for trial in range(n):
        project, truth = syn.house_scene(1000 + trial, **scene).project(noise_px=NOISE_PX, rng=2000 + trial)
        t = time.perf_counter()
        result = core.solve(project)
        times.append(time.perf_counter() - t)
        dof = result.dof
        sigmas.append(result.sigma_px)
        for sid, axes, _ in rows:
            r = result.shapes[sid]
            errors[sid].append([r.position[a] - truth.points[sid][a] for a in axes])
            stds[sid].append([r.position_std[a] for a in axes])
    table, zs = [], []
    for sid, axes, what in rows:
        e, s = np.array(errors[sid]), np.array(stds[sid])
        z = e / s
        zs.append(float(np.sqrt(np.mean(z**2))))
        table.append([f"`{sid}`: {what}", "".join("xyz"[a] for a in axes), float(np.sqrt(np.mean(e**2))),
                      float(np.sqrt(np.mean(s**2))), zs[-1], 100.0 * float(np.mean(np.abs(z) <= 2.0))])
    return table, zs, times, dof, median(sigmas)


def _exact(**scene) -> float:
    """The largest error of any point of five noise-free houses."""
    worst = 0.0
    for seed in range(5):
        project, truth = syn.house_scene(seed, **scene).project()
        result = core.solve(project)
        worst = max(worst, max(float(np.abs(result.shapes[sid].position - X).max()) for sid, X in truth.points.items()))
    return worst


HEAD = ["point", "free axes", "RMS error (m)", "RMS std (m)", "RMS z", "within 2 std (%)"]


def run(cfg: Config) -> Report:
    rep = Report("points", "10. Points and faces")
    rep.text(__doc__.split("\n", 1)[1])
    n = cfg.n(300, 20)
    exact = _exact()
    rows, worst, times, dof, sigma = _trials(n, ROWS)
    rep.table(HEAD, rows, caption=f"The house at σ = {NOISE_PX} px, {n} trials")
    # The std use the marking noise pooled with the a-priori 1 px (section 6), a little above the true noise:
    # an honest std then gives RMS z = NOISE_PX / sigma_px, not 1, and chance spreads it by chi-square.
    expected = NOISE_PX / sigma
    lo = expected * math.sqrt(_chi2_ppf(0.00135, n) / n)
    hi = expected * math.sqrt(_chi2_ppf(1 - 0.00135, n) / n)
    outside = [f"`{sid}` ({z:.3g}: its std {'too small' if z > hi else 'too wide'})"
               for (sid, _, _), z in zip(ROWS, worst) if not lo <= z <= hi]
    verdict = ("all five are inside that band: the reported std matches the error" if not outside else
               f"outside the band: {', '.join(outside)}; the others' are inside")
    rep.text(
        f"Without noise every point comes back to {exact:.1e} m or better (5 houses; tests/test_points.py "
        f"asserts 1e-6). With {NOISE_PX} px of noise the std use the marking noise pooled with the a-priori "
        f"1 px (section 6), here {fmt(sigma)} px at the median with {dof} residual dof, so an honest "
        f"std gives an RMS z of {expected:.3g}, and chance alone over {n} trials puts it between {lo:.3g} and "
        f"{hi:.3g} (99.7 %). The five points' RMS z lie between {min(worst):.3g} and {max(worst):.3g}: "
        f"{verdict}. A point marked in one photo is as certain as its plane or its foot and the camera that sees "
        "it: its std includes both (the pole's height from one photo, to about a centimetre in 4 m here). "
        f"One solve of the house: median {fmt(1e3 * median(times))} ms."
    )
    rep.point(f"Points (the house, σ = {NOISE_PX} px, {n} trials): exact to {exact:.1e} m without noise; RMS of "
              f"error / std {min(worst):.3g} to {max(worst):.3g} for triangulated, planar-face, on-a-face and "
              f"height-from-one-photo points (1 = honest); a solve {fmt(1e3 * median(times))} ms")
    gable_exact = _exact(gable=True)
    rows, zs, _, gable_dof, _ = _trials(n, GABLE_ROWS, gable=True)
    rep.table(HEAD, rows, caption=f"The gable roof (both slopes planar) at σ = {NOISE_PX} px, {n} trials")
    rep.text(f"Without noise the gable house comes back to {gable_exact:.1e} m or better (5 houses); with noise "
             f"both slopes stay planar to round-off (tests/test_points.py), with {gable_dof} residual dof (one more "
             f"than one planar slope: the ridge has four unknowns, not five); RMS z {min(zs):.3g} to {max(zs):.3g} "
             f"(the band above).")
    rep.point(f"Gable roof (two planar slopes sharing the ridge): exact to {gable_exact:.1e} m without noise, RMS of "
              f"error / std {min(zs):.3g} to {max(zs):.3g} for the ridge")
    return rep


def _chi2_ppf(p: float, k: int) -> float:
    return float(scipy.stats.chi2.ppf(p, k))
