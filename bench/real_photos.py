"""Section 4: real photos against someone else's calibration.

- OpenCV's 13 chessboard photos (``opencv-chessboard-left``): Trapeze from
  rectangles alone (the board's outer rectangle and five disjoint sub-grids,
  each a rectangle of known aspect and size, ``bench.datasets.CHESSBOARD_RECTANGLES``)
  in all 13 photos sharing one body, on the undistorted corners, against
  OpenCV's ``calibrateCamera`` from all 54 corners with its 5-coefficient
  distortion model (``reference_calibration.json``, ``default_5dist``).
  Expected: focal within 1 %, principal point within 5 px.
- The same 13 photos' RAW, distorted corners with the lens estimated (issue
  13): the rows and columns as lines, the prior ``distortion`` null; the std's
  honesty over subsets of four photos; and the shipped example
  (``examples/chessboard/``, four raw photos) rendered against the
  photometric floor of its photos (MAD of one photo warped exactly onto
  another: exposure and lighting, which no geometry removes).
- VGG's Merton College I (``vgg-merton-college-1``): the building's corner
  (the two derived rectangles sharing the edge of 3D points 21 and 143, as two
  adjacent faces of a cuboid) calibrates photo 001 alone; the derived
  rectangles seen in two or three photos tie all three photos together for a
  joint calibration. Against VGG's metric cameras (fitted per view: their own
  spread is about 2-3 % on f).

- York Urban (``york-urban-subset``, lines, issue 12): 8 photos of Manhattan
  scenes with hand-labelled segments of three vanishing-point families and one
  calibrated camera (f = 674.9 px). Each family of a photo is a lines set
  (x, y, z of that photo's own frame: the photos share no scene); each photo
  alone with the principal point known, each alone with it free, and all 8
  jointly, one body, principal point free.

All pixels are converted to the project's convention (+0.5 px for the first
two datasets, -0.5 px for York Urban's MATLAB pixels) before anything is compared.
"""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from trapeze import core
from trapeze.core.camera import distortion
from trapeze.core import scene as texturing
from . import baselines

from . import datasets as ds
from .common import Config, Report, Skipped, fmt, pyplot, savefig
from .peers import opencv_calibrate


def _k_row(name, K, ref_K, rms=None, std=None, seconds=None):
    df = 100 * (K[0, 0] / ref_K[0, 0] - 1)
    dpp = float(np.hypot(K[0, 2] - ref_K[0, 2], K[1, 2] - ref_K[1, 2]))
    return [name, fmt(K[0, 0], 5), fmt(K[1, 1], 5), fmt(K[0, 2], 4), fmt(K[1, 2], 4), f"{df:+.2f}", fmt(dpp),
            fmt(rms) if rms is not None else "–", fmt(std) if std is not None else "–",
            fmt(1e3 * seconds) if seconds is not None else "–"]


K_HEAD = ["method", "fu", "fv", "u0", "v0", "Δf %", "Δpp px", "rms px", "std fu px", "ms"]


def _solve(project, **kw):
    t = time.perf_counter()
    r = core.solve(project, **kw)
    return r, time.perf_counter() - t


# --------------------------------------------------------------------------- chessboard


