"""Points (kind "point") and faces (kind "face") in the bundle: parametrisation, start, terms, results.

Every point's world position X is one of four forms, chosen from the project:

- known: X is the known position (a control point). No parameter: its marks tie the cameras.
- free: X itself, three parameters, for a point marked in two photos or more (triangulated).
- plane: ``X = A0 + s (A1 - A0) + t (A2 - A0)``, two parameters s, t, on the plane of three
  *anchors*: a box face's first corner and its two neighbours (``on: {"shape", "face"}``, the face
  as core.scene.meshes.BOX_QUADS lists it), a trapezium's X1, X2, X3 (``on: {"shape"}``), or the three
  points that fix a planar face's plane (below). The anchors move with their shape in the bundle,
  so the point stays on the face exactly.
- axis: ``X = F + h e``, one parameter h, on the line through another point F along a world axis e
  (``on: {"point", "direction"}``): a top above a foot point, so a height from one photo.
- crease: ``X = X0 + h u``, one parameter h, on the line where two planes meet (each spanned by three
  anchors, six in all): X0 is the line's point nearest the first plane's first anchor, u its direction.
  A gable's ridge: the point is in both roof slopes.

A planar face (``"planar": true``) is a hard constraint, by the same plane form: its plane is spanned
by three of its members (first those already fixed by something else: box corners, known points,
points ``on`` a shape or axis; then free points that already span another planar face's plane; then
free points marked in two photos or more), and every other free member is put in that plane with two
parameters, or, when it is a member of a second planar face too, on the crease of the two planes with
one. Two faces that share free points (a gable roof: both slopes through the ridge) so span their planes
with the same shared point, and the other shared points lie on both planes exactly. A face whose fixed
members are more than three and not on one face of a shape cannot be imposed that way and is refused, as
is a free point in three planar faces (no line holds it) and a chain that would make a point depend on
itself.

The marks of points are marks like the corners' (core.solving.bundle projects both the same way); this module
gives their world positions and the derivatives of those positions: the bundle chains them with the
projection's. Columns: ("point", id) blocks after the bundle's own.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import mark_weights
from ..base.errors import UnderdeterminedError, DegenerateInputError
from ..base.geometry import left_jacobian, skew
from ..model.project_model import BOX_QUADS, POINT_LABEL, corner_reference

AXES = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}
#: Parameters per form.
N_PARAMS = {"known": 0, "free": 3, "plane": 2, "crease": 1, "axis": 1}
#: Three anchors closer to a line than this (triangle height over its longest side) fix no plane.
COLLINEAR = 1e-6
#: Two planes closer to parallel than this (sine of their angle) meet in no line a point can be placed on.
PARALLEL = 1e-6


@dataclass
class PointSpec:
    """How one point's position is built (see the module docstring)."""

    id: str
    mode: str  # "known" | "free" | "plane" | "crease" | "axis"
    anchors: list = field(default_factory=list)  # refs ("corner", shape index, label index) or ("point", id)
    axis: np.ndarray | None = None
    known: np.ndarray | None = None
    marks: list = field(default_factory=list)  # (photo id, (2,) pixels), placed photos only
    col: int = -1
    face: str | None = None  # the planar face that put it in a plane (the first of two, for a crease)
    faces: list = field(default_factory=list)  # every planar face that put it in its plane (two for a crease)
    group: int = 0
    planes: set = field(default_factory=set)  # planes it lies on by construction: (shape, face) or ("face", id)

    @property
    def n(self) -> int:
        return N_PARAMS[self.mode]


def _face_corner_refs(model, shape_index: int, face: str | None) -> list:
    """The three anchors of a shape's plane: a box face's first corner and its neighbours; X1, X2, X3."""
    if model.kind == "parallelepiped":
        c = BOX_QUADS[face]
        labels = (c[0], c[1], c[3])
    else:
        labels = model.labels[:3]
    return [("corner", shape_index, model.labels.index(lab)) for lab in labels]


