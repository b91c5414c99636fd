"""Section 1: the paper's simulation (Duan, Wu, Hu 2007, §3.1 and Fig. 3).

K = (1000, 1000, 0, 512, 384), 1024 x 768; a cuboid with two random right
trapezia on each of two adjacent faces (``devkit.synthetic.paper_simulation``,
one random scene per trial, the same scenes at every noise level); prior:
zero skew only. Gaussian noise sigma = 0 ... 2 px on every corner. Methods on
the same noisy marks:

- the paper's linear method (``core.solve(refine=False)``): a failure is an
  ``UnderdeterminedError`` (omega not positive definite, or an implausible camera);
- the refined solution (``core.solve``; its own fallback starts the bundle
  when the linear start fails): a failure is any ``TrapezeError``;
- the normalised DLT given the 16 vertices' true 3D coordinates
  (``bench.baselines.dlt_calibrate``, the paper's comparison): a failure is a
  ``DegenerateInputError`` or a K with a non-positive diagonal.

The paper plots the mean relative error over 100 trials; with a failure rate
of tens of per cent and heavy-tailed errors the mean is dominated by a few
trials, so the tables give the mean (over the trials that succeeded) and the
median. The Cramér-Rao bound is that of the trapezia model (the refined
solution's), per scene from the noise-free solve (see ``bench/scenes.py``);
the DLT knows the 3D coordinates, a different (richer) model, so it may beat
that bound.
"""

from __future__ import annotations

import math
import time

import numpy as np

from trapeze import core
from . import baselines
from devkit import synthetic as syn

from .common import Config, Report, fmt, pyplot, savefig
from .scenes import noise_rng

PARAMS = ("fu", "fv", "u0", "v0")
TRUE = {"fu": 1000.0, "fv": 1000.0, "u0": 512.0, "v0": 384.0}
METHODS = ("linear", "refined", "DLT")
MEDIAN_ABS_OF_NORMAL = 0.6744897501960817  # median |z| of a standard normal


def _k_params(K) -> dict[str, float]:
    return {"fu": K[0, 0], "fv": K[1, 1], "u0": K[0, 2], "v0": K[1, 2]}


def _crb_rel(scene) -> dict[str, float]:
    """Relative Cramér-Rao std at sigma = 1 px (inf where the noise-free normal matrix is singular)."""
    project, _ = scene.project(noise_px=0.0)
    try:
        r = core.solve(project, sigma_px=1.0)
    except core.TrapezeError:
        return {p: math.inf for p in PARAMS}
    std = r.photos["photo0"].std
    return {p: std[p] / TRUE[p] for p in PARAMS}


def run_trial(scene, sigma: float, rng) -> dict[str, dict]:
    """One noisy realisation solved by the three methods: method -> {"ok", "rel": {param: err}, "seconds", ...}."""
    project, _ = scene.project(noise_px=sigma, rng=rng)
    out = {}
    t = time.perf_counter()
    try:
        r = core.solve(project, refine=False)
        out["linear"] = {"ok": True, "K": r.photos["photo0"].K}
    except core.TrapezeError as e:
        msg = str(e)
        why = ("ω not positive definite" if "positive definite" in msg else
               "implausible camera" if "implausible" in msg else type(e).__name__)
        out["linear"] = {"ok": False, "why": why}
    out["linear"]["seconds"] = time.perf_counter() - t
    t = time.perf_counter()
    try:
        r = core.solve(project, uncertainty=False)
        out["refined"] = {"ok": True, "K": r.photos["photo0"].K, "method": r.method}
    except core.TrapezeError as e:
        out["refined"] = {"ok": False, "why": type(e).__name__}
    out["refined"]["seconds"] = time.perf_counter() - t
    X = np.vstack([s.points for s in scene.shapes])
    uv = np.vstack([project.shape(s.id).marked_points("photo0")[1] for s in scene.shapes])
    t = time.perf_counter()
    try:
        K, _, _ = baselines.dlt_calibrate(X, uv)
        ok = bool(np.all(np.diag(K) > 0))
        out["DLT"] = {"ok": ok, "K": K} if ok else {"ok": False, "why": "bad K"}
    except core.DegenerateInputError:
        out["DLT"] = {"ok": False, "why": "degenerate"}
    out["DLT"]["seconds"] = time.perf_counter() - t
    for m in out.values():
        if m["ok"]:
            m["rel"] = {p: abs(v - TRUE[p]) / TRUE[p] for p, v in _k_params(m["K"]).items()}
    return out


