"""Automatic lines (issue 24): York Urban from the photos alone, the detector's recall, speed and memory.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m bench --section detect     (this section of docs/benchmarks.md)
    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m bench.detect [--every N] [--no-joint] [--no-memory]   (printed only)

Per York photo (54: the subset and the training split), the principal point known: core.detect_lines, then
core.solve (its robust mode); the focal error against the database's calibration, the reported std.
"joint": every photo's detected sets in one project, one camera, principal point free. Recall: a labelled
segment counts as found when detected segments lie within 1.5 px and 2 degrees of it along at least 80 % of
its length. Times are CPU seconds of this process (OPENBLAS_NUM_THREADS=1: one thread); 12 MP: a York photo
upscaled to 4000 x 3000; memory: the peak RSS of a fresh process detecting and solving 6000 x 4000 (24 MP).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    __package__ = "bench"

from trapeze import core  # noqa: E402

from . import datasets  # noqa: E402
from .common import Config, Report, Skipped, fmt  # noqa: E402


def covered_fraction(lab_p0, lab_p1, det_p0, det_p1, *, dist_px=1.5, angle_deg=2.0, spacing=0.5):
    """(L,) fraction of each labelled segment's length that detected segments cover: a sample every
    `spacing` px is covered when a detected segment within `angle_deg` passes within `dist_px` across it
    and reaches it (its foot between the detected segment's ends)."""
    det_p0, det_p1 = np.asarray(det_p0, float).reshape(-1, 2), np.asarray(det_p1, float).reshape(-1, 2)
    out = np.zeros(len(lab_p0))
    if len(det_p0) == 0:
        return out
    dt = det_p1 - det_p0
    dlen = np.maximum(np.hypot(*dt.T), 1e-12)
    dt /= dlen[:, None]
    cos_tol = np.cos(np.radians(angle_deg))
    for i, (a, b) in enumerate(zip(np.asarray(lab_p0, float), np.asarray(lab_p1, float))):
        v = b - a
        L = float(np.hypot(*v))
        near = np.abs(dt @ (v / max(L, 1e-12))) >= cos_tol
        if L < 1e-9 or not near.any():
            continue
        k = max(int(np.ceil(L / spacing)), 1)
        pts = a + ((np.arange(k) + 0.5) / k)[:, None] * v
        q0, qt, ql = det_p0[near], dt[near], dlen[near]
        rel = pts[:, None, :] - q0[None]
        along = (rel * qt[None]).sum(-1)
        across = np.abs(rel[..., 0] * qt[None, :, 1] - rel[..., 1] * qt[None, :, 0])
        out[i] = ((across <= dist_px) & (along >= -1e-9) & (along <= ql[None])).any(1).mean()
    return out


def york_image(pid: str, size=None) -> np.ndarray:
    from PIL import Image  # the benchmark reads files; core takes arrays
    im = Image.open(datasets.york_image_path(pid)).convert("RGB")
    return np.asarray(im if size is None else im.resize(size, Image.BICUBIC))


def project(detections, sizes, principal_point, shared: bool) -> dict:
    """A project of detected sets: one camera per photo (or one for all), principal point as given."""
    cams, photos, shapes = [], [], []
    for d in detections:
        body = "cam" if shared else f"cam_{d.photo_id}"
        if not shared or not cams:
            cams.append({"id": body, "skew": 0, "aspect": 1.0, "principal_point": principal_point, "focal_px": None})
        photos.append({"id": d.photo_id, "size": list(sizes[d.photo_id]), "camera": body})
        shapes += d.sets
    return {"format": "trapeze.project", "version": 1, "units": "m", "photos": photos, "cameras": cams,
            "shapes": shapes}


def timed(fn, *a, **k):
    c = time.process_time()
    out = fn(*a, **k)
    return out, time.process_time() - c


def detect_and_solve(image, pid, principal_point):
    H, W = image.shape[:2]
    d = core.detect_lines(image, pid, principal_point=principal_point)
    pp = None if principal_point is None else [float(x) for x in principal_point]
    r = core.solve(core.parse_project(project([d], {pid: (W, H)}, pp if pp is not None else "center", False)))
    return d, r


def memory_24mp(pid: str) -> float:
    code = (f"import sys, resource; sys.path.insert(0, {os.path.dirname(os.path.dirname(os.path.abspath(__file__)))!r})\n"
            "from bench import detect as b\n"
            f"im = b.york_image({pid!r}, (6000, 4000))\n"
            "b.detect_and_solve(im, 'p', None)\n"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)\n")
    return float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()[-1])


