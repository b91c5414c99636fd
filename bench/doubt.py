"""Section 7: hard input. Are valid marks solved, doubtful answers flagged, impossible ones refused?

Each case is a family of synthetic scenes whose truth is known, solved with the noise the user would not know (0.5 px)
and the default a-priori marking noise. A solve ends one of three ways: answered
without a word ("quiet"), answered with a warning about the camera or the fit
("warned"), or refused with a message. For the focal length, "f in 2 std" is
the share of answered solves whose error is within twice the reported std.

- `grazing`: one photo of a box whose top face is seen 0.05-0.4 degrees from
  edge-on (three corners within a pixel of a line), principal point centred.
  Valid marks: none should be refused.
- `telephoto`: three photos at f = 20000 px (20 image sizes), principal point
  free: nearly affine views, the principal point is loose.
- `tiny-1`, `tiny-3`: a box 10-25 px across in one or three photos, principal
  point centred: the marks show almost no perspective.
- `yaw-rect`: one rectangle of unknown aspect turned 0.5-2 degrees about the
  vertical: the focal length is not determined at all.
- `skew-prior`: one photo of a box with a known skew of 2000 or 5000 px (no
  camera has that).
- `spoiled`: two photos of two boxes with one of: two corner labels swapped, a
  mark moved to the image border, a known length 6 times too long, one mark
  27 px off.

The same script runs on any version of the solver (it uses only
`core.solve`, `devkit.synthetic` and `TrapezeError`), so "before" is this file
run on the solver before its hard-input handling (`docs/bench/doubt.before.md`, written by
``python bench/doubt.py --before-table`` with that commit's tree first on
``PYTHONPATH``).
"""

from __future__ import annotations

import copy
import math
import os
import sys
import time

import numpy as np

if __package__ in (None, ""):  # run as a script (also against another checkout of the solver)
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from trapeze import core  # noqa: E402
from devkit import synthetic as syn  # noqa: E402

CAMERA_WORDS = ("camera", "marks do not fit", "mark does not fit", "edge-on", "poorly determined", "loosely", "skew",
                "contradict", "outside the photo", "barely fixed")
HEAD = ["case", "solves", "quiet", "warned", "refused", "f in 2 std", "refusals say"]


def _grazing(seed):
    rng = np.random.default_rng(seed)
    sc = syn.Scene()
    sc.add_body("cam", syn.K_matrix(1100.0, u0=512, v0=384), (1024, 768), principal_point="center")
    sc.add_box("box", (1.0, 0.8, 0.6), origin=(-0.5, -0.4, 0))
    az, el = math.radians(rng.uniform(25, 65)), math.radians(rng.uniform(0.05, 0.4))
    target = np.array([0, 0, 0.6])
    C = target + 4.0 * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    sc.add_photo("photo0", "cam", *syn.look_at(C, target))
    proj, truth = sc.project(noise_px=0.5, rng=rng)
    # through the file format, as a user's project is read
    return core.parse_project(_plain(core.project_to_dict(proj))), 1100.0


def _plain(d):
    import json

    return json.loads(json.dumps(d, default=lambda a: a.tolist()))


def _telephoto(seed):
    K = syn.K_matrix(20000.0, u0=512, v0=384)
    proj, _ = syn.box_scene(seed, n_photos=3, K=K, distance=70.0).project(noise_px=0.5, rng=seed)
    return proj, 20000.0


def _tiny(n_photos):
    def make(seed):
        rng = np.random.default_rng(seed)
        sc = syn.Scene()
        sc.add_body("cam", syn.K_matrix(1100.0, u0=512, v0=384), (1024, 768), principal_point="center")
        sc.add_box("box", rng.uniform(0.6, 1.6, 3), origin=(-0.5, -0.4, 0))
        for j in range(n_photos):
            sc.add_photo(f"photo{j}", "cam", *syn.orbit_camera(rng, (0, 0, 0.4), 100.0))
        return sc.project(noise_px=0.5, rng=seed)[0], 1100.0

    return make


