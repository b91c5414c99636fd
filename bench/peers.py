"""Section 3: peers on the same marks.

- One photo of a box (``cuboid-1`` scenes: principal point at the image
  centre in the truth): fSpy's method (two vanishing points from the box's
  edges a and b, principal point at the centre, ``bench.baselines.two_vp_from_box``),
  the paper's linear solution, and Trapeze refined, with the principal point
  free and with it at the centre (the prior fSpy assumes).
- One rectangle of known aspect in five photos (``rect-5``): OpenCV's
  ``calibrateCamera`` given the rectangle's four corners as a planar target
  of known shape in every photo (pinhole: distortion fixed at zero, fixed
  aspect 1, zero skew, principal point free: Trapeze's model), the paper's
  linear solution, and Trapeze refined.

Same scenes, same noisy marks for every method (one run: every method sees
each realisation). Errors: RMS over the trials of the focal error (in % of
the true focal) and of the principal-point error (Euclidean, px); time: the
median wall time per solve, in-process.
"""

from __future__ import annotations

import time

import numpy as np

from trapeze import core
from . import baselines

from .common import Config, Report, fmt
from .scenes import PP_OFFSET, RECT_T, crb, noise_rng, scenes

SIGMAS = (0.5, 1.0)
f_true = 1.1 * 1024  # the scenes' focal length (box_scene, facade_scene)


def opencv_calibrate(object_points, image_points, size, fix_aspect=True):
    """OpenCV pinhole calibration (no distortion). Points in project pixels; K returned in project pixels."""
    import cv2

    flags = (
        cv2.CALIB_ZERO_TANGENT_DIST
        | cv2.CALIB_FIX_K1
        | cv2.CALIB_FIX_K2
        | cv2.CALIB_FIX_K3
        | (cv2.CALIB_FIX_ASPECT_RATIO if fix_aspect else 0)
    )
    obj = [np.asarray(X, np.float32).reshape(-1, 1, 3) for X in object_points]
    img = [(np.asarray(uv, np.float64) - 0.5).astype(np.float32).reshape(-1, 1, 2) for uv in image_points]
    K0 = np.eye(3)
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, tuple(int(s) for s in size), K0, np.zeros(5),
                                                     flags=flags)  # OpenCV's default stopping criteria
    K = np.array(K, float)
    K[0, 2] += 0.5
    K[1, 2] += 0.5
    return K, rms


class _Acc:
    def __init__(self):
        self.df, self.dpp, self.sec, self.fail = [], [], [], 0

    def add(self, K, Kt, sec):
        self.df.append((K[0, 0] - Kt[0, 0]) / Kt[0, 0])
        self.dpp.append(float(np.hypot(K[0, 2] - Kt[0, 2], K[1, 2] - Kt[1, 2])))
        self.sec.append(sec)

    def row(self, name, n):
        df = np.asarray(self.df)
        return [
            name,
            f"{self.fail} / {n}",
            fmt(100 * np.sqrt(np.mean(df**2))) if df.size else "–",
            fmt(100 * np.median(np.abs(df))) if df.size else "–",
            fmt(np.sqrt(np.mean(np.square(self.dpp)))) if self.dpp else "–",
            fmt(1e3 * np.median(self.sec)) if self.sec else "–",
        ]


def _timed(acc, fn, Kt):
    t = time.perf_counter()
    try:
        K = fn()
    except (core.TrapezeError, np.linalg.LinAlgError):
        acc.fail += 1
        return
    sec = time.perf_counter() - t
    if K is None or not np.all(np.isfinite(K)) or K[0, 0] <= 0:
        acc.fail += 1
        return
    acc.add(K, Kt, sec)


def _with_pp_center(project):
    d = core.project_to_dict(project)
    for c in d["cameras"]:
        c["principal_point"] = "center"
    return core.parse_project(d)