def opencv_segments(image):
    """OpenCV's LSD (a candidate, not a dependency) on the same reduced copy ours searches, its ends moved to the
    project's pixel frame (OpenCV puts a pixel's centre at integer coordinates: +0.5), no points along them."""
    import cv2  # late import: a benchmark candidate (bench extra), not a dependency of the product

    from trapeze.core.image.detection.image import as_grey, reduce
    from trapeze.core.image.detection.segments import SEARCH_SIDE
    from trapeze.core.image.detection.segments_model import Segments

    grey = as_grey(image)
    small, factor = reduce(grey, SEARCH_SIDE)
    lines = cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD).detect(np.clip(small, 0, 255).astype(np.uint8))[0]
    a = np.zeros((0, 4)) if lines is None else lines.reshape(-1, 4).astype(float)
    return Segments.from_endpoints((a[:, :2] + 0.5) * factor, (a[:, 2:] + 0.5) * factor,
                                   (grey.shape[1], grey.shape[0]), factor)


def detect_with(segments, pid, principal_point):
    """core.detect_lines' grouping and sets on another detector's segments (the search compared alone)."""
    from trapeze.core.image.detection.inliers import vp_inliers
    from trapeze.core.image.detection.pipeline import Detection
    from trapeze.core.image.detection.project_sets import lines_sets
    from trapeze.core.image.detection.vanishing import CameraPrior, NoDirections, find_directions

    try:
        dirs = find_directions(segments, CameraPrior(segments.size, tuple(map(float, principal_point)), None))
    except NoDirections:
        raise core.NoStructure(f"found no two vanishing directions in photo {pid!r}") from None
    dirs, scale = vp_inliers(segments, dirs)
    sets = lines_sets(segments, dirs, pid, scale=scale)
    return Detection(pid, sets, len(segments), sum(len(x["marks"][pid]) for x in sets), float(dirs.focal_px),
                     segments, dirs, scale)


CANDIDATES = {
    "ours (numpy/scipy)": lambda im, pid, pp: core.detect_lines(im, pid, principal_point=pp),
    "OpenCV LSD 4.10": lambda im, pid, pp: detect_with(opencv_segments(im), pid, pp),
}


def measure(name, ids, joint=True) -> dict:
    """One candidate over the York photos: recall, CPU times, focal errors, honesty, the joint solve."""
    pp0 = datasets.york_reference()[:2, 2]
    return over_photos(ids, lambda im, pid: CANDIDATES[name](im, pid, pp0), None, joint)


