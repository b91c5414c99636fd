"""Section 8: sub-pixel snapping (core/image/snap.py, `trapeze snap`).

Marks are moved from the true corners by up to 2.5 px (a seeded random
direction and distance, like a careful click), snapped, and compared with
the truth:

- Rendered boxes: cuboids drawn with numpy (three grey levels for the three
  faces seen, exact 8 x 8 supersampled anti-aliasing, so the true projection
  of every corner is known exactly), with and without image noise. Each seen
  corner is a Y (three edges meet: three faces, or two faces and the outline)
  or an L (two outline edges).
- Lines: points of segments marked along the rendered boxes' edges, pushed
  up to 2 px off them, snapped back across (core.image.snap.snap_line_points);
  and a line whose middle point lies next to a short parallel texture edge
  or a crossing shadow edge (render_distracted_edge), or a 25 px segment
  that ends there, which lands on the true edge or stays.
- The shipped synthetic example's Cycles renders (examples/synthetic/images:
  boxes under a random colour field on a checkered ground, some corners
  hidden behind the other box), against the exact projections of truth.json.
- OpenCV's 13 left chessboard photos (raw JPEG, lens distortion and all)
  against OpenCV's own sub-pixel corners (findChessboardCorners +
  cornerSubPix, window 5), which are a measurement, not the truth.
- York Urban's labelled segments on its 54 shared photos (subset and
  training split), snapped as they are and moved like clicks, against the
  database's calibrated camera: each photo's focal length with the principal
  point known, and all photos' camera jointly.

Then the solver's focal error before and after snapping the same moved marks
(the snapped marks weighted by their covariances, and for comparison with
the weights ignored), and the speed of one snap.
"""

from __future__ import annotations

import copy
import json
import math
import os
import re
import time

import numpy as np

from trapeze import core
from trapeze.core.image import snap, snap_lines
from trapeze.core.base.conventions import BOX_LABELS, MARK_COV_FIELD
from trapeze.core.camera import Camera
from trapeze.core.model.project_model import BOX_FACES
from trapeze.core.image.snap_project import corner_neighbours, snap_project
from devkit.synthetic import box_edges, look_at

from . import datasets as ds
from .common import REPO, Config, Report, Skipped, fmt, median, rms

#: How far a simulated click lands from the corner (px, at most; uniform in the disc).
CLICK_ERROR_PX = 2.5
SIZE = (640, 480)
BOX_GREYS = (0.85, 0.35, 0.6)  # the three faces seen, lightest first
BACKGROUND = 0.1


def project_points(K, R, t, X) -> np.ndarray:
    """Pixels (N x 2) of world points X (N x 3) through the pinhole camera K [R | t]."""
    return Camera(K, R, t).project(X)


# --------------------------------------------------------------------------- rendering


def render_polygons(size, polygons, background=BACKGROUND, supersample=8) -> np.ndarray:
    """A grey image (H, W) of convex polygons ((N, 2) pixels, grey) over a background, anti-aliased.

    Each of the supersample^2 samples of a pixel takes the value of the last
    polygon that covers it and the pixel is their mean: exact area coverage
    (to 1 / supersample^2), and no background bleeding between two polygons
    that share an edge (painting coverage-blended polygons one over another
    would leave a seam of background along it, biasing the edge).
    """
    W, H = size
    img = np.full((H, W), float(background))
    pts_all = np.concatenate([np.asarray(p, float) for p, _ in polygons])
    j0, j1 = max(int(np.floor(pts_all[:, 0].min())) - 1, 0), min(int(np.ceil(pts_all[:, 0].max())) + 1, W)
    i0, i1 = max(int(np.floor(pts_all[:, 1].min())) - 1, 0), min(int(np.ceil(pts_all[:, 1].max())) + 1, H)
    if j1 <= j0 or i1 <= i0:
        return img
    us = j0 + (np.arange((j1 - j0) * supersample) + 0.5) / supersample
    vs = i0 + (np.arange((i1 - i0) * supersample) + 0.5) / supersample
    U, V = np.meshgrid(us, vs)
    val = np.full(U.shape, float(background))
    for pts, grey in polygons:
        pts = np.asarray(pts, float)
        area2 = np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1])
        if area2 < 0:
            pts = pts[::-1]
        inside = np.ones(U.shape, bool)
        for k in range(len(pts)):
            p, q = pts[k], pts[(k + 1) % len(pts)]
            inside &= (q[0] - p[0]) * (V - p[1]) - (q[1] - p[1]) * (U - p[0]) >= 0
        val[inside] = grey
    img[i0:i1, j0:j1] = val.reshape(i1 - i0, supersample, j1 - j0, supersample).mean(axis=(1, 3))
    return img