def chessboard(cfg: Config, rep: Report) -> dict:
    ref = ds.chessboard_reference("default_5dist")
    rows, out = [], {}
    variants = [
        ("Trapeze, 6 rectangles, square pixels", dict()),
        ("Trapeze, 6 rectangles, aspect free", dict(aspect=None)),
        ("Trapeze, outer rectangle only", dict(rectangles=ds.CHESSBOARD_RECTANGLES[:1])),
    ]
    for name, kw in variants:
        r, sec = _solve(ds.chessboard_project(**kw))
        p = r.photos["01"]
        rows.append(_k_row(name, p.K, ref.K, r.rms_px, p.std["fu"], sec))
        out[name] = p.K
    lin, sec = _solve(ds.chessboard_project(), refine=False)
    rows.append(_k_row("paper's linear, 6 rectangles", lin.photos["01"].K, ref.K, lin.rms_px, None, sec))
    out["linear"] = lin.photos["01"].K
    # OpenCV on the same 24 corners, and on all 54 (pinhole, undistorted corners)
    pts = ds.chessboard_corners("undistorted")
    pids = ds.chessboard_photo_ids()
    obj = ds.chessboard_object_points()
    project = ds.chessboard_project()
    X = np.vstack([obj[s.id] for s in project.shapes])
    t = time.perf_counter()
    K_cv, rms_cv = opencv_calibrate([X] * len(pids), [np.vstack([s.marked_points(p)[1] for s in project.shapes]) for p in pids],
                                    ds.CB_SIZE)
    rows.append(_k_row("OpenCV calibrateCamera, same 24 corners (pinhole)", K_cv, ref.K, rms_cv, None,
                       time.perf_counter() - t))
    Xall = np.array([[c * ds.CB_SQUARE_M, r * ds.CB_SQUARE_M, 0.0] for r in range(ds.CB_ROWS) for c in range(ds.CB_COLS)])
    t = time.perf_counter()
    K_all, rms_all = opencv_calibrate([Xall] * len(pids), [pts[p] for p in pids], ds.CB_SIZE)
    rows.append(_k_row("OpenCV calibrateCamera, all 54 corners (pinhole)", K_all, ref.K, rms_all, None,
                       time.perf_counter() - t))
    raw, sec = _solve(ds.chessboard_project(corners="raw"))
    rows.append(_k_row("Trapeze on the raw (distorted) corners", raw.photos["01"].K, ref.K, raw.rms_px,
                       raw.photos["01"].std["fu"], sec))
    out["raw"] = raw.photos["01"].K
    rows.append(["reference: OpenCV default_5dist, 54 corners", fmt(ref.K[0, 0], 5), fmt(ref.K[1, 1], 5),
                 fmt(ref.K[0, 2], 4), fmt(ref.K[1, 2], 4), "0", "0", fmt(ref.rms), "–", "–"])
    rep.table(K_HEAD, rows, caption="Chessboard, 13 photos, one shared body (pixels: project convention)")
    main = out["Trapeze, 6 rectangles, square pixels"]
    df = 100 * (main[0, 0] / ref.K[0, 0] - 1)
    dpp = float(np.hypot(*(main[:2, 2] - ref.K[:2, 2])))
    rep.text(
        f"Trapeze from rectangles alone: focal {df:+.2f} % and principal point {dpp:.1f} px from OpenCV's "
        f"54-corner calibration (expected within 1 % and 5 px: {'met' if abs(df) < 1 and dpp < 5 else '**missed**'}). "
        "Solved as a pinhole camera (no `distortion` prior), the raw corners put its focal "
        f"{100 * (out['raw'][0, 0] / ref.K[0, 0] - 1):+.1f} % off (OpenCV's own pinhole fit to the raw corners "
        "is biased the same way, f about 554-558: `pinhole_no_dist_on_raw_corners`): give such photos "
        "`distortion: null` (below: the lens estimated)."
    )
    rep.point(
        f"Chessboard (13 photos, rectangles only, undistorted corners): focal {df:+.2f} %, principal point "
        f"{dpp:.1f} px from OpenCV's 54-corner reference (expected ±1 %, 5 px: "
        f"{'met' if abs(df) < 1 and dpp < 5 else '**missed**'}); on the raw, distorted corners "
        f"{100 * (out['raw'][0, 0] / ref.K[0, 0] - 1):+.1f} % as a pinhole camera."
    )
    _chessboard_plot(cfg, rep, project)
    return out


def _chessboard_plot(cfg, rep, project):
    """Photo 01 (undistorted with the reference's model; an OpenCV sample image) with the rectangles used."""
    try:
        import cv2
    except ImportError:
        return

    ref = ds.chessboard_reference("default_5dist")
    K_cv = ref.K.copy()
    K_cv[:2, 2] -= 0.5
    img = cv2.imread(os.path.join(ds.dataset_dir(ds.CHESSBOARD), "images", "left01.jpg"), cv2.IMREAD_GRAYSCALE)
    img = cv2.undistort(img, K_cv, ref.dist)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    ax.imshow(img, cmap="gray", extent=(0, img.shape[1], img.shape[0], 0))
    for s in project.shapes:
        uv = core.trapezium_to_cyclic(s.marked_points("01")[1])
        uv = np.vstack([uv, uv[:1]])
        ax.plot(uv[:, 0], uv[:, 1], "-", lw=1.2, label=s.id)
    ax.set_axis_off()
    ax.legend(fontsize=6, loc="lower right")
    ax.set_title("left01 (undistorted): the six rectangles of known aspect")
    rep.plot(savefig(fig, cfg, "chessboard_rectangles.png"), "the six chessboard rectangles on photo 01", cfg.out_dir)
    # The plot shows an OpenCV sample image: its licence goes beside it (the data rules).
    import shutil

    shutil.copyfile(os.path.join(ds.dataset_dir(ds.CHESSBOARD), "LICENSE-opencv-debian-copyright.txt"),
                    os.path.join(cfg.plot_dir, "LICENSE-opencv.txt"))
    rep.text("The photo in this plot is OpenCV's sample `left01.jpg` (Apache-2.0 / BSD-3-Clause; licence in "
             "`docs/bench/LICENSE-opencv.txt`). The Merton photos are not reproduced anywhere here.")