def over_photos(ids, detect, distortion, joint: bool) -> dict:
    """`detect(image, pid)` -> Detection on every York photo of `ids`, each solved alone (the principal point
    known, the camera's `distortion` as given: None a pinhole): recall, CPU times, focal errors, honesty; `joint`:
    all photos' sets in one project, one camera, the principal point free."""
    K = datasets.york_reference()
    f0, pp0 = K[0, 0], K[:2, 2]
    cover, errs, z, t_det, t_all, dets, refused = [], [], [], [], [], [], []

    def doc_of(ds, pp, shared):
        doc = project(ds, {d.photo_id: datasets.YORK_SIZE for d in ds}, pp, shared)
        if distortion is not None:
            doc["cameras"][0]["distortion"] = dict(distortion)
        return doc

    for pid in ids:
        im = york_image(pid)
        try:
            d, c1 = timed(detect, im, pid)
            r, c2 = timed(lambda: core.solve(core.parse_project(doc_of([d], pp0.tolist(), False))))
        except core.TrapezeError as e:
            refused.append(f"{pid} ({e})")
            continue
        a, b, _ = datasets.york_labelled(pid)
        cover.append(covered_fraction(a, b, d.segments.p0, d.segments.p1))
        t_det.append(c1)
        t_all.append(c1 + c2)
        f, s = r.photos[pid].K[0, 0], r.photos[pid].std.get("fu") or np.nan
        errs.append(f / f0 - 1)
        z.append((f - f0) / s)
        dets.append(d)
    e = np.abs(errs)
    row = {"recall": 100 * float((np.concatenate(cover) >= 0.8).mean()), "detect": float(np.median(t_det)),
           "all": float(np.median(t_all)), "median": 100 * float(np.median(e)), "within5": 100 * float(np.mean(e <= 0.05)),
           "refused": refused, "rms_z": float(np.sqrt(np.mean(np.square(z)))), "n": len(ids)}
    if joint:
        r, row["joint_s"] = timed(lambda: core.solve(core.parse_project(doc_of(dets, None, True))))
        ph = r.photos[dets[0].photo_id]
        row["joint_f"] = 100 * float(ph.K[0, 0] / f0 - 1)
        row["joint_pp"] = float(np.hypot(*(ph.K[:2, 2] - pp0)))
    return row


def measure_with_lens(ids, lens_ids, joint=True) -> dict:
    """The York camera's lens solved once (core.lens_from_detections, principal point known) from the detected
    lines of the photos `lens_ids` (core.LENS_POINTS points a segment), then every photo of `ids` per photo
    through it and with it known: the columns of `measure`, and the lens."""
    pp0 = datasets.york_reference()[:2, 2]
    c = time.process_time()
    dets = [core.detect_lines(york_image(p), p, principal_point=pp0, points=core.LENS_POINTS) for p in lens_ids]
    lens = core.lens_from_detections(dets, datasets.YORK_SIZE, pp0)
    row = {"lens_s": time.process_time() - c, "lens_photos": lens["photos"], "k1": lens["k1"], "k2": lens["k2"],
           "std": lens["std"]}
    return {**row, **over_photos(ids, lambda im, pid: core.detect_lines(im, pid, principal_point=pp0, lens=lens),
                                 {"model": "radial", "k1": lens["k1"], "k2": lens["k2"]}, joint)}


def opencv_as_two_coefficients(ref, size=None, step: int = 4) -> tuple[float, float]:
    """OpenCV's five-coefficient lens (`ref`: datasets.chessboard_reference()) as the format's two (k1, k2): the least
    squares fit of its radial displacement r (k1 r^2 + k2 r^4 + k3 r^6) by r (k1' r^2 + k2' r^4) over the whole image
    (a pixel every `step`, at its undistorted radius). The models differ, so OpenCV's own k1 is not ours: this is the
    k1 a two-coefficient lens of the same bend over the photo has."""
    W, H = datasets.CB_SIZE if size is None else size
    K, (k1, k2, _, _, k3) = ref.K, ref.dist
    u, v = np.meshgrid(np.arange(0.5, W, step), np.arange(0.5, H, step))
    rd = np.hypot((u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]).ravel()
    r = rd.copy()
    for _ in range(50):  # the undistorted radius of each distorted one (fixed point; converges for this lens)
        r = rd / (1 + k1 * r**2 + k2 * r**4 + k3 * r**6)
    fit = np.linalg.lstsq(np.column_stack([r**3, r**5]), r * (k1 * r**2 + k2 * r**4 + k3 * r**6), rcond=None)[0]
    return float(fit[0]), float(fit[1])


