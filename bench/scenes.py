"""The well-posed synthetic scenes the benchmarks and the statistical tests share, their
Cramér-Rao bounds, and a Monte-Carlo runner.

Cramér-Rao bound. For Gaussian marking noise of sigma px per coordinate, the
bound of the solver's own model (same parameters, same priors) is
``sigma^2 (J^T J)^-1`` with J the Jacobian of the reprojections at the TRUE
parameters. Solving the noise-free project lands exactly on the truth, and
``core.solve(..., sigma_px=sigma)`` then reports ``sqrt(diag(sigma^2 (J^T J)^-1))``
there (propagated to fu, u0, v0 and to the box lengths): that report is the
bound, so :func:`crb` reads it instead of re-deriving the Jacobian. It is
computed for sigma = 1 px and scaled (the bound is linear in sigma).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from trapeze import core
from devkit import synthetic as syn
from trapeze.core.io import BOX_LABELS

RECT_T = 0.7  # the rectangle's known aspect |X1X3| / |X1X2|

#: name -> description, for tables
WELL_POSED = {
    "cuboid-1": "one photo of a cuboid, 7 corners (square pixels, zero skew, principal point free)",
    "cuboids-3x2": "three photos of two cuboids sharing one body (square pixels, zero skew, principal point free)",
    "rect-5": "five photos of one rectangle of known aspect 0.7 (square pixels, zero skew, principal point free)",
}


#: scenes with lines sets (issue 12), for the efficiency of lines against the bound
LINES_SCENES = {
    "lines-3dir": "one photo of 5 lines along each world axis, 2-5 points each (principal point free)",
    "lines-box": "one photo of a cuboid (7 corners) and 3 lines along each of its edges' directions "
                 "(principal point free)",
}


#: cuboid-1 with the true principal point off the image centre (for the fSpy comparison)
PP_OFFSET = (40.0, -30.0)


#: scene kinds with few residual degrees of freedom, for the honesty of the reported std (bench/honesty.py)
FEW_DOF = {
    "cuboid-6": "one photo of a cuboid, 6 corners (two faces): 1 residual dof",
    "cuboid-1": "one photo of a cuboid, 7 corners (three faces): 3 residual dof",
    "cuboid-8": "one photo of a cuboid, all 8 corners marked (the hidden one too): 5 residual dof",
    "rect-1": "one photo of a rectangle of unknown aspect, principal point at the centre: 0 dof",
    "paper": "the paper's scene: four right trapezia of known r on two faces, zero skew only: 0 dof",
}


def make_scene(kind: str, seed: int) -> syn.Scene | None:
    """One scene of `kind`, or None when this seed does not give the wanted view (cuboid-1: 7 corners)."""
    if kind in ("cuboid-6", "cuboid-8"):
        sc = syn.box_scene(seed, n_photos=1, n_boxes=1)
        pr, _ = sc.project()
        if kind == "cuboid-8":
            sc.shapes[0].corners = {"photo0": list(BOX_LABELS)}
            return sc
        return sc if len(pr.shapes[0].marks["photo0"]) == 6 else None
    if kind == "paper":
        return syn.paper_simulation(seed)
    if kind == "rect-1":
        return syn.facade_scene(seed, n_photos=1, shapes=(("rect", dict(r=1.0, t=RECT_T, angle_deg=90.0),
                                                           {"r": 1.0, "angle_deg": 90.0}),))
    if kind in ("cuboid-1", "cuboid-1-offset"):
        K = None
        if kind == "cuboid-1-offset":
            K = syn.K_matrix(1.1 * 1024, u0=512.0 + PP_OFFSET[0], v0=384.0 + PP_OFFSET[1])
        sc = syn.box_scene(seed, n_photos=1, n_boxes=1, K=K)
        pr, _ = sc.project()
        return sc if len(pr.shapes[0].marks["photo0"]) == 7 else None
    if kind in LINES_SCENES:
        K = syn.K_matrix(1000.0, u0=530.0, v0=370.0)
        counts = {"x": 5, "y": 5, "z": 5} if kind == "lines-3dir" else {"x": 3, "y": 3, "z": 3}
        sc = syn.lines_scene(seed, counts, K=K, priors={"principal_point": None}, box=kind == "lines-box")
        pr, _ = sc.project()
        return sc if kind == "lines-3dir" or len(pr.shapes[0].marks["p0"]) == 7 else None
    if kind == "cuboids-3x2":
        return syn.box_scene(seed, n_photos=3, n_boxes=2)
    if kind == "rect-5":
        return syn.facade_scene(
            seed,
            n_photos=5,
            shapes=(("rect", dict(r=1.0, t=RECT_T, angle_deg=90.0), {"r": 1.0, "angle_deg": 90.0, "t": RECT_T}),),
            priors={"principal_point": None},
        )
    raise KeyError(kind)


def scenes(kind: str, count: int, start: int = 0) -> list[tuple[int, syn.Scene]]:
    """The first `count` usable (seed, scene) pairs of `kind` from seed `start` on."""
    out, seed = [], start
    while len(out) < count:
        sc = make_scene(kind, seed)
        if sc is not None:
            out.append((seed, sc))
        seed += 1
        if seed > start + 50 * count + 100:
            raise RuntimeError(f"no {kind} scenes found")
    return out


# --------------------------------------------------------------------------- quantities


def _first_photo(truth) -> str:
    return sorted(truth.K)[0]


def quantities(result: core.Result, truth) -> dict[str, tuple[float, float, float | None]]:
    """name -> (estimate, truth, reported std) for fu, u0, v0 and every box length the marks determine.

    Box lengths are in the units of the format's frame (edge a of the first
    box = 1 unless a length is known), the same in the estimate and the truth.
    """
    pid = _first_photo(truth)
    p = result.photos[pid]
    Kt = truth.K[pid]
    out = {
        "fu": (p.K[0, 0], Kt[0, 0], p.std.get("fu")),
        "u0": (p.K[0, 2], Kt[0, 2], p.std.get("u0")),
        "v0": (p.K[1, 2], Kt[1, 2], p.std.get("v0")),
    }
    for sid, s in result.shapes.items():
        if s.kind != "parallelepiped":
            continue
        std = s.std.get("lengths", {})
        for name, v in s.lengths.items():
            out[f"{sid}.{name}"] = (v, truth.params[sid]["lengths"][name], std.get(name))
    return out


@dataclass
class Bound:
    """Cramér-Rao standard deviations at sigma = 1 px, per quantity (those the marks determine)."""

    std: dict[str, float]

    def at(self, sigma: float) -> dict[str, float]:
        return {k: v * sigma for k, v in self.std.items()}


def crb(scene: syn.Scene) -> Bound:
    """The bound of the solver's model at the truth (see the module docstring)."""
    project, truth = scene.project(noise_px=0.0)
    result = core.solve(project, sigma_px=1.0)
    q = quantities(result, truth)
    for name, (est, tru, _) in q.items():
        if abs(est - tru) > 1e-6 * max(1.0, abs(tru)):
            raise RuntimeError(f"the noise-free solve missed the truth on {name}: {est} vs {tru}")
    return Bound({k: float(s) for k, (_, _, s) in q.items() if s is not None and s > 0})