def _identities(ref, specs, bundle) -> set:
    """The planes a face member lies on by construction: (box, face) for a box corner (three of them) or a
    point on that face, (trapezium, None) for a point on a trapezium, ("face", id) for the members of a planar
    face already imposed; empty for the others. Members that share one are coplanar whatever the solution."""
    if ref[0] == "corner":
        sid = bundle.layout.shapes[ref[1]]
        label = bundle.models[sid].labels[ref[2]]
        return {(sid, f) for f, quad in BOX_QUADS.items() if label in quad}
    return set(specs[ref[1]].planes)


class PointTerms:
    """Points' positions, their start, their parameters' Jacobians and their results, for a `Bundle`.

    Built inside the bundle's constructor (after its layout's own blocks): adds the ("point", id) columns
    (none for a known point) and gives the bundle the points' marks (``mark_photo_id``, ``mark_uv``; their
    rows follow the corners').
    """

    def __init__(self, bundle, problem, placement):
        self.bundle = bundle
        self.problem = problem
        L = bundle.layout
        self.warnings = placement.warnings
        placed = {pid for pid in L.photos if L.photo_size[pid] == 6}  # photos whose centre is a parameter
        group_of_photo = {p.id: g.index for g in problem.groups for p in g.photos}
        group_of_shape = {s.id: g.index for g in problem.groups for s in g.shapes}
        lines_only = {p.id: g for g in problem.groups if not g.shapes for p in g.photos}
        #: points marked only in photos that lines alone place, marked in their group's frame photo: placed once the
        #: frame fixes that photo's position (core.solving.frame_points); point id -> the frame photo
        self.framed: dict[str, str] = {}
        unframed: dict[str, list[str]] = {}  # point -> the photos it is marked in, none of them framed
        self.specs: dict[str, PointSpec] = {}
        for pt in problem.points:
            marks = [(pid, pt.marks[pid][POINT_LABEL]) for pid in pt.marks if pid in placed]
            lost = [pid for pid in pt.marks if pid not in placed]
            if lost and not marks and all(pid in lines_only for pid in lost):
                frames = [pid for pid in lost if lines_only[pid].photos and _frame_photo(lines_only[pid]) == pid]
                if frames:
                    self.framed[pt.id] = frames[0]
                else:
                    unframed[pt.id] = lost
                continue
            if lost:
                self._warn(f"point {pt.id!r}: its marks in {', '.join(map(repr, lost))} are not used: those photos are "
                           "not placed by a box or trapezium")
            groups = sorted({group_of_photo[pid] for pid, _ in marks})
            if len(groups) > 1:
                raise UnderdeterminedError(
                    f"point {pt.id!r} is marked in photos of {len(groups)} groups, which have world frames of their "
                    "own: mark a box or trapezium seen in those photos together, or mark the point in one group only")
            spec = PointSpec(id=pt.id, mode="free", marks=marks, group=groups[0] if groups else 0)
            if pt.position is not None:
                spec.mode, spec.known = "known", np.asarray(pt.position, float)
            elif pt.on is not None and "point" in pt.on:
                spec.mode, spec.axis, spec.anchors = "axis", AXES[pt.on["direction"]], [("point", pt.on["point"])]
            elif pt.on is not None:
                sid = pt.on["shape"]
                if sid not in bundle.shape_index:
                    self._warn(f"point {pt.id!r} is on shape {sid!r}, which was not solved: the point was not placed")
                    continue
                if marks and group_of_shape.get(sid, spec.group) != spec.group:
                    raise UnderdeterminedError(
                        f"point {pt.id!r} is on shape {sid!r}, but marked in photos of another group (another world "
                        f"frame): mark {sid!r} in those photos too, or put the point on a shape they show")
                spec.group = group_of_shape.get(sid, spec.group)
                spec.mode = "plane"
                spec.anchors = _face_corner_refs(bundle.models[sid], bundle.shape_index[sid], pt.on.get("face"))
                spec.planes = {(sid, pt.on.get("face"))}
            self.specs[pt.id] = spec
        if unframed:
            self._warn_unframed(unframed, lines_only)
        self._planar_faces(problem.faces, bundle)
        self._drop_unplaceable()
        self.order = self._topological_order()
        for spec in self.order:
            spec.col = L.n
            if spec.n:  # a block of no columns would share its offset with the next one (see solver._block_of)
                L.offsets[("point", spec.id)] = L.n
                L.n += spec.n
        self.index = {s.id: k for k, s in enumerate(self.order)}
        self.mark_point = np.array([self.index[s.id] for s in self.order for _ in s.marks], int)
        self.mark_photo_id = [pid for s in self.order for pid, _ in s.marks]
        self.mark_uv = np.array([uv for s in self.order for _, uv in s.marks], float).reshape(-1, 2)
        self.n_marks = len(self.mark_uv)
        self.mark_W = _mark_whiteners(problem, self.order)
        self.start = self._start(placement)

    def _warn(self, text: str) -> None:
        if text not in self.warnings:
            self.warnings.append(text)

    def _warn_unframed(self, unframed: dict, lines_only: dict) -> None:
        """One warning for the points left out because only lines place their photos: what would place them."""
        names = ", ".join(map(repr, unframed))
        photos = sorted({pid for v in unframed.values() for pid in v})
        framing = sorted({f for pid in photos for f in [_frame_photo(lines_only[pid])] if f is not None})
        fix = (f"mark them in photo {framing[0]!r}, whose frame places its group (lines measure the other photos' "
               "rotations, not their positions)" if framing else
               f"give photo {photos[0]!r} a frame (its origin and a reference distance: docs/project-format.md) and "
               "mark them there, or mark a box or trapezium in those photos")
        self._warn(f"point{'s' * (len(unframed) > 1)} {names}: marked only in photos that lines alone place "
                   f"({', '.join(map(repr, photos))}), which have no position or scale to place a point from, so "
                   f"{'they were' if len(unframed) > 1 else 'it was'} not placed: {fix}")

    # ------------------------------------------------------------------ the plan
    def _member(self, ref: str, bundle):
        """A face member as an anchor ref, or None when it was not solved."""
        corner = corner_reference(ref)
        if corner:
            sid, label = corner
            if sid not in bundle.shape_index:
                return None
            return ("corner", bundle.shape_index[sid], bundle.models[sid].labels.index(label))
        return ("point", ref) if ref in self.specs else None

    def _planar_faces(self, faces, bundle) -> None:
        """Put the free members of each planar face in the plane of three of its members, and a free member of two
        planar faces on the crease of their planes (module docstring)."""
        spanning = []  # free points chosen to span a face's plane, in the order chosen
        put_in: dict[str, list] = {}  # free point -> [(face id, the face's anchors)] of the planes it is put in
        for face in faces:
            if not face.planar or len(face.points) < 4:  # three points are always in one plane
                continue
            refs = [self._member(r, bundle) for r in face.points]
            if any(r is None for r in refs):
                continue  # a member was not solved: the face is dropped with a warning (`face_results`)
            free = [r for r in refs if r[0] == "point" and self.specs[r[1]].mode == "free"]
            fixed = [r for r in refs if r not in free]
            if len(fixed) > 3:
                common = set.intersection(*(_identities(r, self.specs, bundle) for r in fixed))
                if not common:
                    names = [face.points[refs.index(r)] for r in fixed]
                    raise DegenerateInputError(
                        f"shapes[{face.id!r}]: the face is planar, but {len(fixed)} of its points ({', '.join(names)}) "
                        "are placed by other shapes or constraints, and more than three of them need not lie in one "
                        "plane: drop \"planar\", or leave at most three of its points fixed elsewhere",
                        field=f"shapes[{face.id!r}].planar")
            seen = [r for r in free if len(self.specs[r[1]].marks) >= 2]
            # A free point that spans another face's plane spans this one too (a gable's ridge point spans both
            # slopes), so that the faces' other shared points go on the crease, not each into a plane of a point
            # placed from them; a point marked once that an earlier face placed can span it last.
            placed_once = [r for r in free if r not in seen and r[1] in put_in]
            pool = fixed + [r for r in spanning if r in seen] + [r for r in seen if r not in spanning] + placed_once
            anchors = pool[:3]
            if len(anchors) < 3:
                lone = next(r for r in free if r not in seen)
                raise UnderdeterminedError(
                    f"point {lone[1]!r} is marked in one photo only, and face {face.id!r} has too few other points "
                    "to fix its plane: mark the point in a second photo, or put it on a face (\"on\")")
            for ref in free:
                if ref not in anchors:
                    put_in.setdefault(ref[1], []).append((face.id, list(anchors)))
                elif ref not in spanning:
                    spanning.append(ref)
            for ref in refs:
                if ref[0] == "point":
                    self.specs[ref[1]].planes.add(("face", face.id))
        for pid, planes in put_in.items():
            spec = self.specs[pid]
            spec.faces = [fid for fid, _ in planes]
            if len(planes) > 2:
                raise DegenerateInputError(
                    f"point {pid!r} is in {len(planes)} planar faces ({', '.join(spec.faces)}): two planes hold a "
                    "point on the line where they meet, three fix it outright, which leaves its marks nothing to "
                    "place: drop \"planar\" on all but two of them", field=f"shapes[{spec.faces[-1]!r}].planar")
            spec.face = spec.faces[0]
            spec.mode = "plane" if len(planes) == 1 else "crease"
            spec.anchors = [a for _, anchors in planes for a in anchors]

    def _drop_unplaceable(self) -> None:
        """Points with too few marks for their form: refused (one photo) or left out with a warning (none)."""
        changed = True
        while changed:
            changed = False
            for pid, spec in list(self.specs.items()):
                missing = [a[1] for a in spec.anchors if a[0] == "point" and a[1] not in self.specs]
                if missing:
                    self._warn(f"point {pid!r} is placed from point {missing[0]!r}, which was not placed: "
                               "it was not placed either")
                elif spec.mode == "free" and len(spec.marks) == 1:
                    raise UnderdeterminedError(
                        f"point {pid!r} is marked in one placed photo only ({spec.marks[0][0]!r}), which gives a ray, "
                        "not a position: mark it in a second photo, or put it on a face (\"on\"), or give its known "
                        "position")
                elif spec.mode != "known" and not spec.marks:
                    self._warn(f"point {pid!r} is not marked in any placed photo: it was not placed")
                else:
                    continue
                del self.specs[pid]
                changed = True

    def _topological_order(self) -> list[PointSpec]:
        """The specs with every point after the points it is built from; a point built from itself is refused."""
        done, order, visiting = set(), [], []

        def visit(spec):
            if spec.id in done:
                return
            if spec.id in visiting:
                loop = visiting[visiting.index(spec.id):] + [spec.id]
                raise DegenerateInputError(
                    f"point {spec.id!r} is placed from itself ({' -> '.join(loop)}): its planar faces and the points "
                    "it is \"on\" cannot all hold: drop \"planar\" on one of the faces, or an \"on\"",
                    field=f"shapes[{spec.id!r}]")
            visiting.append(spec.id)
            for a in spec.anchors:
                if a[0] == "point":
                    visit(self.specs[a[1]])
            visiting.pop()
            done.add(spec.id)
            order.append(spec)

        for spec in self.specs.values():
            visit(spec)
        return order

    # ------------------------------------------------------------------ start
    def _start(self, placement) -> dict[str, np.ndarray]:
        """Each point's starting parameters: linear triangulation from the placed cameras (DLT rows), with the
        form's constraint substituted (X = X0 + E y, solved for y in least squares)."""
        b = self.bundle
        K = {bl.id: bl.K0 for bl in b.layout.bodies}
        corners = {}
        for sid in b.layout.shapes:
            corners[sid] = b.models[sid].points(placement.x_shape[sid]) @ placement.R_shape[sid].T + placement.o_shape[sid]
        pos, start = {}, {}

        def anchor(ref):
            if ref[0] == "corner":
                return corners[b.layout.shapes[ref[1]]][ref[2]]
            return pos[ref[1]]

        for spec in self.order:
            rows = [dlt_rows(K[b.problem.project.photo(pid).camera], placement.R_photo[pid], placement.t_photo[pid], uv)
                    for pid, uv in spec.marks]
            pos[spec.id], start[spec.id] = start_position(spec, np.array(rows).reshape(-1, 4),
                                                          [anchor(r) for r in spec.anchors])
        return start

    def fill_x0(self, x: np.ndarray) -> None:
        for spec in self.order:
            x[spec.col : spec.col + spec.n] = self.start[spec.id]

    def warm(self, x: np.ndarray, result) -> None:
        """Start the free points where a previous result (of the same project) put them; the others' few
        parameters start from the triangulation, already close once the cameras are warm."""
        for spec in self.order:
            sr = result.shapes.get(spec.id)
            if spec.mode == "free" and sr is not None and sr.kind == "point":
                x[spec.col : spec.col + 3] = sr.corners[POINT_LABEL]

    # ------------------------------------------------------------------ the model
    def _corner(self, x, poses, ref, with_jacobian: bool):
        """A shape corner's world position, and (cols, 3 x k) derivative when asked."""
        b, L = self.bundle, self.bundle.layout
        delta, Rs, os_ = poses
        si, li = ref[1], ref[2]
        sid = L.shapes[si]
        xf = b.form(x, sid)
        q = Rs[si] @ b.models[sid].points(xf)[li]
        X = q + os_[si]
        if not with_jacobian:
            return X, None
        cols, blocks = [], []
        if sid not in L.fixed_pose:
            cols.append(L.offsets[("pose", sid)] + np.arange(6))
            blocks.append(np.hstack([-skew(q) @ left_jacobian(delta[si]), np.eye(3)]))
        if len(xf):
            cols.append(L.offsets[("form", sid)] + np.arange(len(xf)))
            blocks.append(Rs[si] @ b.models[sid].jacobian(xf)[li])
        if not cols:
            return X, (np.zeros(0, int), np.zeros((3, 0)))
        return X, (np.concatenate(cols), np.hstack(blocks))

    def evaluate(self, x, with_jacobian: bool = True):
        """Positions (n_points x 3, in `order`) and, per point, (cols, 3 x k) of dX/dx."""
        poses = self.bundle.shape_poses(x)
        pos, jac = [], []

        def anchor(ref):
            if ref[0] == "corner":
                return self._corner(x, poses, ref, with_jacobian)
            k = self.index[ref[1]]
            return pos[k], (jac[k] if with_jacobian else None)

        for spec in self.order:
            y = x[spec.col : spec.col + spec.n]
            own = np.zeros(0, int), np.zeros((3, 0))
            if spec.mode == "known":
                X, parts = spec.known, [own]
            elif spec.mode == "free":
                X, parts = y.copy(), [(spec.col + np.arange(3), np.eye(3))]
            else:  # plane, crease, axis: X = X0 + E y through the anchors' positions
                got = [anchor(r) for r in spec.anchors]
                A = [X for X, _ in got]
                X0, E = affine_form(spec, A)
                X = X0 + E @ y
                if with_jacobian:
                    parts = [(J[0], M @ J[1]) for (_, J), M in zip(got, anchor_derivatives(spec, A, y))]
                    parts.append((spec.col + np.arange(spec.n), E))
            pos.append(X)
            jac.append(_sum_columns(parts) if with_jacobian else None)
        return (np.array(pos).reshape(-1, 3), jac)

    def mark_positions(self, x) -> np.ndarray:
        """World positions of the points' marks (n_marks x 3), in the order of ``mark_uv``."""
        return self.evaluate(x, with_jacobian=False)[0][self.mark_point]

    def jacobian_blocks(self, x, JR: np.ndarray, row0: int):
        """(values, rows, cols) of d(marks)/d(what positions depend on), whitened (``mark_W``); JR: d(u, v)/dX per
        mark (n x 2 x 3)."""
        _, jac = self.evaluate(x)
        vals, rows, cols = [], [], []
        for k in range(len(self.order)):
            c, M = jac[k]
            if not len(c):
                continue
            marks = np.flatnonzero(self.mark_point == k)
            V = JR[marks] @ M  # m x 2 x len(c)
            if self.mark_W is not None:  # a snapped mark's two rows mix, as the bundle's own columns' do
                V = self.mark_W[marks] @ V
            r = row0 + 2 * marks[:, None, None] + np.arange(2)[None, :, None]
            vals.append(V.ravel())
            rows.append(np.broadcast_to(r, V.shape).ravel())
            cols.append(np.broadcast_to(c[None, None, :], V.shape).ravel())
        if not vals:
            return np.zeros(0), np.zeros(0, int), np.zeros(0, int)
        return np.concatenate(vals), np.concatenate(rows), np.concatenate(cols)

    def scale_derivative(self, x, shape_index: int) -> np.ndarray:
        """d(mark positions)/d log(size) of one shape scaled about its origin (n_marks x 3), parameters held."""
        b = self.bundle
        poses = b.shape_poses(x)
        sid = b.layout.shapes[shape_index]
        local = b.models[sid].points(b.form(x, sid))
        pos = self.evaluate(x, with_jacobian=False)[0]
        d = []
        for spec in self.order:
            def dA(ref):
                if ref[0] == "corner":
                    return poses[1][ref[1]] @ local[ref[2]] if ref[1] == shape_index else np.zeros(3)
                return d[self.index[ref[1]]]

            def A(ref):
                return self._corner(x, poses, ref, False)[0] if ref[0] == "corner" else pos[self.index[ref[1]]]

            if spec.mode in ("known", "free"):
                d.append(np.zeros(3))
                continue
            M = anchor_derivatives(spec, [A(r) for r in spec.anchors], x[spec.col : spec.col + spec.n])
            d.append(sum(Mk @ dA(r) for Mk, r in zip(M, spec.anchors)))
        return np.array(d).reshape(-1, 3)[self.mark_point]

    # ------------------------------------------------------------------ the result
    def results(self, x, residuals: np.ndarray, shape_result):
        """ShapeResults of the points (position, residual per photo) and of the faces (their vertices)."""
        pos, _ = self.evaluate(x, with_jacobian=False)
        out = {}
        for pt in self.problem.points:  # in the project's order
            if pt.id not in self.index:
                continue
            k = self.index[pt.id]
            spec = self.order[k]
            sr = shape_result(kind="point", corners={POINT_LABEL: pos[k]}, group=spec.group)
            sr.position = pos[k]
            sel = np.flatnonzero(self.mark_point == k)
            sr.residuals_px = {self.mark_photo_id[i]: {POINT_LABEL: residuals[i]} for i in sel}
            out[spec.id] = sr
        poses = self.bundle.shape_poses(x)
        for face in self.problem.faces:
            refs = [self._member(r, self.bundle) for r in face.points]
            if any(r is None for r in refs):
                lost = next(name for name, r in zip(face.points, refs) if r is None)
                if lost not in self.framed:  # a framed group's face is placed with its points (core.solving.frame_points)
                    self._warn(f"face {face.id!r}: {lost!r} was not placed, so neither was the face")
                continue
            V = {name: (self._corner(x, poses, r, False)[0] if r[0] == "corner" else pos[self.index[r[1]]])
                 for name, r in zip(face.points, refs)}
            first = refs[0]
            group = (self.specs[first[1]].group if first[0] == "point"
                     else next((g.index for g in self.problem.groups
                                if self.bundle.layout.shapes[first[1]] in [s.id for s in g.shapes]), 0))
            sr = shape_result(kind="face", corners=V, group=group)
            sr.planar = face.planar
            out[face.id] = sr
        return out

    def position_std(self, x, cov, sigma: float, shapes: dict) -> None:
        """Per-axis std of each point's position (world units), from the covariance of what it is built from."""
        _, jac = self.evaluate(x)
        for k, spec in enumerate(self.order):
            c, M = jac[k]
            if not len(c):
                shapes[spec.id].position_std = [0.0, 0.0, 0.0]
                continue
            C = cov.block(c)
            std = sigma * np.sqrt(np.clip(np.einsum("ij,jk,ik->i", M, C, M), 0.0, None))
            # round-off where the constraint fixes an axis (a point on a face of the frame's box: 0 across it)
            shapes[spec.id].position_std = [float(v) if v > 1e-9 * std.max() else 0.0 for v in std]


