"""Lines sets (kind "lines"): fitted lines, vanishing points, their linear equations, starting rotations.

Their bundle terms (residuals and Jacobian) are `line_terms.LineTerms`.

A lines set is a family of parallel 3D lines of one direction d. In a photo
with rotation R and intrinsics K, every line of the set passes through the
vanishing point v = K R d (homogeneous pixels; at infinity when d is parallel
to the image plane). A marked line says nothing about where its 3D line is,
only which line through v it is, so each marked line has one parameter phi:
its image is the line through v and c + phi n (c the centroid of its marked
points, n the unit normal of their fit). The residual of a marked point is
its signed perpendicular distance in pixels to that image line.

The sign of a set's direction (a line has no orientation): the positive
direction is the one from the first line's first point towards its last
point in the first photo that marks the set. At a pixel x, the image of a
3D line followed along +d moves along v[:2] - x v[2] (for a point in front of
the camera), which is how the rule reads on a vanishing point. In every
later photo whose rotation comes from lines alone, its own first lines say
which way the set points there (lines cannot tell a direction from its
opposite, so this choice changes no residual).

Linear start: the vanishing point of a set with >= 2 lines in a photo is the
least-squares intersection of its fitted lines (the smallest singular vector
of the stacked, unit-normalised lines, in the photo's normalised
coordinates); two orthogonal world axes x, y, z seen in one photo give
``v_i^T omega v_j = 0``, linear in omega (math notes), stacked with the
shapes' and priors' equations of `linear`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..base.errors import UnderdeterminedError
from ..base.geometry import nearest_rotation, sym_row
from ..model.project_model import LINE_AXES, Lines, Photo

AXIS_VECTORS = dict(zip(LINE_AXES, np.eye(3)))
#: The corners an edge runs between, per shape kind (indices into the shape model's labels).
EDGE_CORNERS = {
    "parallelepiped": {"a": (0, 4), "b": (0, 2), "c": (0, 1)},  # BOX_LABELS order: 000 001 010 011 100 ...
    "cohemline": {"a": (0, 1), "b": (0, 2), "c": (0, 4)},  # X1 X2 X3 X4 X5 X6
    "trapezium": {"X1X2": (0, 1), "X1X3": (0, 2)},
}
#: The residual (pixels) of a line's point with no undistorted position (beyond the lens distortion's fold):
#: large enough that the refinement rejects any step that takes a mark there.
BEYOND_FOLD_PX = 1e6
#: Two directions closer than this (sine of their angle) count as one: they fix no rotation.
PARALLEL_SINE = 1e-6


@dataclass
class FittedLine:
    points: np.ndarray  # n x 2 pixels, in the order marked
    centroid: np.ndarray  # 2
    normal: np.ndarray  # 2, unit: the marked direction (first -> last point) turned by +90 degrees


def line_fits(pts: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Total least squares of lines stacked in ``pts`` (n x 2: each line's points in turn, ``counts`` a line), all
    at once: (centroids, unit normals across the lines, of either sign), one row a line."""
    starts = np.cumsum(counts) - counts
    c = np.add.reduceat(pts, starts, axis=0) / counts[:, None]
    d = pts - np.repeat(c, counts, axis=0)
    scatter = np.add.reduceat((d[:, :, None] * d[:, None, :]).reshape(-1, 4), starts, axis=0).reshape(-1, 2, 2)
    return c, np.linalg.eigh(scatter)[1][:, :, 0]  # the smallest eigenvalue's vector: across the line


def fit_lines(lines: list[np.ndarray]) -> list[FittedLine]:
    """Total least squares, all lines at once: each through its centroid along its points' principal direction."""
    counts = np.array([len(p) for p in lines])
    starts = np.cumsum(counts) - counts
    pts = np.vstack(lines)
    c, normals = line_fits(pts, counts)
    marked = pts[starts + counts - 1] - pts[starts]  # each line's first point to its last
    flip = np.einsum("li,li->l", normals, np.column_stack([-marked[:, 1], marked[:, 0]])) < 0
    normals[flip] *= -1
    return [FittedLine(points=p, centroid=ci, normal=ni) for p, ci, ni in zip(lines, c, normals)]


