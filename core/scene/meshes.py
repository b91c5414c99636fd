"""Meshes of the solved shapes (numpy only); see :mod:`.texturing` for the conventions.

Meshes
------
:func:`box_mesh`: 8 vertices, vertex ``i + 2j + 4k`` at corner ``"ijk"``, six
quads wound so that their normals point out of the box (whichever the
handedness of the edges a, b, c). :func:`trapezium_mesh`: one quad with the
vertices X1, X2, X4, X3 (cyclic order round the shape), seen from both sides.
:func:`face_mesh`: a face's polygon (its points in the project's order), seen
from both sides like a trapezium (a roof slope, a gable, a window).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base.conventions import BOX_LABELS, TRAPEZIUM_LABELS
from ..model.project_model import BOX_QUADS


def vertex_index(label: str) -> int:
    """Mesh vertex of box corner ``"ijk"``: ``i + 2j + 4k``."""
    return int(label[0]) + 2 * int(label[1]) + 4 * int(label[2])


@dataclass
class Mesh:
    """One shape as a polygon mesh: ``vertices`` (N x 3, world), ``faces`` (index tuples)."""

    id: str
    kind: str  # "parallelepiped" | "trapezium" | "face"
    vertices: np.ndarray
    faces: tuple[tuple[int, ...], ...]
    face_names: tuple[str, ...]
    two_sided: bool = False  # a lone quad is seen from both sides
    group: int = 0

    def face_points(self, f: int) -> np.ndarray:
        return self.vertices[list(self.faces[f])]

    def normal(self, f: int) -> np.ndarray:
        """Unit normal of face f (Newell's method: right for any planar polygon, by its winding)."""
        return polygon_normal(self.face_points(f))


def polygon_normal(P: np.ndarray) -> np.ndarray:
    P = np.asarray(P, float)
    # Newell: the sum of P_i x P_(i+1), the cross product written out (np.cross's axis handling costs
    # more than the arithmetic on one face, and the texturing takes the normal of every face)
    Q = P[np.r_[1:len(P), 0]]
    n = np.stack([P[:, 1] * Q[:, 2] - P[:, 2] * Q[:, 1], P[:, 2] * Q[:, 0] - P[:, 0] * Q[:, 2],
                  P[:, 0] * Q[:, 1] - P[:, 1] * Q[:, 0]], axis=1).sum(axis=0)
    norm = np.linalg.norm(n)
    return n / norm if norm > 0 else n


def box_mesh(sid: str, corners, group: int = 0) -> Mesh:
    """The box of corners ``{"ijk": xyz}`` (all eight): vertex ``i + 2j + 4k`` at ``"ijk"``,
    six quads with outward normals."""
    V = np.zeros((8, 3))
    for lab in BOX_LABELS:
        V[vertex_index(lab)] = np.asarray(corners[lab], float)
    a, b, c = V[1] - V[0], V[2] - V[0], V[4] - V[0]
    right_handed = np.linalg.det(np.array([a, b, c])) > 0
    faces = []
    for labels in BOX_QUADS.values():
        idx = tuple(vertex_index(lab) for lab in labels)
        faces.append(idx if right_handed else idx[::-1])
    return Mesh(sid, "parallelepiped", V, tuple(faces), tuple(BOX_QUADS), two_sided=False, group=group)


def trapezium_mesh(sid: str, corners, group: int = 0) -> Mesh:
    """The trapezium of corners ``{"X1": xyz, ...}`` (all four) as one quad X1, X2, X4, X3."""
    X = np.array([corners[lab] for lab in TRAPEZIUM_LABELS], float)
    return Mesh(sid, "trapezium", X[[0, 1, 3, 2]].copy(), ((0, 1, 2, 3),), ("quad",), two_sided=True, group=group)


def face_mesh(sid: str, vertices, group: int = 0) -> Mesh:
    """A face (kind "face") of vertices listed in order round it, as one polygon seen from both sides."""
    V = np.array(list(vertices), float).reshape(-1, 3)
    return Mesh(sid, "face", V, (tuple(range(len(V))),), ("polygon",), two_sided=True, group=group)


def meshes_from_result(result) -> list[Mesh]:
    """A :class:`Mesh` for every shape of a ``core.Result`` (in the result's order); points have none."""
    out = []
    for sid, s in result.shapes.items():
        if s.kind == "point":
            continue
        if s.kind == "face":
            out.append(face_mesh(sid, s.corners.values(), group=int(getattr(s, "group", 0))))
        elif s.kind == "parallelepiped":
            out.append(box_mesh(sid, s.corners, group=int(getattr(s, "group", 0))))
        elif s.kind == "trapezium":
            out.append(trapezium_mesh(sid, s.corners, group=int(getattr(s, "group", 0))))
        else:  # a co-hemline pair: no mesh yet (its corners are not one quad)
            raise ValueError(f"shape {sid!r}: no mesh for a {s.kind}")
    return out
