"""Points on an edge: a marked line's points moved across onto the one straight edge they lie on
(:func:`snap_line_points`; the method in `snap`'s module docstring, the steps in :func:`_piece_edge`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..base.conventions import PIXEL_CENTRE
from .snap_base import (
    DEFAULT_MAX_MOVE_PX, DEFAULT_RADIUS_PX, EDGE_BAND_PX, EFFICIENCY_FACTOR, LONG_EDGE_ALIGN_DEG,
    LONG_EDGE_CENTROID_PX, LONG_EDGE_CORRELATION, MIN_CONTRAST, MIN_EDGE_STRENGTH, MODEL_SIGMA_PX,
    NOISE_DISAGREEMENT_SIGMAS, SnapImage, SnapResult, as_image, bilinear, gradients_and_tensors, kept_result,
    noise_variance)
from .snap_shape import robust_line, strip_tensors


# --------------------------------------------------------------------------- points on an edge


#: A marked line's edge is followed in slices across it, one a pixel along the line (or along each piece between
#: two of its points), leaving out LINE_END_PX round each marked point (a segment ends where other edges meet it:
#: a corner, a crossing, the next square of a chessboard), and reaching across as far as a point may move plus
#: LINE_ACROSS_MARGIN_PX (the search window).
LINE_END_PX = 3.0
LINE_ACROSS_MARGIN_PX = 1.5
#: A piece's edge is one straight line through at least LINE_MIN_SLICES of its slices and LINE_MIN_FRACTION of
#: them, scattering about it by at most LINE_MAX_SCATTER_PX (robust std): else it is not one straight edge there.
LINE_MIN_SLICES = 8
LINE_MIN_FRACTION = 0.6
LINE_MAX_SCATTER_PX = 0.5
#: A second edge in the window (:func:`_second_edge`): parallel to the one found, at least
#: LINE_PARALLEL_SEPARATION_PX from it, with LINE_PARALLEL_RATIO of its energy or more (LINE_FAINT_RATIO when it
#: lies nearer the marks), or a rise and a fall of the brightness in the same slices, the smaller LINE_BAND_RATIO
#: of the larger: the line lies on a thin band (a window frame, a mullion, a kerb), and which of its edges was
#: meant is not the snap's to guess.
LINE_PARALLEL_SEPARATION_PX = 1.5
LINE_PARALLEL_RATIO = 0.4
LINE_FAINT_RATIO = 0.1
LINE_BAND_RATIO = 0.25
#: A piece between two of a line's points, fitted on its own, must agree with the line's one straight fit within
#: this (px) plus NOISE_DISAGREEMENT_SIGMAS std of the two (:func:`_bends`), else the line is fitted piece by piece.
LINE_MAX_DISAGREEMENT_PX = 0.25
#: The error of a line's points about the camera model on a real photo, beyond what its image shows (px, across):
#: a lens's bend, an edge not quite straight or not quite parallel to its set, the edge's own profile. Measured
#: on the 54 York Urban photos of bench/snapping.py (the scatter of the snapped lines about their vanishing
#: points, 0.33 px, against the 0.12 px their images claimed); every snapped line point's variance includes it.
LINE_MODEL_SIGMA_PX = 0.3
#: The slices' positions across are sampled this finely (px).
_ACROSS_STEP_PX = 0.25


@dataclass(frozen=True)
class _PieceEdge:
    """The straight edge along one piece of a marked line, from p (s = 0) to q (s = length) along t, in offsets
    across it along n: y(s) = a + b (s - s_mean), a and b independent with variances var_a and var_b."""

    p: np.ndarray
    t: np.ndarray
    n: np.ndarray
    a: float
    b: float
    s_mean: float
    var_a: float
    var_b: float

    def foot(self, x: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        """Where the point x goes on the edge (across only), the variance of that place across, and the normal."""
        s = float(self.t @ (x - self.p))
        normal = (self.n - self.b * self.t) / math.hypot(1.0, self.b)
        on = self.p + self.s_mean * self.t + self.a * self.n  # a point of the edge
        return x - normal * float(normal @ (x - on)), self.var_a + (s - self.s_mean) ** 2 * self.var_b, normal

    def coefficients(self, x: np.ndarray) -> tuple[float, float]:
        """The weights of (a, b) in the edge's offset at the point x (for the points' joint covariance)."""
        return 1.0, float(self.t @ (x - self.p)) - self.s_mean


def snap_line_points(image, points, *, max_move_px: float = DEFAULT_MAX_MOVE_PX) -> list[SnapResult]:
    """Move the points of one marked line ((N, 2) pixels, N >= 2, in order along it) across onto the edge it lies on.

    The line's edge is fitted as one straight line from its first point to its last (its slices across,
    :func:`_piece_edge`), all its points together, and each point moves to its foot on it; a line of three or more
    points whose pieces between them part from that straight line (a lens's curve) is fitted piece by piece
    instead, each point to its foot on its pieces' edges (an inner point: the mean of its two pieces', which must
    agree). The line snaps as a whole or not at all: where it shows no single straight edge (none, or two parallel
    edges of a thin band within the window), where a point would move further than `max_move_px` or off the
    photo, every point stays, with a note saying why. The covariance across the edge
    is the fit's own (from the slices' scatter about it, never below the image noise's bound), scaled so that the
    points, which share their pieces' fits, are not counted as more independent than they are; along the edge a
    point is where it was clicked (a line's residual is its distance across), given 1 px^2 there.
    """
    image = as_image(image)
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(pts)):
        return [kept_result(p, "a point of the line is not a number: mark it again") for p in pts]
    n0, why = _line_normal(pts)
    if n0 is None:
        return [kept_result(p, why) for p in pts]
    if image.value_range <= 0.0:
        return [kept_result(p, "the image is blank: there is no edge to snap to") for p in pts]
    # Along the line (a line's points marked out of order still make one line): one straight edge from its first
    # point to its last, unless the line has more points and its pieces bend (a lens's curve): then each piece.
    order = np.argsort(pts @ np.array([-n0[1], n0[0]]), kind="stable")
    ordered = pts[order]
    whole, why = _piece_edge(image, ordered[0], ordered[-1], max_move_px, inner=ordered[1:-1])
    if whole is not None and not (len(pts) > 2 and _bends(image, ordered, whole, max_move_px)):
        snapped = _line_feet(image, ordered, [whole], [[0]] * len(pts), max_move_px)
    elif len(pts) == 2:
        return [kept_result(p, why.format(where="")) for p in pts]
    else:
        pieces = []
        for k in range(len(pts) - 1):
            edge, piece_why = _piece_edge(image, ordered[k], ordered[k + 1], max_move_px)
            if edge is None:  # (the whole line's reason where it had no straight edge, else this piece's)
                i, j = sorted((int(order[k]) + 1, int(order[k + 1]) + 1))
                where = f" between its points {i} and {j}"
                note = why.format(where="") if whole is None else piece_why.format(where=where)
                return [kept_result(p, note) for p in pts]
            pieces.append(edge)
        owners = [[k for k in (i - 1, i) if 0 <= k < len(pieces)] for i in range(len(pts))]
        snapped = _line_feet(image, ordered, pieces, owners, max_move_px)
    out = [snapped[0]] * len(pts)
    for k, r in zip(order, snapped):
        out[k] = r if r.ok else kept_result(pts[k], r.note)
    return out


def _bends(image: SnapImage, ordered: np.ndarray, whole, max_move_px: float) -> bool:
    """Whether the line's points leave its one straight edge `whole` (fitted from its first point to its last): a
    piece between two of them, long enough to fit on its own, whose edge parts from `whole` at one of its ends by
    more than LINE_MAX_DISAGREEMENT_PX and NOISE_DISAGREEMENT_SIGMAS std (a lens bends the line, or its points
    follow two edges)."""
    for k in range(len(ordered) - 1):
        piece, _ = _piece_edge(image, ordered[k], ordered[k + 1], max_move_px)
        if piece is None:
            continue
        for x in ordered[k:k + 2]:
            (f1, v1, n1), (f2, v2, _) = whole.foot(x), piece.foot(x)
            if abs(n1 @ (f1 - f2)) > LINE_MAX_DISAGREEMENT_PX + NOISE_DISAGREEMENT_SIGMAS * math.sqrt(v1 + v2):
                return True
    return False


def snap_line_point(image, points, index: int, *, max_move_px: float = DEFAULT_MAX_MOVE_PX) -> SnapResult:
    """Point `index` of a marked line through `points` snapped as :func:`snap_line_points` snaps the line (the
    marking tool, as one point of a line is placed: the others are left where they are)."""
    return snap_line_points(image, points, max_move_px=max_move_px)[index]


def _line_normal(pts: np.ndarray):
    """(the unit normal of the line through the points, None) or (None, why there is no line)."""
    if len(pts) < 2:
        return None, "a line needs two or more points: mark its other end"
    c = pts.mean(0)
    _, _, vt = np.linalg.svd(pts - c)
    direction = vt[0]
    if float(np.ptp((pts - c) @ direction)) < 2.0:
        return None, "the line's points are too close together to give its direction: mark them further apart"
    return np.array([-direction[1], direction[0]]), None


def _line_feet(image: SnapImage, pts: np.ndarray, pieces: list, owners: list, max_move_px: float) -> list[SnapResult]:
    """Every point of a line on its pieces' edges (point i on those of `owners[i]`, one or two: see
    snap_line_points), with covariances, or all of them kept."""
    H, W = image.shape
    feet, variances, normals = [], [], []
    rows = np.zeros((len(pts), 2 * len(pieces)))  # each point's offset as a combination of the pieces' (a, b)
    for i, x in enumerate(pts):
        own = owners[i]
        got = [pieces[k].foot(x) for k in own]
        if len(got) == 2:
            (f1, v1, n1), (f2, v2, n2) = got
            # On a real photo two pieces part by more than their fits say (a piece's edge is biased by its
            # polarity, LINE_MODEL_SIGMA_PX: a chessboard row's alternate): their parting is allowed that, and
            # goes into the point's variance as the evidence of their errors.
            gap = float(abs(n1 @ (f1 - f2)))
            if gap > NOISE_DISAGREEMENT_SIGMAS * math.sqrt(v1 + v2 + 2 * LINE_MODEL_SIGMA_PX**2):
                return [kept_result(p, f"the edge bends or breaks at its point {i + 1} (the pieces either side of it "
                                 f"place it {gap:.1f} px apart): add a point where it bends, or move this one")
                        for p in pts]
            w1, w2 = v2 / (v1 + v2), v1 / (v1 + v2)
            got = [(w1 * f1 + w2 * f2, v1 * v2 / (v1 + v2) + 0.25 * gap * gap, (n1 + n2) / np.linalg.norm(n1 + n2))]
            weights = (w1, w2)
        else:
            weights = (1.0,)
        foot, var, normal = got[0]
        for k, w in zip(own, weights):
            rows[i, 2 * k:2 * k + 2] = w * np.array(pieces[k].coefficients(x))
        feet.append(foot)
        variances.append(var)
        normals.append(normal)
    # The points share their pieces' fits: as independent marks (the solver's view) they would claim more than
    # the fits know. Their variances are scaled until the diagonal covers the joint covariance.
    piece_var = np.concatenate([[e.var_a, e.var_b] for e in pieces])
    joint = (rows * piece_var) @ rows.T
    d = 1.0 / np.sqrt(np.diag(joint))
    scale = max(1.0, float(np.linalg.eigvalsh(joint * np.outer(d, d))[-1]))
    out = []
    for x, foot, var, normal in zip(pts, feet, variances, normals):
        t = np.array([-normal[1], normal[0]])
        # A foot off the photo slides along the edge onto its border (along the edge a line's point carries no
        # information): a snapped mark is always in the photo.
        foot = _slid_inside(foot, t, W, H)
        moved = math.inf if foot is None else float(np.hypot(*(foot - x)))
        if foot is None:
            return [kept_result(p, "the line's edge runs off the photo at one of its ends: it stays as marked") for p in pts]
        if moved > max_move_px:
            return [kept_result(p, f"the line's edge is {moved:.1f} px from one of its points, more than the "
                             f"{max_move_px:g} px a snap may move: it stays as marked") for p in pts]
        cov = (scale * var + MODEL_SIGMA_PX**2 + LINE_MODEL_SIGMA_PX**2) * np.outer(normal, normal) + np.outer(t, t)
        out.append(SnapResult(uv=foot, cov=cov, moved_px=moved, ok=True))
    return out


def _slid_inside(x: np.ndarray, t: np.ndarray, W: int, H: int) -> np.ndarray | None:
    """x, or the point of the line through x along t nearest it inside [0, W] x [0, H] when that is at most
    LINE_END_PX away; None when there is none that near."""
    lo, hi = -LINE_END_PX, LINE_END_PX
    for c, size in ((0, W), (1, H)):
        if abs(t[c]) < 1e-12:
            if not 0.0 <= x[c] <= size:
                return None
            continue
        a, b = (0.0 - x[c]) / t[c], (size - x[c]) / t[c]
        lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
    if lo > hi:
        return None
    y = x + min(max(0.0, lo), hi) * t
    return np.clip(y, 0.0, [W, H])  # (round-off at the border)


def _strip_gradients(image: SnapImage, p, t, n, s, o) -> tuple[np.ndarray, np.ndarray]:
    """At p + s t + o n: nJn, tJt and nJt ((3, len(s), len(o)), as :func:`strip_tensors` samples them) and every channel's
    signed derivative across (along n; (C, len(s), len(o))), from the image's gradients (SnapImage.gradients) or,
    for a big photo, those of crops along the strip (one for each _LINE_CHUNK px of it: a long diagonal line needs
    no crop of its whole bounding box)."""
    C = image.pixels.shape[2]
    tensors, across = np.zeros((3, len(s), len(o))), np.zeros((C, len(s), len(o)))
    reach = float(np.max(np.abs(o))) + 2.0
    whole = image.gradients()
    chunk = len(s) if whole is not None else _LINE_CHUNK
    for start in range(0, len(s), chunk):
        part = slice(start, start + chunk)
        sp = s[part]
        centre = p + 0.5 * (sp[0] + sp[-1]) * t
        half = int(math.ceil(0.5 * (sp[-1] - sp[0]) + reach)) + 1
        G, J, i0, j0 = whole or gradients_and_tensors(image.pixels, centre, half)
        tensors[:, part] = strip_tensors(J, i0, j0, p, t, n, sp, o)
        pts = p + sp[:, None, None] * t + o[None, :, None] * n
        g = bilinear(G.reshape(2 * C, *G.shape[2:]), pts[..., 1] - PIXEL_CENTRE - i0, pts[..., 0] - PIXEL_CENTRE - j0)
        across[:, part] = g[0::2] * n[0] + g[1::2] * n[1]
    return tensors, across


#: Slices of a line's edge read from one crop's tensor images (px along the line).
_LINE_CHUNK = 48


def _piece_edge(image: SnapImage, p: np.ndarray, q: np.ndarray, max_move_px: float, inner=()):
    """The straight edge along the piece of a marked line from p to q, or the reason there is none.

    1. Slices across the piece (one a pixel, LINE_END_PX clear of its ends, inside the photo); in each, the
       anisotropic gradient energy across (n^T J n less t^T J t: an edge's gradients are all across it, a
       texture's are not) at offsets up to the window's reach.
    2. The search: the straight line, its two ends each within `max_move_px` of the marked ones, that most
       slices vote for (each slice's energy normalised: one strong blob is one vote).
    3. Thin bands: the energy along that line shifted parallel to itself across the window; a second peak
       LINE_PARALLEL_SEPARATION_PX away or more, LINE_PARALLEL_RATIO as strong or stronger, is a second edge.
    4. The fit: in each slice, the centroid of the energy within LONG_EDGE_CENTROID_PX of the line; a robust
       straight line through them (:func:`robust_line`), repeated round the new line.
    5. Its variance: from the slices' scatter about it (neighbouring slices share pixels: counted as
       1 / LONG_EDGE_CORRELATION independent ones), never below the image noise's bound (Cramér-Rao, as a
       corner's, times EFFICIENCY_FACTOR).

    Returns (_PieceEdge, None) or (None, why): `why` has a ``{where}`` for the caller to name the piece.
    """
    img, rng = image.pixels, image.value_range
    H, W = image.shape
    length = float(np.hypot(*(q - p)))
    t = (q - p) / max(length, 1e-12)
    n = np.array([-t[1], t[0]])
    s = np.arange(LINE_END_PX, length - LINE_END_PX + 1e-9, 1.0)
    for x in np.asarray(inner, float).reshape(-1, 2):  # the line's other marked points: corners, crossings too
        s = s[np.abs(s - float(t @ (x - p))) > LINE_END_PX]
    reach = max_move_px + LINE_ACROSS_MARGIN_PX
    o = np.arange(-reach - LONG_EDGE_CENTROID_PX, reach + LONG_EDGE_CENTROID_PX + 1e-9, _ACROSS_STEP_PX)
    if len(s):
        ends = [p + s[:, None] * t + sign * o[-1] * n for sign in (-1.0, 1.0)]
        inside = np.all([(e[:, 0] >= 1.0) & (e[:, 0] <= W - 1.0) & (e[:, 1] >= 1.0) & (e[:, 1] <= H - 1.0)
                         for e in ends], axis=0)
        s = s[inside]
    if len(s) < LINE_MIN_SLICES:
        return None, ("the line{where} is too short inside the photo to follow its edge (it needs "
                      f"{LINE_MIN_SLICES + 2 * LINE_END_PX:g} px or more): it stays as marked")
    tensors, across = _strip_gradients(image, p, t, n, s, o)
    nJn, tJt = tensors[0], tensors[1]
    e = np.maximum(nJn - tJt, 0.0)
    if math.sqrt(float(e.max()) / img.shape[2]) < MIN_CONTRAST * rng:
        return None, "no edge near the line{where} (a flat part of the photo): it stays as marked"
    a_end, b_end = _vote_ends(e, s, o, length, max_move_px)
    y = a_end + (b_end - a_end) * s / length
    second = _second_edge(e, across, s, o, y, a_end, b_end, max_move_px)
    if second is not None:
        return None, (f"the line{{where}} lies on a thin band ({second}: a frame, a mullion, a kerb), and the snap "
                      "cannot tell which of its edges you meant: it stays as marked; zoom in and place it on that "
                      "edge by hand if it is not there already")
    fit = _fit_piece(tensors, s, o, y)
    if fit is None:
        return None, ("no single straight edge along the line{where} (the edge there is broken, curved or "
                      "textured): it stays as marked")
    a, b, var_r, count, s_mean, sxx = fit
    # The image noise's bound on the edge's offset: the energy within the edge's band over every slice.
    band = np.abs(o[None, :] - (a + b * (s - s_mean))[:, None]) <= EDGE_BAND_PX
    energy = float((nJn * band).sum()) * _ACROSS_STEP_PX
    noise = noise_variance(img, rng, p + 0.5 * length * t, int(math.ceil(DEFAULT_RADIUS_PX)))
    var_slice = max(var_r, EFFICIENCY_FACTOR * noise * count / max(energy, 1e-300))
    return _PieceEdge(p=p, t=t, n=n, a=a, b=b, s_mean=s_mean, var_a=var_slice / count, var_b=var_slice / sxx), None


def _vote_ends(e, s, o, length, max_move_px):
    """The offsets across at the piece's two ends (s = 0 and length) of the straight line most slices vote for."""
    vote = e / np.maximum(e.max(1, keepdims=True), 1e-300)
    grid = np.arange(-max_move_px, max_move_px + 1e-9, _ACROSS_STEP_PX)
    frac = s / length
    pos = (grid[:, None, None] * (1 - frac) + grid[None, :, None] * frac - o[0]) / _ACROSS_STEP_PX  # (na, nb, ns)
    k0 = np.clip(np.floor(pos).astype(int), 0, len(o) - 2)
    f = np.clip(pos - k0, 0.0, 1.0)
    rows = np.arange(len(s))
    score = ((1 - f) * vote[rows, k0] + f * vote[rows, k0 + 1]).sum(-1)
    ia, ib = np.unravel_index(int(np.argmax(score)), score.shape)
    return float(grid[ia]), float(grid[ib])


def _second_edge(e, across, s, o, y, a_end, b_end, max_move_px) -> str | None:
    """Why the line y(s) found is not the one edge in the window, or None.

    Summed over the slices along the line shifted parallel to itself across the window, the edge energy `e` and
    each channel's signed derivative across (`across`) are profiles across the band:
    - a second peak of the energy LINE_PARALLEL_SEPARATION_PX away or more, of LINE_PARALLEL_RATIO of the line's
      strength or more, or a fainter one (LINE_FAINT_RATIO) nearer the marked points than the line found (the
      marks are on that edge: the snap must not take them to its stronger neighbour);
    - in some channel, a rise and a fall both in the window, the smaller LINE_BAND_RATIO of the larger or more: a
      thin band (a frame, a mullion) whose two edges lie too close together for the energy to show two peaks.
    """
    shifts = np.arange(-max_move_px - min(a_end, b_end), max_move_px - max(a_end, b_end) + 1e-9, _ACROSS_STEP_PX)
    pos = (y[:, None] + shifts[None, :] - o[0]) / _ACROSS_STEP_PX
    k0 = np.clip(np.floor(pos).astype(int), 0, len(o) - 2)
    f = np.clip(pos - k0, 0.0, 1.0)
    rows = np.arange(len(s))[:, None]
    profile = ((1 - f) * e[rows, k0] + f * e[rows, k0 + 1]).sum(0)
    at = int(np.argmin(np.abs(shifts)))
    top = float(profile[max(at - 2, 0):at + 3].max())
    found = abs(a_end) + abs(b_end)  # how far the line found lies from the marks (at the piece's ends)
    for k in range(1, len(shifts) - 1):
        if abs(shifts[k]) < LINE_PARALLEL_SEPARATION_PX or profile[k] < max(profile[k - 1], profile[k + 1]):
            continue
        nearer = abs(a_end + shifts[k]) + abs(b_end + shifts[k]) < found
        if profile[k] >= (LINE_FAINT_RATIO if nearer else LINE_PARALLEL_RATIO) * top:
            return f"two parallel edges {abs(float(shifts[k])):.1f} px apart"
    # Slice by slice (a chessboard's row changes from a rise to a fall at every square: summed, they would look
    # like a band), each channel's largest rise and fall in the window; the band shows both in the same slices.
    signed = (1 - f) * across[:, rows, k0] + f * across[:, rows, k0 + 1]  # (C, slices, shifts)
    rise, fall = np.maximum(signed.max(2), 0.0), np.maximum(-signed.min(2), 0.0)
    c = int(np.argmax(np.maximum(rise, fall).sum(1)))  # the channel of the strongest edge
    if np.minimum(rise[c], fall[c]).sum() >= LINE_BAND_RATIO * np.maximum(rise[c], fall[c]).sum():
        both = signed[c].sum(0) * np.sign(rise[c].sum() - fall[c].sum())
        gap = abs(float(shifts[np.argmax(both)] - shifts[np.argmin(both)]))
        return f"a rise and a fall of the brightness {gap:.1f} px apart"
    return None


def _fit_piece(tensors, s, o, y, iterations: int = 3):
    """A robust straight line through the slices' edge positions near y(s) (see _piece_edge, step 4): (a, b, the
    variance of one slice about it, the slices on it, their mean s, their sum of squares about it), or None when
    the slices are not one straight edge.

    A slice with a second edge beside its own (a local peak of LINE_CROWDED_RATIO of its energy or more, between
    LINE_CROWDED_PX and twice LONG_EDGE_CENTROID_PX away: a texture's stripe along part of the line) is left out:
    its centroid would be pulled. The variance of a slice is the larger of its scatter about the line (times
    LONG_EDGE_CORRELATION) and what the scatter of runs of LINE_BLOCK slices says (a texture's edge beside a
    stretch of the line shifts a run of neighbours together, which the slices' own scatter does not show).
    The line must run as its gradients say (:func:`_turned_deg`): a straight fit through two stretches of
    different edges (a step where the line passes from one to the other) is not one edge, though it may fit
    their slices closely.
    """
    nJn, tJt = tensors[0], tensors[1]
    rows = np.arange(len(s))
    local_max = np.zeros(nJn.shape, bool)
    local_max[:, 1:-1] = (nJn[:, 1:-1] >= nJn[:, :-2]) & (nJn[:, 1:-1] > nJn[:, 2:])
    for _ in range(iterations):
        near = np.abs(o[None, :] - y[:, None]) <= LONG_EDGE_CENTROID_PX
        k = np.argmax(np.where(near, nJn, -1.0), axis=1)
        gap = np.abs(o[None, :] - o[k][:, None])
        window = gap <= LONG_EDGE_CENTROID_PX
        wk = np.where(window, nJn, 0.0)
        offset = (wk * o).sum(1) / np.maximum(wk.sum(1), 1e-300)
        peak = nJn[rows, k]
        beside = local_max & (gap >= LINE_CROWDED_PX) & (gap <= 2 * LONG_EDGE_CENTROID_PX + _ACROSS_STEP_PX)
        crowded = (np.where(beside, nJn, 0.0).max(1) >= LINE_CROWDED_RATIO * peak)
        aligned = peak >= math.cos(math.radians(LONG_EDGE_ALIGN_DEG)) ** 2 * (nJn + tJt)[rows, k]
        strong = peak >= MIN_EDGE_STRENGTH**2 * float(np.median(peak))
        ok = aligned & strong & ~crowded & (peak > 0)
        fit = robust_line(s, offset, ok, start=_consensus(s, offset, ok))
        if fit is None:
            return None
        a0, b, _, keep, scatter = fit
        y = a0 + b * s
    count = int(np.count_nonzero(keep))
    if count < max(LINE_MIN_SLICES, LINE_MIN_FRACTION * len(s)) or scatter > LINE_MAX_SCATTER_PX:
        return None
    sk = s[keep]
    s_mean = float(sk.mean())
    sxx = float(((sk - s_mean) ** 2).sum())
    r = offset[keep] - (a0 + b * sk)
    var_r = LONG_EDGE_CORRELATION * float(r @ r) / max(count - 2, 1)
    turned = _turned_deg(tensors[:, keep], o, y[keep], b)
    if turned > LINE_MAX_TURN_DEG + NOISE_DISAGREEMENT_SIGMAS * math.degrees(math.sqrt(var_r / sxx)):
        return None
    blocks = count // LINE_BLOCK
    if blocks >= 3:
        means = r[:blocks * LINE_BLOCK].reshape(blocks, LINE_BLOCK).mean(1)
        var_r = max(var_r, LINE_BLOCK * float(means @ means) / (blocks - 1))
    return a0 + b * s_mean, b, var_r, count, s_mean, sxx


def _consensus(s, y, ok, blocks: int = 6):
    """The ok slices within LINE_CONSENSUS_PX of the straight line most of them lie on: the lines through every
    two of `blocks` runs' medians tried (a straight fit through all of them would split the difference where
    the line passes from one edge to a parallel one beside it, and fit neither)."""
    idx = np.flatnonzero(ok)
    if len(idx) < 2 * blocks:
        return ok
    runs = np.array_split(idx, blocks)
    ms, my = np.array([np.median(s[r]) for r in runs]), np.array([np.median(y[r]) for r in runs])
    best, best_count = ok, -1
    for i in range(blocks):
        for j in range(i + 1, blocks):
            b = (my[j] - my[i]) / (ms[j] - ms[i])
            near = ok & (np.abs(y - (my[i] + b * (s - ms[i]))) <= LINE_CONSENSUS_PX)
            if np.count_nonzero(near) > best_count:
                best, best_count = near, np.count_nonzero(near)
    return best


def _turned_deg(tensors, o, y, b) -> float:
    """The angle (degrees) between the fitted edge o = y(s) (slope b across per px along) and the edge its slices'
    gradients within EDGE_BAND_PX of it show (each slice's summed tensor's principal direction; their median, so
    that a crossing edge in a few slices does not turn it)."""
    band = np.abs(o[None, :] - y[:, None]) <= EDGE_BAND_PX
    nn, tt, nt = ((c * band).sum(1) for c in tensors)
    half_angle = float(np.median(0.5 * np.arctan2(2.0 * nt, nn - tt)))  # the gradients' turn from n toward t
    return abs(math.degrees(math.atan(b) + half_angle))


#: See :func:`_fit_piece`.
LINE_CROWDED_PX = 1.25
#: The slices' band about a candidate line in the consensus search (px): a clean edge's slices lie within it.
LINE_CONSENSUS_PX = 0.3
#: A fitted edge may run this far from its gradients' direction (degrees), plus NOISE_DISAGREEMENT_SIGMAS std of its
#: slope.
LINE_MAX_TURN_DEG = 1.0
LINE_CROWDED_RATIO = 0.25
LINE_BLOCK = 8
