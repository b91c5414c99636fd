"""A lines set's bundle terms: each marked point's residual, its distance to the image of its 3D line, and
their Jacobian (`LineTerms`, used by `bundle.Bundle` beside `points.PointTerms`).

The model is `lines`' (see its docstring): a marked line is the line through its set's vanishing point
and c + phi n, phi its one parameter. Where the body has a lens distortion each mark is undistorted, dropped
onto the model line and the foot distorted back, so the residual is in the photo's pixels like a corner's
(`LineTerms._through_lens`).
"""

from __future__ import annotations

import numpy as np

from ..camera.distortion import distort_jacobian, undistort  # (k1, k2 broadcast: one pair a point)
from ..base.geometry import homogeneous, left_jacobian, skew
from ..model.result_model import LinesResult
from .lines import BEYOND_FOLD_PX, EDGE_CORNERS, LineObservation


class LineTerms:
    """The lines' residuals (one per marked point) and their Jacobian, for a `Bundle`.

    Parameters: one phi per marked line (in the photo's block, after its pose), two per set of free
    direction (a tangent-plane step d = d0 + B theta: lines ignore d's length, so no normalisation is
    needed); sets along x, y, z have none (the group's axes) and sets along an edge use that shape's pose
    and form. Everything else (intrinsics, photo rotations) is the bundle's own.
    """

    def __init__(self, bundle, observations: list[LineObservation], directions: dict[str, np.ndarray]):
        L = bundle.layout
        self.bundle = bundle
        self.memo = None  # (x, what `_lines` computed at x)
        self.observations = observations
        self.sets = []  # (id, kind, data) with kind "fixed" (d), "free" (d0, B, column) or "edge" (shape, i, j)
        set_index = {}
        for o in observations:
            s = o.shape
            if s.id in set_index:
                continue
            set_index[s.id] = len(self.sets)
            d = directions[s.id]
            if isinstance(s.direction, dict):
                sid = s.direction["shape"]
                i, j = EDGE_CORNERS[bundle.models[sid].kind][s.direction["edge"]]
                self.sets.append((s.id, "edge", (sid, i, j)))
            elif s.direction is None:
                B = np.linalg.svd(d[None, :])[2][1:].T  # 3 x 2, orthonormal, orthogonal to d
                self.sets.append((s.id, "free", (d, B, L.offsets[("direction", s.id)])))
            else:
                self.sets.append((s.id, "fixed", d))
        self.set_index = set_index
        # per line
        c, n, lb, lp, ls, lcol = [], [], [], [], [], []
        # per point
        m, owner = [], []
        self.slices = []
        row = 0
        for o in observations:
            col0 = L.offsets[("line", (o.photo.id, o.shape.id))]
            first = len(c)
            for k, f in enumerate(o.fits):
                c.append(f.centroid)
                n.append(f.normal)
                lb.append(bundle.body_index[o.photo.camera])
                lp.append(bundle.photo_index[o.photo.id])
                ls.append(set_index[o.shape.id])
                lcol.append(col0 + k)
            m.append(o.uv)
            owner.append(first + o.line_of_point)
            self.slices.append(slice(row, row + len(o.uv)))
            row += len(o.uv)
        self.c, self.n = np.array(c).reshape(-1, 2), np.array(n).reshape(-1, 2)
        self.l_body, self.l_photo, self.l_set = np.array(lb, int), np.array(lp, int), np.array(ls, int)
        self.l_col = np.array(lcol, int)
        self.m = homogeneous(np.vstack(m)) if m else np.zeros((0, 3))
        self.owner = np.concatenate(owner) if owner else np.zeros(0, int)
        self.n_points = len(self.m)

    # the model
    def directions(self, x) -> np.ndarray:
        """World directions of the sets (not normalised: lines ignore the length)."""
        b = self.bundle
        D = np.zeros((len(self.sets), 3))
        for k, (_, kind, data) in enumerate(self.sets):
            if kind == "fixed":
                D[k] = data
            elif kind == "free":
                d0, B, col = data
                D[k] = d0 + B @ x[col : col + 2]
            else:
                sid, i, j = data
                _, Rs, _ = b.shape_poses(x)
                P = b.models[sid].points(b.form(x, sid))
                D[k] = Rs[b.shape_index[sid]] @ (P[j] - P[i])
        return D

    def _lines(self, x):
        """(intrinsics, rho, photo rotations, directions, camera-frame directions, each line's K, vanishing
        points, points on the lines, model lines, signs), kept for the last x: a result asks for the residuals,
        lines and vanishing points at one x, the optimiser for the residuals and the Jacobian. The bundle drops
        them with its own (`Bundle.forget`) when something x does not show changes."""
        if self.memo is not None and np.array_equal(self.memo[0], x):
            return self.memo[1]
        out = self._lines_uncached(x)
        self.memo = (np.array(x, copy=True), out)
        return out

    def _lines_uncached(self, x):
        b = self.bundle
        intr = b.intrinsics(x)
        rho, Rp, _ = b.photo_poses(x)
        K = np.zeros((len(intr), 3, 3))
        K[:, 0, 0], K[:, 1, 1], K[:, 0, 1], K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = (
            intr[:, 0], intr[:, 1], intr[:, 2], intr[:, 3], intr[:, 4], 1.0)
        D = self.directions(x)
        w = np.einsum("lij,lj->li", Rp[self.l_photo], D[self.l_set])  # camera-frame directions
        Kl = K[self.l_body]
        v = np.einsum("lij,lj->li", Kl, w)  # vanishing points
        phi = x[self.l_col]
        p = homogeneous(self.c + phi[:, None] * self.n)
        line = np.cross(v, p)
        sign = np.sign(np.einsum("li,li->l", line[:, :2], self.n))
        sign[sign == 0] = 1.0
        return intr, rho, Rp, D, w, Kl, v, p, line, sign

    def image_lines(self, x) -> np.ndarray:
        """Each marked line's model line, homogeneous pixels with (a, b) the unit normal along the fit's."""
        *_, line, sign = self._lines(x)
        return line * (sign / np.hypot(line[:, 0], line[:, 1]))[:, None]

    def vanishing_points(self, x) -> np.ndarray:
        """Per marked line (homogeneous pixels) the vanishing point of its set in its photo."""
        return self._lines(x)[6]

    def residuals(self, x) -> np.ndarray:
        """Signed distances (pixels) of the points to their lines (through the lens: `_through_lens`)."""
        if not self.n_points:  # no lines marked (a box's project): nothing to compute
            return np.zeros(0)
        if self.bundle.distorted:
            return self._through_lens(x, *self._lines(x)[-2:])[0]
        lines = self.image_lines(x)
        return np.einsum("pi,pi->p", self.m, lines[self.owner])

    def _through_lens(self, x, line, sign, jacobian: bool = False):
        """The residuals of a bundle whose bodies have lens distortion, in the photo's distorted pixels.

        The model line is straight in the ideal (undistorted) pixels of K; the photo shows it as a curve.
        Each mark m_d is undistorted to m_u (K, the body's k1, k2), m_u is dropped perpendicularly onto the
        line at p, p is distorted back to q, and the residual is n . (m_d - q), n the line's unit normal:
        zero exactly when the mark lies on the curve, and to first order the mark's distance from the curve
        (q is the curve's point next to the mark, n its normal up to the small turn the lens gives it), so
        the residual is in the photo's pixels like a corner's. Without distortion it is the pinhole's
        perpendicular distance exactly. A mark beyond the distortion's fold (no undistorted position, only
        while the refinement tries a step) gets the residual `BEYOND_FOLD_PX`, which no step accepts.

        Returns (r, and with `jacobian`: dr/d line (P x 3), dr/d body parameters (P x maxb)).
        """
        b = self.bundle
        o = self.owner
        body = self.l_body[o]
        intr, dist = b.intrinsics(x)[body], b.distortion(x)[body]
        n = len(o)
        K2 = np.zeros((n, 2, 2))
        K2[:, 0, 0], K2[:, 0, 1], K2[:, 1, 1] = intr[:, 0], intr[:, 2], intr[:, 1]
        K2inv = np.linalg.inv(K2)
        c = intr[:, 3:5]
        md = self.m[:, :2]
        xd = np.einsum("pij,pj->pi", K2inv, md - c)
        xu = xd.copy()
        for i, bl in enumerate(b.layout.bodies):
            sel = body == i
            if bl.distortion0 is not None and sel.any():
                k1, k2 = b.distortion(x)[i]
                xu[sel] = undistort(xd[sel], k1, k2, beyond_fold="nan")
        mu = np.einsum("pij,pj->pi", K2, xu) + c
        lp = line[o]
        h = np.hypot(lp[:, 0], lp[:, 1])  # not norm: its squares overflow for the lines of a 2^31 px photo
        nl = lp[:, :2] / h[:, None]
        e = (np.einsum("pi,pi->p", lp[:, :2], mu) + lp[:, 2]) / h
        foot = mu - e[:, None] * nl
        y = np.einsum("pij,pj->pi", K2inv, foot - c)
        s2 = np.sum(y * y, axis=1)
        yd = y * (1.0 + dist[:, 0] * s2 + dist[:, 1] * s2 * s2)[:, None]
        q = np.einsum("pij,pj->pi", K2, yd) + c
        sp = sign[o]
        r = sp * np.einsum("pi,pi->p", nl, md - q)
        beyond = ~np.isfinite(r)
        r[beyond] = BEYOND_FOLD_PX
        if not jacobian:
            return (r,)
        # dq / dp = K2 Jd(y) K2^-1; d m_u / d m_d = K2 Jd(x_u)^-1 K2^-1 (implicit function theorem)
        xu_safe = np.where(beyond[:, None], xd, xu)
        Qp = K2 @ distort_jacobian(y, dist[:, 0], dist[:, 1]) @ K2inv
        A = np.linalg.inv(distort_jacobian(xu_safe, dist[:, 0], dist[:, 1]))
        M = K2 @ A @ K2inv
        eye = np.eye(2)
        P_perp = eye - nl[:, :, None] * nl[:, None, :]
        dn_dl = np.concatenate([P_perp / h[:, None, None], np.zeros((n, 2, 1))], axis=2)
        de_dl = (np.column_stack([mu, np.ones(n)]) - e[:, None] * np.column_stack([nl, np.zeros(n)])) / h[:, None]
        dp_dl = -nl[:, :, None] * de_dl[:, None, :] - e[:, None, None] * dn_dl
        dr_dl = sp[:, None] * (np.einsum("pi,pij->pj", md - q, dn_dl) - np.einsum("pi,pij->pj", nl, Qp @ dp_dl))
        L = b.layout
        maxb = max((len(bl.free) for bl in L.bodies), default=0)
        dr_db = np.zeros((n, maxb))
        for i, bl in enumerate(L.bodies):
            sel = body == i
            if not sel.any():
                continue
            for j, name in enumerate(bl.free):
                dK2, dc = np.zeros((2, 2)), np.zeros(2)
                if name in ("k1", "k2"):
                    power = 1 if name == "k1" else 2
                    dmu = -np.einsum("pij,pj->pi", K2[sel] @ A[sel], xu_safe[sel] * (np.sum(xu_safe[sel] ** 2, axis=1) ** power)[:, None])
                    dq_direct = np.einsum("pij,pj->pi", K2[sel], y[sel] * (s2[sel] ** power)[:, None])
                else:
                    if name == "f":
                        dK2[0, 0] = bl.S
                        if "fv" not in bl.free:
                            dK2[1, 1] = bl.S * bl.aspect
                    elif name == "fv":
                        dK2[1, 1] = bl.S
                    elif name == "s":
                        dK2[0, 1] = bl.S
                    elif name == "u0":
                        dc[0] = bl.S
                    else:
                        dc[1] = bl.S
                    dmu = (xu_safe[sel] @ dK2.T + dc) - np.einsum("pij,pj->pi", M[sel], xd[sel] @ dK2.T + dc)
                    dq_direct = (yd[sel] @ dK2.T + dc) - np.einsum("pij,pj->pi", Qp[sel], y[sel] @ dK2.T + dc)
                dp = np.einsum("pij,pj->pi", P_perp[sel], dmu)
                dq = np.einsum("pij,pj->pi", Qp[sel], dp) + dq_direct
                dr_db[sel, j] = -sp[sel] * np.einsum("pi,pi->p", nl[sel], dq)
        dr_dl[beyond] = 0.0
        dr_db[beyond] = 0.0
        return r, dr_dl, dr_db

    def jacobian_blocks(self, x, row0: int):
        """(values, rows, cols) of the non-zero entries, rows from row0."""
        b, L = self.bundle, self.bundle.layout
        intr, rho, Rp, D, w, Kl, v, p, line, sign = self._lines(x)
        o = self.owner
        if b.distorted:
            _, dr_dl, dr_db = self._through_lens(x, line, sign, jacobian=True)
        else:
            h = np.linalg.norm(line[:, :2], axis=1)
            lp, hp, sp = line[o], h[o], sign[o]
            dist = np.einsum("pi,pi->p", self.m, lp)
            # dist / hp^3 written so that a wild trial step of the optimiser (a line's |(a, b)| near 1e103, a
            # detected York photo's) underflows to 0 instead of overflowing with a RuntimeWarning
            dist_hp3 = dist / hp * (1.0 / hp) ** 2
            dr_dl = sp[:, None] * (self.m / hp[:, None]
                                   - dist_hp3[:, None] * np.column_stack([lp[:, 0], lp[:, 1], np.zeros(len(o))]))
            dr_db = None
        dr_dv = np.cross(p[o], dr_dl)  # l = v x p: dr/dv = dr/dl (-[p]x) = p x dr/dl
        vals, cols = [], []
        # intrinsics: v = K w
        wl = w[o]
        maxb = max((len(bl.free) for bl in L.bodies), default=0)
        Vb, Cb = np.zeros((len(o), maxb)), -np.ones((len(o), maxb), int)
        for i, bl in enumerate(L.bodies):
            sel = slice(None) if len(L.bodies) == 1 else np.flatnonzero(self.l_body[o] == i)
            off = L.offsets[("body", bl.id)]
            a, wb = dr_dv[sel], wl[sel]
            for j, name in enumerate(bl.free):
                # dr/dv . dv/d(name), dv the vanishing point's move (k1, k2 do not move it, only where the marks'
                # curve runs: dr_db alone)
                if name == "f":
                    dv = a[:, 0] * wb[:, 0]
                    if "fv" not in bl.free:
                        dv = dv + a[:, 1] * (bl.aspect * wb[:, 1])
                elif name == "fv":
                    dv = a[:, 1] * wb[:, 1]
                elif name == "s":
                    dv = a[:, 0] * wb[:, 1]
                elif name == "u0":
                    dv = a[:, 0] * wb[:, 2]
                elif name == "v0":
                    dv = a[:, 1] * wb[:, 2]
                else:
                    dv = 0.0
                Vb[sel, j] = bl.S * dv
                if dr_db is not None:
                    Vb[sel, j] += dr_db[sel, j]
                Cb[sel, j] = off + j
        vals.append(Vb)
        cols.append(Cb)
        # photo rotation: d(R d)/d rho = -[R d]x J_l(rho)
        dr_dw = np.einsum("pi,pij->pj", dr_dv, Kl[o])
        Jl = left_jacobian(rho)[self.l_photo[o]]
        vals.append(np.einsum("pi,pij->pj", np.cross(wl, dr_dw), Jl))  # dr/dw (-[w]x) = w x dr/dw
        photo_off = np.array([L.offsets[("photo", pid)] for pid in L.photos], int)
        cols.append(photo_off[self.l_photo[o]][:, None] + np.arange(3))
        # phi: l = [v]x p, dp/dphi = (n, 0)
        dl_dphi = np.cross(v[o], np.column_stack([self.n[o], np.zeros(len(o))]))
        vals.append(np.einsum("pi,pi->p", dr_dl, dl_dphi)[:, None])
        cols.append(self.l_col[o][:, None])
        direction = _direction_blocks(self, x, dr_dw, Rp, D)
        if direction is not None:
            vals.append(direction[0])
            cols.append(direction[1])
        V = np.concatenate(vals, axis=1)
        C = np.concatenate(cols, axis=1)
        rows = np.broadcast_to((row0 + np.arange(len(o)))[:, None], V.shape)
        keep = C >= 0
        return V[keep], rows[keep], C[keep]

    # the result
    def results(self, x, group_of: dict[str, int]) -> dict:
        """A `LinesResult` per set: direction, vanishing points, residuals (std: `direction_std`)."""
        if not self.sets:
            return {}
        b = self.bundle
        D = self.directions(x)
        lines = self.image_lines(x)
        vps = self.vanishing_points(x)
        dist = self.residuals(x)
        out = {}
        for k, (sid, _, _) in enumerate(self.sets):
            shape = b.problem.project.shape(sid)
            out[sid] = LinesResult(direction=D[k] / np.linalg.norm(D[k]), axis=shape.direction, group=group_of.get(sid, 0))
        line0 = 0
        for o, sl in zip(self.observations, self.slices):
            r = out[o.shape.id]
            nl = len(o.fits)
            own = self.owner[sl] - line0
            v = vps[line0]
            S = max(o.photo.size)
            if abs(v[2]) * 1e9 <= S * np.linalg.norm(v[:2]):  # a point further than a billion photo widths
                r.vanishing_points[o.photo.id] = None
                r.image_directions[o.photo.id] = v[:2] / np.linalg.norm(v[:2])
            else:
                r.vanishing_points[o.photo.id] = v[:2] / v[2]
            normals = lines[line0 : line0 + nl, :2]
            r.line_normals[o.photo.id] = normals
            d = dist[sl]
            if np.all(np.diff(own) >= 0):  # the points line by line, as the marks hold them: slices
                ends = np.cumsum(np.bincount(own, minlength=nl)).tolist()
                r.distances_px[o.photo.id] = [d[a:b] for a, b in zip([0] + ends[:-1], ends)]
            else:
                r.distances_px[o.photo.id] = [d[own == i] for i in range(nl)]
            r.residuals_px[o.photo.id] = dict(zip(o.labels, -d[:, None] * normals[own]))
            line0 += nl
        for r in out.values():
            d = np.concatenate([np.concatenate(v) for v in r.distances_px.values()])
            r.rms_px = float(np.sqrt(np.mean(d**2))) if len(d) else 0.0
        return out

    def direction_std(self, x, cov, sigma: float, results: dict) -> None:
        """Per-axis std of each set's unit direction: 0 for an axis, from the covariance for the others."""
        b, L = self.bundle, self.bundle.layout
        D = self.directions(x)
        for k, (sid, kind, data) in enumerate(self.sets):
            r = results[sid]
            if kind == "fixed":
                r.direction_std = np.zeros(3)
                continue
            d = D[k]
            P = (np.eye(3) - np.outer(d, d) / (d @ d)) / np.linalg.norm(d)  # d(d / |d|) / dd
            if kind == "free":
                _, B, col = data
                G, idx = P @ B, col + np.arange(2)
            else:
                shape_id, i, j = data
                si = b.shape_index[shape_id]
                delta, Rs, _ = b.shape_poses(x)
                xf = b.form(x, shape_id)
                blocks, idx = [], []
                if shape_id not in L.fixed_pose:
                    blocks.append(-skew(d) @ left_jacobian(delta[si]))
                    idx.append(L.offsets[("pose", shape_id)] + np.arange(3))
                if len(xf):
                    Jm = b.models[shape_id].jacobian(xf)
                    blocks.append(Rs[si] @ (Jm[j] - Jm[i]))
                    idx.append(L.offsets[("form", shape_id)] + np.arange(len(xf)))
                if not blocks:
                    r.direction_std = np.zeros(3)
                    continue
                G, idx = P @ np.hstack(blocks), np.concatenate(idx)
            C = cov.block(idx)
            std = sigma * np.sqrt(np.clip(np.einsum("ij,jk,ik->i", G, C, G), 0.0, None))
            r.direction_std = np.where(std < 1e-12, 0.0, std)  # round-off where priors fix it (a right angle)