def homogeneous_line(fit: FittedLine, N: np.ndarray | None = None) -> np.ndarray:
    """The fitted line as a homogeneous 3-vector (pixels, or the coordinates of normaliser N), unit length."""
    line = np.array([fit.normal[0], fit.normal[1], -fit.normal @ fit.centroid])
    if N is not None:
        line = np.linalg.solve(N.T, line)  # lines map by N^-T
    return line / np.linalg.norm(line)


def direction_sign(v: np.ndarray, first: FittedLine, N: np.ndarray | None = None) -> float:
    """+1 when the homogeneous vanishing point v is the set's positive direction by the marks' rule, else -1.

    v is in pixels, or in the coordinates of normaliser N (a similarity: the sign is the same).
    """
    m0, m1 = first.points[0], first.points[-1]
    if N is not None:
        m0, m1 = (N @ np.append(m0, 1.0))[:2], (N @ np.append(m1, 1.0))[:2]
    g = v[:2] - m0 * v[2]
    return 1.0 if g @ (m1 - m0) >= 0 else -1.0


#: A line is left out of its set's vanishing point when the others' point (it left out) fits them this many times
#: better than the point of all (in their median miss), and it misses that point by this many times the others'
#: typical miss (a robust std, 1.4826 median) and by this many pixels at least: a mislabelled line.
VP_OUTLIER_GAIN, VP_OUTLIER_FACTOR, VP_OUTLIER_PX = 2.0, 5.0, 3.0


def vanishing_point(fits: list[FittedLine], N: np.ndarray) -> np.ndarray | None:
    """The least-squares common point of >= 2 lines (normalised coordinates), signed by the rule; None for one.

    Of four lines or more, a line that the others' point misses by far is left out of it, one at a time while
    three remain (at most a quarter of the set): one mislabelled line moves a least-squares point enough for the
    linear calibration to find no camera (a line across a set of near-parallel ones pulls their point into the
    photo), where the others' point gives the camera that the bundle then refines with every line (and names
    the one that does not fit).
    """
    if len(fits) < 2:
        return None
    normal, C = np.array([f.normal for f in fits]), np.array([f.centroid for f in fits])
    L = np.column_stack([normal, -np.einsum("li,li->l", normal, C)]) @ np.linalg.inv(N)  # N^-T l
    L /= np.linalg.norm(L, axis=1, keepdims=True)
    keep = np.ones(len(fits), bool)
    v = np.linalg.eigh(L.T @ L)[1][:, 0]  # the smallest singular vector of L (3 x 3 work for any count)
    if len(fits) < 5:
        return v * direction_sign(v, fits[0], N)
    lines = (C, normal, 0.5 * np.hypot(*np.array([f.points[-1] - f.points[0] for f in fits]).T))
    if _miss_px(lines, v[None], N).max() <= VP_OUTLIER_PX:
        return v * direction_sign(v, fits[0], N)  # every line meets the point: none to leave out
    while keep.sum() >= 5 and (~keep).sum() < len(fits) // 4:
        idx = np.flatnonzero(keep)
        M = L[keep].T @ L[keep]
        V = np.linalg.eigh(M[None] - np.einsum("ni,nj->nij", L[idx], L[idx]))[1][:, :, 0]  # each line left out
        miss = _miss_px(lines, V, N)[:, idx]  # (left out, line)
        others = np.where(np.eye(len(idx), dtype=bool), np.nan, miss)
        typical = np.nanmedian(others, axis=1)
        best = int(np.argmin(typical))
        now = np.median(_miss_px(lines, v[None], N)[0, idx])
        if not (typical[best] * VP_OUTLIER_GAIN < now
                and miss[best, best] > max(VP_OUTLIER_FACTOR * 1.4826 * typical[best], VP_OUTLIER_PX)):
            break
        keep[idx[best]] = False
        v = V[best]
    return v * direction_sign(v, fits[0], N)