def _mark_whiteners(problem, order: list[PointSpec]) -> np.ndarray | None:
    """(n_marks, 2, 2) whitening of the marks of the points `order`, in the order of `PointTerms.mark_uv`,
    as a corner's (core.solving.mark_weights: a snapped mark's ``mark_cov_px2`` under label "P", I for a
    clicked one), or None when no mark of a point has a covariance (then nothing is weighted)."""
    sigma0 = mark_weights.scale_px(problem.project)
    point_of = {pt.id: pt for pt in problem.points}
    blocks = [mark_weights.corner_whiteners(point_of[s.id], pid, [POINT_LABEL], sigma0)
              for s in order for pid, _ in s.marks]
    if all(b is None for b in blocks):
        return None
    return np.concatenate([np.eye(2)[None] if b is None else b for b in blocks]).reshape(-1, 2, 2)


def _frame_photo(group) -> str | None:
    """The photo whose frame fixes a lines-only group's origin and scale (its first framed photo: core.solving.frame)."""
    return next((p.id for p in group.photos if p.frame is not None), None)


def dlt_rows(K: np.ndarray, R: np.ndarray, t: np.ndarray, uv) -> np.ndarray:
    """The two linear triangulation rows (2 x 4, on [X, 1]) of one mark seen by the camera K [R | t]."""
    P = np.column_stack([R, t])
    m = np.linalg.solve(K, np.array([uv[0], uv[1], 1.0]))
    return np.array([m[0] * P[2] - P[0], m[1] * P[2] - P[1]])


