"""Section 5: speed and scaling.

In-process wall time of ``core.solve`` (linear start, refinement and
uncertainty), single process. Stages are timed by running the chain that
``core.solving.solver.solve_full`` runs, one call at a time:

- *linear start*: ``build_problem`` (the marks' invariants), ``core.solving.linear.calibrate``
  (omega from every prior) and ``core.solving.poses.place`` (poses and shapes), plus
  building the ``core.solving.bundle.Bundle``;
- *refinement*: ``Bundle.solve`` from the linear start;
- *uncertainty and result*: the Result, the covariance (Schur complement) and
  the standard deviations, through solve_full's own helpers.

Scenes: ``devkit.synthetic.street_scene`` (boxes along a street, every photo
seeing two neighbouring boxes, one body, principal point prior at the centre)
with n photos and n/2 boxes; 7 corners of each box marked per photo. Lines
(issue 12): one photo of 600 segments along the three world axes, 2 to 5
points each (`devkit.synthetic.lines_scene`, principal point free), solved with
its uncertainty; and a drag: 20 segments, one end point moved, re-solved from
the previous result (the live solve's warm start). Memory:
the peak of Python allocations (``tracemalloc``) during one full solve. The
growth exponent is the slope of log(time) against log(photos) from 10 photos
up. This is a shared 2-core machine: the load average is printed with the
tables, medians and best runs are given, and everything is measured twice:
in this process with numpy's default BLAS threading, and in a fresh process
with one BLAS thread (``OPENBLAS_NUM_THREADS=1``).
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import time
import tracemalloc

import numpy as np

from trapeze import core
from devkit import synthetic as syn
from trapeze.core.solving.bundle import Bundle
from trapeze.core.solving.linear import calibrate
from trapeze.core.solving.poses import place
from trapeze.core.solving.problem import build_problem

from .common import REPO, Config, Report, fmt, growth_exponent, machine, pyplot, savefig

TARGETS_MS = {"one photo, one box": 5.0, "three photos, two boxes": 20.0, "200 photos, 100 boxes": 2000.0,
              "one photo, 600 line segments": 50.0, "one photo, 20 line segments, warm re-solve": 16.0}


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
        from trapeze.core.solving import solver

        result, J = solver._result(bundle, x, "linear+bundle", [], int(info["nfev"]))
        cov = solver._covariance(bundle, J)
        solver._uncertainty(bundle, x, cov, result, None)
        out["uncertainty"] = time.perf_counter() - t4
    except Exception:  # noqa: BLE001 - a private API: fall back, never fail the benchmark
        pass
    return out


def full_time(run, repeat: int) -> list[float]:
    """Seconds of `run()` (a full solve), `repeat` times."""
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        run()
        out.append(time.perf_counter() - t)
    return out


def lines_photo(seed: int, n_segments: int):
    """One photo of n segments along the three world axes (principal point free), 0.5 px of noise."""
    n = n_segments // 3
    counts = {"x": n_segments - 2 * n, "y": n, "z": n}
    K = syn.K_matrix(1000.0, u0=530.0, v0=370.0)
    return syn.lines_scene(seed, counts, K=K, priors={"principal_point": None}).project(noise_px=0.5, rng=seed)[0]


def lines_drag(seed: int):
    """(project, run): a drag of one end point of 20 segments by a fraction of a pixel, re-solved from the
    previous result, as the add-on's live solve does."""
    project = lines_photo(seed, 20)
    previous = core.solve(project)
    moved = copy.deepcopy(project)
    moved.shape("lines_x").marks["p0"][0][0] += [0.3, -0.2]
    return project, lambda: core.solve(moved, warm_start=previous)