def _miss_px(lines: tuple, V: np.ndarray, N: np.ndarray) -> np.ndarray:
    """(points, lines): how far each line's end points lie from the line through its centroid and each vanishing
    point of V (rows, normalised coordinates): half its length times the sine of the angle between the two, px.
    `lines`: the lines' (centroids, unit normals, half lengths), arrays of one row a line."""
    vp = np.linalg.solve(N, V.T).T  # to pixels
    C, normal, half = lines
    towards = vp[:, None, :2] - C[None] * vp[:, None, 2:3]
    return half * np.abs(np.einsum("li,pli->pl", normal, towards)) / np.maximum(np.linalg.norm(towards, axis=2), 1e-300)


@dataclass
class LineObservation:
    """One lines set marked in one photo."""

    photo: Photo
    shape: Lines
    fits: list[FittedLine]
    labels: list[str]  # "i.j": line i, point j (1-based)
    uv: np.ndarray  # all points, n x 2 pixels
    line_of_point: np.ndarray  # index into fits of each point
    N: np.ndarray  # the photo's normaliser
    vp: np.ndarray | None  # vanishing point in normalised coordinates, signed (None with one line)

    @property
    def where(self) -> str:
        return f"shapes[{self.shape.id!r}].marks[{self.photo.id!r}]"


def line_observation(photo: Photo, shape: Lines, N: np.ndarray) -> LineObservation:
    lines = shape.marks[photo.id]
    labels, uv = shape.marked_points(photo.id)
    counts = np.array([len(p) for p in lines])
    uv = np.asarray(uv, float)
    fits = fit_lines(np.split(uv, np.cumsum(counts)[:-1]))  # each line's points, views of uv
    owner = np.repeat(np.arange(len(lines)), counts)
    return LineObservation(photo=photo, shape=shape, fits=fits, labels=labels, uv=uv, line_of_point=owner, N=N,
                           vp=vanishing_point(fits, N))


def omega_rows(observations: list[LineObservation]) -> list[np.ndarray]:
    """``v_i^T omega v_j = 0`` for every two different world axes with vanishing points in one photo."""
    rows = []
    by_photo: dict[str, dict[str, np.ndarray]] = {}
    for o in observations:
        if isinstance(o.shape.direction, str) and o.vp is not None:
            by_photo.setdefault(o.photo.id, {}).setdefault(o.shape.direction, o.vp)
    for vps in by_photo.values():
        for a, b in itertools.combinations(sorted(vps), 2):
            rows.append(sym_row(vps[a], vps[b]))
    return rows


# --------------------------------------------------------------------------- starting rotations


def _camera_direction(o: LineObservation, K: np.ndarray) -> np.ndarray:
    d = np.linalg.solve(o.N @ K, o.vp)
    return d / np.linalg.norm(d)


def _plane_normal(fit: FittedLine, K: np.ndarray) -> np.ndarray:
    """The normal (camera frame) of the plane through the camera centre and a marked line."""
    n = K.T @ homogeneous_line(fit)
    return n / np.linalg.norm(n)


#: No turn and the half turns about the axes: turning a camera by one changes no axis's lines, only signs.
_HALF_TURNS = [np.diag(d) for d in ((1.0, 1.0, 1.0), (1.0, -1.0, -1.0), (-1.0, 1.0, -1.0), (-1.0, -1.0, 1.0))]


#: How much better (sum of squared unit-vector misfits) other signs must fit before the marks' own are
#: overruled: a wrong sign of a direction misfits by about (2 sin angle)^2, noise by (a few degrees)^2.
SIGN_MARGIN = 0.1


