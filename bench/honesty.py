"""Section 6: are the reported standard deviations honest, even with few residual degrees of freedom?

A standard deviation is honest when the error it comes with is about that
size: over many noisy trials the RMS of error / std is near 1 and
|error| <= 2 std holds in about 95 % of them (a Gaussian's 95.4 %). The goal
is RMS <= 1.3 and coverage >= 85 % in every scene kind, at a
marking noise of 0.5 px that the solver is NOT told: it gets what a user
gets, the default a-priori marking noise of 1 px (`marking_sigma_px`).

Scene kinds (``bench/scenes.py``), from the fewest residual degrees of
freedom (dof = marked coordinates minus unknowns) to many: one photo of a
cuboid with 6, 7 or 8 corners marked (1, 3, 5 dof; square pixels, zero skew,
principal point free), three photos of two cuboids, five photos of a
rectangle of known aspect, and the paper's scene (four right trapezia of
known r, zero skew only: 0 dof). Each quantity (focal length fu, principal
point u0, v0, the box lengths) is divided by its own reported std.

"before" is what the solver reported until now, sigma = sqrt(RSS / dof)
from the residuals alone (nothing at all without redundancy); it is
reconstructed exactly from the same trials, since a std is proportional to
the sigma it was computed with (``Result.sigma_residuals_px`` against
``Result.sigma_px``). "sigma known" gives the solver the true noise
(``solve(sigma_px=0.5)``): it shows how good the first-order covariance
itself is, apart from the estimate of sigma.
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np
import scipy.integrate
import scipy.stats

from trapeze.core.io import DEFAULT_MARKING_SIGMA_PX
from trapeze.core.solving.solver import PRIOR_DOF

from .common import Config, Report, fmt
from .scenes import FEW_DOF, WELL_POSED, Trials, monte_carlo, scenes

KINDS = ("cuboid-6", "cuboid-1", "cuboid-8", "rect-1", "paper", "rect-5", "cuboids-3x2")
GOAL_SIGMA = 0.5
SIGMAS = (0.5, 1.0, 2.0)
GOAL_RMS, GOAL_COVERAGE = 1.3, 0.85
#: (scenes, trials per scene) per kind: full run, quick run
COUNTS = {
    "cuboid-6": ((6, 25), (2, 5)),
    "cuboid-1": ((8, 40), (2, 10)),
    "cuboid-8": ((8, 40), (2, 10)),
    "cuboids-3x2": ((4, 25), (2, 4)),
    "rect-5": ((4, 40), (2, 5)),
    "rect-1": ((8, 40), (2, 10)),
    "paper": ((10, 20), (3, 5)),
}


@functools.lru_cache(maxsize=None)  # one integral per dof, not per trial
def pooled_z_moments(sigma: float, prior: float, dof: int, prior_dof: float = PRIOR_DOF) -> tuple[float, float]:
    """(E[z^2], E[z^4]) of z = error / std under the linear model, with the pooled sigma of `marking_sigma`.

    The error is N(0, sigma^2 c) and the std is s sqrt(c) with
    s^2 = (prior_dof prior^2 + sigma^2 chi2_dof) / (prior_dof + dof), independent
    of the error (least squares: residuals and estimate are independent). So
    E[z^2] = sigma^2 E[1/s^2] and E[z^4] = 3 sigma^4 E[1/s^4], one integral over
    the chi-square density each (dof = 0: s = prior).
    """
    w = prior_dof + dof
    if dof == 0:
        return (sigma / prior) ** 2, 3 * (sigma / prior) ** 4

    def moment(k):
        f = lambda q: (w / (prior_dof * prior**2 + sigma**2 * q)) ** k * scipy.stats.chi2.pdf(q, dof)  # noqa: E731
        return scipy.integrate.quad(f, 0, np.inf, limit=200)[0]

    return sigma**2 * moment(1), 3 * sigma**4 * moment(2)


def describe(kind: str) -> str:
    return {**WELL_POSED, **FEW_DOF}[kind]


def rescaled(tr: Trials, factor) -> Trials:
    """The same trials with every std multiplied by factor[i] (per trial; nan: no std)."""
    out = Trials(names=tr.names, err=tr.err, crb=tr.crb, failures=tr.failures, n=tr.n, dof=tr.dof)
    f = np.asarray(factor, float)
    out.std = {k: list(np.asarray(v, float) * f) for k, v in tr.std.items()}
    return out


def before(tr: Trials) -> Trials:
    """The std the residuals alone gave: std x sigma_res / sigma_used."""
    return rescaled(tr, np.asarray(tr.sigma_res, float) / np.asarray(tr.sigma_used, float))


def stats(tr: Trials) -> dict[str, tuple[float, float]]:
    """quantity -> (RMS of error / std, coverage of |error| <= 2 std)."""
    return {k: (tr.z_rms(k), tr.coverage(k)) for k in tr.names if k in tr.err}


def worst(st: dict[str, tuple[float, float]]) -> tuple[str, float, float, float]:
    """(the least honest quantity: the largest RMS, that RMS, the smallest RMS, the lowest coverage)."""
    k = max(st, key=lambda q: st[q][0] if math.isfinite(st[q][0]) else math.inf)
    return k, st[k][0], min(r for r, _ in st.values()), min(c for _, c in st.values())


def measure(kind: str, sigma: float, n_scenes: int, n_trials: int, known: bool = False, scene_list=None) -> Trials:
    return monte_carlo(kind, sigma, n_scenes, n_trials, uncertainty=True, sigma_known=known, seed=29,
                       scene_list=scene_list)


def passes(st) -> bool:
    return all(math.isfinite(r) and r <= GOAL_RMS and c >= GOAL_COVERAGE for r, c in st.values())


def predicted_rms(tr: Trials, sigma: float, prior: float = DEFAULT_MARKING_SIGMA_PX) -> float:
    """RMS(error / std) the linear model predicts for these trials' dof (`pooled_z_moments`)."""
    if not tr.dof:
        return math.nan
    return math.sqrt(float(np.mean([pooled_z_moments(sigma, prior, d)[0] for d in tr.dof])))


