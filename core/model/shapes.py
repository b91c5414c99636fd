"""Shapes in their own frames, with their priors built into the parameters.

A shape model turns a short vector of free parameters into the shape's
corners in its own frame (the frame the file format prescribes for the first
shape of a group) and gives the derivatives the bundle adjustment needs.
Known priors are not residuals: they remove parameters. A right angle is no
parameter at all; a known ratio ties two lengths to one parameter.

Box frame: corner 000 at the origin, a along +X, face ab in the XY plane,
c on the +Z side. A box labelled left-handed (a, b, c) has b on the -Y side.
Trapezium frame: X1 at the origin, X1->X2 along +X, the shape in the XZ
plane with X3 on the +Z side.
"""

from __future__ import annotations

import math

import numpy as np

from ..base.conventions import BOX_LABELS, COHEMLINE_LABELS, TRAPEZIUM_LABELS
from ..base.errors import ProjectFormatError
from ..base.unionfind import UnionFind
from .project_model import CoHemline, Parallelepiped, Trapezium

_IJK = np.array([[int(c) for c in lab] for lab in BOX_LABELS], float)  # 8 x 3


class KnownLengths:
    """Lengths tied into classes by known ratios; a class is free or fixed.

    length[name] = coef[name] * base[class]. A class with a known member is
    fixed; the caller may fix the class of a reference length to set the scale.
    """

    def __init__(self, names, known: dict, ratios: dict, where: str):
        self.names = list(names)
        uf = UnionFind(self.names)  # length = uf.ratio(name) * length of the class root
        for key, value in ratios.items():
            num, den = key.split("/")
            if not uf.union(num, den, value):  # already tied: the ratio must agree
                if abs(uf.ratio(num) / uf.ratio(den) - value) > 1e-6 * value:
                    raise ProjectFormatError(f"{where}.ratios: the known ratios contradict each other: drop one", field=where)
        self.cls = {n: uf.find(n) for n in self.names}
        self.coef = {n: uf.ratio(n) for n in self.names}
        self.fixed: dict[str, float] = {}  # class root -> base value
        for n, v in known.items():
            root = self.cls[n]
            base = v / self.coef[n]
            if root in self.fixed and abs(self.fixed[root] - base) > 1e-6 * base:
                raise ProjectFormatError(f"{where}: the known lengths and ratios contradict each other", field=where)
            self.fixed[root] = base
        self.roots = []
        for n in self.names:
            if self.cls[n] not in self.roots:
                self.roots.append(self.cls[n])

    def is_fixed(self, name: str) -> bool:
        return self.cls[name] in self.fixed

    def fix(self, name: str, value: float) -> None:
        self.fixed[self.cls[name]] = value / self.coef[name]

    def free_roots(self) -> list[str]:
        return [r for r in self.roots if r not in self.fixed]


class ShapeModel:
    """Interface: names of free parameters, corners, derivatives, description."""

    kind: str
    labels: tuple[str, ...]
    free: list[str]

    def points(self, x: np.ndarray) -> np.ndarray:  # n_labels x 3
        raise NotImplementedError

    def jacobian(self, x: np.ndarray) -> np.ndarray:  # n_labels x 3 x n_free
        raise NotImplementedError

    def describe(self, x: np.ndarray) -> dict[str, dict[str, float]]:
        raise NotImplementedError

    def scale_is_free(self) -> bool:
        raise NotImplementedError

    def fix_scale(self, value: float) -> None:
        """Fix the reference length (box edge a, trapezium X1X2) to `value`."""
        raise NotImplementedError

    def release_scale(self) -> tuple[str, float]:
        """Undo `fix_scale`: the reference length becomes a parameter again; returns its (name, value)."""
        raise NotImplementedError