def chessboard_lens(cfg: Config, rep: Report) -> None:
    """The raw, distorted corners with the lens estimated (issue 13), the std's honesty, and the example's
    renders against the photometric floor of its photos."""
    import cv2  # late import: the bench extra, OpenCV's undistortion is the reference's own

    ref = ds.chessboard_reference("default_5dist")
    K_cv = ref.K.copy()
    K_cv[:2, 2] -= ds.HALF_PIXEL
    r, sec = _solve(ds.chessboard_project(corners="raw", grid_lines=True))
    p = r.photos["01"]
    ours, theirs = [], []
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    for pid, uv in ds.chessboard_corners("raw").items():
        q = r.photos[pid]
        ours.append(uv - distortion.undistort_pixels(uv, q.K, q.distortion.k1, q.distortion.k2))
        und = cv2.undistortPointsIter((uv - ds.HALF_PIXEL).reshape(-1, 1, 2), K_cv, ref.dist, None, K_cv, criteria)
        theirs.append(uv - (und.reshape(-1, 2) + ds.HALF_PIXEL))
    ours, theirs = np.vstack(ours), np.vstack(theirs)
    gap = np.linalg.norm(ours - theirs, axis=1)
    disp = np.linalg.norm(theirs, axis=1)
    df = 100 * (p.K[0, 0] / ref.K[0, 0] - 1)
    rep.text(
        "**The raw, distorted corners with the lens estimated** (issue 13; "
        "`bench.datasets.chessboard_project(corners=\"raw\", grid_lines=True)`: the 13 photos, the six rectangles "
        "plus the board's rows and columns as two lines sets along the outer rectangle's edges, the rectangles' "
        "corners left out of the lines so that no corner is counted twice, the prior `distortion` null): "
        f"f {p.K[0, 0]:.2f} ± {p.std['fu']:.2f} px against OpenCV's {ref.K[0, 0]:.2f} ({df:+.2f} %), principal "
        f"point ({p.K[0, 2]:.2f}, {p.K[1, 2]:.2f}) against ({ref.K[0, 2]:.2f}, {ref.K[1, 2]:.2f}) "
        f"({np.hypot(*(p.K[:2, 2] - ref.K[:2, 2])):.2f} px), k1 {p.distortion.k1:.4f} ± {p.std['k1']:.4f}, "
        f"k2 {p.distortion.k2:.3f} ± {p.std['k2']:.3f} against OpenCV's five coefficients (k1 {ref.dist[0]:.3f}, "
        f"k2 {ref.dist[1]:.3f}, k3 {ref.dist[4]:.3f}, small tangential terms: the two models trade k2 against k3). "
        f"The displacement each model predicts at the {len(disp)} observed corners (raw minus undistorted): "
        f"OpenCV's reaches {disp.max():.1f} px (mean {disp.mean():.1f} px); Trapeze's differs from it by "
        f"{np.sqrt(np.mean(gap ** 2)):.2f} px RMS, {gap.max():.2f} px at most. RMS residual {r.rms_px:.2f} px; "
        f"{sec:.1f} s."
    )
    # Is the std honest? Two disjoint sets of four photos each (the example's three rectangles, rows and columns):
    # their focal lengths differ by (f_A - f_B) / sqrt(std_A^2 + std_B^2), which is about N(0, 1) when the stds are
    # right, whatever reference one trusts. OpenCV's own calibrateCameraExtended std on the same pairs (all 54
    # corners, k1, k2 with and without k3) says whether the over-dispersion is Trapeze's or the data's.
    rng = np.random.default_rng(0)
    ids = ds.chessboard_photo_ids()
    pairs = [tuple(sorted(x) for x in np.split(rng.permutation(ids)[:8], 2)) for _ in range(cfg.n(12, 3))]
    z, z_ref = [], []
    for pair in pairs:
        f_std = []
        for sub in pair:
            rs = core.solve(ds.chessboard_project(corners="raw", grid_lines=True, photos=sub,
                                                  rectangles=ds.CHESSBOARD_EXAMPLE_RECTANGLES))
            f_std.append((rs.photos[sub[0]].K[0, 0], rs.photos[sub[0]].std["fu"]))
            z_ref.append((f_std[-1][0] - ref.K[0, 0]) / f_std[-1][1])
        (fa, sa), (fb, sb) = f_std
        z.append((fa - fb) / np.hypot(sa, sb))
    z, z_ref = np.array(z), np.array(z_ref)
    z_cv = {name: _opencv_pair_z(cv2, pairs, flags) for name, flags in (
        ("k1, k2", cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST),
        ("k1, k2, k3", cv2.CALIB_ZERO_TANGENT_DIST))}
    rms_z = float(np.sqrt(np.mean(z ** 2)))
    rep.text(
        f"Honesty of the std of f: over {len(z)} pairs of disjoint sets of four photos, (f_A - f_B) / "
        f"sqrt(std_A² + std_B²) has RMS {rms_z:.2f} (an honest std gives about 1; against OpenCV's 13-photo f, "
        f"(f - f_ref) / std has RMS {np.sqrt(np.mean(z_ref ** 2)):.2f}). OpenCV's own std "
        "(calibrateCameraExtended, all 54 corners of each photo) on the same pairs: "
        + ", ".join(f"RMS {v:.2f} with {k}" for k, v in z_cv.items())
        + ". Both report stds about that many times too small on these photos: the corners' errors are not "
        "independent pixel noise (a board that is not quite flat or printed true, the detector's bias at each "
        "corner), which neither solver's noise model holds; a k3 does not change it. A Trapeze std is the "
        "spread that independent marking errors of the residuals' size would give."
    )
    rep.point(
        f"Chessboard, raw corners with the lens estimated (13 photos, rows and columns as lines): focal {df:+.2f} %, "
        f"k1 {p.distortion.k1:.3f}; its displacement within {np.sqrt(np.mean(gap ** 2)):.2f} px RMS of OpenCV's; "
        f"the std of f {rms_z:.1f} times too small between disjoint four-photo sets "
        f"(OpenCV's own {z_cv['k1, k2']:.1f} times on the same sets)."
    )
    _chessboard_floor(cfg, rep, cv2, ref, K_cv)


