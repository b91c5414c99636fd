"""Section 5: speed and scaling.

In-process wall time of ``core.solve`` (linear start, refinement and
uncertainty), single process. Stages are timed by running the chain that
``core.solver.solve_full`` runs, one call at a time:

- *linear start*: ``build_problem`` (the marks' invariants), ``core.linear.calibrate``
  (omega from every prior) and ``core.poses.place`` (poses and shapes), plus
  building the ``core.bundle.Bundle``;
- *refinement*: ``Bundle.solve`` from the linear start;
- *uncertainty and result*: the Result, the covariance (Schur complement) and
  the standard deviations, through solve_full's own helpers.

Scenes: ``core.synthetic.street_scene`` (boxes along a street, every photo
seeing two neighbouring boxes, one body, principal point prior at the centre)
with n photos and n/2 boxes; 7 corners of each box marked per photo. Memory:
the peak of Python allocations (``tracemalloc``) during one full solve. The
growth exponent is the slope of log(time) against log(photos) from 10 photos
up. This is a shared 2-core machine: the load average is printed with the
tables, and medians of several runs are given.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import tracemalloc

import numpy as np

from trapeze import core
from trapeze.core import synthetic as syn
from trapeze.core.bundle import Bundle
from trapeze.core.linear import calibrate
from trapeze.core.poses import place
from trapeze.core.problem import build_problem

from .common import REPO, Config, Report, fmt, growth_exponent, machine, pyplot, savefig

TARGETS_MS = {"one photo, one box": 5.0, "three photos, two boxes": 20.0, "200 photos, 100 boxes": 2000.0}


def stage_times(project) -> dict[str, float]:
    """Seconds of each stage (see the module docstring); raises if the linear start fails."""
    t0 = time.perf_counter()
    problem = build_problem(project)
    t1 = time.perf_counter()
    cal = calibrate(problem)
    t2 = time.perf_counter()
    if len(cal.K) < len(problem.bodies):
        raise RuntimeError("the linear start failed on a speed scene")
    placement = place(problem, dict(cal.K))
    bundle = Bundle(problem, dict(cal.K), placement)
    t3 = time.perf_counter()
    x, info = bundle.solve(bundle.x0())
    t4 = time.perf_counter()
    out = {"problem": t1 - t0, "calibrate": t2 - t1, "place": t3 - t2, "linear": t3 - t0, "refine": t4 - t3,
           "nfev": info["nfev"], "n": bundle.layout.n, "m": bundle.m, "uncertainty": None}
    # The result and uncertainty stages through solve_full's own (private) helpers; if their
    # signatures change, the stage is reported as the difference to a full solve instead.
    try:
        from trapeze.core import solver

        result, J = solver._result(bundle, x, "linear+bundle", [], int(info["nfev"]))
        cov = solver._covariance(bundle, J)
        solver._uncertainty(bundle, x, cov, result, None)
        out["uncertainty"] = time.perf_counter() - t4
    except Exception:  # noqa: BLE001 - a private API: fall back, never fail the benchmark
        pass
    return out


def full_time(project, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        core.solve(project)
        out.append(time.perf_counter() - t)
    return out


def peak_memory(project) -> float:
    tracemalloc.start()
    try:
        core.solve(project)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def street(n_photos: int, seed: int = 0):
    return syn.street_scene(seed, n_photos=n_photos, n_boxes=max(1, n_photos // 2)).project(noise_px=0.5, rng=seed)[0]


def issue2(cfg: Config, rep: Report) -> None:
    cases = [
        ("one photo, one box", lambda s: syn.box_scene(s, 1, 1), cfg.n(40, 10), cfg.n(3, 2)),
        ("three photos, two boxes", lambda s: syn.box_scene(s, 3, 2), cfg.n(15, 5), cfg.n(3, 2)),
        ("200 photos, 100 boxes", None, cfg.n(3, 1), 1),
    ]
    rows = []
    for name, make, repeat, n_scenes in cases:
        times, stages = [], []
        for seed in range(n_scenes):
            if make is None:
                if cfg.quick:
                    continue
                project = street(200, seed)
            else:
                project = make(seed).project(noise_px=0.5, rng=seed)[0]
            core.solve(project)  # warm caches (imports, first-call overheads)
            times += full_time(project, repeat)
            stages.append(stage_times(project))
        if not times:
            rows.append([name, "–", "–", "–", "–", fmt(TARGETS_MS[name]), "not run (--quick)"])
            continue
        med, best = 1e3 * float(np.median(times)), 1e3 * min(times)
        target = TARGETS_MS[name]
        verdict = ("met" if med <= target else
                   f"met by the best run only (median {med / target:.1f}x the target)" if best <= target else
                   f"**missed** ({med / target:.1f}x)")
        rows.append([
            name, fmt(med), fmt(best),
            fmt(1e3 * np.median([s["linear"] for s in stages])), fmt(1e3 * np.median([s["refine"] for s in stages])),
            fmt(target), verdict,
        ])
    rep.table(
        ["case", "median ms (full solve)", "best ms", "linear start ms", "refinement ms", "target ms", "target"],
        rows,
        caption="Issue 2's speed targets: full core.solve (linear start + refinement + uncertainty), in-process",
    )
    rep.point("Speed (median full solve, in-process): " + "; ".join(f"{r[0]} {r[1]} ms (target {r[5]} ms: {r[6]})" for r in rows) + ".")


def scaling(cfg: Config, rep: Report) -> dict:
    ns = [1, 2, 5, 10, 20, 50, 100, 200] if not cfg.quick else [1, 2, 5, 10, 20, 50]
    rows, data = [], {}
    for n in ns:
        project = street(n)
        repeat = (5 if n <= 20 else 3 if n <= 100 else 2) if not cfg.quick else 2
        core.solve(project)
        full = full_time(project, repeat)
        st = [stage_times(project) for _ in range(repeat)]
        mem = peak_memory(project)
        # best of the runs: the least disturbed by other processes on a shared machine
        d = {
            "photos": n, "boxes": max(1, n // 2), "marks": sum(len(v) for s in project.shapes for v in s.marks.values()),
            "full": float(np.min(full)), "full_median": float(np.median(full)),
            **{k: float(np.min([s[k] for s in st])) for k in ("problem", "calibrate", "place", "linear", "refine")},
            "nfev": st[0]["nfev"], "n": st[0]["n"], "m": st[0]["m"], "mem": mem,
        }
        unc = [s["uncertainty"] for s in st if s["uncertainty"] is not None]
        d["rest"] = float(np.min(unc)) if unc else max(1e-6, d["full"] - d["linear"] - d["refine"])
        data[n] = d
        rows.append([n, d["boxes"], d["marks"], d["n"], fmt(1e3 * d["full"]), fmt(1e3 * d["full_median"]),
                     fmt(1e3 * d["calibrate"]), fmt(1e3 * d["place"]), fmt(1e3 * d["linear"]),
                     fmt(1e3 * d["refine"]), d["nfev"], fmt(1e3 * d["rest"]), fmt(d["mem"] / 2**20)])
    rep.table(
        ["photos", "boxes", "marked corners", "unknowns", "full solve ms (best)", "full solve ms (median)",
         "linear ω ms", "placement ms", "linear start ms (all)", "refinement ms", "evaluations",
         "uncertainty + result ms", "peak memory MiB"],
        rows,
        caption="Scaling on street scenes (best of 2-5 runs; each stage timed on its own, through the "
        "functions solve_full chains, so the stages need not add up to the full solve exactly)",
    )
    big = [n for n in ns if n >= 10]
    exps = {}
    for key, label in (("full", "full solve"), ("linear", "linear start"), ("refine", "refinement"),
                       ("rest", "uncertainty + result"), ("mem", "peak memory")):
        y = [data[n][key] for n in big]
        if all(v > 0 for v in y):
            exps[label] = growth_exponent(big, y)
    rep.table(["quantity", f"growth exponent ({big[0]}-{big[-1]} photos)"], [[k, fmt(v)] for k, v in exps.items()],
              caption="Fitted growth: time ∝ photos^exponent (1 = linear)")
    rep.point(f"Scaling {big[0]}-{big[-1]} photos (street scenes): growth exponents " + ", ".join(
        f"{k} {fmt(v)}" for k, v in exps.items()) + f"; {ns[-1]} photos solve in {1e3 * data[ns[-1]]['full']:.0f} ms "
        f"(best run), peak memory {data[ns[-1]]['mem'] / 2**20:.0f} MiB.")
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    ax = axes[0]
    x = np.array(ns)
    for key, label, style in (("full", "full solve", "ko-"), ("linear", "linear start", "s-"),
                              ("refine", "refinement", "^-"), ("rest", "uncertainty + result", "v-")):
        ax.loglog(x, [max(data[n][key], 1e-5) for n in ns], style, label=label)
    ax.loglog(x, data[10]["full"] * x / 10, "k:", alpha=0.5, label="∝ photos (reference)")
    ax.set_xlabel("photos (boxes = photos / 2)")
    ax.set_ylabel("seconds")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    ax.set_title("solve time on street scenes")
    ax = axes[1]
    ax.loglog(x, [data[n]["mem"] / 2**20 for n in ns], "o-")
    ax.set_xlabel("photos")
    ax.set_ylabel("MiB")
    ax.grid(alpha=0.3, which="both")
    ax.set_title("peak memory (tracemalloc) of one solve")
    fig.tight_layout()
    rep.plot(savefig(fig, cfg, "scaling.png"), "solve time and memory against the number of photos", cfg.out_dir)
    return {"data": data, "exps": exps}


def _parse_build_table(text: str) -> list[dict[str, float]]:
    """Rows of build_scene.py's printed table, by its header names (photos, build, rebuild, ...)."""
    rows, head = [], None
    for line in text.splitlines():
        tok = line.replace("per photo", "per_photo").split()
        if tok and tok[0] == "photos":
            head = tok
            continue
        if head and tok and tok[0].isdigit():
            row = {}
            for k, v in zip(head, tok):
                try:
                    row.setdefault(k, float(v))
                except ValueError:
                    pass
            rows.append(row)
    return rows