def _row(kind: str, tr: Trials, st, predicted: float | None = None) -> list:
    dof = sorted(set(tr.dof))
    row = [kind, "/".join(map(str, dof)) if dof else "–", f"{tr.n - tr.failures} ({tr.failures})"]
    if all(not math.isfinite(r) for r, _ in st.values()):  # no std at all (before, without redundancy)
        row += ["no std", "0", "no std", "no std", "0"]
    else:
        q, r, r_min, c = worst(st)
        fu = st.get("fu", (math.nan, math.nan))
        row += [fmt(fu[0]), fmt(100 * fu[1], 3), f"{fmt(r)} ({q})", fmt(r_min), fmt(100 * c, 3)]
    if predicted is not None:
        row.append(fmt(predicted))
    return row + ["yes" if passes(st) else "**no**"]


HEAD = ["scene", "dof", "solved (refused)", "RMS z fu", "cover fu %", "largest RMS z (which)", "smallest RMS z",
        "lowest cover %", "goal met"]
HEAD_PREDICTED = HEAD[:-1] + ["predicted RMS z"] + HEAD[-1:]

WHY = """**The statistics, and why.** The std are sigma sqrt(diag (J^T J)^-1) at the solution;
what changed is sigma. It is now
sigma^2 = (nu0 sigma0^2 + RSS) / (nu0 + dof) with sigma0 the project's
`marking_sigma_px` (default 1 px, careful hand clicks) and nu0 = 1
(`core.solving.solver.marking_sigma`): the posterior scale of sigma^2 under a scaled
inverse chi-square prior worth nu0 residual degrees of freedom. It becomes
RSS / dof as the dof grow, is sigma0 with no redundancy at all (so a minimal
solve still gets a std, and a wildly uncertain one shows it: the paper's scene),
and never falls below sigma0 sqrt(nu0 / (nu0 + dof)) however small the
residuals happen to be. The alternatives, measured against the same goal:

- RSS / dof alone (before): error / std is Student's t with dof degrees, whose
  RMS is infinite for dof <= 2 and sqrt(3) = 1.73 for 3 (the "before" table).
- Student's t quantiles for the printed interval: right in principle, but the
  std itself is what users read, and with 1 dof the 95 % interval would be
  12.7 std wide; the cause is the estimate of sigma, which t does not fix.
- a floor, max(sigma0, sqrt(RSS / dof)): at 0.5 px it is the 1 px prior even
  with 50 dof, so well-determined std would be twice too large; and when the
  residuals exceed sigma0 it is the residual estimate again, t-tailed.

The weight nu0 is the smallest that meets the goal from 0.5 to 1 px of noise
with 1-7 dof while leaving the 50-dof scenes as the residuals say (predicted
RMS below, linear model, `pooled_z_moments`; the measured tables agree with it
within the first-order covariance's own accuracy, the "sigma known" table).
A larger weight buys little: it is more cautious at 0.5 px and hardly less
optimistic at 2 px."""


def predicted_table(rep: Report) -> None:
    dofs = (0, 1, 3, 5, 7, 50)
    rows = []
    for nu0 in (1.0, 2.0, 3.0, 5.0):
        for sigma in SIGMAS:
            rows.append([fmt(nu0), f"{sigma:g}"] + [
                fmt(math.sqrt(pooled_z_moments(sigma, DEFAULT_MARKING_SIGMA_PX, d, nu0)[0])) for d in dofs])
    rep.table(["prior weight nu0", "noise px"] + [f"dof {d}" for d in dofs], rows,
              caption="Predicted RMS(error / std) with a 1 px prior, by prior weight, noise and dof (linear model)")


