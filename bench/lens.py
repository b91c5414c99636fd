"""Section: lens distortion against the Cramér-Rao bound of the model with distortion.

One scene design (``syn.lines_scene``: five photos of a cuboid with lines
along x, along its edge c and of a direction of their own, f = 1000 px,
principal point free), its marks sent through OpenCV's radial distortion
(k1 from -0.3 to +0.1) and Gaussian noise σ = 0.5 px, the prior
``distortion`` null (estimate k1, k2 with the rest). Each trial draws its own
line points, so each has its own bound: the noise-free solve of that trial's
project lands on the truth and reports sqrt(diag(σ² (JᵀJ)⁻¹)) there
(``core.solve(..., sigma_px=σ)``, as ``bench/scenes.py`` explains), with the
Jacobian of the model with distortion. The efficiency ratio is the RMS over
the trials of error / bound (1 = the limit); the honesty ratio is the RMS of
error / the std the user sees (σ estimated from the residuals, pooled with
the 1 px marking prior), 1 when the std are right.
"""

from __future__ import annotations

import time

import numpy as np

from trapeze import core
from devkit import synthetic as syn

from .common import Config, Report, fmt, rms_ratio_interval

SIGMA = 0.5
#: k1 of the brief, each with a k2 that keeps the model from folding over inside the photos
LENSES = ((-0.3, 0.05), (-0.1, 0.0), (0.1, -0.02))
QUANTITIES = ("fu", "k1", "k2")
TARGET_TOLERANCE = 0.15  # issue 13: with noise, within 15 % of the bound


def _scene(k1: float, k2: float) -> syn.Scene:
    sc = syn.lines_scene(7, counts={"x": 5, "c": 4, None: 3}, box=True, n_photos=5,
                         priors={"principal_point": None, "distortion": None},
                         K=syn.K_matrix(1000.0, u0=530, v0=370))
    sc.bodies[0].lens = (k1, k2)
    return sc


def _values(photo) -> dict[str, float]:
    return {"fu": float(photo.K[0, 0]), "k1": photo.distortion.k1, "k2": photo.distortion.k2}


def trials(k1: float, k2: float, n: int, seed0: int = 1000) -> dict:
    """{quantity: (errors, bounds, reported std)} over n trials, plus failures and seconds."""
    sc = _scene(k1, k2)
    truth = {"fu": 1000.0, "k1": k1, "k2": k2}
    out = {q: ([], [], []) for q in QUANTITIES}
    failures, seconds = 0, []
    for i in range(n):
        seed = seed0 + i  # one seed: the same line points in the clean and the noisy project
        clean = core.solve(sc.project(noise_px=0.0, rng=seed)[0], sigma_px=SIGMA).photos["p0"]
        for q, v in _values(clean).items():
            if abs(v - truth[q]) > 1e-6 * max(1.0, abs(truth[q])):
                raise RuntimeError(f"the noise-free solve missed the truth on {q}: {v} vs {truth[q]}")
        t = time.perf_counter()
        try:
            noisy = core.solve(sc.project(noise_px=SIGMA, rng=seed)[0]).photos["p0"]
        except core.TrapezeError:
            failures += 1
            continue
        seconds.append(time.perf_counter() - t)
        for q, v in _values(noisy).items():
            err, bound, std = out[q]
            err.append(v - truth[q])
            bound.append(clean.std[q])
            std.append(noisy.std[q])
    return {"q": out, "failures": failures, "seconds": seconds}


def _ratio(num, den) -> float:
    return float(np.sqrt(np.mean((np.asarray(num) / np.asarray(den)) ** 2)))


def run(cfg: Config) -> Report:
    rep = Report("lens", "Lens distortion against the Cramér-Rao bound")
    rep.text(__doc__.split("\n\n", 1)[1])
    n = cfg.n(50, 4)
    lo, hi = rms_ratio_interval(n)
    rows, fu_ratios = [], {}
    t0 = time.perf_counter()
    for k1, k2 in LENSES:
        res = trials(k1, k2, n)
        for q in QUANTITIES:
            err, bound, std = res["q"][q]
            ratio = _ratio(err, bound)
            if q == "fu":
                fu_ratios[k1] = ratio
            rows.append([f"{k1:+g}, {k2:+g}", q, fmt(float(np.sqrt(np.mean(np.square(err))))),
                         fmt(float(np.sqrt(np.mean(np.square(bound))))), fmt(ratio), fmt(_ratio(err, std)),
                         f"{res['failures']}"])
        rep.seconds = time.perf_counter() - t0
    rep.text(
        f"{n} noisy trials per lens at σ = {SIGMA:g} px ({time.perf_counter() - t0:.0f} s in all, two solves a "
        f"trial). With {n} trials an efficient estimator's ratio, and an honest std's, falls in "
        f"[{lo:.2f}, {hi:.2f}] (about 95 %)."
    )
    rep.table(
        ["k1, k2", "quantity", "RMS error", "CRB (RMS over trials)", "RMS(error / CRB)",
         "RMS(error / reported std)", "failures"],
        rows,
        caption=f"Focal length fu (px) and k1, k2 estimated with the rest, σ = {SIGMA:g} px",
    )
    met = all(abs(r - 1.0) <= TARGET_TOLERANCE for r in fu_ratios.values())
    rep.point(
        f"Lens distortion estimated at σ = {SIGMA:g} px: RMS focal error / Cramér-Rao bound of the model with "
        "distortion " + ", ".join(f"{fmt(r)} (k1 {k1:+g})" for k1, r in fu_ratios.items())
        + f"; the 15 % target {'met' if met else '**missed**'} ({n} trials each, band [{lo:.2f}, {hi:.2f}])."
    )
    return rep