# --------------------------------------------------------------------------- Monte Carlo


@dataclass
class Trials:
    names: list[str]
    err: dict[str, list[float]] = field(default_factory=dict)  # estimate - truth
    std: dict[str, list[float]] = field(default_factory=dict)  # reported std (uncertainty=True)
    crb: dict[str, list[float]] = field(default_factory=dict)  # the bound for that trial's scene at its sigma
    failures: int = 0
    methods: dict[str, int] = field(default_factory=dict)
    seconds: list[float] = field(default_factory=list)
    n: int = 0
    dof: list[int] = field(default_factory=list)  # per solved trial: residual degrees of freedom
    sigma_used: list[float] = field(default_factory=list)  # the sigma its std were computed with
    sigma_res: list[float] = field(default_factory=list)  # sqrt(RSS / dof) (nan without redundancy)

    def add(self, q, bound: dict[str, float]):
        for k in self.names:
            if k not in q or k not in bound:
                continue
            est, tru, s = q[k]
            self.err.setdefault(k, []).append(est - tru)
            self.std.setdefault(k, []).append(np.nan if s is None else s)
            self.crb.setdefault(k, []).append(bound[k])

    def ratio(self, k) -> float:
        """RMS of error / bound: the efficiency ratio (1 = efficient)."""
        e, b = np.asarray(self.err[k]), np.asarray(self.crb[k])
        return float(np.sqrt(np.mean((e / b) ** 2)))

    def z_rms(self, k) -> float:
        """RMS of error / reported std (1 = the reported std matches the spread)."""
        e, s = np.asarray(self.err[k]), np.asarray(self.std[k])
        ok = np.isfinite(s) & (s > 0)
        return float(np.sqrt(np.mean((e[ok] / s[ok]) ** 2))) if ok.any() else float("nan")

    def coverage(self, k, m: float = 2.0) -> float:
        """Fraction of the trials with |error| <= m reported std (a missing std covers nothing)."""
        e, s = np.asarray(self.err[k]), np.asarray(self.std[k])
        return float(np.mean(np.abs(e) <= m * np.nan_to_num(s, nan=0.0)))

    def rms_err(self, k) -> float:
        return float(np.sqrt(np.mean(np.asarray(self.err[k]) ** 2)))

    def rms_crb(self, k) -> float:
        return float(np.sqrt(np.mean(np.asarray(self.crb[k]) ** 2)))


def noise_rng(*key: int | float) -> np.random.Generator:
    """A generator seeded by a tuple of numbers (sigma in millipixels), the same on every machine."""
    return np.random.default_rng([int(round(k * 1000)) if isinstance(k, float) else int(k) for k in key])


def monte_carlo(
    kind: str,
    sigma: float,
    n_scenes: int,
    n_trials: int,
    names=None,
    uncertainty: bool = False,
    sigma_known: bool = False,
    seed: int = 0,
    scene_list=None,
) -> Trials:
    """n_trials noisy solves of each of n_scenes scenes of `kind` at `sigma` px.

    uncertainty: also record the reported std (sigma estimated from the
    residuals, or the true sigma with `sigma_known`).
    """
    scene_list = scenes(kind, n_scenes) if scene_list is None else scene_list
    tr: Trials | None = None
    for s_seed, sc in scene_list:
        bound = crb(sc).at(sigma)
        if tr is None:
            tr = Trials(names=list(bound) if names is None else list(names))
        for i in range(n_trials):
            project, truth = sc.project(noise_px=sigma, rng=noise_rng(seed, s_seed, i, sigma))
            t = time.perf_counter()
            try:
                result = core.solve(project, uncertainty=uncertainty, sigma_px=sigma if sigma_known else None)
            except core.TrapezeError:
                tr.failures += 1
                tr.n += 1
                continue
            tr.seconds.append(time.perf_counter() - t)
            tr.methods[result.method] = tr.methods.get(result.method, 0) + 1
            tr.add(quantities(result, truth), bound)
            tr.dof.append(result.dof)
            tr.sigma_used.append(np.nan if result.sigma_px is None else result.sigma_px)
            res = getattr(result, "sigma_residuals_px", result.sigma_px)
            tr.sigma_res.append(np.nan if res is None else res)
            tr.n += 1
    return tr