def render_distracted_edge(rng, distractor: str, size=(160, 120), noise=0.0, supersample=8):
    """A straight edge (grey 0.75 on 0.25) with a distraction next to one point of a line marked on it.

    `distractor` "texture": a short stripe parallel to the edge, 2-4 px off it on either side, 8-14 px long and
    of a darker or lighter grey than what it lies on (its edge nearer the true one as strong as that or
    stronger); "crossing": a second edge crossing the true one at 25-90 degrees within 3 px (along) of the
    point, the grey of one side of it scaled by 0.5-0.8 (a shadow's boundary). Exact area coverage by
    supersampling. Returns (image, a point of the true edge, its unit normal, the line's three points: the
    distracted one first, then two 25 px either side of it, each 0-2 px off the edge)."""
    W, H = size
    centre = np.array([W / 2, H / 2]) + rng.uniform(-5, 5, 2)
    angle = rng.uniform(0, math.pi)
    t = np.array([math.cos(angle), math.sin(angle)])
    n = np.array([-t[1], t[0]])
    us = (np.arange(W * supersample) + 0.5) / supersample
    vs = (np.arange(H * supersample) + 0.5) / supersample
    U, V = np.meshgrid(us, vs)
    across = (U - centre[0]) * n[0] + (V - centre[1]) * n[1]
    along = (U - centre[0]) * t[0] + (V - centre[1]) * t[1]
    val = np.where(across >= 0, 0.75, 0.25)
    point_along = rng.uniform(-3, 3)
    if distractor == "texture":
        side = rng.choice([-1.0, 1.0])
        gap, width, length = rng.uniform(2.0, 3.5), rng.uniform(2.0, 4.0), rng.uniform(10.0, 16.0)
        grey = (0.75 - rng.uniform(0.5, 0.7)) if side > 0 else (0.25 + rng.uniform(0.5, 0.7))
        o = side * across
        stripe = (o >= gap) & (o <= gap + width) & (np.abs(along - point_along - rng.uniform(-3, 3)) <= length / 2)
        val = np.where(stripe, grey, val)
    elif distractor == "crossing":
        a = rng.choice([-1.0, 1.0]) * math.radians(rng.uniform(20, 90))
        c = np.array([math.cos(angle + a), math.sin(angle + a)])  # the crossing edge's direction
        cn = np.array([-c[1], c[0]])
        x0 = centre + (point_along + rng.uniform(-3, 3)) * t
        val = np.where((U - x0[0]) * cn[0] + (V - x0[1]) * cn[1] >= 0, val * rng.uniform(0.3, 0.7), val)
    else:
        raise ValueError(distractor)
    img = val.reshape(H, supersample, W, supersample).mean(axis=(1, 3))
    if noise:
        img = img + rng.normal(0.0, noise, img.shape)
    points = [centre + (point_along + s) * t + rng.uniform(-2, 2) * n for s in (0.0, -25.0, 25.0)]
    return img, centre, n, points


class BoxView:
    """One photo of a cuboid: the image, the camera, and every seen corner's true pixel and junction kind."""

    def __init__(self, K, R, t, lengths, noise=0.0, seed=0, size=SIZE):
        self.K, self.R, self.t, self.size, self.lengths = K, R, t, size, tuple(lengths)
        edges = box_edges(lengths, (90.0, 90.0, 90.0))
        X = {lab: np.array([int(c) for c in lab], float) @ edges for lab in BOX_LABELS}
        centre_cam = -R.T @ t
        box_centre = sum(X.values()) / 8
        seen_faces = []
        for face in BOX_FACES.values():
            P = np.array([X[lab] for lab in face])
            normal = np.cross(P[1] - P[0], P[3] - P[0])
            if normal @ (P.mean(0) - box_centre) < 0:
                normal = -normal
            if normal @ (centre_cam - P.mean(0)) > 1e-9:
                seen_faces.append(face)
        uv = {lab: project_points(K, R, t, X[lab][None])[0] for lab in BOX_LABELS}
        # One grey a seen face (at most three are seen), in BOX_FACES's order.
        polys = [([uv[lab] for lab in face], BOX_GREYS[k % 3]) for k, face in enumerate(seen_faces)]
        self.image = render_polygons(size, polys)
        if noise:
            self.image = self.image + np.random.default_rng(seed).normal(0.0, noise, self.image.shape)
        self.noise = noise
        counts = {lab: sum(lab in face for face in seen_faces) for lab in BOX_LABELS}
        self.corners = {lab: uv[lab] for lab in BOX_LABELS if counts[lab] > 0}
        # 3 faces or 2 faces (plus the outline): three edges meet (Y); 1 face: two outline edges (L).
        self.kind = {lab: ("Y" if counts[lab] >= 2 else "L") for lab in self.corners}

    def project_dict(self, marks: dict) -> dict:
        """A one-photo project of this box with the given marks (label -> (u, v)); principal point at the centre."""
        return {
            "format": "trapeze.project", "version": 1, "units": "m",
            "photos": [{"id": "photo", "size": list(self.size), "camera": "camera"}],
            "cameras": [{"id": "camera", "skew": 0.0, "aspect": 1.0, "principal_point": "center", "focal_px": None}],
            "shapes": [{"id": "box", "kind": "parallelepiped",
                        "known": {"angles_deg": {"ab": 90, "bc": 90, "ca": 90}, "lengths": {"a": self.lengths[0]},
                                  "ratios": {}},
                        "marks": {"photo": {lab: [float(u), float(v)] for lab, (u, v) in marks.items()}}}],
        }


def box_views(noise=0.0, n=6) -> list[BoxView]:
    """`n` seeded photos of a 1.6 x 1.0 x 0.8 cuboid from around and above, f = 700 px, principal point centred."""
    W, H = SIZE
    K = np.array([[700.0, 0.0, W / 2], [0.0, 700.0, H / 2], [0.0, 0.0, 1.0]])
    lengths = (1.6, 1.0, 0.8)
    centre = np.array([0.8, 0.5, 0.4])
    views = []
    for k in range(n):
        rng = np.random.default_rng(100 + k)
        az = math.radians(20 + 55 * k + rng.uniform(-10, 10))
        el = math.radians(rng.uniform(20, 40))
        dist = rng.uniform(4.0, 5.5)
        eye = centre + dist * np.array([math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el)])
        R, t = look_at(eye, centre + rng.uniform(-0.1, 0.1, 3), roll_deg=rng.uniform(-8, 8))
        views.append(BoxView(K, R, t, lengths, noise=noise, seed=k))
    return views


