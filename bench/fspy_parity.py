"""Section 8: fSpy parity, and where Trapeze goes further.

Parity: .fspy files written from known cameras (``bench/fspy_files.py``:
the control points are projections of known axis segments, the stored
solution is the known camera), in every fSpy mode and two axis assignments,
imported by ``core.io.fspy`` and solved by ``core.solve``. fSpy's closed form is
exactly determined in each mode (two segments a vanishing point, as many
coordinates as unknowns), so Trapeze must give fSpy's camera to round-off:
the table shows the largest differences over the axis assignments (focal
length and principal point in pixels, rotation as the angle between the two
rotations, position relative to the camera's distance from the origin) and
the median time of one import plus solve.

Beyond fSpy, at σ = 0.5 px on the marks (``devkit.synthetic.lines_scene``:
1024 x 768, f = 1000 px, principal point at the centre, a camera 7 units from
lines of the x and y axes): fSpy's closed form takes exactly two segments a
vanishing point in one photo; Trapeze takes the same two (and must agree), or
every line a direction, or several photos of one camera body, and gives a
standard deviation with each answer. Every line is marked by its two end
points, as fSpy's segments are. A trial is refused when the two vanishing
points admit no real focal length (fSpy: f² < 0; Trapeze: no camera fits). RMS focal error in % of the truth over
the trials; "RMS z" is the RMS of (error / reported std): 1 when the std is
honest.
"""

from __future__ import annotations

import time

import numpy as np

from trapeze import core
from trapeze.core.io import fspy
from trapeze.core.solving.frame import DEFAULT_FRAME_DEPTH
from trapeze.core.base.geometry import matrix_to_rotvec
from devkit.synthetic import lines_scene

from . import fspy_files as ff
from .common import Config, Report, fmt, median, rms

MODES = {
    "2 VPs, principal point Default": dict(),
    "2 VPs, principal point Manual": dict(pp_mode="Manual"),
    "2 VPs, principal point from the 3rd VP": dict(pp_mode="FromThirdVanishingPoint"),
    "2 VPs, quad mode": dict(quad=True),
    "2 VPs, reference distance": dict(reference=("z", (0.3, 1.3), np.array([1.0, 0.5, 0.0]))),
    "1 VP (focal length known), Default": dict(mode="1vp"),
    "1 VP (focal length known), Manual": dict(mode="1vp", pp_mode="Manual"),
}
AXES = ((("x", 1), ("y", -1)), (("z", -1), ("x", 1)))
SIGMA = 0.5
F_TRUE = 1000.0


def _angle_deg(Ra, Rb) -> float:
    """The angle of the rotation between two rotations (from its rotation vector: arccos of the trace loses
    half the digits near 0)."""
    return float(np.degrees(np.linalg.norm(matrix_to_rotvec(Ra @ Rb.T))))


def parity() -> list[list]:
    rows = []
    for name, kw in MODES.items():
        dK = dR = dC = 0.0
        times = []
        for axes in AXES:
            off_centre = kw.get("pp_mode") in ("Manual", "FromThirdVanishingPoint")
            K, R, t = ff.camera(axes=axes, pp=(540.0, 360.0) if off_centre else (512.0, 384.0),
                                distance=7.3 if "reference" in kw else DEFAULT_FRAME_DEPTH)
            data = ff.fspy_file(ff.Scene(K, R, t, (1024, 768), axes=axes), **kw)
            start = time.perf_counter()
            imp = fspy.import_fspy(fspy.read_fspy(data, "bench.fspy"), "bench.fspy", "bench.png")
            got = core.solve(core.parse_project(imp.document)).photos[fspy.PHOTO_ID]
            times.append(time.perf_counter() - start)
            st = imp.stored
            dK = max(dK, float(np.abs(got.K - st.K).max()))
            dR = max(dR, _angle_deg(got.R, st.R))
            dC = max(dC, float(np.linalg.norm(got.position - st.centre) / np.linalg.norm(st.centre)))
        rows.append([name, dK, dR, dC, 1e3 * median(times)])
    return rows


def _closed_form_focal(project) -> float | None:
    """fSpy's 2-VP focal length from a lines project's first two sets (two lines each), principal point at the centre."""
    photo = project.photos[0]
    p = np.array([photo.width / 2, photo.height / 2])
    vps = []
    for s in project.shapes[:2]:
        (a0, a1), (b0, b1) = (line[[0, -1]] for line in s.marks[photo.id][:2])
        x = np.cross(np.cross([*a0, 1], [*a1, 1]), np.cross([*b0, 1], [*b1, 1]))
        vps.append(x[:2] / x[2])
    f2 = -np.dot(vps[0] - p, vps[1] - p)
    return float(np.sqrt(f2)) if f2 > 0 else None