def start_position(spec: PointSpec, rows: np.ndarray, anchors: list) -> tuple[np.ndarray, np.ndarray]:
    """(X, its parameters) from the triangulation rows (n x 4) and the anchors' positions: the free point's null
    vector, or the form's constraint substituted (X = X0 + E y, y in least squares)."""
    if spec.mode == "known":
        return spec.known, np.zeros(0)
    if spec.mode == "free":
        h = np.linalg.svd(rows)[2][-1]
        X = h[:3] / h[3] if abs(h[3]) > 1e-12 * np.linalg.norm(h) else h[:3] * 1e6
        return X, X
    check_planes(spec, anchors)
    X0, E = affine_form(spec, anchors)
    y = np.linalg.lstsq(rows[:, :3] @ E, -(rows[:, :3] @ X0 + rows[:, 3]), rcond=None)[0]
    return X0 + E @ y, y


def check_planes(spec: PointSpec, anchors: list) -> None:
    """Refuse anchors that fix no plane (three on one line), or two planes that meet in no line (a crease)."""
    planes = [anchors[:3], anchors[3:]] if spec.mode == "crease" else [anchors] if spec.mode == "plane" else []
    normals = []
    for k, (A0, A1, A2) in enumerate(planes):
        where = f"face {spec.faces[k]!r}" if spec.faces else f"point {spec.id!r}"
        longest = max(np.linalg.norm(A1 - A0), np.linalg.norm(A2 - A0), np.linalg.norm(A2 - A1))
        n = np.cross(A1 - A0, A2 - A0)
        if np.linalg.norm(n) / max(longest, 1e-300) <= COLLINEAR * longest:
            raise DegenerateInputError(
                f"{where}: the three points that fix the plane of point {spec.id!r} are on one line, so they fix no "
                "plane: list the face's points in another order (three that span it first), or mark a third point",
                field=f"shapes[{spec.faces[k] if spec.faces else spec.id!r}]")
        normals.append(n / np.linalg.norm(n))
    if len(normals) == 2 and np.linalg.norm(np.cross(*normals)) <= PARALLEL:
        raise DegenerateInputError(
            f"point {spec.id!r} is in planar faces {spec.faces[0]!r} and {spec.faces[1]!r}, whose planes are parallel, "
            "so no line is in both: drop \"planar\" on one of them, or check their points",
            field=f"shapes[{spec.faces[1]!r}].planar")