def box_peers(sigma, n_scenes, n_trials, kind="cuboid-1"):
    accs = {k: _Acc() for k in ("fSpy (2 VPs, pp at centre)", "paper's linear", "Trapeze refined, pp free",
                                "Trapeze refined, pp at centre")}
    crb_f, crb_f_centre = [], []
    n = 0
    for s_seed, sc in scenes(kind, n_scenes):
        b = crb(sc)
        crb_f.append(b.std["fu"] * sigma)
        p0, t0 = sc.project()
        crb_f_centre.append(core.solve(_with_pp_center(p0), sigma_px=sigma).photos["photo0"].std["fu"])
        for i in range(n_trials):
            project, truth = sc.project(noise_px=sigma, rng=noise_rng(3, s_seed, i, sigma))
            Kt = truth.K["photo0"]
            marks = project.shapes[0].marks["photo0"]
            size = project.photos[0].size
            _timed(accs["fSpy (2 VPs, pp at centre)"], lambda: baselines.two_vp_from_box(marks, size)[0], Kt)
            _timed(accs["paper's linear"], lambda: core.solve(project, refine=False).photos["photo0"].K, Kt)
            _timed(accs["Trapeze refined, pp free"], lambda: core.solve(project, uncertainty=False).photos["photo0"].K, Kt)
            pc = _with_pp_center(project)
            _timed(accs["Trapeze refined, pp at centre"], lambda: core.solve(pc, uncertainty=False).photos["photo0"].K, Kt)
            n += 1
    return accs, n, float(np.sqrt(np.mean(np.square(crb_f)))), float(np.sqrt(np.mean(np.square(crb_f_centre))))


def rect_peers(sigma, n_scenes, n_trials):
    accs = {k: _Acc() for k in ("OpenCV calibrateCamera", "paper's linear", "Trapeze refined")}
    crb_f = []
    n = 0
    for s_seed, sc in scenes("rect-5", n_scenes):
        crb_f.append(crb(sc).std["fu"] * sigma)
        L = sc.shapes[0].params["length"]
        X = np.array([[0, 0, 0], [L, 0, 0], [0, RECT_T * L, 0], [L, RECT_T * L, 0]], float)  # X1..X4
        for i in range(n_trials):
            project, truth = sc.project(noise_px=sigma, rng=noise_rng(3, s_seed, i, sigma))
            pid = sorted(truth.K)[0]
            Kt = truth.K[pid]
            shape = project.shapes[0]
            pids = [p.id for p in project.photos]
            size = project.photos[0].size
            _timed(accs["OpenCV calibrateCamera"],
                   lambda: opencv_calibrate([X] * len(pids), [shape.marked_points(p)[1] for p in pids], size)[0], Kt)
            _timed(accs["paper's linear"], lambda: core.solve(project, refine=False).photos[pid].K, Kt)
            _timed(accs["Trapeze refined"], lambda: core.solve(project, uncertainty=False).photos[pid].K, Kt)
            n += 1
    return accs, n, float(np.sqrt(np.mean(np.square(crb_f))))


HEAD = ["method", "failures", "RMS focal error %", "median |focal error| %", "RMS pp error px", "ms / solve (median)"]