class BoxModel(ShapeModel):
    """A lattice O + i a + j b + k c; `coeffs` holds (i, j, k) per corner."""

    kind = "parallelepiped"
    labels = BOX_LABELS
    coeffs = _IJK
    edge_index = (0, 4, 2, 1)  # corners 000, 100, 010, 001: origin, ends of a, b, c

    def __init__(self, shape: Parallelepiped):
        self.shape = shape
        self.where = f"shapes[{shape.id!r}].known"
        self.len = KnownLengths("abc", shape.lengths, shape.ratios, self.where)
        self.known_angles = {k: math.radians(v) for k, v in shape.angles_deg.items()}
        self.hand = 1.0
        self._values = {"a": 1.0, "b": 1.0, "c": 1.0, "ab": math.pi / 2, "bc": math.pi / 2, "ca": math.pi / 2}
        self._layout()

    def _layout(self) -> None:
        self.free = [f"len:{r}" for r in self.len.free_roots()] + [
            f"ang:{k}" for k in ("ab", "bc", "ca") if k not in self.known_angles
        ]

    def scale_is_free(self) -> bool:
        return not self.len.is_fixed("a")

    def fix_scale(self, value: float) -> None:
        self.len.fix("a", value)
        self._layout()

    def release_scale(self) -> tuple[str, float]:
        root = self.len.cls["a"]
        value = self.len.fixed.pop(root)
        self._layout()
        return f"len:{root}", value

    def set_values(self, lengths: dict[str, float], angles_rad: dict[str, float], hand: float) -> np.ndarray:
        """Free-parameter vector closest to an estimate (priors override it)."""
        self.hand = 1.0 if hand >= 0 else -1.0
        x = []
        for name in self.free:
            kind, key = name.split(":")
            if kind == "len":
                members = [n for n in "abc" if self.len.cls[n] == key]
                # least squares for the class base from the member estimates
                num = sum(lengths[n] * self.len.coef[n] for n in members)
                den = sum(self.len.coef[n] ** 2 for n in members)
                x.append(num / den)
            else:
                x.append(angles_rad[key])
        return np.array(x, float)

    def _geometry(self, x):
        base = dict(self.len.fixed)
        ang = dict(self.known_angles)
        for name, v in zip(self.free, x):
            kind, key = name.split(":")
            if kind == "len":
                base[key] = v
            else:
                ang[key] = v
        L = {n: self.len.coef[n] * base[self.len.cls[n]] for n in "abc"}
        return L, ang, base

    def _edges(self, L, ang):
        g, al, be = ang["ab"], ang["bc"], ang["ca"]
        h = self.hand
        cg, sg = math.cos(g), math.sin(g)
        cx = math.cos(be)
        cy = (math.cos(al) - math.cos(be) * cg) / sg
        cz2 = 1.0 - cx * cx - cy * cy
        cz = math.sqrt(max(cz2, 1e-12))
        a = np.array([L["a"], 0.0, 0.0])
        bu = np.array([cg, h * sg, 0.0])
        cu = np.array([cx, h * cy, cz])
        return a, L["b"] * bu, L["c"] * cu, (bu, cu, cx, cy, cz, cg, sg)

    def points(self, x: np.ndarray) -> np.ndarray:
        L, ang, _ = self._geometry(x)
        a, b, c, _ = self._edges(L, ang)
        return self.coeffs @ np.vstack([a, b, c])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        L, ang, _ = self._geometry(x)
        _, _, _, (bu, cu, cx, cy, cz, cg, sg) = self._edges(L, ang)
        h = self.hand
        al, be = ang["bc"], ang["ca"]
        J = np.zeros((len(self.coeffs), 3, len(self.free)))
        i, j, k = self.coeffs[:, 0:1], self.coeffs[:, 1:2], self.coeffs[:, 2:3]
        for col, name in enumerate(self.free):
            kind, key = name.split(":")
            if kind == "len":
                d = np.zeros(3)
                da = np.array([1.0, 0, 0]) * self.len.coef["a"] * (self.len.cls["a"] == key)
                db = bu * self.len.coef["b"] * (self.len.cls["b"] == key)
                dc = cu * self.len.coef["c"] * (self.len.cls["c"] == key)
                J[:, :, col] = i * da + j * db + k * dc + d
                continue
            # derivative of the unit vectors of b and c with respect to one angle
            dbu = np.zeros(3)
            if key == "ab":
                dbu = np.array([-sg, h * cg, 0.0])
                dcx = 0.0
                dcy = (math.cos(be) - math.cos(al) * cg) / (sg * sg)
            elif key == "bc":
                dcx = 0.0
                dcy = -math.sin(al) / sg
            else:  # "ca"
                dcx = -math.sin(be)
                dcy = math.sin(be) * cg / sg
            dcz = -(cx * dcx + cy * dcy) / cz
            dcu = np.array([dcx, h * dcy, dcz])
            J[:, :, col] = j * (L["b"] * dbu) + k * (L["c"] * dcu)
        return J

    def describe(self, x: np.ndarray) -> dict[str, dict[str, float]]:
        L, ang, _ = self._geometry(x)
        return {
            "lengths": {n: float(L[n]) for n in "abc"},
            "angles_deg": {k: float(math.degrees(ang[k])) for k in ("ab", "bc", "ca")},
        }