def affine_form(spec: PointSpec, anchors: list) -> tuple[np.ndarray, np.ndarray]:
    """(X0, E) with X = X0 + E y, for a point on a plane, a crease or an axis through its anchors' positions."""
    if spec.mode == "plane":
        A0, A1, A2 = anchors
        return A0, np.column_stack([A1 - A0, A2 - A0])
    if spec.mode == "axis":
        return anchors[0], spec.axis[:, None]
    X0, u = _crease_line(anchors)
    return X0, u[:, None]


def anchor_derivatives(spec: PointSpec, anchors: list, y: np.ndarray) -> list[np.ndarray]:
    """dX / d(anchor k), 3 x 3 each, at parameters y (the anchors' positions `anchors`)."""
    I3 = np.eye(3)
    if spec.mode == "plane":
        s, t = y
        return [(1 - s - t) * I3, s * I3, t * I3]
    if spec.mode == "axis":
        return [I3]
    return _crease_derivatives(anchors, float(y[0]))


def _crease_line(anchors: list) -> tuple[np.ndarray, np.ndarray]:
    """The line where two planes meet, each through three anchors (A0, A1, A2, B0, B1, B2): (X0, u), X0 its point
    nearest A0 (A0 + lam w, w = d x n1 in the first plane across the line, n2 . w = |d|^2), u = d / |d|."""
    A0, A1, A2, B0, B1, B2 = anchors
    n1, n2 = np.cross(A1 - A0, A2 - A0), np.cross(B1 - B0, B2 - B0)
    d = np.cross(n1, n2)
    d2 = float(d @ d)
    return A0 + (n2 @ (B0 - A0)) / d2 * np.cross(d, n1), d / np.sqrt(d2)