def _direction_blocks(terms: LineTerms, x, dr_dw, Rp, D):
    """(values, columns) of each point's row of `terms` for the sets' directions (-1: no column), or None when
    every set's direction is fixed (the world axes')."""
    if all(kind == "fixed" for _, kind, _ in terms.sets):
        return None
    b, L, o = terms.bundle, terms.bundle.layout, terms.owner
    dr_dD = np.einsum("pi,pij->pj", dr_dw, Rp[terms.l_photo[o]])
    maxd = 2
    for _, kind, data in terms.sets:
        if kind == "edge":
            maxd = max(maxd, 3 + len(b.models[data[0]].free))
    Vd, Cd = np.zeros((len(o), maxd)), -np.ones((len(o), maxd), int)
    pset = terms.l_set[o]
    for k, (_, kind, data) in enumerate(terms.sets):
        if kind == "fixed":
            continue
        sel = pset == k
        if not sel.any():
            continue
        if kind == "free":
            _, B, col = data
            Vd[sel, :2] = dr_dD[sel] @ B
            Cd[sel, :2] = col + np.arange(2)
            continue
        sid, i, j = data
        si = b.shape_index[sid]
        delta, Rs, _ = b.shape_poses(x)
        xf = b.form(x, sid)
        nf = len(xf)
        if sid not in L.fixed_pose:
            dD = -skew(D[k]) @ left_jacobian(delta[si])
            Vd[sel, :3] = dr_dD[sel] @ dD
            Cd[sel, :3] = L.offsets[("pose", sid)] + np.arange(3)
        if nf:
            Jm = b.models[sid].jacobian(xf)
            dD = Rs[si] @ (Jm[j] - Jm[i])  # 3 x nf
            Vd[sel, 3 : 3 + nf] = dr_dD[sel] @ dD
            Cd[sel, 3 : 3 + nf] = L.offsets[("form", sid)] + np.arange(nf)
    return Vd, Cd