def cautious_text(after: dict, other: dict) -> str:
    """How cautious the default is, and where it is not honest, from the measured statistics."""
    def values(kinds, st):
        return [v[0] for k in kinds if k in st for v in st[k].values()] or [math.nan]

    def rms_range(kinds, st):
        r = values(kinds, st)
        return f"{fmt(min(r))}-{fmt(max(r))}"

    def factor(kinds, st):
        r = values(kinds, st)
        return f"{fmt(1 / max(r))}-{fmt(1 / min(r))}"

    redundant = [k for k in ("cuboid-6", "cuboid-1", "cuboid-8") if k in after]
    minimal = [k for k in ("rect-1", "paper") if k in after]
    many = [k for k in ("cuboids-3x2",) if k in after]
    worse = {k: st for (k, sigma), st in other.items() if sigma == max(SIGMAS) and k in ("cuboid-6", "cuboid-1")}
    return (f"How cautious it is (measured above): at {GOAL_SIGMA} px, half the assumed 1 px, RMS z of the one-photo "
            f"boxes with 1-5 dof is {rms_range(redundant, after)} (the std are {factor(redundant, after)} times the "
            f"spread of the errors), with no redundancy ({', '.join(minimal)}) {rms_range(minimal, after)} (the "
            f"assumed sigma is twice the true one; part of the rest is the first-order covariance, see the "
            f"\"sigma known\" table), and with "
            f"50 dof ({', '.join(many)}) {rms_range(many, after)}: right. Where it is not honest: marks worse than the "
            f"prior ({max(SIGMAS):g} px) with 3 dof or fewer give RMS z {rms_range(list(worse), worse)}; every such "
            "result carries the warning that the residuals cannot check sigma and that `marking_sigma_px` should be "
            "set to how precisely the marks were placed.")


def run(cfg: Config) -> Report:
    rep = Report("honesty", "6. Honest standard deviations")
    rep.text(__doc__.split("\n\n", 1)[1])
    rep.text("\n".join(f"- `{k}`: {describe(k)}" for k in KINDS))
    t0 = time.perf_counter()
    after_rows, before_rows, known_rows, other_rows = [], [], [], []
    after, other = {}, {}
    total = 0
    for kind in KINDS:
        n_scenes, n_trials = COUNTS[kind][1 if cfg.quick else 0]
        sl = scenes(kind, n_scenes)
        for sigma in SIGMAS:
            tr = measure(kind, sigma, n_scenes, n_trials, scene_list=sl)
            total += tr.n
            if sigma == GOAL_SIGMA:
                after[kind] = stats(tr)
            else:
                other[(kind, sigma)] = stats(tr)
            if sigma == GOAL_SIGMA:
                after_rows.append(_row(kind, tr, stats(tr), predicted_rms(tr, sigma)))
                before_rows.append(_row(kind, tr, stats(before(tr))))
                trk = measure(kind, sigma, n_scenes, n_trials, known=True, scene_list=sl)
                total += trk.n
                known_rows.append(_row(kind, trk, stats(trk)))
            else:
                other_rows.append([f"{sigma:g}"] + _row(kind, tr, stats(tr), predicted_rms(tr, sigma)))
                other_rows.append([f"{sigma:g} before"] + _row(kind, tr, stats(before(tr)), math.nan))
    rep.text(f"{total} noisy solves in all ({time.perf_counter() - t0:.0f} s). z = error / reported std, per "
             "quantity; cover = share of trials with |z| <= 2; a refused solve counts in neither. Goal: largest RMS z <= 1.3 and lowest cover >= 85 %.")
    rep.table(HEAD, before_rows, caption=f"Before: sigma from the residuals alone, noise {GOAL_SIGMA} px")
    rep.table(HEAD_PREDICTED, after_rows,
              caption=f"After: the default (1 px prior pooled with the residuals), noise {GOAL_SIGMA} px")
    rep.table(HEAD, known_rows, caption=f"Reference: the true sigma {GOAL_SIGMA} px given to the solver")
    rep.table(["noise px"] + HEAD_PREDICTED, other_rows,
              caption="Other noise levels, after and before (the prior stays 1 px)")
    rep.text(WHY)
    predicted_table(rep)
    rep.text(cautious_text(after, other))
    met = sum(r[-1] == "yes" for r in after_rows)
    rep.point(f"Honest std: with the default 1 px prior, {met} of {len(after_rows)} scene kinds meet RMS(error/std) "
              f"<= {GOAL_RMS} and 2-std coverage >= {100 * GOAL_COVERAGE:.0f} % at {GOAL_SIGMA} px noise "
              f"(before: {sum(r[-1] == 'yes' for r in before_rows)} of {len(before_rows)}).")
    return rep
