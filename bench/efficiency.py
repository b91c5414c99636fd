"""Section 2: efficiency of the refined solution against the Cramér-Rao bound.

Three well-posed scenes (``bench/scenes.py``), several random scenes of each,
Gaussian noise sigma = 0.25, 0.5, 1, 2 px, many noisy realisations of each.
For every quantity (focal length fu, principal point u0 and v0, the box
lengths the marks determine) the efficiency ratio is
``sqrt(mean((error / bound)^2))`` over all trials: the RMS error over the
bound, pooled over the scenes (each error divided by its own scene's bound);
1 is efficient. With N trials, a perfectly efficient Gaussian estimator gives
a ratio within about 1 +- 2 / sqrt(2N) (the RMS of N standard normals), so
the tables give that interval too.

The same trials also check the reported standard deviation: the RMS of
error / reported std, near 1 when the std is right. By default sigma is the
residuals' estimate pooled with the a-priori marking noise of 1 px
(``core.solving.solver.marking_sigma``, section 6). With many residual degrees of
freedom (three photos of two cuboids: about 50) the residuals decide and the
RMS is about 1; with few (one photo of a box: 14 coordinates, 11 unknowns, 3
left) the prior weighs in, and at 0.5 px of noise the std are cautious (RMS
about 0.8, as section 6 predicts); with the true sigma given
(``sigma_px``) it is 1.
"""

from __future__ import annotations

import time

import numpy as np

from .common import Config, Report, fmt, pyplot, rms_ratio_interval, savefig
from .scenes import LINES_SCENES, WELL_POSED, monte_carlo, scenes

SIGMAS = (0.25, 0.5, 1.0, 2.0)
TARGET_TOLERANCE = 0.15  # the target: RMS focal error at 0.5 px within 15 % of the bound


def _label(name: str) -> str:
    return {"fu": "focal fu", "u0": "principal point u0", "v0": "principal point v0"}.get(name, f"length {name}")


