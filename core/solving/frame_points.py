"""Points of a lines-only group that has a frame: placed from the frame photo once the frame fixes its camera.

Lines measure a photo's rotation, not its position, so the points of a group of lines only have no camera
to be triangulated from (core.solving.points leaves them to this module). A photo's ``frame`` (core.solving.frame) puts that
photo's camera somewhere: the world origin on the ray through its origin point, at the depth its reference
distance gives. From that camera a point marked in the frame photo lies on a known ray, and what puts it at
one depth on it is what places a point marked in one photo anywhere (core.solving.points' forms):

- a known position (a control point: its mark is a residual, nothing is solved);
- ``on: {"point": F, "direction": e}``, F placed (known, or placed here): on the axis line through F;
- a planar face three of whose other points are placed (known points span the ground, say: (0, 0, 0),
  (1, 0, 0) and (0, 1, 0) for z = 0): in their plane.

Each is the maximum-likelihood point of its form for its one mark, with the camera held (the solved bundle
does not see these marks: they are not in its residuals or degrees of freedom). A point marked in another
photo of the group, or needing a triangulation (two photos of one unknown position), is not placed, with a
warning that says what to add.

Uncertainty, to first order by central differences: the frame photo's intrinsics and rotation with the
bundle's covariance, and the frame's clicks and the points' marks with the marking noise (core.solving.frame's
propagation, `frame.propagate`).
"""

from __future__ import annotations

import numpy as np

from . import frame as frame_mod
from ..base.geometry import camera_centre
from ..camera.camera import Camera
from .points import AXES, PointSpec, affine_form, check_planes
from ..model.project_model import POINT_LABEL
from ..model.result_model import ShapeResult

#: Gauss-Newton iterations of a point along an axis (one unknown, two coordinates): quadratic from its linear start.
ITERATIONS = 8


def place_framed_points(bundle, x: np.ndarray, result, cov=None) -> None:
    """Add to `result` the points core.solving.points left to a frame photo (``bundle.points.framed``) and the faces they
    close; warn for those no form places."""
    framed = bundle.points.framed
    if not framed:
        return
    problem = bundle.problem
    for pid in dict.fromkeys(framed.values()):
        if pid not in result.photos:
            continue
        ids = [pt.id for pt in problem.points if framed.get(pt.id) == pid]
        order, known, left = _plan(problem, ids, pid)
        if left:
            result.warnings.append(
                f"point{'s' * (len(left) > 1)} {', '.join(map(repr, left))} in photo {pid!r}: a frame photo gives a "
                "point's ray, not its depth: give its known position, put it on another point along an axis "
                "(\"on\": {\"point\", \"direction\"}), or in a planar face with three points already placed (known "
                "points span a plane)")
        if not order:
            continue
        photo = problem.project.photo(pid)
        i = bundle.layout.photos.index(pid)
        body = next(b for b in bundle.layout.bodies if b.id == photo.camera)
        idx = np.concatenate([bundle.layout.offsets[("body", body.id)] + np.arange(len(body.free)),
                              bundle.layout.offsets[("photo", pid)] + np.arange(bundle.layout.photo_size[pid])])
        where = f"photos[{pid!r}].frame"
        pixels0 = np.concatenate([frame_mod.frame_points(photo.frame)] + [s.marks[0][1] for s in order])
        n_frame = len(frame_mod.frame_points(photo.frame))

        def positions(theta, pixels):
            xv = x.copy()
            xv[idx] = theta
            K = bundle.K(xv, photo.camera)
            _, Rs, Cs = bundle.photo_poses(xv)
            fr = frame_mod.with_points(photo.frame, pixels[:n_frame])
            sim = frame_mod.similarity(fr, K, Rs[i], Cs[i], where)
            camera = (K, Rs[i], sim.translation(Rs[i], -Rs[i] @ Cs[i]), bundle.body_distortion(xv, photo.camera))
            marks = pixels[n_frame:].reshape(-1, 2)
            return np.concatenate(list(_solve(order, known, camera, marks).values()))

        X = positions(x[idx], pixels0).reshape(-1, 3)
        if cov is not None and result.sigma_px:
            Sigma = frame_mod.propagate(positions, x[idx], result.sigma_px**2 * cov.joint_block(idx), pixels0,
                                        result.sigma_px)
            std = np.sqrt(np.clip(np.diag(Sigma), 0.0, None)).reshape(-1, 3)
        else:
            std = np.full(X.shape, np.nan)
        pr = result.photos[pid]
        group = pr.group
        for k, spec in enumerate(order):
            sr = ShapeResult(kind="point", corners={POINT_LABEL: X[k]}, group=group)
            sr.position = X[k]
            sr.position_std = [0.0 if spec.mode == "known" else float(v) for v in std[k]]
            sr.residuals_px = {pid: {POINT_LABEL: pr.project(X[k][None])[0] - spec.marks[0][1]}}
            result.shapes[spec.id] = sr
        _faces(problem, result, {s.id for s in order}, group)


