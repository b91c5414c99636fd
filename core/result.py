"""The result of a solve, and its file form (``trapeze.result`` version 1).

Camera model (from the contract): ``x_cam = R @ X_world + t``,
``[u, v, 1] ~ K @ x_cam``, OpenCV camera axes (x right, y down, z forward),
pixels with the centre of the top-left pixel at (0.5, 0.5).

Fields beyond the contract (allowed: readers ignore unknown fields):
per photo ``group``, ``position`` (camera centre in the world) and
``residuals_px``-based statistics; per shape ``std`` (of lengths and angles),
``residuals_px`` (per photo, per mark) and ``group``; top level ``groups``,
``sigma_px`` (the marking noise the standard deviations use),
``sigma_source`` (where it comes from), ``sigma_residuals_px`` (what the
residuals alone imply), ``sigma_prior_px`` (the a-priori noise), ``dof`` and
``iterations``. Files without the newer fields still read (as None).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ProjectFormatError
from .project import BOX_LABELS

FORMAT = "trapeze.result"
VERSION = 1


@dataclass
class PhotoResult:
    K: np.ndarray  # 3x3
    R: np.ndarray  # 3x3, camera_from_world rotation
    t: np.ndarray  # 3, camera_from_world translation
    rms_px: float
    std: dict[str, float | None] = field(default_factory=dict)  # fu, fv, u0, v0, s
    group: int = 0
    position_std: list[float] | None = None  # std of the camera centre (world units)

    @property
    def position(self) -> np.ndarray:
        """The camera centre in world coordinates."""
        return -self.R.T @ self.t

    def project(self, X: np.ndarray) -> np.ndarray:
        """Pixels of world points X (N x 3)."""
        x = (self.R @ np.asarray(X, float).T).T + self.t
        uvw = (self.K @ x.T).T
        return uvw[:, :2] / uvw[:, 2:3]


@dataclass
class ShapeResult:
    kind: str
    corners: Any  # box: {label: xyz}; trapezium: 4 x 3 (X1..X4)
    lengths: dict[str, float] = field(default_factory=dict)  # box a, b, c; trapezium "X1X2" ...
    angles_deg: dict[str, float] = field(default_factory=dict)
    std: dict[str, dict[str, float | None]] = field(default_factory=dict)  # "lengths"/"angles_deg"/...
    residuals_px: dict[str, Any] = field(default_factory=dict)  # photo -> marks like the project's
    group: int = 0
    # trapezium similarity invariants
    r: float | None = None
    t: float | None = None
    angle_deg: float | None = None


@dataclass
class Result:
    photos: dict[str, PhotoResult]
    shapes: dict[str, ShapeResult]
    warnings: list[str] = field(default_factory=list)
    method: str = "linear+bundle"
    rms_px: float = 0.0
    sigma_px: float | None = None  # the marking noise the std use (see core.solver.marking_sigma)
    dof: int = 0  # residual degrees of freedom: marked coordinates minus unknowns
    sigma_source: str | None = None  # "given", "prior+residuals" or "prior" (None: an older file)
    sigma_residuals_px: float | None = None  # sqrt(RSS / dof); None without redundancy
    sigma_prior_px: float | None = None  # the a-priori marking noise pooled in
    iterations: int = 0
    groups: list[dict] = field(default_factory=list)  # {"photos": [...], "shapes": [...], "frame": id}


def describe_sigma(result) -> str:
    """One line: the residual degrees of freedom and the marking noise the std use (a Result or its dict)."""
    get = result.get if isinstance(result, dict) else lambda k: getattr(result, k, None)
    dof, sigma, source = get("dof"), get("sigma_px"), get("sigma_source")
    res, prior = get("sigma_residuals_px"), get("sigma_prior_px")
    head = f"{dof} residual dof"
    if sigma is None:
        return f"{head}, no redundancy: no marking noise estimate"
    if source == "given":
        return f"{head}, marking noise {sigma:.2g} px (given)"
    if source == "prior":
        return f"{head}, marking noise {sigma:.2g} px assumed (a-priori; the residuals cannot check it)"
    if source == "prior+residuals" and res is not None and prior is not None:
        return f"{head}, marking noise {sigma:.2g} px (residuals {res:.2g} px pooled with the a-priori {prior:.3g} px)"
    return f"{head}, marking noise {sigma:.2g} px (from the residuals)"  # files from before the a-priori noise


def _f(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if np.isfinite(x) else None


def _mat(a) -> list:
    return [[float(v) for v in row] for row in np.asarray(a, float)]


def result_to_dict(result: Result) -> dict:
    photos = {}
    for pid, p in result.photos.items():
        photos[pid] = {
            "K": _mat(p.K),
            "R": _mat(p.R),
            "t": [float(v) for v in p.t],
            "rms_px": float(p.rms_px),
            "std": {k: _f(v) for k, v in p.std.items()},
            "position": [float(v) for v in p.position],
            "position_std": None if p.position_std is None else [float(v) for v in p.position_std],
            "group": p.group,
        }
    shapes = {}
    for sid, s in result.shapes.items():
        if s.kind == "parallelepiped":
            corners: Any = {lab: [float(v) for v in s.corners[lab]] for lab in BOX_LABELS}
        else:
            corners = _mat(s.corners)
        d: dict[str, Any] = {"kind": s.kind, "corners": corners}
        if s.kind == "trapezium":
            d.update({"r": _f(s.r), "t": _f(s.t), "angle_deg": _f(s.angle_deg)})
        d["lengths"] = {k: float(v) for k, v in s.lengths.items()}
        d["angles_deg"] = {k: float(v) for k, v in s.angles_deg.items()}
        d["std"] = {k: {n: _f(v) for n, v in sub.items()} for k, sub in s.std.items()}
        res: dict[str, Any] = {}
        for pid, r in s.residuals_px.items():
            if isinstance(r, dict):
                res[pid] = {lab: [float(r[lab][0]), float(r[lab][1])] for lab in r}
            else:
                res[pid] = _mat(r)
        d["residuals_px"] = res
        d["group"] = s.group
        shapes[sid] = d
    return {
        "format": FORMAT,
        "version": VERSION,
        "method": result.method,
        "rms_px": float(result.rms_px),
        "sigma_px": _f(result.sigma_px),
        "sigma_source": result.sigma_source,
        "sigma_residuals_px": _f(result.sigma_residuals_px),
        "sigma_prior_px": _f(result.sigma_prior_px),
        "dof": int(result.dof),
        "iterations": int(result.iterations),
        "photos": photos,
        "shapes": shapes,
        "groups": result.groups,
        "warnings": list(result.warnings),
    }


def result_from_dict(data: Any, source: str = "result") -> Result:
    """Read a result file back (the add-on keeps results this way)."""
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ProjectFormatError(f"{source}: not a {FORMAT} file: solve the project again")
    if data.get("version") != VERSION:
        raise ProjectFormatError(f"{source}: version {data.get('version')!r} is not {VERSION}: solve again")
    try:
        photos = {
            pid: PhotoResult(
                K=np.array(p["K"], float),
                R=np.array(p["R"], float),
                t=np.array(p["t"], float),
                rms_px=float(p.get("rms_px", 0.0)),
                std={k: (None if v is None else float(v)) for k, v in p.get("std", {}).items()},
                group=int(p.get("group", 0)),
                position_std=p.get("position_std"),
            )
            for pid, p in data["photos"].items()
        }
        shapes = {}
        for sid, s in data["shapes"].items():
            if s["kind"] == "parallelepiped":
                corners: Any = {lab: np.array(s["corners"][lab], float) for lab in BOX_LABELS}
            else:
                corners = np.array(s["corners"], float)
            res = {}
            for pid, r in s.get("residuals_px", {}).items():
                res[pid] = {k: np.array(v, float) for k, v in r.items()} if isinstance(r, dict) else np.array(r, float)
            shapes[sid] = ShapeResult(
                kind=s["kind"],
                corners=corners,
                lengths={k: float(v) for k, v in s.get("lengths", {}).items()},
                angles_deg={k: float(v) for k, v in s.get("angles_deg", {}).items()},
                std=s.get("std", {}),
                residuals_px=res,
                group=int(s.get("group", 0)),
                r=s.get("r"),
                t=s.get("t"),
                angle_deg=s.get("angle_deg"),
            )
    except (KeyError, TypeError, ValueError) as e:
        raise ProjectFormatError(f"{source}: malformed result ({e}): solve the project again") from None
    return Result(
        photos=photos,
        shapes=shapes,
        warnings=list(data.get("warnings", [])),
        method=data.get("method", ""),
        rms_px=float(data.get("rms_px", 0.0)),
        sigma_px=data.get("sigma_px"),
        dof=int(data.get("dof", 0)),
        sigma_source=data.get("sigma_source"),
        sigma_residuals_px=data.get("sigma_residuals_px"),
        sigma_prior_px=data.get("sigma_prior_px"),
        iterations=int(data.get("iterations", 0)),
        groups=list(data.get("groups", [])),
    )


def result_to_json(result: Result) -> str:
    return json.dumps(result_to_dict(result), indent=1, allow_nan=False)