def click_near(rng, uv) -> np.ndarray:
    """A click up to CLICK_ERROR_PX from uv, uniform over the disc."""
    a = rng.uniform(0, 2 * math.pi)
    r = CLICK_ERROR_PX * math.sqrt(rng.uniform())
    return np.asarray(uv, float) + r * np.array([math.cos(a), math.sin(a)])


def read_image(path: str) -> np.ndarray:
    from PIL import Image  # late import: Pillow reads the photos; only this section needs it

    with Image.open(path) as im:
        return np.asarray(im.convert("L" if im.mode in ("L", "1") else "RGB"), dtype=np.float64)


# --------------------------------------------------------------------------- measurements


def _errors(image, truths: dict, rng, trials: int):
    """(errors px, chi2 of each error under its covariance, notes of marks kept, the kept clicks' errors px) over
    `trials` clicks per corner."""
    errs, chi2, notes, kept = [], [], [], []
    for _ in range(trials):
        for T in truths.values():
            click = click_near(rng, T)
            r = snap.snap_corner(image, click)
            if r.ok:
                e = r.uv - T
                errs.append(float(np.hypot(*e)))
                chi2.append(float(e @ np.linalg.solve(r.cov, e)))
            else:
                notes.append(r.note)
                kept.append(float(np.hypot(*(click - T))))
    return np.array(errs), np.array(chi2), notes, kept


def boxes(cfg: Config, rep: Report) -> None:
    trials = cfg.n(20, 3)
    rows = []
    for noise in (0.0, 0.01, 0.03):
        rng = np.random.default_rng(7)
        for kind in ("Y", "L"):
            errs, chi2, notes = [], [], []
            for view in box_views(noise=noise):
                truths = {lab: uv for lab, uv in view.corners.items() if view.kind[lab] == kind}
                e, c, n, _ = _errors(view.image, truths, rng, trials)
                errs += list(e)
                chi2 += list(c)
                notes += n
            errs = np.array(errs)
            rows.append([f"{noise:g}", kind, len(errs) + len(notes), len(notes), rms(errs),
                         float(np.percentile(errs, 95)), float(errs.max()), float(np.mean(chi2) / 2)])
    rep.table(["noise (of contrast 0.25-0.75)", "junction", "snaps", "kept", "RMS error px", "95 % px", "max px",
               "mean χ²/2"], rows,
              caption=f"Rendered boxes: 6 photos, every seen corner, {trials} clicks each up to {CLICK_ERROR_PX} px off")
    rep.text("χ²/2 is the mean of eᵀ C⁻¹ e / 2 over the snapped marks (error e, reported covariance C): "
             "1 when the covariance is right, above 1 when it is too small.")
    worst = max(r[6] for r in rows if r[0] == "0")
    rep.point(f"snapping, rendered boxes: noise-free Y and L corners within {worst:.2f} px of the truth after clicks "
              f"up to {CLICK_ERROR_PX} px off")


def lines(cfg: Config, rep: Report) -> None:
    """Points of lines marked along the rendered boxes' edges, pushed off them, snapped back across."""
    trials = cfg.n(5, 1)
    rows = []
    for noise in (0.0, 0.01, 0.03):
        rng = np.random.default_rng(9)
        errs, chi2, kept = [], [], 0
        for view in box_views(noise=noise):
            faces = [f for f in BOX_FACES.values() if all(lab in view.corners for lab in f)]
            edges = {tuple(sorted((f[k], f[(k + 1) % 4]))) for f in faces for k in range(4)}
            for a_lab, b_lab in sorted(edges):
                a, b = view.corners[a_lab], view.corners[b_lab]
                if np.linalg.norm(b - a) < 30:  # too short for three points between the corners' windows
                    continue
                d = (b - a) / np.linalg.norm(b - a)
                n = np.array([-d[1], d[0]])
                for _ in range(trials):
                    pts = [a + f * (b - a) + rng.uniform(-2, 2) * n for f in (0.3, 0.5, 0.7)]
                    for r in snap.snap_line_points(view.image, pts):
                        kept += _tally_across(r, a, n, errs, chi2)
        rows.append(_lines_row("the boxes' edges", noise, np.array(errs), chi2, kept))
    distracted = {"texture": "beside a texture's edge", "crossing": "by a crossing edge"}
    for name, what in distracted.items():
        for noise in (0.0, 0.02):
            rows.append(_lines_row(what, noise, *_distracted(name, noise, cfg.n(100, 20))))
    # A segment that ends by the distraction (its other end 25 px along), with and without the crowded slices left
    # out and the check for a second edge.
    short = {name: [_distracted(name, noise, cfg.n(100, 20), points=2) for noise in (0.0, 0.02)] for name in distracted}
    checks = snap_lines._second_edge, snap_lines.LINE_CROWDED_RATIO
    try:
        snap_lines._second_edge, snap_lines.LINE_CROWDED_RATIO = (lambda *args: None), math.inf
        blind = [_distracted("texture", noise, cfg.n(100, 20), points=2) for noise in (0.0, 0.02)]
    finally:
        snap_lines._second_edge, snap_lines.LINE_CROWDED_RATIO = checks

    def pooled(runs):  # (points snapped, kept, RMS px, max px, mean chi2) over both noise levels
        e, c = np.concatenate([r[0] for r in runs]), np.concatenate([r[1] for r in runs])
        return len(e), sum(r[2] for r in runs), rms(e), float(e.max()), float(np.mean(c))

    rep.table(["edges", "noise", "points", "kept", "RMS across px", "95 % px", "max px", "mean χ² across"], rows,
              caption=f"Lines: three points on each seen edge of the 6 rendered boxes (30 px or longer), pushed up to "
                      f"2 px off it, {trials} times each, snapped back onto it (core.image.snap.snap_line_points); and a "
                      f"line's point by a distraction ({cfg.n(100, 20)} images each)")
    rep.text("The error is the distance across the edge (a line's residual); along it a point stays where it was. "
             "χ² across is e² over what the image claims across (nᵀ C n less the floor every snapped line point "
             f"gets for real photos, core.image.snap.LINE_MODEL_SIGMA_PX = {snap.LINE_MODEL_SIGMA_PX:g} px, measured on "
             "York Urban below): 1 when it is right. The distractions (bench.snapping.render_distracted_edge): a "
             "stripe 10-16 px long parallel to the edge, 2-3.5 px off it, at least as strong as the edge; or a "
             "shadow's edge crossing it at 20-90 degrees within 3 px of the point, which is the middle one of the "
             "line's three (the others 25 px either side). A line is fitted as one straight edge from its first "
             "point to its last (core.image.snap, `_piece_edge`), all its points together; a slice with a second edge "
             "beside its own is left out, and the line stays where a second parallel edge is in reach. A 25 px "
             "segment that ends at the distracted point is harder: "
             + "; ".join(f"{distracted[name]} {n} snapped and {k} kept, {r:.3f} px RMS, max {m:.2f} px, mean χ² "
                         f"{c:.2f}" for name, (n, k, r, m, c) in ((nm, pooled(runs)) for nm, runs in short.items()))
             + "; with the crowded slices kept and no check for a second edge, the texture-distracted ones' "
             + "{0} snapped and {1} kept, {2:.3f} px RMS, max {3:.2f} px, mean χ² {4:.2f}.".format(*pooled(blind)))
    blind_chi2 = pooled(blind)[4]
    rep.point(f"snapping, lines: points up to 2 px off a rendered edge land {rows[0][4]:.3f} px RMS across it "
              f"(noise-free), {rows[2][4]:.3f} px at noise 0.03; beside a texture's edge "
              f"{rows[3][3] + rows[4][3]} of {rows[3][2] + rows[4][2]} stay, the others within "
              f"{max(rows[3][6], rows[4][6]):.2f} px (a segment ending there without the checks for a second "
              f"edge: mean χ² {blind_chi2:.2f})")


