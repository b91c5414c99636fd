"""What one photo's marks say about a shape, before anything is known of the camera.

Paper §1.2 (trapezia) and §1.3 (parallelepipeds, co-hemline trapezia).
Everything here works on homogeneous image points in any coordinates reached
from pixels by a homography N (normally the normaliser of ``geometry``);
directions come out as image vectors ``v`` with ``X_direction ~ K^-1 v``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base.errors import DegenerateInputError
from ..base.geometry import dlt


def trapezium_qs(m: np.ndarray) -> np.ndarray:
    """[q1, q2, q3] = [-m1, m2, m3]^-1 m4 (paper eq. 3), for 4 x 3 homogeneous points."""
    A = np.column_stack([-m[0], m[1], m[2]])
    return np.linalg.solve(A, m[3])


@dataclass
class PlanarView:
    """A trapezium (or a box face) as seen in one photo.

    ``scaled[j]`` is the image point of corner X_j multiplied by the factor that
    makes ``X_j = c K^-1 scaled[j]`` with one common c > 0 (paper eq. 3 with
    the factor alpha4 / r taken out): so differences of rows are the images of
    the side vectors, all with the same scale.
    """

    scaled: np.ndarray  # 4 x 3, rows X1..X4

    @property
    def v12(self) -> np.ndarray:  # X2 - X1
        return self.scaled[1] - self.scaled[0]

    @property
    def v13(self) -> np.ndarray:  # X3 - X1
        return self.scaled[2] - self.scaled[0]

    @property
    def v24(self) -> np.ndarray:  # X4 - X2
        return self.scaled[3] - self.scaled[1]


def planar_view(m: np.ndarray, r: float) -> PlanarView | None:
    """Scaled corners from four homogeneous points X1..X4 with X4 - X3 = r (X2 - X1).

    Returns None when the points cannot be such a trapezium in front of a
    camera (a depth would be negative): the corners are in the wrong order or
    r is wrong. With q4 = 1 the depths are alpha_j ~ (q1/r, q2/r, q3, 1),
    so scaled = (q1, q2, r q3, r) . m_j up to the common factor alpha4 / r.
    """
    q = trapezium_qs(m)
    s = np.array([q[0], q[1], r * q[2], r])
    if np.any(s <= 0):
        return None
    return PlanarView(scaled=s[:, None] * m)


# --------------------------------------------------------------------------- boxes


@dataclass
class BoxView:
    """A parallelepiped as seen in one photo: its projective camera in box coordinates.

    ``P`` maps the box's affine coordinates (i, j, k, 1) to the image, so
    ``M = P[:, :3]`` is the infinite homography of the paper (eq. 13),
    ``[a b c]_camera = mu K^-1 M`` and ``X_000 camera = mu K^-1 P[:, 3]`` with one
    mu > 0.
    """

    P: np.ndarray  # 3 x 4

    @property
    def M(self) -> np.ndarray:
        return self.P[:, :3]

    @property
    def origin(self) -> np.ndarray:
        return self.P[:, 3]


def box_view_dlt(labels: list[str], m: np.ndarray, where: str = "box") -> BoxView:
    """P from six or more labelled corners (a DLT from canonical cube coordinates).

    The paper computes M from exactly six corners of two adjacent faces; a DLT
    (Wilczkowiak, Sturm, Boyer 2005, the paper's ref. [14]) uses every marked
    corner. The cube coordinates are centred for conditioning.
    """
    ijk = np.array([[int(c) for c in lab] for lab in labels], float) - 0.5
    Pc, s = dlt(ijk, m)
    if s[-2] < 1e-9 * s[0]:
        raise DegenerateInputError(
            f"{where}: the marked corners do not determine the box (they lie on one plane or one line "
            "in the photo): mark corners of two adjacent faces",
            field=where,
        )
    P = np.column_stack([Pc[:, :3], Pc[:, 3] - 0.5 * Pc[:, :3].sum(axis=1)])
    if P[2, 3] < 0:  # mu > 0: corner 000 in front of the camera
        P = -P
    return BoxView(P=P)


#: The paper's six points of two co-hemline trapezia, as box corners:
#: X1X2 || X3X4 || X5X6, X1..X4 one face, X1 X2 X5 X6 the adjacent face.
COHEMLINE_LABELS = ("000", "100", "010", "110", "001", "101")


def _cohemline_qs(m: np.ndarray) -> np.ndarray:
    """q1, q2, q3, q5, q6 of the least-squares system (9)-(10), from X1..X6 (6 x 3 homogeneous)."""
    z = np.zeros(3)
    A = np.vstack([np.column_stack([-m[0], m[1], m[2], z, z]), np.column_stack([z, z, m[2], -m[4], m[5]])])
    return np.linalg.lstsq(A, np.concatenate([m[3], m[3]]), rcond=None)[0]


def cohemline_M(m: np.ndarray, r1: float = 1.0, r2: float = 1.0, qs: np.ndarray | None = None) -> np.ndarray:
    """M(r1, r2) of eq. (13) from the six points X1..X6 (6 x 3 homogeneous).

    The columns are the images of X2 - X1, X3 - X1 and X5 - X1, up to one
    common factor; for a parallelepiped (r1 = r2 = 1) they are the edges a,
    b, c. ``qs``: the system's solution if already at hand.
    """
    q1, q2, q3, q5, _q6 = _cohemline_qs(m) if qs is None else qs
    return np.column_stack([q2 * m[1] - q1 * m[0], r1 * q3 * m[2] - q1 * m[0], r2 * q5 * m[4] - q1 * m[0]]) / r1


def cohemline_view(m: np.ndarray, r1: float, r2: float) -> BoxView | None:
    """The projective camera of a co-hemline pair: P = [M(r1, r2) | q1 m1 / r1].

    By eqs. (11) and (14), X_j - X1 = alpha4 K^-1 M[:, .] and X1 = alpha4 q1 / r1
    K^-1 m1 with one depth alpha4 > 0, so P plays the role of a box's. None
    when a depth would be negative (corners in the wrong order, wrong r1, r2).
    """
    qs = _cohemline_qs(m)
    q1, q2, q3, q5, q6 = qs
    depths = np.array([q1 / r1, q2 / r1, q3, 1.0, r2 * q5 / r1, r2 * q6 / r1])  # of X1..X6, times alpha4
    if np.any(depths <= 0):
        return None
    M = cohemline_M(m, r1, r2, qs)
    return BoxView(P=np.column_stack([M, q1 * m[0] / r1]))


def box_face_view(labels: list[str], m: np.ndarray) -> tuple[str, PlanarView] | None:
    """A box seen only by one face: that face as a parallelogram (r = 1).

    Returns the face's two edge names (e.g. "ab") and its planar view, with
    X1 = the face's origin corner, X1->X2 along the first edge, X1->X3 along
    the second.
    """
    have = dict(zip(labels, m))
    for (e1, e2), (i1, i2) in ((("a", "b"), (0, 1)), (("a", "c"), (0, 2)), (("b", "c"), (1, 2))):
        for fixed in (0, 1):
            k = 3 - i1 - i2
            corners = []
            for u, v in ((0, 0), (1, 0), (0, 1), (1, 1)):
                ijk = [0, 0, 0]
                ijk[i1], ijk[i2], ijk[k] = u, v, fixed
                corners.append("".join(map(str, ijk)))
            if all(c in have for c in corners):
                view = planar_view(np.array([have[c] for c in corners]), 1.0)
                if view is not None:
                    return e1 + e2, view
    return None
