"""Section 10: points and faces (kinds "point" and "face"): exact, honest, and what one photo gives.

The scene is `core.synthetic.house_scene`: a 6 x 4 x 3 cuboid house (a = 6 known, right angles), its
gable roof's two ridge points 1.5 above the top seen in three photos (ridge_e triangulated, ridge_w in the
planar south roof's plane through the eaves and ridge_e), four window corners on the front wall (on face
j0) and a pole 4 high on the ground in front (foot on face k0's plane, top along z above it), those seen
in the first photo only. 1024 x 768, f = 1024 px, principal point at the centre, cameras 14 to 17 units
away within about 60 degrees of each other. Each trial draws new cameras and new noise.

Per point and per free axis (an axis its constraint fixes has std 0 and no error): the RMS error, the
RMS reported std, RMS z = RMS(error / std) (1 when the std is honest) and the fraction within 2 std
(95 % for a Gaussian).
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.stats

from trapeze import core
from trapeze.core import synthetic as syn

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


def run(cfg: Config) -> Report:
    rep = Report("points", "10. Points and faces")
    rep.text(__doc__.split("\n", 1)[1])
    n = cfg.n(300, 20)
    exact = 0.0
    for seed in range(5):
        project, truth = syn.house_scene(seed).project()
        result = core.solve(project)
        exact = max(exact, max(float(np.abs(result.shapes[sid].position - X).max()) for sid, X in truth.points.items()))
    errors = {sid: [] for sid, _, _ in ROWS}
    stds = {sid: [] for sid, _, _ in ROWS}
    times, dof, sigmas = [], None, []
    for trial in range(n):
        project, truth = syn.house_scene(1000 + trial).project(noise_px=NOISE_PX, rng=2000 + trial)
        t = time.perf_counter()
        result = core.solve(project)
        times.append(time.perf_counter() - t)
        dof = result.dof
        sigmas.append(result.sigma_px)
        for sid, axes, _ in ROWS:
            r = result.shapes[sid]
            errors[sid].append([r.position[a] - truth.points[sid][a] for a in axes])
            stds[sid].append([r.position_std[a] for a in axes])
    rows, worst = [], []
    for sid, axes, what in ROWS:
        e, s = np.array(errors[sid]), np.array(stds[sid])
        z = e / s
        rms_z = float(np.sqrt(np.mean(z**2)))
        worst.append(rms_z)
        rows.append([f"`{sid}`: {what}", "".join("xyz"[a] for a in axes), float(np.sqrt(np.mean(e**2))),
                     float(np.sqrt(np.mean(s**2))), rms_z, 100.0 * float(np.mean(np.abs(z) <= 2.0))])
    rep.table(["point", "free axes", "RMS error (m)", "RMS std (m)", "RMS z", "within 2 std (%)"], rows,
              caption=f"The house at σ = {NOISE_PX} px, {n} trials")
    # The std use the marking noise pooled with the a-priori 1 px (section 6), a little above the true noise:
    # an honest std then gives RMS z = NOISE_PX / sigma_px, not 1, and chance spreads it by chi-square.
    expected = NOISE_PX / median(sigmas)
    lo = expected * math.sqrt(_chi2_ppf(0.00135, n) / n)
    hi = expected * math.sqrt(_chi2_ppf(1 - 0.00135, n) / n)
    outside = [f"`{sid}` ({z:.3g}: its std {'too small' if z > hi else 'too wide'})"
               for (sid, _, _), z in zip(ROWS, worst) if not lo <= z <= hi]
    verdict = ("all five are inside that band: the reported std matches the error" if not outside else
               f"outside the band: {', '.join(outside)}; the others' are inside")
    rep.text(
        f"Without noise every point comes back to {exact:.1e} m or better (5 houses; tests/test_points.py "
        f"asserts 1e-6). With {NOISE_PX} px of noise the std use the marking noise pooled with the a-priori "
        f"1 px (section 6), here {fmt(median(sigmas))} px at the median with {dof} residual dof, so an honest "
        f"std gives an RMS z of {expected:.3g}, and chance alone over {n} trials puts it between {lo:.3g} and "
        f"{hi:.3g} (99.7 %). The five points' RMS z lie between {min(worst):.3g} and {max(worst):.3g}: "
        f"{verdict}. A point marked in one photo is as certain as its plane or its foot and the camera that sees "
        "it: its std includes both (the pole's height from one photo, to about a centimetre in 4 m here). "
        f"One solve of the house: median {fmt(1e3 * median(times))} ms."
    )
    rep.point(f"Points (the house, σ = {NOISE_PX} px, {n} trials): exact to {exact:.1e} m without noise; RMS of "
              f"error / std {min(worst):.3g} to {max(worst):.3g} for triangulated, planar-face, on-a-face and "
              f"height-from-one-photo points (1 = honest); a solve {fmt(1e3 * median(times))} ms")
    return rep


def _chi2_ppf(p: float, k: int) -> float:
    return float(scipy.stats.chi2.ppf(p, k))