def _distracted(name: str, noise: float, trials: int, points: int = 3):
    """(errors across px, chi2 across, kept) of the distracted point of `trials` render_distracted_edge images, its
    line of the first `points` of the image's three (2: a 25 px segment from the distracted point)."""
    rng = np.random.default_rng(5)
    errs, chi2, kept = [], [], 0
    for _ in range(trials):
        img, on_edge, normal, pts = render_distracted_edge(rng, name, noise=noise)
        kept += _tally_across(snap.snap_line_points(img, pts[:points])[0], on_edge, normal, errs, chi2)
    return np.array(errs), np.array(chi2), kept


def _tally_across(r, on_edge, normal, errs: list, chi2: list) -> int:
    """Add a line point's snap `r` to `errs` (its distance across the edge through `on_edge` with unit `normal`)
    and `chi2` (that distance squared over the image's claim across: the covariance across less the real photos'
    floor, core.image.snap.LINE_MODEL_SIGMA_PX); 1 when it was kept instead, else 0."""
    if not r.ok:
        return 1
    e = float(normal @ (r.uv - on_edge))
    errs.append(abs(e))
    chi2.append(e * e / (float(normal @ r.cov @ normal) - snap.LINE_MODEL_SIGMA_PX**2))
    return 0


def _lines_row(what: str, noise: float, errs: np.ndarray, chi2, kept: int) -> list:
    """A row of the lines table: points, kept, RMS, 95 %, max across (px) and mean chi2."""
    return [what, f"{noise:g}", len(errs) + kept, kept, rms(errs),
            float(np.percentile(errs, 95)) if len(errs) else math.nan,
            float(errs.max()) if len(errs) else math.nan, float(np.mean(chi2))]


def hidden_by(X, camera_centre, box_corners: dict) -> bool:
    """Whether the box of `box_corners` (label -> world point, O + i a + j b + k c) is in front of the world point
    X as seen from `camera_centre`: the segment between them passes through the box."""
    O = np.asarray(box_corners["000"], float)
    A = np.column_stack([np.asarray(box_corners[lab], float) - O for lab in ("100", "010", "001")])
    c0, c1 = np.linalg.solve(A, np.asarray(camera_centre, float) - O), np.linalg.solve(A, np.asarray(X, float) - O)
    lo, hi = 0.0, 1.0 - 1e-9  # along the segment, camera (0) to X (1): where it is inside every slab
    for k in range(3):
        d = c1[k] - c0[k]
        if abs(d) < 1e-12:
            if not 0.0 <= c0[k] <= 1.0:
                return False
            continue
        lo, hi = max(lo, min(-c0[k] / d, (1 - c0[k]) / d)), min(hi, max(-c0[k] / d, (1 - c0[k]) / d))
    return lo < hi


def example_corners():
    """The synthetic example's marked corners: per (photo, shape), its image, the shape's kind, and per label the
    true projection and whether the other box hides it (from truth.json)."""
    base = os.path.join(REPO, "examples", "synthetic")
    with open(os.path.join(base, "truth.json"), encoding="utf-8") as f:
        truth = json.load(f)
    project = core.load_project(os.path.join(base, "project.json"))
    out = []
    for photo in project.photos:
        P = truth["photos"][photo.id]
        K, R, t = (np.array(P[k], float) for k in ("K", "R", "t"))
        image = snap.as_image(read_image(project.image_path(photo)))
        for shape in project.shapes:
            if photo.id not in shape.marks:
                continue
            others = [s for s in project.shapes if s.id != shape.id and s.kind == "parallelepiped"]
            corners = {}
            for lab in shape.marked_points(photo.id)[0]:
                X = np.array(truth["shapes"][shape.id]["corners"][lab], float)
                hidden = any(hidden_by(X, -R.T @ t, truth["shapes"][o.id]["corners"]) for o in others)
                corners[lab] = (project_points(K, R, t, X[None])[0], hidden)
            out.append((photo.id, shape, image, corners))
    return out