def _rotation_from_pairs(world: list[np.ndarray], cam: list[np.ndarray], axis: list[bool]) -> np.ndarray | None:
    """camera_from_world R with R world_i ~ +-cam_i (Kabsch); None when the directions are all parallel.

    Lines cannot tell d from -d, and turning the camera half a turn about an axis of the frame changes no
    axis's lines: with two axes or more their marked signs stand (with three, the last turns over if they
    are left-handed: the right-hand rule), and another of the four half-turned rotations is taken only
    when it fits the other directions (edges, directions of their own) clearly better. Without two axes,
    the first pair keeps its sign and the others turn over only where that fits clearly better.
    """
    W, C, A = np.array(world), np.array(cam), np.array(axis, bool)
    if len(W) < 2 or np.linalg.svd(W, compute_uv=False)[1] < PARALLEL_SINE:
        return None
    if np.linalg.svd(C, compute_uv=False)[1] < PARALLEL_SINE:
        return None
    if A.sum() < 2 or np.linalg.svd(W[A], compute_uv=False)[1] < PARALLEL_SINE:
        return _signed_fit(W, C)
    Ca = C[A].copy()
    if np.linalg.det(Ca.T @ W[A]) < 0:  # left-handed as marked: the last axis follows the right-hand rule
        last = np.argmax(W[A], axis=1) == np.argmax(W[A], axis=1).max()
        Ca[last] *= -1
    R0 = nearest_rotation(Ca.T @ W[A])
    candidates = [R0 @ F for F in _HALF_TURNS]  # the marks' own first
    misfit = [float(np.minimum(((W[~A] @ R.T - C[~A]) ** 2).sum(1), ((W[~A] @ R.T + C[~A]) ** 2).sum(1)).sum())
              for R in candidates]
    best = next(R for R, m in zip(candidates, misfit) if m <= min(misfit) + SIGN_MARGIN)
    S = np.where(np.einsum("ij,ij->i", W @ best.T, C) >= 0, 1.0, -1.0)[:, None]
    return nearest_rotation((S * C).T @ W)


def _signed_fit(W: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Kabsch over the sign choices of all pairs but the first: the fewest (then latest) turns that fit within
    SIGN_MARGIN of the best."""
    k = len(W)
    combos = sorted(itertools.product((1.0, -1.0), repeat=k - 1),
                    key=lambda s: (sum(x < 0 for x in s), [x < 0 for x in s]))
    fits = []
    for signs in combos:
        S = np.concatenate([[1.0], signs])[:, None]
        R = nearest_rotation((S * C).T @ W)
        fits.append((float(((W @ R.T - S * C) ** 2).sum()), R))
    least = min(cost for cost, _ in fits)
    return next(R for cost, R in fits if cost <= least + SIGN_MARGIN)


def _known_pairs(obs: list[LineObservation], K: np.ndarray, world: dict[str, np.ndarray]):
    """(world direction, camera direction) pairs one photo's lines give, for the sets of known direction.

    A set with a vanishing point gives its direction; a set with one line only gives its direction as the
    meet of that line's plane with the plane orthogonal to another known direction (the horizon: with K known
    and a direction known, one line of a direction orthogonal to it fixes its vanishing point).
    """
    pairs = [(world[o.shape.id], _camera_direction(o, K), isinstance(o.shape.direction, str))
             for o in obs if o.shape.id in world and o.vp is not None]
    for o in obs:
        if o.shape.id not in world or o.vp is not None:
            continue
        d = world[o.shape.id]
        partner = next(((w, c) for w, c, _ in pairs if abs(w @ d) < PARALLEL_SINE), None)
        if partner is None:
            continue
        c = np.cross(_plane_normal(o.fits[0], K), partner[1])
        if np.linalg.norm(c) < PARALLEL_SINE:
            continue
        c /= np.linalg.norm(c)
        pairs.append((d, c * direction_sign(K @ c, o.fits[0]), isinstance(o.shape.direction, str)))
    return pairs


def _rotation(pairs) -> np.ndarray | None:
    return _rotation_from_pairs(*map(list, zip(*pairs))) if pairs else None


def _free_direction(sid: str, obs: list[LineObservation], K: dict, R_photo: dict) -> np.ndarray | None:
    """A set's world direction from every marked line of it in the placed photos: orthogonal to all their planes."""
    mine = [o for o in obs if o.shape.id == sid and o.photo.id in R_photo]
    normals = [R_photo[o.photo.id].T @ _plane_normal(f, K[o.photo.camera]) for o in mine for f in o.fits]
    if len(normals) < 2:
        return None
    _, s, Vt = np.linalg.svd(np.array(normals))
    if s[1] < PARALLEL_SINE * s[0]:
        return None
    d = Vt[-1]
    o = mine[0]
    return d * direction_sign(K[o.photo.camera] @ R_photo[o.photo.id] @ d, o.fits[0])