def _opencv_pair_z(cv2, pairs, flags) -> float:
    """RMS of (f_A - f_B) / sqrt(std_A² + std_B²) of OpenCV's calibrateCameraExtended on each pair of photo sets
    (all 54 raw corners of each photo, OpenCV's pixel convention), with the model `flags`."""
    raw = ds.chessboard_corners("raw")
    board = np.zeros((54, 3), np.float32)
    for r in range(6):
        for c in range(9):
            board[ds.chessboard_corner_index(c, r)] = (c * ds.CB_SQUARE_M, r * ds.CB_SQUARE_M, 0.0)

    def focal(sub):
        pts = [(raw[p] - ds.HALF_PIXEL).astype(np.float32).reshape(-1, 1, 2) for p in sub]
        out = cv2.calibrateCameraExtended([board] * len(sub), pts, ds.CB_SIZE, None, None, flags=flags)
        return out[1][0, 0], float(out[5].ravel()[0])

    z = []
    for a, b in pairs:
        (fa, sa), (fb, sb) = focal(a), focal(b)
        z.append((fa - fb) / np.hypot(sa, sb))
    return float(np.sqrt(np.mean(np.square(z))))


def _board_mask(uv_outer_cv, size):
    """The board's outer rectangle of inner corners (the example's mesh) in one photo, eroded by 2 px."""
    import cv2  # late import: the bench extra

    m = np.zeros((size[1], size[0]), np.uint8)
    cv2.fillConvexPoly(m, np.round(uv_outer_cv * 16).astype(np.int32), 1, shift=4)
    return texturing.erode(m.astype(bool), 2)