def run(cfg: Config) -> Report:
    rep = Report("efficiency", "2. Efficiency against the Cramér-Rao bound")
    rep.text(__doc__.split("\n\n", 1)[1])
    n_scenes = cfg.n(4, 2)
    n_trials = cfg.n(50, 10)
    results = {}
    t0 = time.perf_counter()
    for kind in WELL_POSED:
        sl = scenes(kind, n_scenes)
        for sigma in SIGMAS:
            results[(kind, sigma)] = monte_carlo(kind, sigma, n_scenes, n_trials, uncertainty=True, scene_list=sl)
    elapsed = time.perf_counter() - t0
    N = n_scenes * n_trials
    lo, hi = rms_ratio_interval(N)
    rep.text(
        f"{n_scenes} scenes x {n_trials} noisy trials = {N} solves per scene kind and noise level "
        f"({elapsed:.0f} s in all). An efficient estimator's ratio would fall in [{lo:.2f}, {hi:.2f}] "
        "(about 95 %)."
    )
    for kind, desc in WELL_POSED.items():
        names = results[(kind, SIGMAS[0])].names
        rows = []
        for name in names:
            row = [_label(name)]
            for sigma in SIGMAS:
                tr = results[(kind, sigma)]
                row.append(f"{fmt(tr.ratio(name))}")
            tr = results[(kind, 0.5)]
            row += [fmt(tr.rms_err(name)), fmt(tr.rms_crb(name)), fmt(tr.z_rms(name))]
            rows.append(row)
        fails = sum(results[(kind, s)].failures for s in SIGMAS)
        methods = {}
        for s in SIGMAS:
            for m, c in results[(kind, s)].methods.items():
                methods[m] = methods.get(m, 0) + c
        ms = 1e3 * np.median(np.concatenate([results[(kind, s)].seconds for s in SIGMAS]))
        rep.table(
            ["quantity"] + [f"ratio σ={s:g}" for s in SIGMAS] + ["RMS error at 0.5 px", "CRB at 0.5 px",
                                                                   "RMS(err / reported std) at 0.5 px"],
            rows,
            caption=f"{kind}: {desc}. Failures {fails} of {N * len(SIGMAS)}; methods "
            + ", ".join(f"{m} {c}" for m, c in sorted(methods.items()))
            + f"; median {ms:.1f} ms per solve (with uncertainty)",
        )

    # The target's check: RMS focal error at 0.5 px within 15 % of the bound on two scenes.
    rows = []
    for kind in ("cuboid-1", "cuboids-3x2"):
        tr = results[(kind, 0.5)]
        r = tr.ratio("fu")
        rows.append([kind, fmt(tr.rms_err("fu")), fmt(tr.rms_crb("fu")), fmt(r),
                     "yes" if abs(r - 1.0) <= TARGET_TOLERANCE else "**no**"])
    rep.table(
        ["scene", "RMS fu error px", "CRB fu px (RMS over scenes)", "ratio", "within 15 %"],
        rows,
        caption="Target: the refinement's RMS focal error at σ = 0.5 px within 15 % of the bound",
    )

    lines_section(cfg, rep)

    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), sharey=True)
    for ax, kind in zip(axes, WELL_POSED):
        names = results[(kind, SIGMAS[0])].names
        for name in names:
            ax.plot(SIGMAS, [results[(kind, s)].ratio(name) for s in SIGMAS], "o-", label=_label(name), alpha=0.8)
        ax.axhspan(lo, hi, color="0.85", label="efficient (95 %)")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xticks(SIGMAS)
        ax.set_xticklabels([f"{s:g}" for s in SIGMAS])
        ax.set_xlabel("noise σ (px)")
        ax.set_title(kind)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    axes[0].set_ylabel("RMS error / Cramér-Rao bound")
    fig.suptitle("Efficiency of the refined solution (1 = the physical limit)")
    fig.tight_layout()
    rep.plot(savefig(fig, cfg, "efficiency.png"), "efficiency ratios against noise", cfg.out_dir)
    worst = max(
        ((kind, name, s, results[(kind, s)].ratio(name)) for kind in WELL_POSED for s in SIGMAS
         for name in results[(kind, s)].names),
        key=lambda x: abs(x[3] - 1.0),
    )
    rep.text(
        f"Largest departure from 1: {worst[0]}, {_label(worst[1])} at σ = {worst[2]:g} px, ratio {fmt(worst[3])}. "
        "Ratios above the band at the largest noise mean the estimator has left the linear regime (the "
        "bound is a first-order statement); ratios inside it mean nothing better is possible from these marks."
    )
    rep.point(
        "Efficiency (RMS error / Cramér-Rao bound, 1 = the limit) of the focal length at σ = 0.5 px: "
        + ", ".join(f"{k} {fmt(results[(k, 0.5)].ratio('fu'))}" for k in WELL_POSED)
        + f"; the 15 % target {'met' if all(abs(results[(k, 0.5)].ratio('fu') - 1) <= TARGET_TOLERANCE for k in ('cuboid-1', 'cuboids-3x2')) else '**missed**'}; "
        f"largest departure over all quantities and noise levels {fmt(worst[3])} ({worst[0]}, {_label(worst[1])}, σ = {worst[2]:g})."
    )
    return rep


def lines_section(cfg: Config, rep: Report) -> None:
    """Issue 12's target on lines: the RMS focal error at 0.5 px within 15 % of the bound, lines only and
    lines with a box (the bound, as above, is the solver's own model at the truth)."""
    n_scenes, n_trials = cfg.n(8, 2), cfg.n(50, 10)
    rows, ratios = [], {}
    for kind, desc in LINES_SCENES.items():
        tr = monte_carlo(kind, 0.5, n_scenes, n_trials, uncertainty=True)
        r = tr.ratio("fu")
        ratios[kind] = r
        rows.append([f"{kind}: {desc}", fmt(tr.rms_err("fu")), fmt(tr.rms_crb("fu")), fmt(r),
                     "yes" if abs(r - 1.0) <= TARGET_TOLERANCE else "**no**", fmt(tr.z_rms("fu")),
                     f"{tr.failures} of {tr.n}"])
    lo, hi = rms_ratio_interval(n_scenes * n_trials)
    rep.table(
        ["scene", "RMS fu error px", "CRB fu px", "ratio", "within 15 %", "RMS(err / reported std)", "failures"],
        rows,
        caption=f"Lines (issue 12): σ = 0.5 px, {n_scenes} scenes x {n_trials} trials each; an efficient "
                f"estimator's ratio falls in [{lo:.2f}, {hi:.2f}] (about 95 %)",
    )
    rep.point("Lines: RMS focal error / Cramér-Rao bound at σ = 0.5 px: "
              + ", ".join(f"{k} {fmt(v)}" for k, v in ratios.items())
              + f" (the 15 % target {'met' if all(abs(v - 1) <= TARGET_TOLERANCE for v in ratios.values()) else '**missed**'}).")