def peak_memory(project) -> float:
    tracemalloc.start()
    try:
        core.solve(project)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def street(n_photos: int, seed: int = 0):
    return syn.street_scene(seed, n_photos=n_photos, n_boxes=max(1, n_photos // 2)).project(noise_px=0.5, rng=seed)[0]


TARGET_CASES = ("one photo, one box", "three photos, two boxes", "200 photos, 100 boxes", "one photo, 600 line segments",
                "one photo, 20 line segments, warm re-solve")
SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def measure_targets(quick: bool) -> dict:
    """case -> {"times": [s], "linear": [s], "refine": [s]}: full solves of 1-3 seeded scenes, repeated."""
    makers = {
        "one photo, one box": (lambda s: syn.box_scene(s, 1, 1).project(noise_px=0.5, rng=s)[0], 10 if quick else 40,
                               2 if quick else 3),
        "three photos, two boxes": (lambda s: syn.box_scene(s, 3, 2).project(noise_px=0.5, rng=s)[0],
                                    5 if quick else 15, 2 if quick else 3),
        "200 photos, 100 boxes": (lambda s: street(200, s), 3, 1),
        "one photo, 600 line segments": (lambda s: lines_photo(s, 600), 5 if quick else 20, 2 if quick else 3),
        "one photo, 20 line segments, warm re-solve": (lines_drag, 10 if quick else 40, 2 if quick else 3),
    }
    out = {}
    for name in TARGET_CASES:
        make, repeat, n_scenes = makers[name]
        if quick and name.startswith("200"):
            continue
        times, lin, ref = [], [], []
        for seed in range(n_scenes):
            made = make(seed)
            project, run = made if isinstance(made, tuple) else (made, lambda p=made: core.solve(p))
            run()  # warm caches (imports, first-call overheads)
            times += full_time(run, repeat)
            st = stage_times(project)
            lin.append(st["linear"])
            ref.append(st["refine"])
        out[name] = {"times": times, "linear": lin, "refine": ref}
    return out


def measure_scaling(quick: bool) -> dict:
    """photos -> timings and memory of street scenes (best of 2-5 runs: the least disturbed by other processes)."""
    ns = [1, 2, 5, 10, 20, 50, 100, 200] if not quick else [1, 2, 5, 10, 20, 50]
    data = {}
    for n in ns:
        project = street(n)
        repeat = (5 if n <= 20 else 3 if n <= 100 else 2) if not quick else 2
        core.solve(project)
        full = full_time(lambda: core.solve(project), repeat)
        st = [stage_times(project) for _ in range(repeat)]
        d = {
            "photos": n, "boxes": max(1, n // 2), "marks": sum(len(v) for s in project.shapes for v in s.marks.values()),
            "full": float(np.min(full)), "full_median": float(np.median(full)),
            **{k: float(np.min([s[k] for s in st])) for k in ("problem", "calibrate", "place", "linear", "refine")},
            "nfev": st[0]["nfev"], "n": st[0]["n"], "m": st[0]["m"], "mem": peak_memory(project),
        }
        unc = [s["uncertainty"] for s in st if s["uncertainty"] is not None]
        d["rest"] = float(np.min(unc)) if unc else max(1e-6, d["full"] - d["linear"] - d["refine"])
        data[n] = d
    return data


def _child(quick: bool) -> None:
    """Entry of the single-threaded-BLAS subprocess: the measurements as one JSON line on stdout."""
    out = {"targets": measure_targets(quick), "scaling": {str(k): v for k, v in measure_scaling(quick).items()}}
    print("BENCH-JSON " + json.dumps(out))


def measure_single_thread(quick: bool) -> dict | None:
    """The same measurements in a fresh process whose BLAS runs one thread (None if that fails)."""
    env = dict(os.environ, **SINGLE_THREAD_ENV)
    args = [sys.executable, "-m", __name__, "--child"] + (["--quick"] if quick else [])
    try:
        p = subprocess.run(args, cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    except subprocess.TimeoutExpired:
        return None
    for line in p.stdout.splitlines():
        if line.startswith("BENCH-JSON "):
            d = json.loads(line[len("BENCH-JSON "):])
            d["scaling"] = {int(k): v for k, v in d["scaling"].items()}
            return d
    print(p.stderr[-2000:], file=sys.stderr)
    return None


def _verdict(med: float, best: float, target: float) -> str:
    if med <= target:
        return "met"
    if best <= target:
        return f"best run only ({med / target:.1f}x at the median)"
    return f"**missed** ({med / target:.1f}x)"


def targets(cfg: Config, rep: Report, default: dict, single: dict | None) -> None:
    rows, verdicts = [], []
    for name in TARGET_CASES:
        target = TARGETS_MS[name]
        row = [name]
        for m in (default, single):
            if m is None or name not in m:
                row += ["–", "–", "not run" + (" (--quick)" if cfg.quick else "")]
                continue
            t = np.asarray(m[name]["times"]) * 1e3
            med, best = float(np.median(t)), float(t.min())
            row += [fmt(med), fmt(best), _verdict(med, best, target)]
        src = single if single is not None and name in single else default
        if name in src:
            row += [fmt(1e3 * np.median(src[name]["linear"])), fmt(1e3 * np.median(src[name]["refine"]))]
        else:
            row += ["–", "–"]
        row.append(fmt(target))
        rows.append(row)
        verdicts.append(f"{name} {row[1]} / {row[4]} ms (target {fmt(target)} ms: {row[3]} / {row[6]})")
    rep.table(
        ["case", "median ms, BLAS threads (default)", "best ms", "target", "median ms, one BLAS thread", "best ms",
         "target", "linear start ms (one thread)", "refinement ms (one thread)", "target ms"],
        rows,
        caption="Speed targets: full core.solve (linear start + refinement + uncertainty), in-process",
    )
    ratios = [np.median(default[k]["times"]) / np.median(single[k]["times"]) for k in TARGET_CASES
              if single is not None and k in default and k in single]
    rep.text(
        "Why two measurements: numpy's OpenBLAS runs two threads by default on this 2-core machine, and "
        "while another process holds a core those threads wait for each other, which can make the small "
        "dense algebra of a few-photo solve several times slower than with one thread "
        "(`OPENBLAS_NUM_THREADS=1`, the second measurement, in a fresh process). A user solving while "
        "something else runs sees the first. "
        + ("" if not ratios else
           f"In this run the default threading was up to {max(ratios):.1f}x slower than one thread." if max(ratios) >= 1.2
           else f"In this run the two agree within {100 * max(abs(r - 1) for r in ratios):.0f} %: no contention.")
    )
    rep.point("Speed (median full solve, in-process; default BLAS threads / one BLAS thread): "
              + "; ".join(verdicts) + ".")


def scaling(cfg: Config, rep: Report, data: dict, single: dict | None) -> dict:
    ns = sorted(data)
    src = single if single else data
    which = "one BLAS thread" if single else "default BLAS threads"
    rows = []
    for n in ns:
        d = src[n]
        rows.append([n, d["boxes"], d["marks"], d["n"], fmt(1e3 * data[n]["full"]),
                     fmt(1e3 * single[n]["full"]) if single and n in single else "–",
                     fmt(1e3 * d["calibrate"]), fmt(1e3 * d["place"]), fmt(1e3 * d["linear"]),
                     fmt(1e3 * d["refine"]), d["nfev"], fmt(1e3 * d["rest"]), fmt(d["mem"] / 2**20)])
    rep.table(
        ["photos", "boxes", "marked corners", "unknowns", "full solve ms (default threads)",
         "full solve ms (one BLAS thread)", "linear ω ms", "placement ms", "linear start ms (all)",
         "refinement ms", "evaluations", "uncertainty + result ms", "peak memory MiB"],
        rows,
        caption=f"Scaling on street scenes (best of 2-5 runs; the stages are from the {which} run, each timed "
        "on its own through the functions solve_full chains, so they need not add up to the full solve exactly)",
    )
    big = [n for n in ns if n >= 10]
    exps = {}
    for key, label, d in (("full", "full solve (default threads)", data), ("full", f"full solve ({which})", src),
                          ("linear", "linear start", src), ("refine", "refinement", src),
                          ("rest", "uncertainty + result", src), ("mem", "peak memory", src)):
        y = [d[n][key] for n in big]
        if all(v > 0 for v in y):
            exps[label] = growth_exponent(big, y)
    rep.table(["quantity", f"growth exponent ({big[0]}-{big[-1]} photos)"], [[k, fmt(v)] for k, v in exps.items()],
              caption="Fitted growth: time ∝ photos^exponent (1 = linear)")
    rep.point(f"Scaling {big[0]}-{big[-1]} photos (street scenes): growth exponents " + ", ".join(
        f"{k} {fmt(v)}" for k, v in exps.items()) + f"; {ns[-1]} photos solve in {1e3 * src[ns[-1]]['full']:.0f} ms "
        f"(best run, {which}), peak memory {src[ns[-1]]['mem'] / 2**20:.0f} MiB.")
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    ax = axes[0]
    x = np.array(ns)
    for key, label, style in (("full", f"full solve ({which})", "ko-"), ("linear", "linear start", "s-"),
                              ("refine", "refinement", "^-"), ("rest", "uncertainty + result", "v-")):
        ax.loglog(x, [max(src[n][key], 1e-5) for n in ns], style, label=label)
    if single:
        ax.loglog(x, [data[n]["full"] for n in ns], "o--", color="0.5", label="full solve (default threads)")
    ax.loglog(x, src[10]["full"] * x / 10, "k:", alpha=0.5, label="∝ photos (reference)")
    ax.set_xlabel("photos (boxes = photos / 2)")
    ax.set_ylabel("seconds")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    ax.set_title("solve time on street scenes")
    ax = axes[1]
    ax.loglog(x, [src[n]["mem"] / 2**20 for n in ns], "o-")
    ax.set_xlabel("photos")
    ax.set_ylabel("MiB")
    ax.grid(alpha=0.3, which="both")
    ax.set_title("peak memory (tracemalloc) of one solve")
    fig.tight_layout()
    rep.plot(savefig(fig, cfg, "scaling.png"), "solve time and memory against the number of photos", cfg.out_dir)
    return {"data": data, "single": single, "exps": exps}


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
    sizes = "1x1,2x1,5x2,10x5,20x10,50x25" + ("" if cfg.quick else ",100x50,200x100")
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
        err = (p.stderr or out).replace(REPO + os.sep, "")  # paths in the repository, not this machine's
        rep.text(f"`trapeze build`: `{cmd}` exited with status {p.returncode}:\n\n```\n{err[-2000:]}\n```")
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
        last = rows[-1]
        if all(r.get("visibility", 0) > 0 for r in rows):
            ev = growth_exponent(n, [r["visibility"] for r in rows])
            stage = (f"the visibility stage (which photo textures each face) grows as photos^{ev:.2f} and takes "
                     f"{last['visibility']:.2f} s of the {last['build']:.2f} s build at {int(last['photos'])} photos")
            if ev > 1.3:
                vis = f" **Where it loses:** {stage}."
                rep.text(vis.strip())
            else:
                vis = f" Of it, {stage}."
        at = [r for r in rows if r["photos"] == 100 and r is not last]
        also = f" ({fmt(at[0]['build'])} s for 100)" if at else ""
        rep.point(f"`trapeze build`: {fmt(last['build'])} s for {int(last['photos'])} photos{also}, growth exponent "
                  f"{fmt(growth_exponent(n, [r['build'] for r in rows]))} ({int(n[0])}-{int(n[-1])} photos).{vis}")


def run(cfg: Config) -> Report:
    rep = Report("speed", "5. Speed and scaling")
    rep.text(__doc__.split("\n\n", 1)[1])
    rep.text(f"Machine at the start of this section: {machine()}.")
    default = {"targets": measure_targets(cfg.quick), "scaling": measure_scaling(cfg.quick)}
    single = measure_single_thread(cfg.quick)
    if single is None:
        rep.text("(The one-BLAS-thread measurement failed; only the in-process one is shown.)")
    targets(cfg, rep, default["targets"], single and single["targets"])
    scaling(cfg, rep, default["scaling"], single and single["scaling"])
    build_benchmark(cfg, rep)
    rep.text(f"Machine at the end of this section: {machine()}.")
    return rep


if __name__ == "__main__":
    if "--child" in sys.argv:
        _child("--quick" in sys.argv)