class TrapeziumModel(ShapeModel):
    """X1 = 0, X2 = L e_x, X3 = L (p, 0, q), X4 = X3 + r L e_x, with (p, q) = t (cos, sin) theta."""

    kind = "trapezium"
    labels = TRAPEZIUM_LABELS

    def __init__(self, shape: Trapezium):
        self.shape = shape
        self.r = float(shape.r)
        self.length = shape.length
        iso = shape.isosceles and abs(self.r - 1.0) > 1e-12
        th = None if shape.angle_deg is None else math.radians(shape.angle_deg)
        t = shape.t
        self.p_fixed = None
        self.mode = "pq"  # free p and q
        if iso:
            self.p_fixed = (1.0 - self.r) / 2.0
            if th is not None:
                if abs(math.cos(th)) < 1e-12:
                    raise ProjectFormatError(
                        f"shapes[{shape.id!r}].known: an isosceles trapezium with r != 1 has no right angle: "
                        "drop one of the two",
                        field=f"shapes[{shape.id!r}].known",
                    )
                t = self.p_fixed / math.cos(th)
                if t <= 0:
                    raise ProjectFormatError(
                        f"shapes[{shape.id!r}].known: isosceles with r = {self.r:g} needs an angle "
                        f"{'above' if self.r > 1 else 'below'} 90 degrees: check the angle or r",
                        field=f"shapes[{shape.id!r}].known",
                    )
            if t is not None:
                if t <= abs(self.p_fixed):
                    raise ProjectFormatError(
                        f"shapes[{shape.id!r}].known: t = {t:g} is too short for an isosceles trapezium with "
                        f"r = {self.r:g}: check t or r",
                        field=f"shapes[{shape.id!r}].known",
                    )
                self.mode = "fixed"
                self.pq = (self.p_fixed, math.sqrt(t * t - self.p_fixed**2))
            else:
                self.mode = "q"
        elif th is not None and t is not None:
            self.mode = "fixed"
            self.pq = (t * math.cos(th), t * math.sin(th))
        elif th is not None:
            self.mode = "t"
            self.theta = th
        elif t is not None:
            self.mode = "theta"
            self.t = t
        self.scale_fixed = self.length
        self._layout()

    def _layout(self):
        self.free = [] if self.scale_fixed is not None else ["len:L"]
        self.free += {"pq": ["p", "q"], "q": ["q"], "t": ["t"], "theta": ["theta"], "fixed": []}[self.mode]

    def scale_is_free(self) -> bool:
        return self.scale_fixed is None

    def fix_scale(self, value: float) -> None:
        self.scale_fixed = value
        self._layout()

    def release_scale(self) -> tuple[str, float]:
        value, self.scale_fixed = self.scale_fixed, None
        self._layout()
        return "len:L", value

    def set_values(self, L: float, t: float, theta: float) -> np.ndarray:
        x = []
        for name in self.free:
            x.append({"len:L": L, "p": t * math.cos(theta), "q": t * math.sin(theta), "t": t, "theta": theta}[name])
        return np.array(x, float)

    def _pq(self, x):
        v = dict(zip(self.free, x))
        L = v.get("len:L", self.scale_fixed)
        if self.mode == "pq":
            p, q = v["p"], v["q"]
        elif self.mode == "q":
            p, q = self.p_fixed, v["q"]
        elif self.mode == "t":
            p, q = v["t"] * math.cos(self.theta), v["t"] * math.sin(self.theta)
        elif self.mode == "theta":
            p, q = self.t * math.cos(v["theta"]), self.t * math.sin(v["theta"])
        else:
            p, q = self.pq
        return L, p, q, v

    def points(self, x: np.ndarray) -> np.ndarray:
        L, p, q, _ = self._pq(x)
        return L * np.array([[0.0, 0, 0], [1.0, 0, 0], [p, 0, q], [p + self.r, 0, q]])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        L, p, q, v = self._pq(x)
        J = np.zeros((4, 3, len(self.free)))
        for col, name in enumerate(self.free):
            if name == "len:L":
                J[:, :, col] = np.array([[0.0, 0, 0], [1.0, 0, 0], [p, 0, q], [p + self.r, 0, q]])
                continue
            if name == "p":
                dp, dq = 1.0, 0.0
            elif name == "q":
                dp, dq = 0.0, 1.0
            elif name == "t":
                dp, dq = math.cos(self.theta), math.sin(self.theta)
            else:  # theta
                dp, dq = -self.t * math.sin(v["theta"]), self.t * math.cos(v["theta"])
            J[2, :, col] = J[3, :, col] = L * np.array([dp, 0.0, dq])
        return J

    def describe(self, x: np.ndarray) -> dict[str, dict[str, float]]:
        L, p, q, _ = self._pq(x)
        t = math.hypot(p, q)
        X = self.points(x)
        return {
            "lengths": {
                "X1X2": float(L),
                "X3X4": float(self.r * L),
                "X1X3": float(t * L),
                "X2X4": float(np.linalg.norm(X[3] - X[1])),
            },
            "angles_deg": {"X1": float(math.degrees(math.atan2(q, p)))},
            "invariants": {"r": self.r, "t": float(t), "angle_deg": float(math.degrees(math.atan2(q, p)))},
        }