def build_benchmark(cfg: Config, rep: Report) -> None:
    """`trapeze build` (Blender scene building), timed by bench/build_scene.py (another owner's) when it exists."""
    script = os.path.join(REPO, "bench", "build_scene.py")
    if not os.path.exists(script):
        rep.text("`trapeze build`: not measured: `bench/build_scene.py` (its benchmark) does not exist yet.")
        return
    sizes = "1x1,2x1,5x2,10x5,20x10,50x25" + ("" if cfg.quick else ",100x50")
    args = [sys.executable, script, "--sizes", sizes, "--repeat", "1"]
    cmd = "python bench/build_scene.py " + " ".join(args[2:])
    t = time.perf_counter()
    try:
        p = subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=600)
    except subprocess.TimeoutExpired:
        rep.text(f"`trapeze build`: `{cmd}` did not finish within 600 s.")
        return
    out = "\n".join(line for line in (p.stdout or "").splitlines() if not line.startswith("Info:"))
    if p.returncode != 0:
        rep.text(f"`trapeze build`: `{cmd}` exited with status {p.returncode}:\n\n```\n{(p.stderr or out)[-2000:]}\n```")
        return
    rep.text(f"`trapeze build` (Blender scene building: cameras, projection materials, meshes), measured by "
             f"`{cmd}` ({time.perf_counter() - t:.0f} s), its output:\n\n```\n{out.strip()}\n```")
    rows = [r for r in _parse_build_table(out) if r.get("photos", 0) >= 5 and r.get("build", 0) > 0]
    if len(rows) >= 2:
        n = [r["photos"] for r in rows]
        rep.table(["quantity", f"growth exponent ({int(n[0])}-{int(n[-1])} photos)"],
                  [[k, fmt(growth_exponent(n, [r[k] for r in rows]))] for k in ("build", "rebuild", "visibility")
                   if all(r.get(k, 0) > 0 for r in rows)],
                  caption="`trapeze build`: fitted growth, time ∝ photos^exponent")
        vis = ""
        if all(r.get("visibility", 0) > 0 for r in rows):
            ev = growth_exponent(n, [r["visibility"] for r in rows])
            last = rows[-1]
            if ev > 1.3:
                vis = (f" **Where it loses:** the visibility stage (which photo textures each face) grows as "
                       f"photos^{ev:.1f} and takes {last['visibility']:.2f} s of the {last['build']:.2f} s build at "
                       f"{int(last['photos'])} photos.")
                rep.text(vis.strip())
        rep.point(f"`trapeze build`: {fmt(rows[-1]['build'])} s for {int(rows[-1]['photos'])} photos, growth exponent "
                  f"{fmt(growth_exponent(n, [r['build'] for r in rows]))} ({int(n[0])}-{int(n[-1])} photos).{vis}")


def run(cfg: Config) -> Report:
    rep = Report("speed", "5. Speed and scaling")
    rep.text(__doc__.split("\n\n", 1)[1])
    rep.text(f"Machine at the start of this section: {machine()}.")
    issue2(cfg, rep)
    scaling(cfg, rep)
    build_benchmark(cfg, rep)
    rep.text(f"Machine at the end of this section: {machine()}.")
    return rep