def _chessboard_floor(cfg, rep, cv2, ref, K_cv) -> None:
    """MAD(photo X, photo Y warped onto X) over the board: the best any geometry can do with a texture from Y."""
    photos = ds.CHESSBOARD_EXAMPLE_PHOTOS
    und = {}
    for pid in photos:
        img = cv2.imread(os.path.join(ds.dataset_dir(ds.CHESSBOARD), "images", f"left{pid}.jpg"), cv2.IMREAD_GRAYSCALE)
        und[pid] = cv2.undistort(img, K_cv, ref.dist).astype(float)
    corners = {pid: uv - ds.HALF_PIXEL for pid, uv in ds.chessboard_corners("undistorted").items()}
    outer = [ds.chessboard_corner_index(c, r) for c, r in ((0, 0), (8, 0), (8, 5), (0, 5))]
    floor = {}
    for x in photos:
        mask = _board_mask(corners[x][outer], ds.CB_SIZE)
        for y in photos:
            H, _ = cv2.findHomography(corners[x], corners[y])  # X's pixels -> Y's, the board plane
            warped = cv2.warpPerspective(und[y], H, ds.CB_SIZE, flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP)
            floor[x, y] = float(np.abs(und[x] - warped)[mask].mean())
    renders, face_photos = _example_renders()
    rows = []
    for x in photos:
        row = [x] + [fmt(floor[x, y]) if x != y else "0" for y in photos]
        if renders is not None:
            c = renders[x]
            row += [fmt(c.mad_255), "–" if not c.align_tiles else f"{c.align_median_px:.2f} / {c.align_p95_px:.2f}"]
        rows.append(row)
    head = ["photo X"] + [f"texture from {y}" for y in photos]
    if renders is not None:
        head += ["example's render MAD", "alignment px (median / 95 %)"]
        sources = "; ".join(f"{sid} from {', '.join(sorted(set(p for p in v if p)))}" for sid, v in face_photos.items())
    rep.table(head, rows, caption="Chessboard example: photometric floor, MAD /255 of photo X and photo Y "
                                  "warped onto it over the board (both undistorted with OpenCV's calibration)")
    rep.text(
        "The floor is the best any geometry can do with a texture from Y: the board-plane homography from "
        "OpenCV's undistorted corners puts every square where X shows it, and what is left is exposure and "
        "lighting, which differ between the photos and across the board. The example's build (`make demo`) "
        f"textures each rectangle from one photo ({sources}), so compare each render with the column of the "
        "photo that textures most of the board: the renders' MAD sits at that floor while their textures are a "
        "fraction of a pixel from the photos (the alignment, `core.image.alignment`, over the pixels textured from the other "
        "photos; 06 shows its own texture almost everywhere, so it has no such tiles). A MAD of 6/255 is out of "
        "reach for these photos whatever the geometry."
        if renders is not None else
        "The floor is the best any geometry can do with a texture from Y: what is left is exposure and lighting, "
        "which differ between the photos and across the board (the example's renders: `make demo`, needs bpy)."
    )


def _example_renders():
    """The shipped chessboard example built and rendered (needs bpy): (photo id -> its PhotoCheck, shape id ->
    the photo of each face), or (None, None) without bpy."""
    from trapeze.cli.build import import_bpy

    if import_bpy() is None:
        return None, None
    from trapeze.addon import batch  # late import: the add-on side needs bpy, which only this table uses

    project = os.path.join(ds.REPO, "examples", "chessboard", "project.json")
    with tempfile.TemporaryDirectory() as tmp:
        rep = batch.build_project(project, os.path.join(tmp, "chessboard.blend"), render_dir=tmp)
    return {c.photo: c for c in rep.renders}, rep.face_photos


# --------------------------------------------------------------------------- Merton


def _with(project, **camera):
    d = core.project_to_dict(project)
    for c in d["cameras"]:
        c.update(camera)
    return core.parse_project(d)