def example_snaps(trials: int, seed: int, shape_aware: bool = True):
    """Every marked corner of the synthetic example clicked `trials` times (the shape's other corners clicked too),
    snapped: a list of (hidden, true uv, click, SnapResult)."""
    rng = np.random.default_rng(seed)
    out = []
    for _, shape, image, corners in example_corners():
        for _ in range(trials):
            clicks = {lab: click_near(rng, uv) for lab, (uv, _) in corners.items()}
            for lab, (uv, hidden) in corners.items():
                neighbours = corner_neighbours(shape.kind, lab, clicks) if shape_aware else None
                out.append((hidden, uv, clicks[lab], snap.snap_corner(image, clicks[lab], neighbours=neighbours or None)))
    return out


def example_renders(cfg: Config, rep: Report) -> None:
    trials = cfg.n(10, 2)
    rows, reasons, summary = [], {}, None
    for name, aware in (("shape-aware (the shape's other marks give its edges)", True),
                        ("generic (the window round the click alone)", False)):
        snaps = example_snaps(trials, 11, aware)
        visible = [(uv, c, r) for hidden, uv, c, r in snaps if not hidden]
        errs = np.array([float(np.hypot(*(r.uv - uv))) for uv, _, r in visible if r.ok])
        # Never worse: a snapped mark no farther from the truth than its click, give or take 3 of its std.
        worse = sum(1 for uv, c, r in visible if r.ok and np.hypot(*(r.uv - uv)) > np.hypot(*(c - uv)) + 3 * r.sigma_px)
        hidden_kept = sum(1 for hidden, _, _, r in snaps if hidden and not r.ok)
        n_hidden = sum(1 for hidden, *_ in snaps if hidden)
        rows.append([name, len(visible), len(errs), rms(errs), float(np.percentile(errs, 95)), float(errs.max()), worse,
                     f"{hidden_kept} of {n_hidden}"])
        if aware:
            summary = (len(visible), len(errs), rms(errs), float(errs.max()), hidden_kept, n_hidden)
            for _, _, r in visible:
                if not r.ok:
                    key = r.note.split(" (")[0] if "away" not in r.note else "the nearest corner is too far"
                    reasons[key] = reasons.get(key, 0) + 1
    n_corners = len({(pid, shape.id, lab) for pid, shape, _, corners in example_corners() for lab in corners})
    rep.table(["snapping", "visible clicks", "snapped", "RMS error px", "95 % px", "max px",
               "worse than the click (by 3 std)", "hidden kept"], rows,
              caption=f"The synthetic example's Cycles renders: {n_corners} marked corners, {trials} clicks each "
                      f"(up to {CLICK_ERROR_PX} px off; every corner of the shape clicked)")
    rep.text("Visible clicks kept, by reason: "
             + "; ".join(f"{k}: {v}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1]))
             + ". These renders are hard on purpose: a saturated random colour field on every face (emission: two "
               "faces meeting at an edge differ only by the field, so a box's own edges between two of its faces "
               "hardly show, and a Y of three faces has no edge to see), a checkered ground whose lines meet the "
               "boxes' bottom edges, Cycles' 1.5 px filter, and corners of the long box hidden behind the tall one "
               "(hidden: the other box is in front of the corner, from truth.json). The shape-aware snap fits each "
               "edge toward a neighbouring mark along a strip up to 40 % of the way (core.image.snap, `neighbours`) and "
               "moves a corner only where two or more of those edges are clear straight edges from the corner on; "
               "a hidden corner's edges start further out, behind what hides it, and it stays where clicked.")
    rep.point(f"snapping, the synthetic example's Cycles renders (shape-aware): {summary[1]} of {summary[0]} clicks on "
              f"visible corners snapped, {summary[2]:.3f} px RMS from the true projections (max {summary[3]:.2f} px); "
              f"{summary[4]} of {summary[5]} clicks on hidden corners kept where clicked")


def chessboard(cfg: Config, rep: Report) -> None:
    raw = ds.chessboard_corners("raw")
    rng = np.random.default_rng(3)
    trials = cfg.n(3, 1)
    rows, all_err, all_notes, all_kept = [], [], [], []
    for pid in ds.chessboard_photo_ids():
        image = read_image(os.path.join(ds.dataset_dir(ds.CHESSBOARD), "images", f"left{pid}.jpg"))
        e, _, n, kept = _errors(image, dict(enumerate(raw[pid])), rng, trials)
        all_err += list(e)
        all_notes += n
        all_kept += kept
        rows.append([pid, len(e) + len(n), len(n), rms(e), float(e.max()) if len(e) else None, rms(list(e) + kept)])
    everything = rms(all_err + all_kept)
    rows.append(["all", len(all_err) + len(all_notes), len(all_notes), rms(all_err), float(np.max(all_err)),
                 everything])
    rep.table(["photo", "snaps", "kept", "RMS px", "max px", "RMS of every mark px"], rows,
              caption=f"OpenCV's chessboards: all 54 corners of each photo, {trials} clicks each, against OpenCV's "
                      "cornerSubPix corners")
    rep.text("RMS px and max px are of the snapped marks; the RMS of every mark counts the kept ones too, where they "
             "were clicked. The board's outermost inner corners, whose arms run one square and meet its white "
             "margin, snap as the others do: each arm of the check along the edges ends where its edge does "
             "(core.image.snap, `_arm`), and an X's line is fitted through both its arms.")
    rep.point(f"snapping, OpenCV chessboards: clicks up to {CLICK_ERROR_PX} px off snap to {rms(all_err):.3f} px RMS "
              f"of OpenCV's sub-pixel corners ({len(all_notes)} of {len(all_err) + len(all_notes)} kept; "
              f"{everything:.3f} px RMS over every mark, the kept ones where clicked)")


# --------------------------------------------------------------------------- York Urban's labelled segments


#: How far (px, at most, uniform) the York clicks' row moves each labelled end across its line.
YORK_CLICK_PX = 2.0


def york_available() -> tuple[bool, str]:
    """(True, "") when both York Urban folders are there, else (False, why)."""
    for name in (ds.YORK, ds.YORK_TRAIN):
        ok, why = ds.available(name)
        if not ok:
            return False, why
    return True, ""


def york_moved(project, rng, px: float):
    """`project` with every line's points moved across the line by up to `px` (uniform, each on its own), kept in
    the photo (a click on a labelled segment)."""
    out = copy.deepcopy(project)
    for shape in out.shapes:
        for lines in shape.marks.values():
            for i, line in enumerate(lines):
                d = (line[-1] - line[0]) / np.linalg.norm(line[-1] - line[0])
                moved = line + rng.uniform(-px, px, (len(line), 1)) * np.array([-d[1], d[0]])
                lines[i] = np.clip(moved, 0.0, ds.YORK_SIZE)
    return out


def york_snaps(click_px: float = 0.0, seed: int = 1, datasets=(ds.YORK, ds.YORK_TRAIN)):
    """Every shared York photo's labelled segments (of `datasets`) as one project a photo (principal point known),
    as labelled or moved by up to `click_px` across (:func:`york_moved`), and the same snapped (`trapeze snap`'s
    snap_project): {photo: (marks, snapped, the snaps)}."""
    pp = ds.york_reference()[:2, 2]
    rng = np.random.default_rng(seed)
    out = {}
    for pid in ds.york_ids(datasets):
        project = ds.york_project([pid], principal_point=pp)
        if click_px:
            project = york_moved(project, rng, click_px)
        snapped, snaps = snap_project(project, {pid: read_image(ds.york_image_path(pid))})
        out[pid] = (project, snapped, snaps)
    return out


def york_focal_errors(projects: dict) -> dict:
    """{photo: |f / f_true - 1| in %} of each photo's own solve (NaN when refused)."""
    f_true = ds.york_reference()[0, 0]
    return {pid: 100 * abs(_focal(p, pid) / f_true - 1) for pid, p in projects.items()}


def york_joint(projects: dict):
    """One project of every photo's (a dict of one-photo projects), one camera, its principal point free."""
    docs = [core.project_to_dict(p) for p in projects.values()]
    camera = dict(docs[0]["cameras"][0], principal_point=None)
    doc = dict(docs[0], photos=[ph for d in docs for ph in d["photos"]], cameras=[camera],
               shapes=[sh for d in docs for sh in d["shapes"]])
    return core.parse_project(doc)


def york_joint_errors(project) -> tuple[float, float]:
    """(|f / f_true - 1| in %, principal point error px) of the joint solve."""
    K_true = ds.york_reference()
    K = next(iter(core.solve(project, uncertainty=False).photos.values())).K
    return 100 * abs(K[0, 0] / K_true[0, 0] - 1), float(np.hypot(*(K[:2, 2] - K_true[:2, 2])))


def york_snapped_scatter(runs: dict) -> tuple[float, int]:
    """The snapped lines' residuals over their claimed std, pooled over the photos of `runs` (york_snaps's), each
    photo solved from its snapped lines alone (1 when the covariances are right), and its degrees of freedom."""
    rss, dof = 0.0, 0
    for pid, (_, snapped, _) in runs.items():
        alone = copy.deepcopy(snapped)
        for shape in alone.shapes:
            covs = shape.extra.get(MARK_COV_FIELD, {}).get(pid, {})
            keep = [i for i in range(len(shape.marks[pid])) if f"{i + 1}.1" in covs]
            shape.extra[MARK_COV_FIELD] = {pid: {f"{k + 1}.{j + 1}": covs[f"{i + 1}.{j + 1}"]
                                                 for k, i in enumerate(keep) for j in range(len(shape.marks[pid][i]))}}
            shape.marks[pid] = [shape.marks[pid][i] for i in keep]
        alone.shapes[:] = [s for s in alone.shapes if len(s.marks[pid]) >= 2]
        try:
            result = core.solve(core.parse_project(core.project_to_dict(alone)), uncertainty=False)
        except core.TrapezeError:  # too few snapped lines left to solve the photo
            continue
        if result.sigma_residuals_px is not None:
            rss += result.sigma_residuals_px**2 * result.dof
            dof += result.dof
    return math.sqrt(rss / dof) if dof else math.nan, dof


def york(cfg: Config, rep: Report) -> None:
    rows, runs = [], {}
    for name, click_px in (("labelled", 0.0), (f"moved up to {YORK_CLICK_PX:g} px (clicks)", YORK_CLICK_PX)):
        runs[name] = york_snaps(click_px)
        rows += _york_rows(name, runs[name])
    labelled = runs["labelled"]
    before = york_focal_errors({pid: r[0] for pid, r in labelled.items()})
    after = york_focal_errors({pid: r[1] for pid, r in labelled.items()})
    changed = [(pid, before[pid], after[pid]) for pid in labelled if abs(after[pid] - before[pid]) > 0.005]
    kept: dict = {}
    for s in (s for r in labelled.values() for s in r[2] if s.label.endswith(".1") and not s.result.ok):
        key = re.sub(r" [\d.]+ px", " N px", s.result.note.split(" (")[0].split(":")[0])
        kept[key] = kept.get(key, 0) + 1
    scatter, dof = york_snapped_scatter(runs[rows[2][0]])
    rep.table(["marks", "", "photos", "median |Δf| %", "worse by > 1 point", "better by > 1 point", "lines snapped",
               "joint |Δf| %", "joint principal point error px"], rows,
              caption="York Urban's labelled segments on the 54 shared photos (york-urban-subset and york-urban-train): "
                      "each photo alone with the principal point known, and all jointly (one camera, principal point "
                      "free), before and after `trapeze snap`")
    rep.text("Against York Urban's calibrated camera (f = 674.9 px). Worse or better: a photo's own focal error "
             "after the snap against before, in percentage points. The labels are careful (their lines meet at their "
             "vanishing points to about 0.3 px, as snapped ones do): where a photo's sets have enough lines, its "
             "lines stay as marked unless snapping them at least halves their scatter about their vanishing points "
             "(core.image.snap_evidence), and snapped points are weighed against the clicks by how far the snap moved "
             "them. Labelled lines kept, by reason: "
             + "; ".join(f"{k}: {v}" for k, v in sorted(kept.items(), key=lambda kv: -kv[1]))
             + ". Photos whose answer changed: "
             + ("; ".join(f"{pid} {b:.2f} % -> {a:.2f} %" for pid, b, a in changed) or "none")
             + f". The clicks' rows move each labelled end across its line by up to {YORK_CLICK_PX:g} px (uniform, "
               "seeded) and snap the moved marks; solved from its snapped lines alone, each photo's residuals over "
               f"their claimed std are {scatter:.2f} (pooled over {dof} degrees of freedom; 1 when the covariances "
               "are right, below 1 conservative): the floor core.image.snap.LINE_MODEL_SIGMA_PX in every snapped line "
               "point's variance is this check's. Before issue 21 the snap took the labels from 1.81 % to 2.56 % "
               "median, 21 photos worse by more than a point (line ends onto the neighbouring edge of a thin band, "
               "each end on its own).")
    rep.point(f"snapping, York Urban's labelled segments (54 photos, principal point known): median focal error "
              f"{fmt(rows[0][3])} % as labelled, {fmt(rows[1][3])} % snapped, {rows[1][4]} photos worse by "
              f"more than a point; jointly the principal point {rows[0][8]:.2f} -> {rows[1][8]:.2f} px off; snapped "
              f"lines' residuals over their claimed std {scatter:.2f}")


def _york_rows(name: str, runs: dict) -> list:
    """The table's two rows for one kind of marks: as they are, and snapped."""
    before = york_focal_errors({pid: r[0] for pid, r in runs.items()})
    after = york_focal_errors({pid: r[1] for pid, r in runs.items()})
    d = np.array([after[pid] - before[pid] for pid in runs])
    lines = [s for r in runs.values() for s in r[2] if s.label.endswith(".1")]  # a line by its first point
    rows = []
    for snapped, errs in ((False, before), (True, after)):
        jf, jpp = york_joint_errors(york_joint({pid: r[int(snapped)] for pid, r in runs.items()}))
        what = "snapped" if snapped else "as " + name.split(" (")[0]
        rows.append([name, what, len(runs), median(list(errs.values())),
                     int(np.sum(d > 1)) if snapped else "", int(np.sum(d < -1)) if snapped else "",
                     f"{sum(s.result.ok for s in lines)} of {len(lines)}" if snapped else "", jf, jpp])
    return rows


def _snapped(doc: dict, images: dict):
    """The project of `doc` and the same project with its marks snapped on `images`."""
    project = core.parse_project(doc)
    return project, snap_project(project, images)[0]


def _unweighted(project):
    """The project with its marks' covariances dropped: the snapped marks solved as if clicked."""
    out = copy.deepcopy(project)
    for shape in out.shapes:
        shape.extra.pop(MARK_COV_FIELD, None)
    return out


def _focal(project, photo_id: str) -> float:
    """The solved focal length of a photo (NaN when the solve is refused)."""
    try:
        return core.solve(project, uncertainty=False).photos[photo_id].K[0, 0]
    except core.TrapezeError:
        return float("nan")


def focal(cfg: Config, rep: Report) -> None:
    rows = []
    trials = cfg.n(10, 2)
    for noise in (0.0, 0.01):
        before, after, plain = [], [], []
        for k, view in enumerate(box_views(noise=noise)):
            f_true = view.K[0, 0]
            for trial in range(trials):
                rng = np.random.default_rng(1000 * k + trial)
                marks = {lab: click_near(rng, uv) for lab, uv in view.corners.items()}
                project, snapped = _snapped(view.project_dict(marks), {"photo": view.image})
                before.append(_focal(project, "photo") / f_true - 1)
                after.append(_focal(snapped, "photo") / f_true - 1)
                plain.append(_focal(_unweighted(snapped), "photo") / f_true - 1)
        rows.append([f"rendered boxes, noise {noise:g}", f"{len(before)} solves, 1 photo, 6-7 corners",
                     _pct_median(before), _pct_median(after), _pct_median(plain), _pct_fail(before), _pct_fail(after)])
    # The shipped example: its Cycles renders, marks at the true projections moved like clicks.
    base = os.path.join(REPO, "examples", "synthetic")
    with open(os.path.join(base, "truth.json"), encoding="utf-8") as f:
        truth = json.load(f)
    with open(os.path.join(base, "project.json"), encoding="utf-8") as f:
        example = json.load(f)
    example_images = {p["id"]: read_image(os.path.join(base, p["image"])) for p in example["photos"]}
    f_true = truth["cameras"]["camera"]["K"][0][0]
    before, after, plain = [], [], []
    # 20 solves: the median of 5 moved by half a percent from one seed set to the next (most marks stay clicks).
    for trial in range(cfg.n(20, 1)):
        rng = np.random.default_rng(500 + trial)
        doc = json.loads(json.dumps(example))
        for shape in doc["shapes"]:
            for pid, marks in shape["marks"].items():
                P = truth["photos"][pid]
                K, R, t = (np.array(P[k], float) for k in ("K", "R", "t"))
                for lab in marks:
                    X = np.array(truth["shapes"][shape["id"]]["corners"][lab], float)
                    marks[lab] = [float(c) for c in click_near(rng, project_points(K, R, t, X[None])[0])]
        project, snapped = _snapped(doc, example_images)
        before.append(_focal(project, "front") / f_true - 1)
        after.append(_focal(snapped, "front") / f_true - 1)
        plain.append(_focal(_unweighted(snapped), "front") / f_true - 1)
    rows.append(["the synthetic example (Cycles renders)", f"{len(before)} solves, 3 photos, 2 boxes",
                 _pct_median(before), _pct_median(after), _pct_median(plain), _pct_fail(before), _pct_fail(after)])
    raw = ds.chessboard_corners("raw")
    ref_doc = ds.chessboard_project_dict(corners="raw")
    ref = core.solve(core.parse_project(ref_doc)).photos["01"]
    f_ref, f_ref_std = ref.K[0, 0], 100 * ref.std["fu"] / ref.K[0, 0]
    images = {pid: read_image(os.path.join(ds.dataset_dir(ds.CHESSBOARD), "images", f"left{pid}.jpg"))
              for pid in raw}
    before, after, plain = [], [], []
    for trial in range(cfg.n(5, 1)):
        rng = np.random.default_rng(trial)
        doc = json.loads(json.dumps(ref_doc))
        for shape in doc["shapes"]:
            for pid, pts in shape["marks"].items():
                shape["marks"][pid] = [[float(c) for c in click_near(rng, p)] for p in pts]
        project, snapped = _snapped(doc, images)
        before.append(_focal(project, "01") / f_ref - 1)
        after.append(_focal(snapped, "01") / f_ref - 1)
        plain.append(_focal(_unweighted(snapped), "01") / f_ref - 1)
    rows.append(["OpenCV chessboards (raw corners)", f"{len(before)} solves, 13 photos, 6 rectangles",
                 _pct_median(before), _pct_median(after), _pct_median(plain), _pct_fail(before), _pct_fail(after)])
    rep.table(["project", "solves", "median |Δf| before %", "median |Δf| after %", "after, unweighted %",
               "refused before", "refused after"],
              rows, caption=f"The solver's focal error with marks up to {CLICK_ERROR_PX} px off, before and after "
                            "`trapeze snap`'s snapping")
    rep.text("Rendered boxes: against the true f = 700 px (principal point known: at the centre). The synthetic "
             "example: against its true f = 672 px (principal point free). Chessboards: "
             "against the focal length the same solver gets from OpenCV's own raw corners (a pinhole fit of "
             "distorted corners, f about 555 px: the comparison isolates the marking error from the lens's; that fit "
             f"itself is known to {f_ref_std:.1f} % (its std: the lens's misfit, not the corners', dominates), so "
             "differences well under that are the weighting of a misfit, not the snap's error).")
    rep.point(f"snapping, focal error (median |Δf|, clicks up to {CLICK_ERROR_PX} px off): "
              + "; ".join(f"{r[0]} {fmt(r[2])} % before, {fmt(r[3])} % after" for r in rows))


def _pct_median(x) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return 100 * float(np.median(np.abs(x))) if x.size else float("nan")


def _pct_fail(x) -> str:
    x = np.asarray(x, float)
    return f"{int(np.sum(~np.isfinite(x)))} of {x.size}"


def speed(cfg: Config, rep: Report) -> None:
    view = box_views(noise=0.01, n=1)[0]
    rng = np.random.default_rng(5)
    clicks = [click_near(rng, uv) for uv in view.corners.values() for _ in range(cfg.n(30, 5))]
    rows = []
    for name, pixels in (("640 x 480 grey", view.image), ("640 x 480 RGB", np.repeat(view.image[:, :, None], 3, 2))):
        prepared = snap.as_image(pixels)  # once a photo, as the marking tool and `trapeze snap` do
        snap.snap_corner(prepared, clicks[0])  # warm up
        # CPU time of this process: on a machine shared with other work, wall time measures the others too
        t, wall = time.process_time(), time.perf_counter()
        for c in clicks:
            snap.snap_corner(prepared, c)
        rows.append([name, len(clicks), (time.process_time() - t) / len(clicks) * 1e3,
                     (time.perf_counter() - wall) / len(clicks) * 1e3])
    ms = rows[0][2]
    rep.table(["image", "marks", "ms a mark (CPU)", "ms a mark (wall)"], rows,
              caption="Speed of one snap (the image prepared once: core.image.snap.as_image)")
    rep.point(f"snapping speed: {ms:.2f} ms a mark (CPU time) on a 640 x 480 image")


def run(cfg: Config) -> Report:
    # The chessboards or nothing: a page without them would replace the
    # committed measurements of a machine that had the data.
    for ok, why in (ds.available(ds.CHESSBOARD), york_available()):
        if not ok:
            raise Skipped(why)
    rep = Report("snapping", "8. Sub-pixel snapping")
    rep.text(__doc__.split("\n\n", 1)[1])
    boxes(cfg, rep)
    lines(cfg, rep)
    example_renders(cfg, rep)
    chessboard(cfg, rep)
    york(cfg, rep)
    focal(cfg, rep)
    speed(cfg, rep)
    return rep