def _yaw_rect(seed):
    tilt = math.radians((0.5, 1.0, 2.0)[seed % 3])
    sc = syn.Scene()
    sc.add_body("cam", syn.K_matrix(1100.0, u0=512, v0=384), (1024, 768), principal_point="center")
    u, v = np.array([math.cos(tilt), 0, math.sin(tilt)]), np.array([0, 1.0, 0])
    sc.add_trapezium("rect", origin=-u - 0.75 * v, u=u, v=v, L=2.0, r=1.0, t=0.75, angle_deg=90,
                     known={"r": 1.0, "angle_deg": 90})
    sc.add_photo("photo0", "cam", np.eye(3), np.array([0, 0, 3.0]))
    return sc.project(noise_px=0.5, rng=seed)[0], 1100.0


def _skew(seed):
    proj, truth = syn.box_scene(seed // 2, n_photos=1).project(noise_px=0.5, rng=seed)
    proj.cameras[0].skew = (2000.0, 5000.0)[seed % 2]
    return proj, None


def _spoiled(seed):
    proj = syn.box_scene(seed // 4, n_photos=2, n_boxes=2).project(noise_px=0.5, rng=seed // 4)[0]
    kind = seed % 4
    m = proj.shapes[0].marks["photo0"]
    labs = list(m)
    if kind == 0:
        m[labs[0]], m[labs[-1]] = m[labs[-1]].copy(), m[labs[0]].copy()
    elif kind == 1:
        m[labs[1]] = np.array([0.5, m[labs[1]][1]])
    elif kind == 2:
        proj.shapes[0].lengths = {"a": 1.0, "b": 3.0}
    else:
        m1 = proj.shapes[1].marks["photo1"]
        lab = list(m1)[2]
        m1[lab] = m1[lab] + np.array([25.0, -10.0])
    return proj, None


CASES = {
    "grazing": (_grazing, 30, 10),
    "telephoto": (_telephoto, 8, 3),
    "tiny-1": (_tiny(1), 24, 6),
    "tiny-3": (_tiny(3), 24, 6),
    "yaw-rect": (_yaw_rect, 9, 3),
    "skew-prior": (_skew, 6, 2),
    "spoiled": (_spoiled, 12, 4),
}


def _reason(message: str) -> str:
    """A refusal's gist, for the table."""
    for key, gist in (
        ("edge-on", "edge-on"),
        ("no measurable perspective", "no perspective"),
        ("no camera fits", "no camera fits"),
        ("do not fit one consistent scene", "marks do not fit"),
        ("skew", "skew prior"),
        ("behind photo", "shape behind photo"),
        ("is not fixed", "something not fixed"),
        ("not positive definite", "omega indefinite"),
        ("linear equations for", "too few equations"),  # the wording before issue 21
        ("conditions the camera", "too few equations"),
        ("implausible", "implausible"),
    ):
        if key in message:
            return gist
    return message[:30]


def measure(case: str, quick: bool = False) -> list:
    make, n_full, n_quick = CASES[case]
    n = n_quick if quick else n_full
    quiet = warned = refused = inside = answered_with_truth = 0
    reasons: dict[str, int] = {}
    for seed in range(n):
        try:
            proj, f_true = make(seed)
            r = core.solve(proj)
        except core.TrapezeError as e:
            refused += 1
            gist = _reason(str(e))
            reasons[gist] = reasons.get(gist, 0) + 1
            continue
        doubts = [w for w in r.warnings if any(word in w for word in CAMERA_WORDS)]
        warned += bool(doubts)
        quiet += not doubts
        if f_true is not None:
            p = r.photos["photo0"]
            sd = (p.std or {}).get("fu")
            answered_with_truth += 1
            inside += sd is not None and abs(p.K[0, 0] - f_true) <= 2 * sd
    cover = f"{inside}/{answered_with_truth}" if answered_with_truth else "-"
    said = ", ".join(f"{k} {v}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1])) or "-"
    return [case, str(n), str(quiet), str(warned), str(refused), cover, said]


def table(quick: bool = False) -> list[list[str]]:
    return [measure(case, quick) for case in CASES]


def markdown(rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(HEAD) + " |", "|" + "---|" * len(HEAD)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- marks and priors that do not fit

#: Line ends moved across their line by these many pixels (York), corners by these many times the noise (synthetic).
MOVES_PX = (3, 5, 8, 10, 15, 25)
MOVES_SIGMA = (5, 10, 15, 20, 30)


def moved_across(line, by: float) -> np.ndarray:
    """A marked line with its last point moved `by` pixels across it (to the left of its marked direction)."""
    out = np.array(line, float)
    a, b = out[0], out[-1]
    out[-1] = b + by * np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
    return out


def relabelled(project, pid: str, src: str = "z", dst: str = "y", k: int = 0):
    """The project with line k of photo pid's `src` set moved to its `dst` set (a mislabelled segment); the moved
    line's number in its new set (from 1, as the sidebar shows it)."""
    project = copy.deepcopy(project)
    moved = project.shape(f"{pid}_{src}").marks[pid].pop(k)
    project.shape(f"{pid}_{dst}").marks[pid].append(moved)
    return project, len(project.shape(f"{pid}_{dst}").marks[pid])


def named_outliers(result) -> list[str]:
    """The warnings (of a Result, or a list of them) that name marks not fitting the others."""
    return [w for w in getattr(result, "warnings", result) if "not fit the others" in w]


def _warnings_or_none(project):
    """The solve's warnings, or None where it is refused (a photo whose lines fix no camera)."""
    try:
        return core.solve(project).warnings
    except core.TrapezeError:
        return None


def _york_photo(pid, ref, rng):
    """One York photo's row of counts: clean (principal point known / free) named anything; one line end moved by
    each of MOVES_PX named that line; a z line labelled y named with the principal point's advice, and its time;
    principal_point "center" or the reference's said to be contradicted. None where a solve is refused."""
    from bench import datasets as ds

    def named(warnings, words=None):
        if warnings is None:
            return None
        found = named_outliers(warnings)
        return any(words in w for w in found) if words else bool(found)

    out = {}
    known = ds.york_project([pid], principal_point=ref[:2, 2])
    out["clean"] = named(_warnings_or_none(known))
    out["clean free"] = named(_warnings_or_none(ds.york_project([pid])))
    sets = [s for s in known.shapes if s.marks[pid]]
    for by in MOVES_PX:
        trial = copy.deepcopy(known)
        s = trial.shape(sets[int(rng.integers(len(sets)))].id)
        k = int(rng.integers(len(s.marks[pid])))
        s.marks[pid][k] = moved_across(s.marks[pid][k], by)
        out[by] = named(_warnings_or_none(trial), f"line {k + 1} of {s.id!r}")
    if {f"{pid}_z", f"{pid}_y"} <= {s.id for s in sets}:
        wrong, line = relabelled(ds.york_project([pid]), pid)
        t = time.perf_counter()
        try:
            r = core.solve(wrong)
            ph = r.photos[pid]
            (width, height), std = ds.YORK_SIZE, ph.std or {}
            doubtful = (not (0 <= ph.K[0, 2] <= width and 0 <= ph.K[1, 2] <= height)  # outside the photo, or loose
                        or std.get("u0", 0) > 0.25 * width or std.get("v0", 0) > 0.25 * height)
            out["relabel"] = (named(r.warnings, f"line {line} of '{pid}_y'"),
                              doubtful and any("set principal_point to \"center\"" in w for w in r.warnings), doubtful)
        except core.TrapezeError:
            out["relabel"] = None
        out["relabel s"] = time.perf_counter() - t
    a = np.random.default_rng(int(pid[1:])).uniform(0.0, 2 * math.pi)  # a direction of its own: rng's draws stay
    off = np.array([math.cos(a), math.sin(a)])
    for name, pp in (("center", "center"), ("reference", ref[:2, 2]),
                     *((by, ref[:2, 2] + by * off) for by in PP_OFF_PX)):
        warnings = _warnings_or_none(ds.york_project([pid], principal_point=pp))
        out[name] = None if warnings is None else any("the marks contradict principal_point" in w for w in warnings)
    return out


ROW_CENTRE = "principal_point \"center\" said to be contradicted"
ROW_REFERENCE = "principal_point the reference's said to be contradicted"
#: The wrong principal points given on York: the reference's moved this far (px) in a random direction a photo.
PP_OFF_PX = (40, 80)


def row_off(by) -> str:
    return f"principal_point {by} px off the reference's said to be contradicted"


def york_table(quick: bool):
    """Rows of the York table, or None when the photos are absent."""
    from bench import datasets as ds

    if not ds.available(ds.YORK)[0]:
        return None
    ids = ds.york_ids((ds.YORK, ds.YORK_TRAIN) if ds.available(ds.YORK_TRAIN)[0] else (ds.YORK,))
    ids = ids[:8] if quick else ids
    ref = ds.york_reference()
    rng = np.random.default_rng(0)
    per = [_york_photo(pid, ref, rng) for pid in ids]
    n = len(per)

    def share(key):
        vals = [p[key] for p in per if key in p]
        said = [v for v in vals if v is not None]
        refused = f" ({len(vals) - len(said)} refused)" if len(said) < len(vals) else ""
        return f"{sum(map(bool, said))}/{len(said)}{refused}"

    rows = [["clean, principal point known", share("clean")], ["clean, principal point free", share("clean free")]]
    rows += [[f"one line end moved {by} px (named that line)", share(by)] for by in MOVES_PX]
    rel = [p["relabel"] for p in per if "relabel" in p]
    solved = [r for r in rel if r is not None]
    times = sorted(p["relabel s"] for p in per if "relabel s" in p)
    rows += [["a z line labelled y: named that line", f"{sum(r[0] for r in solved)}/{len(solved)} "
              f"({len(rel) - len(solved)} refused)"],
             ["... principal point outside the photo or loose, with the advice",
              f"{sum(r[1] for r in solved)}/{sum(r[2] for r in solved)}"],
             ["... solve time, median / slowest (s)", f"{times[len(times) // 2]:.2f} / {times[-1]:.2f}"],
             [ROW_CENTRE, share("center")], [ROW_REFERENCE, share("reference")]]
    rows += [[row_off(by), share(by)] for by in PP_OFF_PX]
    return rows, n


def _synthetic_rows(quick: bool):
    """Detection of a corner moved by k sigma, false alarms on clean trials; priors the same way."""
    n = 8 if quick else 40
    rows = []
    for k in (0,) + MOVES_SIGMA:
        named = 0
        for trial in range(n):
            proj = syn.box_scene(100 + trial, n_photos=3, n_boxes=2).project(noise_px=0.5, rng=trial)[0]
            marks = proj.shape("box0").marks["photo0"]
            label = sorted(marks)[trial % len(marks)]
            marks[label] = marks[label] + 0.5 * k * np.array([math.cos(trial), math.sin(trial)])
            warned = named_outliers(core.solve(proj))
            named += bool(warned) and (k == 0 or f"corner {label} of 'box0' in photo 'photo0'" in warned[0])
        rows.append([f"a corner moved {k} sigma" if k else "clean (a false alarm)", f"{named}/{n}"])
    for dx in (0, 20, 40, 60):
        said = 0
        for trial in range(n):
            K = syn.K_matrix(1126.4, u0=512 + dx, v0=384 - 0.75 * dx)
            proj = syn.box_scene(600 + trial, n_photos=3, n_boxes=2, K=K, priors={"principal_point": "center"})
            r = core.solve(proj.project(noise_px=0.5, rng=trial)[0])
            said += any("contradict principal_point" in w for w in r.warnings)
        what = f"principal point {1.25 * dx:g} px off the centre" if dx else "principal point at the centre (a false alarm)"
        rows.append([f"principal_point \"center\", {what}", f"{said}/{n}"])
    return rows


MISFIT_TEXT = """**Marks and priors that do not fit.** Each mark is tested against the other marks' noise (its
residual over the std its leverage leaves it, the noise estimated from the others: an externally studentized
residual, `core.solving.checks.mark_outliers`), named where a good mark would be that far off by chance in less than 1 %
of projects (Bonferroni over its marks) and 10 sigma at least; each principal point or focal length given (and a
known box angle or ratio) is freed one Gauss-Newton step from the solution and named where the marks put it
further than chance allows (`core.solving.contradiction`, 1 % a project). Synthetic: three photos of two boxes, 0.5 px
of noise; a corner moved by k times the noise in a random direction; the true principal point moved (dx, -0.75 dx)
off the centre. York: every photo of `../shared/data/` (subset and train), its labelled segments as lines sets;
a line end moved across its line in a random line; the first z line put in the y set."""


def run(cfg):
    from .common import REPO, Report

    rep = Report("doubt", "7. Hard input: valid marks solved, doubtful answers flagged")
    rep.text(__doc__.split("\n\n", 1)[1])
    t0 = time.perf_counter()
    rows = table(cfg.quick)
    before = os.path.join(REPO, "docs", "bench", "doubt.before.md")
    if os.path.exists(before):
        with open(before, encoding="utf-8") as f:
            rep.text("Before (the solver of commit 0778fc4, same cases):\n\n" + f.read())
    rep.table(HEAD, rows, caption=f"After: this solver ({time.perf_counter() - t0:.0f} s)")
    by = {r[0]: r for r in rows}
    rep.point(f"Hard input (section 7): {by['grazing'][4]} of {by['grazing'][1]} grazing-face photos refused; "
              f"telephoto f within 2 std in {by['telephoto'][5]}; tiny boxes within 2 std in {by['tiny-1'][5]} "
              f"(one photo) and {by['tiny-3'][5]} (three)")
    rep.text(MISFIT_TEXT)
    t0 = time.perf_counter()
    rows = _synthetic_rows(cfg.quick)
    rep.table(["synthetic case", "named"], rows, caption=f"Synthetic marks and priors ({time.perf_counter() - t0:.0f} s)")
    t0 = time.perf_counter()
    york = york_table(cfg.quick)
    if york is not None:
        rows, n = york
        before = os.path.join(REPO, "docs", "bench", "doubt.york.before.md")
        if os.path.exists(before):
            with open(before, encoding="utf-8") as f:
                rep.text("Before (the solver of commit b6d3a6b, York's subset of 8 photos, the same cases):\n\n" + f.read())
        rep.table(["York case", "photos"], rows, caption=f"After: York Urban, {n} photos ({time.perf_counter() - t0:.0f} s)")
        found = dict(rows)
        centre, reference = found[ROW_CENTRE], found[ROW_REFERENCE]
        rep.text(
            f"On York a line end moved 15 px is named in {found['one line end moved 15 px (named that line)']} "
            f"photos and 10 px in {found['one line end moved 10 px (named that line)']}, a clean photo in "
            f"{found['clean, principal point known']}: the 10 sigma bar is set by York's clean labels (their "
            "largest normalised residual reaches 8). The principal point's test says \"contradicted\" with the "
            f"reference's principal point on {reference} photos and with the centre (13 px from it) on {centre}: the "
            "freed principal point's std holds the scene's own departure from parallel and orthogonal directions "
            "(`core.solving.direction_noise`, the model that makes the detected focal std honest: 1.25 deg a set), "
            "which more lines do not average away; without it the test named the reference's on 25/54. That std is "
            "tens of px in v0 and hundreds in u0 on York (far vanishing points), so a wrong principal point is named "
            f"on {found[row_off(40)]} photos 40 px off and {found[row_off(80)]} 80 px off (about what the std says: "
            "tests/test_outliers.py); on the synthetic boxes, whose edges are one rigid shape's and keep the test "
            "without that term, it names a centre 25 px off in most trials and a true one in none.")
        rep.point(f"Marks that do not fit (section 7): a York line end moved 15 px is named in "
                  f"{found['one line end moved 15 px (named that line)']} photos, a clean one in "
                  f"{found['clean, principal point known']}; a relabelled line takes "
                  f"{found['... solve time, median / slowest (s)']} s (median / slowest)")
    return rep


if __name__ == "__main__":
    if "--before-york" in sys.argv:  # the York table of the subset's 8 photos, on whatever solver is first on the path
        rows, _ = york_table(quick=True)
        path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs", "bench",
                            "doubt.york.before.md")
        with open(path, "w", encoding="utf-8") as f:
            f.write("| York case | photos |\n|---|---|\n" + "".join(f"| {a} | {b} |\n" for a, b in rows))
        sys.exit(0)
    rows = table(quick="--quick" in sys.argv)
    text = markdown(rows)
    if "--before-table" in sys.argv:
        path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs", "bench", "doubt.before.md")
        with open(path, "w", encoding="utf-8") as f:
            f.write(text)
    print(text)