def further(n_trials: int) -> tuple[list[list], dict]:
    K = np.array([[F_TRUE, 0, 512.0], [0, F_TRUE, 384.0], [0, 0, 1.0]])
    priors = {"principal_point": "center"}
    cases = {
        "fSpy's closed form (2 lines a VP, 1 photo)": (dict(counts={"x": 2, "y": 2}), "fspy"),
        "Trapeze, the same 2 lines a VP": (dict(counts={"x": 2, "y": 2}), "trapeze"),
        "Trapeze, 6 lines a direction": (dict(counts={"x": 6, "y": 6}), "trapeze"),
        "Trapeze, 3 photos of one body, 2 lines a VP each": (dict(counts={"x": 2, "y": 2}, n_photos=3), "trapeze"),
        "Trapeze, 3 photos of one body, 6 lines a direction": (dict(counts={"x": 6, "y": 6}, n_photos=3), "trapeze"),
    }
    rows, raw = [], {}
    for name, (kw, method) in cases.items():
        errs, z, times, failed, flagged = [], [], [], 0, 0
        for trial in range(n_trials):
            seed = 9000 + trial  # the same scenes and noise for fSpy and Trapeze on two lines
            sc = lines_scene(seed, K=K, priors=priors, **kw)
            project, _ = sc.project(SIGMA, np.random.default_rng(seed))
            for shape in project.shapes:  # end points only, as fSpy's segments
                shape.marks = {pid: [line[[0, -1]] for line in lines] for pid, lines in shape.marks.items()}
            start = time.perf_counter()
            if method == "fspy":
                f = _closed_form_focal(project)
                times.append(time.perf_counter() - start)
                if f is None:
                    failed += 1
                    continue
                errs.append(f / F_TRUE - 1)
                continue
            try:
                result = core.solve(project, sigma_px=SIGMA)
            except core.TrapezeError:
                failed += 1
                continue
            times.append(time.perf_counter() - start)
            photo = result.photos[project.photos[0].id]
            flagged += any("poorly determined" in w for w in result.warnings)
            errs.append(photo.K[0, 0] / F_TRUE - 1)
            z.append((photo.K[0, 0] - F_TRUE) / photo.std["fu"])
        raw[name] = errs
        rows.append([name, f"{failed} / {n_trials}", "–" if method == "fspy" else f"{flagged} / {n_trials}",
                     100 * rms(errs), 100 * median(np.abs(errs)), rms(z) if z else None, 1e3 * median(times)])
    return rows, raw


def run(cfg: Config) -> Report:
    rep = Report("fspy", "9. fSpy parity")
    rep.text(__doc__.split("\n\n", 1)[1])
    rows = parity()
    rep.table(["fSpy mode", "max abs. focal/pp diff. (px)", "max rotation diff. (deg)", "max rel. position diff.",
               "import + solve (ms)"], rows, caption="Trapeze's solve of an imported .fspy against fSpy's stored camera")
    worst = [max(r[i] for r in rows) for i in (1, 2, 3)]
    n = cfg.n(200, 20)
    frows, raw = further(n)
    rep.table(["method", "refused", "warned: focal poorly determined", "RMS focal error (%)",
               "median abs. focal error (%)", "RMS z of f", "median time (ms)"], frows,
              caption=f"Beyond fSpy: lines of the x and y axes, σ = {SIGMA:g} px, {n} trials")
    zs = [r[5] for r in frows if r[5] is not None]
    two_f, two_t = raw["fSpy's closed form (2 lines a VP, 1 photo)"], raw["Trapeze, the same 2 lines a VP"]
    same = len(two_f) == len(two_t) and np.allclose(two_f, two_t, rtol=0, atol=1e-9)
    rep.text(
        f"**Reading the tables.** On every fSpy mode Trapeze reproduces fSpy's camera to round-off (at most "
        f"{fmt(worst[0])} px, {fmt(worst[1])}°, {fmt(worst[2])} of the distance). With noise, on the same two lines "
        f"a vanishing point, Trapeze's focal lengths are fSpy's ({'identical in every trial' if same else 'NOT identical'}: "
        "both are exact fits); two short segments a vanishing point leave the focal length loose (median error "
        f"{fmt(frows[1][4])} %, the RMS dominated by a few trials far off), and Trapeze says so: it warns that the "
        f"focal length is poorly determined in {frows[1][2]} trials and reports a std that covers the error (RMS z "
        f"{fmt(frows[1][5])}), where fSpy gives a number alone. More lines a direction (median {fmt(frows[2][4])} %, "
        f"RMS {fmt(frows[2][3])} %) and several photos of one camera (six lines a direction in three photos: median "
        f"{fmt(frows[4][4])} %, RMS {fmt(frows[4][3])} %) are what fSpy cannot take; three photos of only two lines a "
        f"vanishing point each help the median ({fmt(frows[3][4])} %) but leave some trials loose, flagged in "
        f"{frows[3][2]}. RMS z of the focal length over all Trapeze rows: {fmt(min(zs))} to {fmt(max(zs))} (1 when "
        "the std is honest)."
    )
    rep.point(
        f"fSpy parity: Trapeze reproduces fSpy's stored camera in all {len(MODES)} fSpy modes to round-off (focal and "
        f"pp within {fmt(worst[0])} px, rotation {fmt(worst[1])}°, position {fmt(worst[2])} relative); at σ = {SIGMA:g} px "
        f"median focal error with fSpy's two lines a VP {fmt(frows[0][4])} % (Trapeze on the same lines: the same, "
        f"with a std and a warning where it is loose), Trapeze with six lines a direction {fmt(frows[2][4])} %, with "
        f"three photos of six lines a direction {fmt(frows[4][4])} %."
    )
    return rep