def _plan(problem, ids: list[str], pid: str) -> tuple[list[PointSpec], dict[str, np.ndarray], list[str]]:
    """The forms of the points `ids` (marked in frame photo pid), in an order that places each point's anchors
    first; the known positions they may read; the points left with no form."""
    points = {pt.id: pt for pt in problem.points}
    known = {pt.id: np.asarray(pt.position, float) for pt in problem.points if pt.position is not None}
    placed, order, pending = set(known), [], list(ids)
    progress = True
    while pending and progress:
        progress = False
        for pt_id in list(pending):
            pt = points[pt_id]
            spec = PointSpec(id=pt_id, mode="free", marks=[(pid, np.asarray(pt.marks[pid][POINT_LABEL], float))])
            if pt.position is not None:
                spec.mode, spec.known = "known", known[pt_id]
            elif pt.on is not None and "point" in pt.on and pt.on["point"] in placed:
                spec.mode, spec.axis, spec.anchors = "axis", AXES[pt.on["direction"]], [("point", pt.on["point"])]
            else:
                face = next((f for f in problem.faces if f.planar and pt_id in f.points
                             and sum(m in placed and m != pt_id for m in f.points) >= 3), None)
                if face is None:
                    continue
                spec.mode, spec.face, spec.faces = "plane", face.id, [face.id]
                spec.anchors = [("point", m) for m in face.points if m in placed and m != pt_id][:3]
            placed.add(pt_id)
            order.append(spec)
            pending.remove(pt_id)
            progress = True
    return order, known, pending


def _solve(order: list[PointSpec], known: dict, camera, marks: np.ndarray) -> dict[str, np.ndarray]:
    """Each point's position from its mark (rows of `marks`, in `order`) seen by the camera (K, R, t, lens)."""
    K, R, t, lens = camera
    pos = dict(known)
    out = {}
    for spec, uv in zip(order, marks):
        if spec.mode == "known":
            out[spec.id] = spec.known
            continue
        anchors = [pos[r[1]] for r in spec.anchors]
        check_planes(spec, anchors)
        X0, E = affine_form(spec, anchors)
        pos[spec.id] = out[spec.id] = X0 + E @ _fit(X0, E, uv, K, R, t, lens)
    return out


def _project(X, K, R, t, lens) -> np.ndarray:
    return Camera(K, R, t, *(lens or ())).project(X[None])[0]


def _fit(X0, E, uv, K, R, t, lens) -> np.ndarray:
    """y of X = X0 + E y whose projection is nearest the mark: the ray's, then Gauss-Newton (finite differences)."""
    P = np.column_stack([R, t])
    m = np.linalg.solve(K, np.array([uv[0], uv[1], 1.0]))
    rows = np.array([m[0] * P[2] - P[0], m[1] * P[2] - P[1]])
    y = np.linalg.lstsq(rows[:, :3] @ E, -(rows[:, :3] @ X0 + rows[:, 3]), rcond=None)[0]
    if len(y) == len(uv):  # as many unknowns as coordinates: the ray's point is exact
        return y if lens is None else _gauss_newton(X0, E, uv, K, R, t, lens, y)
    return _gauss_newton(X0, E, uv, K, R, t, lens, y)


def _gauss_newton(X0, E, uv, K, R, t, lens, y) -> np.ndarray:
    scale = np.linalg.norm(X0 - camera_centre(R, t)) + 1.0
    for _ in range(ITERATIONS):
        r = _project(X0 + E @ y, K, R, t, lens) - uv
        h = 1e-7 * scale
        J = np.column_stack([(_project(X0 + E @ (y + h * e), K, R, t, lens)
                              - _project(X0 + E @ (y - h * e), K, R, t, lens)) / (2 * h) for e in np.eye(len(y))])
        y = y - np.linalg.lstsq(J, r, rcond=None)[0]
    return y


def _faces(problem, result, placed: set, group: int) -> None:
    """The faces every member of which is now placed (a framed point, or a known point), as core.solving.points' are."""
    for face in problem.faces:
        members = face.points
        if face.id in result.shapes or not any(m in placed for m in members):
            continue
        if not all(m in result.shapes and result.shapes[m].kind == "point" for m in members):
            lost = next(m for m in members if m not in result.shapes)
            result.warnings.append(f"face {face.id!r}: {lost!r} was not placed, so neither was the face")
            continue
        sr = ShapeResult(kind="face", corners={m: result.shapes[m].position for m in members}, group=group)
        sr.planar = face.planar
        result.shapes[face.id] = sr