def merton(cfg: Config, rep: Report) -> dict:
    ref = ds.merton_reference()
    K1 = ref["001"].K
    rows, out = [], {}
    box = ds.merton_box_project()
    for name, project, kw in [
        ("Trapeze, cuboid, pp free", box, {}),
        ("Trapeze, cuboid, pp at centre", _with(box, principal_point="center"), {}),
    ]:
        r, sec = _solve(project, **kw)
        rows.append(_k_row(name, r.photos["001"].K, K1, r.rms_px, r.photos["001"].std["fu"], sec))
        out[name] = r.photos["001"].K
    try:
        lin, sec = _solve(box, refine=False)
        rows.append(_k_row("paper's linear, cuboid, pp free", lin.photos["001"].K, K1, lin.rms_px, None, sec))
    except core.TrapezeError as e:
        rows.append(["paper's linear, cuboid, pp free", f"failed: {e}"] + ["–"] * 8)
    marks = box.shapes[0].marks["001"]
    t = time.perf_counter()
    K_fspy, _ = baselines.two_vp_from_box(marks, ds.MERTON_SIZE)
    rows.append(_k_row("fSpy (2 VPs, pp at centre)", K_fspy, K1, None, None, time.perf_counter() - t))
    # The same marks with the corner's actual angles (from VGG's 3D points) instead of 90°.
    d = core.project_to_dict(box)
    labels = ds.merton_box_labels()
    p3d = np.loadtxt(f"{ds.dataset_dir(ds.MERTON)}/3D/p3d")
    X = {lab: p3d[pid] for lab, pid in labels.items()}
    a, b, c = X["100"] - X["000"], X["010"] - X["000"], X["001"] - X["000"]

    def ang(u, v):
        return float(np.degrees(np.arccos(u @ v / np.linalg.norm(u) / np.linalg.norm(v))))

    angles = {"ab": ang(a, b), "bc": ang(b, c), "ca": ang(c, a)}
    d["shapes"][0]["known"]["angles_deg"] = angles
    r, sec = _solve(core.parse_project(d))
    rows.append(_k_row("Trapeze, the corner's measured angles, pp free", r.photos["001"].K, K1, r.rms_px,
                       r.photos["001"].std["fu"], sec))
    out["measured angles"] = r.photos["001"].K
    rows.append(["reference: VGG view 001", fmt(K1[0, 0], 5), fmt(K1[1, 1], 5), fmt(K1[0, 2], 4), fmt(K1[1, 2], 4),
                 "0", "0", "–", "–", "–"])
    rep.table(K_HEAD, rows, caption="Merton College, photo 001 from the building's corner alone (six corners)")
    fr = out["Trapeze, cuboid, pp free"]
    rep.text(
        "The building's corner is not a cuboid: VGG's 3D points of its six corners make angles "
        + ", ".join(f"{k} {v:.2f}°" for k, v in angles.items())
        + ", and the faces close to within about 2 %. Six corners of one box in one photo give exactly the "
        "three right angles the focal length and principal point need, with one coordinate to spare, so "
        f"the 2.5° error goes straight into the camera: focal {100 * (fr[0, 0] / K1[0, 0] - 1):+.1f} %, "
        f"principal point {np.hypot(*(fr[:2, 2] - K1[:2, 2])):.0f} px off with the principal point free "
        "(**a loss, caused by the data, not the solver**: with the measured angles the same marks give "
        f"{100 * (out['measured angles'][0, 0] / K1[0, 0] - 1):+.1f} %). With the principal point at the "
        f"centre (76 px from VGG's) the focal is {100 * (out['Trapeze, cuboid, pp at centre'][0, 0] / K1[0, 0] - 1):+.1f} % off."
    )

    # --- joint
    Km = ds.merton_mean_K()
    rows = []
    joint = {}
    for name, project in [
        ("rectangles in 2-3 photos + corner, pp free", ds.merton_joint_project()),
        ("rectangles in 2-3 photos, pp free", ds.merton_joint_project(include_box=False)),
        ("rectangles in 2-3 photos + corner, pp at centre", _with(ds.merton_joint_project(), principal_point="center")),
    ]:
        try:
            r, sec = _solve(project)
        except core.TrapezeError as e:
            rows.append([name, f"failed: {e}"] + ["–"] * 9)
            continue
        joint[name] = r
        K = r.photos["001"].K
        rel = ds.relative_pose_errors(r.photos)
        rows.append([name, len(project.shapes), fmt(K[0, 0], 5), fmt(K[0, 2], 4), fmt(K[1, 2], 4),
                     f"{100 * (K[0, 0] / Km[0, 0] - 1):+.2f}", fmt(np.hypot(*(K[:2, 2] - Km[:2, 2]))),
                     " / ".join(fmt(e[0], 2) for e in rel.values()), " / ".join(fmt(e[1], 2) for e in rel.values()),
                     fmt(r.rms_px), fmt(1e3 * sec)])
    rep.table(
        ["joint solve (3 photos, one body, square pixels)", "shapes", "f", "u0", "v0", "Δf % vs VGG mean",
         "Δpp px vs VGG mean", "rotation error ° (001-002 / 001-003 / 002-003)", "baseline direction error °",
         "rms px", "ms"],
        rows,
        caption=f"Merton College, all three photos jointly; VGG's mean K (square pixels): f {Km[0, 0]:.1f}, "
        f"pp ({Km[0, 2]:.1f}, {Km[1, 2]:.1f}); VGG's per-view f " + ", ".join(
            f"{v} {ref[v].K[0, 0]:.0f}" for v in ds.MERTON_VIEWS),
    )
    # --- the replica: ideal shapes projected by VGG's cameras, no noise
    replica, K_true, _ = ds.merton_replica_project()
    try:
        r, sec = _solve(replica)
        K = r.photos["001"].K
        rel = ds.relative_pose_errors(r.photos)
        out["replica"] = (r.rms_px, K[0, 0] / K_true[0, 0] - 1)
        rep.table(
            ["noise-free replica", "f", "true f", "u0", "v0", "true pp", "rms px", "rotation error °", "ms"],
            [["Trapeze", fmt(K[0, 0], 5), fmt(K_true[0, 0], 5), fmt(K[0, 2], 4), fmt(K[1, 2], 4),
              f"({K_true[0, 2]:.1f}, {K_true[1, 2]:.1f})", fmt(r.rms_px),
              " / ".join(fmt(e[0], 2) for e in rel.values()), fmt(1e3 * sec)]],
            caption="The joint project with every mark replaced by an exact projection of ideal shapes "
            "through VGG's poses and one square-pixel K (`bench.datasets.merton_replica_project`): "
            "a correct solver returns rms 0 and the true K",
        )
        exact = r.rms_px < 1e-6 and abs(K[0, 0] / K_true[0, 0] - 1) < 1e-6
        out["replica_exact"] = exact
        if exact:
            rep.text(
                "The replica is recovered exactly (rms "
                f"{r.rms_px:.1e} px, K and relative rotations to rounding): what separates the joint solves "
                "above from VGG is the data's, not the solver's — derived \"rectangles\" whose corners are off "
                "a true rectangle by up to 2.8° and 2.6 % out of plane in VGG's own 3D points, a corner that is "
                "not a cuboid, and a camera VGG fitted per view with fy/fx = 0.98-1.0 against Trapeze's one "
                "square-pixel body. (This replica found a placement bug, fixed since: rectangles seen by two "
                "photos of different rigid clusters kept a guessed size in the bundle, over-constraining it: "
                "rms 3.2 px and f +5.7 % on these exact marks.)"
            )
        else:
            warn = sum(1 for w in r.warnings if "seen from one place only" in w)
            rep.text(
                f"**Where Trapeze loses (a solver bug).** On exact, noise-free marks the joint solve ends at rms "
                f"{r.rms_px:.2f} px with the focal {100 * (K[0, 0] / K_true[0, 0] - 1):+.1f} % off ({warn} shapes "
                "reported as \"seen from one place only\"): a correct solver returns rms 0 and the true K here, "
                "so the joint real-data solves above are off by more than the data's own errors."
            )
    except core.TrapezeError as e:
        rep.text(f"noise-free replica: failed ({e})")
    jn = joint.get("rectangles in 2-3 photos + corner, pp free")
    if jn is not None:
        Kj = jn.photos["001"].K
        rel = ds.relative_pose_errors(jn.photos)
        rep.point(
            f"Merton, photo 001 from the building's corner alone: focal {100 * (fr[0, 0] / K1[0, 0] - 1):+.1f} % "
            f"with the principal point free (**loses**: the corner is not a cuboid, bc = {angles['bc']:.1f}°), "
            f"{100 * (out['Trapeze, cuboid, pp at centre'][0, 0] / K1[0, 0] - 1):+.1f} % with it at the centre, "
            f"{100 * (out['measured angles'][0, 0] / K1[0, 0] - 1):+.1f} % given the measured angles. Joint, 3 photos: "
            f"focal {100 * (Kj[0, 0] / Km[0, 0] - 1):+.1f} % vs VGG's mean, principal point "
            f"{np.hypot(*(Kj[:2, 2] - Km[:2, 2])):.0f} px off, relative rotations off by up to "
            f"{max(e[0] for e in rel.values()):.1f}°; "
            + ("a noise-free replica is recovered exactly." if out.get("replica_exact") else
               (f"**a solver bug**: a noise-free replica ends at rms {out['replica'][0]:.2f} px, focal "
                f"{100 * out['replica'][1]:+.1f} %." if "replica" in out else "**the noise-free replica fails**."))
        )
    _merton_plot(cfg, rep, box, joint)
    return out