def run(cfg: Config) -> Report:
    rep = Report("paper", "1. The paper's simulation (its Fig. 3)")
    levels = np.arange(0.0, 2.0001, 0.25) if not cfg.quick else np.array([0.0, 0.5, 1.0, 2.0])
    n_trials = cfg.n(100, 15)
    scenes = [syn.paper_simulation(i) for i in range(n_trials)]
    crb = [_crb_rel(sc) for sc in scenes]
    rep.text(__doc__.split("\n\n", 1)[1].split("The paper plots")[0].strip())
    run_trial(scenes[0], 0.0, noise_rng(0))  # warm-up: first-call costs stay out of the timings
    stats = {}  # (sigma, method) -> dict
    t0 = time.perf_counter()
    for sigma in levels:
        runs = [run_trial(sc, float(sigma), noise_rng(1, i, float(sigma))) for i, sc in enumerate(scenes)]
        for m in METHODS:
            ok = [r[m] for r in runs if r[m]["ok"]]
            fails = [r[m] for r in runs if not r[m]["ok"]]
            st = {
                "fail": len(fails) / len(runs),
                "why": {w: sum(1 for f in fails if f["why"] == w) for w in {f["why"] for f in fails}},
                "ms": 1e3 * float(np.median([r[m]["seconds"] for r in runs])),
            }
            for p in PARAMS:
                e = np.array([o["rel"][p] for o in ok])
                st[f"mean_{p}"] = float(e.mean()) if e.size else math.nan
                st[f"med_{p}"] = float(np.median(e)) if e.size else math.nan
            if m == "refined":
                st["sweep"] = sum(1 for o in ok if o.get("method") == "sweep+bundle") / len(runs)
                both = [r for r in runs if r["linear"]["ok"] and r["refined"]["ok"]]
                st["same"] = sum(
                    1 for r in both if abs(r["linear"]["K"][0, 0] - r["refined"]["K"][0, 0]) <= 1e-6 * TRUE["fu"]
                ) / max(1, len(both))
                lin_failed = [r for r in runs if not r["linear"]["ok"]]
                st["rescued"] = sum(1 for r in lin_failed if r["refined"]["ok"]) / max(1, len(lin_failed))
            stats[(float(sigma), m)] = st
    elapsed = time.perf_counter() - t0

    crb_med = {p: float(np.median([c[p] for c in crb])) for p in PARAMS}
    crb_singular = sum(1 for c in crb if not math.isfinite(c["fu"]))
    n = n_trials
    rep.text(
        f"{n} trials a level (scene seeds 0-{n - 1}, the same scenes at every level), "
        f"{len(levels)} levels, {3 * n * len(levels)} solves in {elapsed:.0f} s. "
        f"Cramér-Rao bound of the trapezia model over the {n} scenes (relative std at σ = 1 px): median "
        + ", ".join(f"{p} {100 * crb_med[p]:.0f} %" for p in PARAMS)
        + (f"; singular (no bound) in {crb_singular} scenes" if crb_singular else "")
        + ". Four right trapezia and zero skew give exactly the five equations ω needs (math-notes): the "
        "configuration is minimal, so the bound is large — at 1 px noise an efficient estimator would still "
        "err by about its median relative std on the median scene. Where the methods' median errors fall "
        "below the bound's curve, nothing is beating the physical limit: the medians are over the trials "
        "that succeeded (where ω happened to be positive definite, a selected subset), far outside the "
        "small-noise regime in which the bound is a statement about the error."
    )
    rows = []
    for sigma in levels:
        s = float(sigma)
        row = [f"{s:.2f}"]
        for m in METHODS:
            row.append(f"{100 * stats[(s, m)]['fail']:.0f} %")
        row.append(f"{100 * stats[(s, 'refined')]['sweep']:.0f} %")
        for m in METHODS:
            row.append(f"{fmt(100 * stats[(s, m)]['med_fu'])} / {fmt(100 * stats[(s, m)]['mean_fu'])}")
        row.append(fmt(100 * MEDIAN_ABS_OF_NORMAL * crb_med["fu"] * s))
        rows.append(row)
    rep.table(
        ["σ px", "linear fails", "refined fails", "DLT fails", "refined via sweep", "linear fu % (median / mean)",
         "refined fu %", "DLT fu %", "CRB median abs fu %"],
        rows,
        caption="Failure rates and relative focal error (successful trials)",
    )
    rows = []
    for sigma in levels:
        s = float(sigma)
        for m in METHODS:
            st = stats[(s, m)]
            rows.append([f"{s:.2f}", m, f"{100 * st['fail']:.0f} %"] + [
                f"{fmt(100 * st['med_' + p])} / {fmt(100 * st['mean_' + p])}" for p in PARAMS
            ] + [", ".join(f"{w}: {c}" for w, c in sorted(st["why"].items())) or "–", fmt(st["ms"])])
    rep.table(
        ["σ px", "method", "fails", "fu % med / mean", "fv %", "u0 %", "v0 %", "failure causes", "ms / solve (median)"],
        rows,
        caption="All four intrinsics: relative error in %, median / mean over the successful trials",
    )

    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5))
    colours = {"linear": "tab:red", "refined": "tab:blue", "DLT": "tab:green"}
    for ax, p in zip(axes.flat[:4], PARAMS):
        for m in METHODS:
            y = [100 * stats[(float(s), m)][f"med_{p}"] for s in levels]
            ym = [100 * stats[(float(s), m)][f"mean_{p}"] for s in levels]
            style = dict(marker="s", ms=9, fillstyle="none", lw=2.5, alpha=0.7) if m == "linear" else dict(marker="o", ms=4)
            ax.plot(levels, y, "-", color=colours[m], label=f"{m} (median)", **style)
            ax.plot(levels, ym, ":", color=colours[m], alpha=0.6, label=f"{m} (mean)")
        ax.plot(levels, [100 * MEDIAN_ABS_OF_NORMAL * crb_med[p] * s for s in levels], "k--", label="CRB (median |err| of an efficient estimator)")
        ax.set_title(f"relative error of {p}")
        ax.set_xlabel("noise σ (px)")
        ax.set_ylabel("%")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    ax = axes.flat[4]
    for m in METHODS:
        style = dict(marker="s", ms=9, fillstyle="none", lw=2.5, alpha=0.7) if m == "linear" else dict(marker="o", ms=4)
        ax.plot(levels, [100 * stats[(float(s), m)]["fail"] for s in levels], "-", color=colours[m], label=m, **style)
    ax.plot(levels, [100 * stats[(float(s), "refined")]["sweep"] for s in levels], "s--", color="tab:purple", label="refined, started by the focal sweep")
    ax.set_title("failures (no positive-definite ω / no solution)")
    ax.set_xlabel("noise σ (px)")
    ax.set_ylabel("% of trials")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax = axes.flat[5]
    finite = [100 * c["fu"] for c in crb if math.isfinite(c["fu"])]
    ax.hist(finite, bins=np.geomspace(max(1e-1, min(finite)), max(finite) * 1.01, 25), color="0.5")
    ax.set_xscale("log")
    ax.set_title("CRB relative std of fu at σ = 1 px, per scene")
    ax.set_xlabel("% (log scale)")
    ax.set_ylabel("scenes")
    fig.suptitle(f"The paper's simulation: {n} random scenes a level (paper_simulation seeds 0-{n - 1})")
    fig.tight_layout()
    path = savefig(fig, cfg, "paper_simulation.png")
    rep.plot(path, "relative errors and failure rates on the paper's simulation", cfg.out_dir)
    s1 = 1.0 if 1.0 in levels else float(levels[-1])
    rep.text(
        "**Where Trapeze loses.** The paper's linear method on its own setting fails (ω not positive "
        f"definite, or an implausible camera) in {100 * stats[(s1, 'linear')]['fail']:.0f} % of the trials at "
        f"{s1:g} px, and its median focal error there is {fmt(100 * stats[(s1, 'linear')]['med_fu'])} % "
        f"against the DLT's {fmt(100 * stats[(s1, 'DLT')]['med_fu'])} % (the DLT is given the 16 vertices' 3D "
        "coordinates, which the trapezia method does not know). The paper (§3.1) reports its method "
        "beating the DLT; on this reconstruction of the setting it does not. The refinement cannot help: the "
        "marks give exactly as many equations as unknowns (zero degrees of freedom left), so where the "
        "linear ω is positive definite the refined solution is the same exact fit (identical focal length "
        f"in {100 * stats[(s1, 'refined')]['same']:.0f} % of those trials at {s1:g} px), and where it is "
        "not, no camera fits the marks exactly and the solver refuses the project (it found a "
        f"solution in {100 * stats[(s1, 'refined')]['rescued']:.0f} % of the linear method's failures at {s1:g} px). "
        "The bound itself (dashed) is large: four small trapezia in one photo do not determine the camera "
        "at these noise levels, whatever the estimator. Use more constraints (a box, several photos, "
        "shared bodies, more priors): section 2's scenes are well posed."
    )
    st_l, st_r, st_d = stats[(s1, "linear")], stats[(s1, "refined")], stats[(s1, "DLT")]
    rep.point(
        f"Paper's simulation at σ = {s1:g} px ({n} trials): the linear method fails in {100 * st_l['fail']:.0f} % "
        f"(refined: {100 * st_r['fail']:.0f} %, DLT: {100 * st_d['fail']:.0f} %); median relative focal error "
        f"linear {fmt(100 * st_l['med_fu'])} %, refined {fmt(100 * st_r['med_fu'])} %, DLT (given 3D) "
        f"{fmt(100 * st_d['med_fu'])} %; the bound's median relative std {100 * crb_med['fu'] * s1:.0f} %: a "
        "minimal configuration, **Trapeze loses to the DLT here**."
    )
    return rep