def chessboard_lens() -> dict:
    """The raw OpenCV chessboards (13 photos, `distortion: null`) from their detected edges alone, as `trapeze detect`
    solves a body's lens: every photo detected (core.LENS_POINTS points a segment; a body whose principal point is
    the centre or free: its lens solves it), core.lens_from_detections on core.lens_photos of them. Errors against
    OpenCV's five-coefficient calibration of the corners (`default_5dist`), and k1, k2 against that lens as two
    coefficients (`opencv_as_two_coefficients`)."""
    from PIL import Image  # the benchmark reads files; core takes arrays

    folder = os.path.join(datasets.dataset_dir(datasets.CHESSBOARD), "images")
    ids = datasets.chessboard_photo_ids()
    c = time.process_time()
    dets = [core.detect_lines(np.asarray(Image.open(os.path.join(folder, f"left{pid}.jpg")).convert("L")), pid,
                              points=core.LENS_POINTS) for pid in ids]
    chosen = set(core.lens_photos(ids))
    lens = core.lens_from_detections([d for d in dets if d.photo_id in chosen], datasets.CB_SIZE, None)
    ref = datasets.chessboard_reference()
    K, s = lens["K"], lens["std"]
    k1_two, k2_two = opencv_as_two_coefficients(ref)
    return {"photos": lens["photos"], "cpu_s": time.process_time() - c, "f": K[0, 0], "f_ref": ref.K[0, 0],
            "f_err": 100 * (K[0, 0] / ref.K[0, 0] - 1), "f_std": 100 * s.get("fu", np.nan) / ref.K[0, 0],
            "pp_off": float(np.hypot(*(K[:2, 2] - ref.K[:2, 2]))), "k1": lens["k1"], "k1_std": s.get("k1", np.nan),
            "k1_ref": float(ref.dist[0]), "k1_err": 100 * (lens["k1"] / ref.dist[0] - 1), "k2": lens["k2"],
            "k2_std": s.get("k2", np.nan), "k1_two": k1_two, "k2_two": k2_two}


def _chessboard_rows(rep) -> None:
    ok, why = datasets.available(datasets.CHESSBOARD)
    if not ok:
        rep.text(f"The chessboard row is left out: {why}")
        return
    m = chessboard_lens()
    rep.table(["case", "photos", "focal err", "its std", "principal point off", "k1 (OpenCV's)", "k1 err",
               "OpenCV's as two: k1, k2", "k2", "CPU"],
              [["chessboard, lens from detected edges", str(m["photos"]), f"{m['f_err']:+.2f} %", f"{m['f_std']:.2f} %",
                f"{m['pp_off']:.1f} px", f"{m['k1']:+.4f} +- {m['k1_std']:.4f} ({m['k1_ref']:+.4f})",
                f"{m['k1_err']:+.1f} %", f"{m['k1_two']:+.4f}, {m['k2_two']:+.4f}",
                f"{m['k2']:+.4f} +- {m['k2_std']:.4f}", f"{m['cpu_s']:.0f} s"]],
              caption="The raw OpenCV chessboards (13 photos, 640 x 480, one body, `distortion: null`) from their detected "
                      "edges alone: the lens `trapeze detect` solves first (core.lens_from_detections, principal point "
                      "free), against OpenCV's calibration of the corners")
    rep.text(CHESSBOARD_TEXT)
    rep.point(f"The raw chessboards' lens from detected edges alone: focal {m['f_err']:+.2f} % (issue's bar 1 %), "
              f"k1 {m['k1_err']:+.1f} % of OpenCV's (bar 20 %); k1 {m['k1']:+.4f} +- {m['k1_std']:.4f} against "
              f"OpenCV's lens as two coefficients {m['k1_two']:+.4f}")