def run(cfg: Config) -> Report:
    rep = Report("peers", "3. Peers on the same marks")
    rep.text(__doc__.split("\n\n", 1)[1])
    n_scenes, n_trials = cfg.n(5, 2), cfg.n(40, 8)
    summary = {}
    for sigma in SIGMAS:
        accs, n, crb_f, crb_fc = box_peers(sigma, n_scenes, n_trials)
        rows = [a.row(name, n) for name, a in accs.items()]
        rows.append(["Cramér-Rao bound, pp free / pp at centre", "–",
                     f"{fmt(100 * crb_f / f_true)} / {fmt(100 * crb_fc / f_true)}", "–", "–", "–"])
        rep.table(HEAD, rows, caption=f"One photo of a box (cuboid-1, {n_scenes} scenes x {n_trials} trials), σ = {sigma:g} px")
        summary[("box", sigma)] = accs
        accs, n, crb_f = rect_peers(sigma, n_scenes, n_trials)
        rows = [a.row(name, n) for name, a in accs.items()]
        rows.append(["Cramér-Rao bound", "–", fmt(100 * crb_f / f_true), "–", "–", "–"])
        rep.table(HEAD, rows, caption=f"One rectangle of known aspect in five photos (rect-5, {n_scenes} scenes x {n_trials} trials), σ = {sigma:g} px")
        summary[("rect", sigma)] = accs
    sigma = 0.5
    accs, n, crb_f, crb_fc = box_peers(sigma, n_scenes, n_trials, kind="cuboid-1-offset")
    rows = [a.row(name, n) for name, a in accs.items()]
    rows.append(["Cramér-Rao bound (pp free; a centred pp is a wrong prior here)", "–", fmt(100 * crb_f / f_true),
                 "–", "–", "–"])
    rep.table(HEAD, rows, caption=f"One photo of a box whose true principal point is {PP_OFFSET} px off the image "
              f"centre (cuboid-1-offset, {n_scenes} scenes x {n_trials} trials), σ = {sigma:g} px")
    summary[("offset", sigma)] = accs

    def rmsf(acc):
        return 100 * float(np.sqrt(np.mean(np.square(acc.df)))) if acc.df else float("nan")

    b = summary[("box", 0.5)]
    r = summary[("rect", 0.5)]
    fspy, tc, tf = b["fSpy (2 VPs, pp at centre)"], b["Trapeze refined, pp at centre"], b["Trapeze refined, pp free"]
    cv, tr = r["OpenCV calibrateCamera"], r["Trapeze refined"]
    rep.text(
        "**Reading the tables (σ = 0.5 px).** "
        f"On one box, fSpy's closed form has an RMS focal error of {fmt(rmsf(fspy))} % against "
        f"{fmt(rmsf(tc))} % for Trapeze with the same centred-principal-point prior and {fmt(rmsf(tf))} % "
        "with the principal point free (which it must then also estimate: the harder problem). "
        f"fSpy is {'faster' if np.median(fspy.sec) < np.median(tc.sec) else 'slower'} "
        f"({fmt(1e3 * np.median(fspy.sec))} ms against {fmt(1e3 * np.median(tc.sec))} ms): a closed form "
        "against a bundle adjustment. "
        f"On the rectangle in five photos OpenCV's calibrateCamera and Trapeze solve the same maximum-likelihood "
        f"problem: {fmt(rmsf(cv))} % and {fmt(rmsf(tr))} % RMS focal error; OpenCV takes "
        f"{fmt(1e3 * np.median(cv.sec))} ms, Trapeze {fmt(1e3 * np.median(tr.sec))} ms. "
        "Where the truth's principal point is at the centre, fSpy's assumption is a free gift; on real "
        "cameras it is not (Merton's is 60-80 px off centre, section 4). With the principal point "
        f"{PP_OFFSET} px off centre fSpy's RMS focal error becomes "
        f"{fmt(rmsf(summary[('offset', 0.5)]['fSpy (2 VPs, pp at centre)']))} % and Trapeze's with the pp free "
        f"{fmt(rmsf(summary[('offset', 0.5)]['Trapeze refined, pp free']))} %."
    )
    off = summary[("offset", 0.5)]
    rep.point(
        f"Peers at σ = 0.5 px, RMS focal error: one box: fSpy {fmt(rmsf(fspy))} %, Trapeze (pp at centre) "
        f"{fmt(rmsf(tc))} %, Trapeze (pp free) {fmt(rmsf(tf))} %; with the true pp {PP_OFFSET} px off centre fSpy "
        f"{fmt(rmsf(off['fSpy (2 VPs, pp at centre)']))} % vs Trapeze {fmt(rmsf(off['Trapeze refined, pp free']))} %; "
        f"rectangle in 5 photos: OpenCV {fmt(rmsf(cv))} %, Trapeze {fmt(rmsf(tr))} %. Speed: fSpy "
        f"{fmt(1e3 * np.median(fspy.sec))} ms vs Trapeze {fmt(1e3 * np.median(tc.sec))} ms; OpenCV "
        f"{fmt(1e3 * np.median(cv.sec))} ms vs Trapeze {fmt(1e3 * np.median(tr.sec))} ms."
    )
    return rep