def _crease_derivatives(anchors: list, h: float) -> list[np.ndarray]:
    """d(X0 + h u) / d(anchor k) for the six anchors of `_crease_line`, by the chain rule through n1, n2, d, w."""
    A0, A1, A2, B0, B1, B2 = anchors
    e1, e2, f1, f2 = A1 - A0, A2 - A0, B1 - B0, B2 - B0
    n1, n2 = np.cross(e1, e2), np.cross(f1, f2)
    d = np.cross(n1, n2)
    d2 = float(d @ d)
    u = d / np.sqrt(d2)
    w, b = np.cross(d, n1), B0 - A0
    lam = (n2 @ b) / d2
    I3, Z = np.eye(3), np.zeros((3, 3))
    Dn1 = [skew(e2) - skew(e1), -skew(e2), skew(e1), Z, Z, Z]  # n1 = e1 x e2, e1 = A1 - A0, e2 = A2 - A0
    Dn2 = [Z, Z, Z, skew(f2) - skew(f1), -skew(f2), skew(f1)]
    Db = [-I3, Z, Z, I3, Z, Z]
    across = (I3 - np.outer(u, u)) / np.sqrt(d2)  # du = across dd
    out = []
    for k in range(6):
        Dd = skew(n1) @ Dn2[k] - skew(n2) @ Dn1[k]
        Dw = skew(d) @ Dn1[k] - skew(n1) @ Dd
        Dlam = (b @ Dn2[k] + n2 @ Db[k]) / d2 - 2.0 * lam * (d @ Dd) / d2
        out.append((I3 if k == 0 else Z) + lam * Dw + np.outer(w, Dlam) + h * across @ Dd)
    return out


def _sum_columns(parts):
    """Sum of (cols, 3 x k) derivatives over the union of their columns."""
    cols = np.concatenate([c for c, _ in parts]) if parts else np.zeros(0, int)
    if not len(cols):
        return np.zeros(0, int), np.zeros((3, 0))
    M = np.hstack([m for _, m in parts])
    uniq, inv = np.unique(cols, return_inverse=True)
    out = np.zeros((3, len(uniq)))
    np.add.at(out.T, inv, M.T)
    return uniq, out