CHESSBOARD_TEXT = (
    "The chessboard row: a flat board has two orthogonal directions, so a photo's third axis, when it holds under "
    "0.3 of the strongest axis's segments, is left a direction of its own (core/image/detection/lens.py "
    "WEAK_AXIS_FRACTION); the board's rows, found square by square, are joined into whole lines (chains); the "
    "lens is solved again with every photo grouped through the last lens (REGROUP_PASSES, at most 3, until f moves "
    "under 0.5 %): the pinhole grouping of so strong a barrel (k1 -0.28) is misled by the bent rows (measured before "
    "the frame rule: pinhole grouping alone f +42 %, the weak third axis freed +23 %, regrouped three times +0.9 %). "
    "And the photos' "
    "own frame is left out (lens.frame_edges: a segment within 8 px of a side and parallel to it within 1 px): these "
    "photos have a black capture band (rows 0-4, the last row, the first and last columns) whose edges are straight "
    "in the pixels and told the lens there is no bend at the border: with them k1 came out -0.346 (+23 %), k2 +0.36. "
    "What else was measured (on the 7 photos, against the straight lines through OpenCV's own corners undistorted "
    "by its lens): the detected points near a corner, where the edge flips polarity, are not biased (mean offset "
    "-0.01 px within 2 px of a junction, RMS 0.39 against 0.23 px further away; leaving out the points within 5 px "
    "of a junction moves k1 by 0.001); 30 points a segment instead of 6 move k1 by 0.002; the detected points on the "
    "board's lines alone give k1 -0.316, and OpenCV's corners as lines (our model, rows and columns only) -0.306. "
    "OpenCV's k1 is one of five coefficients (k3 +0.163): the same lens as our two over the whole image is k1 "
    "-0.314, k2 +0.181 (`opencv_as_two_coefficients`; its published calibration, another corner window, gives "
    "-0.314, +0.186 too), which is what our k1 can be compared with; OpenCV's own k1 (-0.281) only within the "
    "bar's 20 %. The stds: a segment's points share its edge's error (their mean offset scatters 0.21 px where "
    "independent points would give 0.07 px), so the solve's own std is too small (k1 +- 0.0026); the lens reports "
    "the photos' jackknife where larger (core/image/detection/lens_std.py). The focal's std is the jackknife's: "
    "the solve's (about 10 %) carries the scene's direction error computed photo by photo (core/solving/robust.py), "
    "and with two directions a photo and the principal point free no one photo fixes a focal there. The "
    "regrouping passes do not settle on these photos: allowed to go on, f goes 536, 536, 570, 538, 558 px and k1 "
    "-0.33 to -0.35 (a photo's grouping flips); grouping through the last lens's focal too settles them (k1 -0.321, "
    "f +0.53 % after 3 passes) but makes York's lens rows worse (median 1.57 %, 85 % within 5 %): not kept, and "
    "the jackknife std covers that spread.")


def _cells(name, m, t12, rss, zip_added) -> list:
    """A row of the table from `measure`'s (or `measure_with_lens`') numbers."""
    return [name, f"{m['recall']:.1f} %", f"{m['detect']:.3f} s", f"{m['all']:.3f} s", t12, rss, zip_added,
            f"{m['median']:.2f} %", f"{m['within5']:.0f} %", str(len(m["refused"])), f"{m['rms_z']:.2f}",
            f"{m.get('joint_f', float('nan')):+.2f} %", f"{m.get('joint_pp', float('nan')):.1f} px"]


def _lens_text(lensed) -> str:
    """What the lens rows are, with the lenses they found."""
    lenses = "; ".join(f"from {m['lens_photos']} photos k1 {m['k1']:+.4f} +- {m['std'].get('k1', 0):.4f}, k2 "
                       f"{m['k2']:+.4f} +- {m['std'].get('k2', 0):.4f} ({m['lens_s']:.1f} s CPU)" for m in lensed)
    return ("The lens rows: York's camera is a barrel lens (the database models none). Its lens is solved once "
            "(core.lens_from_detections: one body, `distortion: null`, principal point known) from the detected lines "
            f"of some of its photos (core.lens_photos' rule, every 6th: {lensed[0]['lens_photos']}; and every 18th: "
            f"{lensed[1]['lens_photos']}, the fewest `trapeze detect` solves a lens from, core.LENS_MIN_PHOTOS), then every "
            "photo detected per photo through it (the grouping on undistorted segments) and solved with it known, "
            f"principal point known; their detect columns are detection through the lens, their joint column the one "
            f"camera with the lens known and the principal point free. The lenses: {lenses}. The lens photos are "
            "among the 54 (the issue's tuning set).")