def _merton_plot(cfg, rep, box, joint):
    """Marks and reprojections in photo 001's pixel frame (no photo: VGG's images stay out of the repository)."""
    name = "rectangles in 2-3 photos + corner, pp free"
    if name not in joint:
        return
    r = joint[name]
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for ax, v in zip(axes, ds.MERTON_VIEWS):
        proj = ds.merton_joint_project()
        for s in proj.shapes:
            if v not in s.marks:
                continue
            m = s.marked_points(v)[1]
            res = np.array(list(r.shapes[s.id].residuals_px[v].values()))  # in the same (label) order
            ax.plot(m[:, 0], m[:, 1], "k.", ms=3)
            ax.quiver(m[:, 0], m[:, 1], res[:, 0], res[:, 1], angles="xy", scale_units="xy", scale=0.1, color="tab:red", width=0.003)
        ax.set_xlim(0, 1024)
        ax.set_ylim(768, 0)
        ax.set_aspect("equal")
        ax.set_title(f"view {v}: marks and residuals x10 (rms {r.photos[v].rms_px:.1f} px)")
    fig.suptitle("Merton College, joint solve: reprojection residuals (the photos themselves are not reproduced)")
    fig.tight_layout()
    rep.plot(savefig(fig, cfg, "merton_residuals.png"), "Merton joint solve residuals", cfg.out_dir)