def edge_direction(model, x_form: np.ndarray, R_shape: np.ndarray, edge: str) -> np.ndarray:
    """The world direction of a shape's edge (unit), from its model's corners."""
    i, j = EDGE_CORNERS[model.kind][edge]
    P = model.points(x_form)
    d = R_shape @ (P[j] - P[i])
    return d / np.linalg.norm(d)


def place_lines(problem, K: dict, placement) -> None:
    """Rotations of the photos that only lines place, and the world directions of every lines set.

    Fills ``placement.R_photo`` / ``t_photo`` (camera centre at the world origin: lines measure no position)
    and ``placement.line_directions``; raises UnderdeterminedError naming the lines to add where a photo's
    rotation or a set's direction is not fixed.
    """
    obs_all = problem.line_observations
    for g in problem.groups:
        gobs = [o for o in obs_all if o.shape in g.lines]
        if not gobs:
            continue
        world: dict[str, np.ndarray] = {}
        axis_sets = [s for s in g.lines if isinstance(s.direction, str)]
        if g.shapes:
            for s in axis_sets:
                world[s.id] = AXIS_VECTORS[s.direction]
        else:
            if not axis_sets:
                raise UnderdeterminedError(
                    f"lines sets {', '.join(repr(s.id) for s in g.lines)}: none has a direction \"x\", \"y\" or "
                    "\"z\", so nothing fixes the world's axes: set the direction of one set to \"x\", \"y\" or "
                    "\"z\" (the axis it runs along), or mark a box or trapezium")
            if not _fix_lines_frame(g, gobs, K, placement, world, axis_sets):
                return _refuse_rotation(g.photos[0], gobs, K)
        _grow(g, gobs, K, placement, world)


def _fix_lines_frame(g, gobs, K, placement, world, axis_sets) -> bool:
    """The axes of a group of lines sets only: its first photo's lines of two or three axes (signs: the rule)."""
    trial = {s.id: AXIS_VECTORS[s.direction] for s in axis_sets}
    p = g.photos[0]
    mine = [o for o in gobs if o.photo.id == p.id]
    R = _rotation(_known_pairs(mine, K[p.camera], trial))
    if R is None:
        return False
    placement.R_photo[p.id], placement.t_photo[p.id] = R, np.zeros(3)
    world.update(trial)
    return True


def _grow(g, gobs, K, placement, world) -> None:
    R_photo = placement.R_photo
    for s in g.lines:
        if isinstance(s.direction, dict) and s.direction["shape"] in placement.R_shape:
            sid = s.direction["shape"]
            world[s.id] = edge_direction(placement.models[sid], placement.x_shape[sid], placement.R_shape[sid],
                                         s.direction["edge"])
    pending = [p for p in g.photos if p.id not in R_photo]
    progress = True
    while progress:
        progress = False
        for s in g.lines:
            if s.direction is None and s.id not in world:
                d = _free_direction(s.id, gobs, K, R_photo)
                if d is not None:
                    world[s.id], progress = d, True
        for p in list(pending):
            mine = [o for o in gobs if o.photo.id == p.id]
            R = _rotation(_known_pairs(mine, K[p.camera], world))
            if R is not None:
                R_photo[p.id], placement.t_photo[p.id] = R, np.zeros(3)
                pending.remove(p)
                progress = True
                if g.shapes:
                    placement.warnings.append(
                        f"photo {p.id!r}: only lines place it, so its rotation is solved and its position is "
                        "not (it is put at the world origin): mark a box or trapezium corner in it for a position")
                else:  # a group of lines only: its first photo's centre is the origin (a gauge), the others unknown
                    placement.warnings.append(
                        f"photo {p.id!r}: lines fix its rotation but not its position (it is put where photo "
                        f"{g.photos[0].id!r} is): mark a box or trapezium in it and in {g.photos[0].id!r} "
                        "for a position")
    line_only = {o.photo.id for o in gobs} - {o.photo.id for o in getattr(g, "observations", [])}
    for p in pending:
        if p.id in line_only:
            _refuse_rotation(p, gobs, K)
    for s in g.lines:
        if s.id not in world and any(o.photo.id in R_photo for o in gobs if o.shape is s):
            raise UnderdeterminedError(
                f"shapes[{s.id!r}]: the direction of these lines is not fixed: mark a second line of it (or mark it "
                "in another photo), or give its direction")
        if s.id in world:
            placement.line_directions[s.id] = world[s.id]