HEAD = ["candidate", "recall", "detect 640x480", "detect+solve 640x480", "detect+solve 12 MP", "peak RSS 24 MP",
        "zip added", "median abs focal err", "within 5 %", "refused", "RMS(err/std)", "joint f", "joint pp"]


def york_photos(cfg: Config) -> list:
    """The York photos a section measures (the subset's and the training split's, every 6th with --quick), on one
    BLAS thread (CPU seconds of one thread); Skipped where the data is absent."""
    for name in (datasets.YORK, datasets.YORK_TRAIN):
        ok, why = datasets.available(name)
        if not ok:
            raise Skipped(why)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    return datasets.york_ids((datasets.YORK, datasets.YORK_TRAIN))[:: 1 if not cfg.quick else 6]


def run(cfg: Config) -> Report:
    ids = york_photos(cfg)
    rep = Report("detect", "11. Automatic lines")
    rep.text(__doc__.split("\n", 1)[1].split("\n\n", 1)[1] + (
        "\nBoth candidates run here, in this process, on the same reduced copy, through the same grouping, "
        "inlier test and solve: the search is what differs (OpenCV's segments have no points along them). "
        "`lsdetect` (an LSD in Rust) was measured by the prototype only (round 2, before its refinement "
        "changes): recall 34.1 %, median 3.62 %, 69 % within 5 %; it is not a dependency here."))
    big = york_image(ids[0], (4000, 3000))
    zip_added = {"ours (numpy/scipy)": "0 (source)", "OpenCV LSD 4.10": "49.9/38.8/56.5/54.8 MB"}
    rows, ours = [], None
    for name in CANDIDATES:
        m = measure(name, ids, joint=not cfg.quick)
        _, t12 = timed(lambda: core.solve(core.parse_project(project(
            [CANDIDATES[name](big, "p12", (2000.0, 1500.0))], {"p12": (4000, 3000)}, [2000.0, 1500.0], False))))
        rss = memory_24mp(ids[0]) if name.startswith("ours") and not cfg.quick else float("nan")
        rows.append(_cells(name, m, f"{t12:.2f} s", "-" if rss != rss else f"{rss:.0f} MB", zip_added[name]))
        ours = ours or m
    lensed = []
    for lens_ids in (core.lens_photos(ids), ids[::18] if not cfg.quick else ids[::3]):
        m = measure_with_lens(ids, lens_ids, joint=not cfg.quick)
        lensed.append(m)
        rows.append(_cells(f"ours, the body's lens from {m['lens_photos']} York photos first", m, "-", "-", "0 (source)"))
    rep.table(HEAD, rows, caption=f"York Urban, {len(ids)} photos from their pixels alone (CPU seconds of one thread, "
                                  "medians; 12 MP: one York photo upscaled to 4000 x 3000)")
    rep.text(f"zip added: the extension's zips for linux-x64 / windows-x64 / macos-x64 / macos-arm64 carry scipy's "
             f"wheels today (72.9 / 77.8 / 38.7 / 58.3 MB); ours adds none. The issue's per-photo target (median at most "
             f"2 %) is not reached from one photo alone: York's lens is a barrel, which the per-photo pinhole solve "
             f"cannot hold. The joint solve of all {ours['n']} photos took {fmt(ours.get('joint_s', float('nan')))} s CPU.")
    rep.text(_lens_text(lensed))
    _chessboard_rows(rep)
    rep.point(f"Automatic lines on York ({ours['n']} photos, principal point known): median focal error "
              f"{ours['median']:.2f} %, {ours['within5']:.0f} % within 5 %, RMS(err/std) {ours['rms_z']:.2f}, "
              f"{len(ours['refused'])} refused; detect + solve {ours['all']:.2f} s CPU at 640 x 480")
    m = lensed[0]
    rep.point(f"Automatic lines on York, the camera's lens first from {m['lens_photos']} of its photos: median focal "
              f"error {m['median']:.2f} %, {m['within5']:.0f} % within 5 %, RMS(err/std) {m['rms_z']:.2f}, "
              f"{len(m['refused'])} refused")
    return rep


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    run(Config(quick=args.quick))


if __name__ == "__main__":
    main()