def york(cfg: Config, rep: Report) -> dict:
    """York Urban: lines alone, photo by photo and jointly, against the calibrated camera."""
    ref = ds.york_reference()
    rows, out = [], {}
    for pid in ds.york_ids():
        n = sum(len(v) for sh in ds.york_project([pid]).shapes for v in sh.marks.values())
        for name, pp in (("pp known", ref[:2, 2]), ("pp free", None)):
            try:
                r, sec = _solve(ds.york_project([pid], principal_point=pp))
            except core.TrapezeError as e:
                rows.append([f"{pid}, {n} segments, {name}", f"failed: {e}"] + ["–"] * 8)
                continue
            ph = r.photos[pid]
            out[(pid, name)] = ph.K
            rows.append(_k_row(f"{pid}, {n} segments, {name}", ph.K, ref, r.rms_px, ph.std["fu"], sec))
    joint = ds.york_project()
    r, sec = _solve(joint)
    ph = r.photos[ds.york_ids()[0]]
    n = sum(len(v) for sh in joint.shapes for v in sh.marks.values())
    rows.append(_k_row(f"all 8 jointly, one body, {n} segments, pp free", ph.K, ref, r.rms_px, ph.std["fu"], sec))
    rows.append(["reference: York Urban's calibration", fmt(ref[0, 0], 5), fmt(ref[1, 1], 5), fmt(ref[0, 2], 4),
                 fmt(ref[1, 2], 4), "0", "0", "–", "–", "–"])
    rep.table(K_HEAD, rows, caption="York Urban: the labelled segments as lines sets (zero skew, square pixels)")
    alone = np.array([out[k][0, 0] for k in out if k[1] == "pp known"])
    spread = 100 * (alone / ref[0, 0] - 1)
    rep.text(
        f"Photo by photo with the principal point known the focal length lands within {np.abs(spread).max():.1f} % "
        f"of the calibration (RMS {np.sqrt(np.mean(spread**2)):.1f} %), though each photo's std is 2-4 px (0.3-0.5 %): "
        "the labelled segments' errors are not independent pixel noise (hand-labelled end points, no lens "
        "distortion model, Manhattan directions 86.7-89.9° apart in the reference itself, NOTES.md), so a "
        "single photo's std understates its error. Jointly the eight photos share one body and their "
        f"systematic errors average: focal {100 * (ph.K[0, 0] / ref[0, 0] - 1):+.2f} %, principal point "
        f"{np.hypot(*(ph.K[:2, 2] - ref[:2, 2])):.1f} px off with the principal point free."
    )
    rep.point(f"York Urban (lines only): all 8 photos jointly, principal point free: focal "
              f"{100 * (ph.K[0, 0] / ref[0, 0] - 1):+.2f} %, principal point {np.hypot(*(ph.K[:2, 2] - ref[:2, 2])):.1f} px "
              f"from the calibration; photo by photo with it known, within {np.abs(spread).max():.1f} %.")
    return out


def run(cfg: Config) -> Report:
    # Both datasets or nothing: a page with one of them "skipped" would replace
    # the committed measurements of a machine that had the data.
    for name in (ds.CHESSBOARD, ds.MERTON):
        ok, why = ds.available(name)
        if not ok:
            raise Skipped(why)
    rep = Report("real", "4. Real photos")
    rep.text(__doc__.split("\n\n", 1)[1])
    chessboard(cfg, rep)
    chessboard_lens(cfg, rep)
    merton(cfg, rep)
    if ds.available(ds.YORK)[0]:
        york(cfg, rep)
    return rep