def _refuse_rotation(photo, gobs, K) -> None:
    mine = [o for o in gobs if o.photo.id == photo.id]
    axes = sorted({o.shape.direction for o in mine if isinstance(o.shape.direction, str)})
    single = [o for o in mine if o.vp is None]
    if len(axes) >= 2 and single:
        o = single[0]
        raise UnderdeterminedError(
            f"{o.where}: one line of direction {_name(o.shape)}, and photo {photo.id!r} has no other way to its "
            f"rotation: mark a second line for direction {_name(o.shape)}")
    have = f"only direction {axes[0]}" if axes else "no direction x, y or z"
    own = sorted({o.shape.id for o in mine if o.shape.direction is None})
    axis = f", or set the direction of {', '.join(map(repr, own))} to its axis if it runs along one" if own else ""
    raise UnderdeterminedError(
        f"photo {photo.id!r}: its rotation is not fixed by its lines ({have}): mark lines of a second direction "
        f"(x, y or z){axis}, or mark a box or trapezium in it")


def _name(shape: Lines) -> str:
    return shape.direction if isinstance(shape.direction, str) else repr(shape.id)


def refusal_for_body(body, observations: list[LineObservation], why: str) -> str:
    """What a body calibrated by lines alone lacks, in words: which lines or priors to add."""
    by_photo: dict[str, list[LineObservation]] = {}
    for o in observations:
        by_photo.setdefault(o.photo.id, []).append(o)
    best = max(by_photo.values(), key=lambda obs: len({o.shape.direction for o in obs if o.vp is not None
                                                       and isinstance(o.shape.direction, str)}))
    with_vp = sorted({o.shape.direction for o in best if o.vp is not None and isinstance(o.shape.direction, str)})
    single = [o for o in best if o.vp is None and isinstance(o.shape.direction, str)
              and o.shape.direction not in with_vp]
    pp = " or set principal_point \"center\"" if body.principal_point is None else ""
    focal = " or give focal_px" if body.focal_px is None else ""
    own = [o.shape.id for o in best if o.shape.direction is None and o.vp is not None]
    if len(with_vp) + len(single) < 2 and own:
        # Lines of a direction of their own give no equation for the camera: the likelier fix is their axis.
        sets = ", ".join(repr(sid) for sid in own)
        if not with_vp and not single:
            return (f"no lines set has a direction x, y or z ({sets}: directions of their own): set the direction "
                    f"of one set to \"x\", \"y\" or \"z\" and of another to a second axis, where they run along "
                    f"the axes{',' * bool(focal)}{focal}")
        return (f"set the direction of {sets} to a second axis (x, y or z) if it runs along one, or mark lines of a "
                f"second direction{',' * bool(focal)}{focal}")
    if len(with_vp) + len(single) < 2:
        return "mark lines of a second direction (x, y or z)" + focal
    if single:
        o = single[0]
        return f"mark a second line for direction {o.shape.direction} ({o.where} has one){focal}"
    if len(with_vp) < 3 and body.principal_point is None:
        return f"mark a third direction{pp}"
    return f"mark another direction, or give focal_px ({why})"