class CoHemlineModel(BoxModel):
    """Two trapezia sharing X1X2: X1 = 0, X2 = a, X3 = b, X4 = b + r1 a, X5 = c, X6 = c + r2 a.

    In the box's frame (a along +X, b in the XY plane, c on the +Z side).
    """

    kind = "cohemline"
    labels = COHEMLINE_LABELS
    edge_index = (0, 1, 2, 4)

    def __init__(self, shape: CoHemline):
        super().__init__(shape)
        self.coeffs = np.array(
            [[0, 0, 0], [1, 0, 0], [0, 1, 0], [shape.r1, 1, 0], [0, 0, 1], [shape.r2, 0, 1]], float
        )


def make_model(shape) -> ShapeModel:
    if shape.kind == "parallelepiped":
        return BoxModel(shape)
    if shape.kind == "cohemline":
        return CoHemlineModel(shape)
    return TrapeziumModel(shape)


def reference_length(model: ShapeModel, x: np.ndarray) -> float:
    """The length that `fix_scale` fixes: box (or co-hemline) edge a, trapezium X1X2."""
    d = model.describe(x)["lengths"]
    return d["X1X2"] if model.kind == "trapezium" else d["a"]


def has_known_length(shape) -> bool:
    if shape.kind == "trapezium":
        return shape.length is not None
    return bool(shape.lengths)
