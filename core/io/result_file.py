"""The result file (``trapeze.result`` version 1): a :class:`Result` to JSON and back, checked.

The data classes are :mod:`.result_model`.

Cameras and pixels follow :mod:`trapeze.core.base.conventions`.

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
from typing import Any

import numpy as np

from ..base.conventions import RESULT_FORMAT as FORMAT
from ..base.conventions import RESULT_VERSION as VERSION
from ..base.errors import ProjectFormatError
from .jsonio import BadNumber, check_json_tree, decode_json, read_text_file
from ..model.project_model import LABELLED_IN_FILES, SHAPE_KINDS, RadialDistortion, points_from_file, points_to_file
from ..model.result_model import LinesResult, PhotoResult, Result, ShapeResult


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
        if p.distortion is not None:
            photos[pid]["distortion"] = {"model": p.distortion.model, "k1": float(p.distortion.k1),
                                         "k2": float(p.distortion.k2)}
    shapes = {}
    for sid, s in result.shapes.items():
        if s.kind == "face":  # its vertices, in order, named by the project's point ids and "box:ijk" corners
            shapes[sid] = {"kind": "face", "points": list(s.corners), "corners": [_vec(v) for v in s.corners.values()],
                           "planar": bool(s.planar), "group": s.group}
            continue
        d: dict[str, Any] = {"kind": s.kind, "corners": points_to_file(s.kind, s.corners)}
        if s.kind == "point":
            d["position"] = _vec(s.position if s.position is not None else s.corners["P"])
            d["position_std"] = _vec(s.position_std)
        if s.kind == "trapezium":
            d.update({"r": _f(s.r), "t": _f(s.t), "angle_deg": _f(s.angle_deg)})
        d["lengths"] = {k: float(v) for k, v in s.lengths.items()}
        d["angles_deg"] = {k: float(v) for k, v in s.angles_deg.items()}
        d["std"] = {k: {n: _f(v) for n, v in sub.items()} for k, sub in s.std.items()}
        d["residuals_px"] = {pid: points_to_file(s.kind, r) for pid, r in s.residuals_px.items()}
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
        **({"lines": {sid: lines_to_dict(r) for sid, r in result.lines.items()}} if result.lines else {}),
        "warnings": list(result.warnings),
    }


def _vec(v) -> list | None:
    return None if v is None else [float(a) for a in v]


def lines_to_dict(r: LinesResult) -> dict:
    """A lines set's result in the file: signed distances per line as nested lists mirroring the marks,
    with each line's unit normal (a point's residual vector, mark to line, is -distance * normal)."""
    return {
        "direction": _vec(r.direction),
        "direction_std": _vec(r.direction_std),
        "vanishing_points": {pid: _vec(v) for pid, v in r.vanishing_points.items()},
        "image_directions": {pid: _vec(v) for pid, v in r.image_directions.items()},
        "residuals_px": {pid: [_vec(d) for d in ds] for pid, ds in r.distances_px.items()},
        "line_normals": {pid: _mat(n) for pid, n in r.line_normals.items()},
        "rms_px": float(r.rms_px),
        "group": r.group,
        "axis": dict(r.axis) if isinstance(r.axis, dict) else r.axis,
    }


def lines_from_dict(d: dict) -> LinesResult:
    r = LinesResult(direction=np.array(d["direction"], float), group=int(d.get("group", 0)),
                    rms_px=float(d.get("rms_px", 0.0)), axis=d.get("axis"))
    std = d.get("direction_std")
    r.direction_std = None if std is None else np.array(std, float)
    r.vanishing_points = {pid: None if v is None else np.array(v, float) for pid, v in d.get("vanishing_points", {}).items()}
    r.image_directions = {pid: np.array(v, float) for pid, v in d.get("image_directions", {}).items()}
    for pid, ds in d.get("residuals_px", {}).items():
        normals = np.array(d["line_normals"][pid], float).reshape(-1, 2)
        r.line_normals[pid] = normals
        r.distances_px[pid] = [np.array(x, float) for x in ds]
        r.residuals_px[pid] = {f"{i + 1}.{j + 1}": -dist * normals[i] for i, x in enumerate(ds) for j, dist in enumerate(x)}
    return r


def result_from_text(text: str, source: str = "result") -> Result:
    """A result from the text of a result file (the same guards as a project's:
    nesting depth, numbers no double holds, duplicate keys)."""
    return result_from_dict(decode_json(text, source), source=source)


def load_result(path: str) -> Result:
    """Read a result file (a regular file of at most 64 MiB)."""
    return result_from_text(read_text_file(path, "result"), source=path)


def result_from_dict(data: Any, source: str = "result") -> Result:
    """Read a result file back (the add-on keeps results this way).

    Raises :class:`ProjectFormatError` naming the field for anything that is
    not a result this version writes: a missing or mistyped field, a number
    that is not finite, K not an upper-triangular camera matrix with positive
    focal lengths, R not a rotation. So a caller can use every number.
    """
    _check_result(data, source)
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
                distortion=(None if p.get("distortion") is None else
                            RadialDistortion(k1=float(p["distortion"]["k1"]), k2=float(p["distortion"]["k2"]),
                                             model=p["distortion"].get("model", "radial"))),
            )
            for pid, p in data["photos"].items()
        }
        shapes = {}
        for sid, s in data["shapes"].items():
            if s["kind"] == "face":
                shapes[sid] = ShapeResult(kind="face", corners=dict(zip(s["points"], np.array(s["corners"], float))),
                                          group=int(s.get("group", 0)), planar=bool(s.get("planar", False)))
                continue
            shapes[sid] = ShapeResult(
                kind=s["kind"],
                corners=points_from_file(s["kind"], s["corners"]),
                lengths={k: float(v) for k, v in s.get("lengths", {}).items()},
                angles_deg={k: float(v) for k, v in s.get("angles_deg", {}).items()},
                std=s.get("std", {}),
                residuals_px={pid: points_from_file(s["kind"], r) for pid, r in s.get("residuals_px", {}).items()},
                group=int(s.get("group", 0)),
                r=s.get("r"),
                t=s.get("t"),
                angle_deg=s.get("angle_deg"),
            )
            if s["kind"] == "point":
                shapes[sid].position = shapes[sid].corners["P"]
                shapes[sid].position_std = s.get("position_std")
        lines = {sid: lines_from_dict(d) for sid, d in data.get("lines", {}).items()}
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as e:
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
        lines=lines,
    )


def result_to_json(result: Result) -> str:
    return json.dumps(result_to_dict(result), indent=1, allow_nan=False)


#: How far R R^T may be from the identity (and K's fixed entries from 0 and 1):
#: a result writes 17 significant digits, so anything past rounding is not a
#: rotation. Loose enough for a file rounded to 7 digits by another tool.
_ROTATION_TOL = 1e-6


def _check_result(data: Any, source: str) -> None:
    """Refuse a result dict that is not what :func:`result_to_dict` writes."""
    if not isinstance(data, dict):
        raise ProjectFormatError(f"{source}: not a {FORMAT} file (expected an object): solve the project again")
    check_json_tree(data, source, "result", numbers=False)
    if data.get("format") != FORMAT:
        got = "it is missing" if "format" not in data else f"it is {_what(data.get('format'))}"
        raise ProjectFormatError(f"{source}: not a {FORMAT} file (format: {got}): solve the project again", field="format")
    if isinstance(data.get("version"), bool) or data.get("version") != VERSION:
        raise ProjectFormatError(
            f"{source}: version {_what(data.get('version'))} is not {VERSION}: solve again", field="version"
        )
    c = _FieldChecks(source)
    _check_totals(c, data)
    _check_groups(c, data)
    for pid, p in c.obj("photos", data.get("photos")).items():
        _check_photo(c, f"photos[{pid!r}]", p)
    for sid, sh in c.obj("shapes", data.get("shapes")).items():
        _check_shape(c, f"shapes[{sid!r}]", sh)
    for sid, lr in c.obj("lines", data.get("lines", {})).items():  # lines sets (`lines_to_dict`)
        _check_lines_set(c, f"lines[{sid!r}]", lr)


class _FieldChecks:
    """The checks of a result file's fields: each refuses naming the field's path (``photos['a'].K``)."""

    def __init__(self, source: str):
        self.source = source
        self.groups: list = []  # the file's groups, once read: a ``group`` index must name one

    def fail(self, where: str, what: str) -> None:
        raise ProjectFormatError(f"{self.source}: {where}: {what}: solve the project again", field=where)

    def obj(self, where, value) -> dict:
        if not isinstance(value, dict):
            self.fail(where, f"expected an object, got {_what(value)}")
        return value

    def number(self, where, value, *, nullable=False, minimum=None) -> None:
        if value is None and nullable:
            return
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(float(value)):
            self.fail(where, f"expected a finite number, got {_what(value)}")
        if minimum is not None and value < minimum:
            self.fail(where, f"is {value:g}, less than {minimum:g}")

    def integer(self, where, value) -> None:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(where, f"expected an integer, got {_what(value)}")

    def array(self, where, value, shape) -> np.ndarray:
        arr, why = _nested_numbers(value, shape)
        if arr is None:
            self.fail(where, f"expected {' x '.join(map(str, shape))} finite numbers: {why}")
        return arr

    def group(self, where, value) -> None:
        self.integer(where, value)
        if self.groups and not 0 <= value < len(self.groups):
            self.fail(where, f"is {value}, but there are {len(self.groups)} groups")


def _check_totals(c: _FieldChecks, data: dict) -> None:
    """The solve's own numbers: rms, sigma, dof, iterations, method, warnings."""
    for key in ("rms_px", "sigma_px"):
        if key in data:
            c.number(key, data[key], nullable=key == "sigma_px", minimum=0.0)
    for key in ("dof", "iterations"):
        if key in data:
            c.integer(key, data[key])
    if "method" in data and not isinstance(data["method"], str):
        c.fail("method", f"expected a string, got {_what(data['method'])}")
    warnings = data.get("warnings", [])
    if not isinstance(warnings, list) or not all(isinstance(w, str) for w in warnings):
        c.fail("warnings", f"expected a list of strings, got {_what(warnings)}")


def _check_groups(c: _FieldChecks, data: dict) -> None:
    groups = data.get("groups", [])
    if not isinstance(groups, list):
        c.fail("groups", f"expected a list, got {_what(groups)}")
    for n, g in enumerate(groups):
        g = c.obj(f"groups[{n}]", g)
        for key in ("photos", "shapes"):
            ids = g.get(key, [])
            if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
                c.fail(f"groups[{n}].{key}", f"expected a list of ids, got {_what(ids)}")
        if g.get("frame") is not None and not isinstance(g["frame"], str):
            c.fail(f"groups[{n}].frame", f"expected a shape id, got {_what(g['frame'])}")
    c.groups = groups


def _check_photo(c: _FieldChecks, w: str, p: Any) -> None:
    p = c.obj(w, p)
    K = c.array(f"{w}.K", p.get("K"), (3, 3))
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        c.fail(f"{w}.K", f"the focal lengths are {K[0, 0]:g} and {K[1, 1]:g}, not positive")
    lower = np.array([K[1, 0], K[2, 0], K[2, 1], K[2, 2] - 1.0])
    if np.abs(lower).max() > _ROTATION_TOL * max(1.0, abs(K[0, 0])):
        c.fail(f"{w}.K", "is not a camera matrix [[fu, s, u0], [0, fv, v0], [0, 0, 1]]")
    R = c.array(f"{w}.R", p.get("R"), (3, 3))
    # Entries past 1 cannot be a rotation's (and would overflow R R^T).
    err = float(np.abs(R @ R.T - np.eye(3)).max()) if np.abs(R).max() <= 1.0 + _ROTATION_TOL else np.inf
    if err > _ROTATION_TOL or np.linalg.det(R) <= 0:
        if err <= _ROTATION_TOL:
            why = "a reflection"
        else:
            why = "entries past 1" if err == np.inf else f"R R^T differs from I by {err:.2g}"
        c.fail(f"{w}.R", f"is not a rotation ({why})")
    c.array(f"{w}.t", p.get("t"), (3,))
    if "rms_px" in p:
        c.number(f"{w}.rms_px", p["rms_px"], minimum=0.0)
    for k, v in c.obj(f"{w}.std", p.get("std", {})).items():
        c.number(f"{w}.std.{k}", v, nullable=True, minimum=0.0)
    if "group" in p:
        c.group(f"{w}.group", p["group"])
    if p.get("position_std") is not None:
        c.array(f"{w}.position_std", p["position_std"], (3,))
    if p.get("distortion") is not None:
        d = c.obj(f"{w}.distortion", p["distortion"])
        if d.get("model", "radial") != "radial":
            c.fail(f"{w}.distortion.model", f'expected "radial", got {_what(d.get("model"))}')
        for k in ("k1", "k2"):
            c.number(f"{w}.distortion.{k}", d.get(k))


def _check_shape(c: _FieldChecks, w: str, sh: Any) -> None:
    sh = c.obj(w, sh)
    kind = sh.get("kind")
    if not isinstance(kind, str) or kind not in SHAPE_KINDS:
        c.fail(f"{w}.kind", f"unknown kind {_what(kind)}")
    if kind == "face":
        refs = sh.get("points")
        if not isinstance(refs, list) or len(refs) < 3 or not all(isinstance(r, str) for r in refs):
            c.fail(f"{w}.points", f"expected a list of three or more ids, got {_what(refs)}")
        c.array(f"{w}.corners", sh.get("corners"), (len(refs), 3))
        if "group" in sh:
            c.group(f"{w}.group", sh["group"])
        return
    if kind == "point":
        c.array(f"{w}.corners", sh.get("corners"), (3,))
        if sh.get("position_std") is not None:
            c.array(f"{w}.position_std", sh["position_std"], (3,))
        for pid, r in c.obj(f"{w}.residuals_px", sh.get("residuals_px", {})).items():
            c.array(f"{w}.residuals_px[{pid!r}]", r, (2,))
        if "group" in sh:
            c.group(f"{w}.group", sh["group"])
        return
    labels = SHAPE_KINDS[kind].labels()
    if kind in LABELLED_IN_FILES:
        corners = c.obj(f"{w}.corners", sh.get("corners"))
        for lab in labels:
            c.array(f"{w}.corners.{lab}", corners.get(lab), (3,))
    else:
        c.array(f"{w}.corners", sh.get("corners"), (len(labels), 3))
    for key in ("lengths", "angles_deg"):
        for k, v in c.obj(f"{w}.{key}", sh.get(key, {})).items():
            c.number(f"{w}.{key}.{k}", v)
    for key in ("r", "t", "angle_deg"):
        if key in sh:
            c.number(f"{w}.{key}", sh[key], nullable=True)
    for key, sub in c.obj(f"{w}.std", sh.get("std", {})).items():
        for k, v in c.obj(f"{w}.std.{key}", sub).items():
            c.number(f"{w}.std.{key}.{k}", v, nullable=True, minimum=0.0)
    for pid, r in c.obj(f"{w}.residuals_px", sh.get("residuals_px", {})).items():
        if kind in LABELLED_IN_FILES:
            for lab, v in c.obj(f"{w}.residuals_px[{pid!r}]", r).items():
                if lab not in labels:
                    c.fail(f"{w}.residuals_px[{pid!r}].{lab}", "is not a corner label")
                c.array(f"{w}.residuals_px[{pid!r}].{lab}", v, (2,))
        else:
            c.array(f"{w}.residuals_px[{pid!r}]", r, (len(labels), 2))
    if "group" in sh:
        c.group(f"{w}.group", sh["group"])


def _check_lines_set(c: _FieldChecks, w: str, lr: Any) -> None:
    lr = c.obj(w, lr)
    c.array(f"{w}.direction", lr.get("direction"), (3,))
    if lr.get("direction_std") is not None:
        c.array(f"{w}.direction_std", lr["direction_std"], (3,))
    for pid, v in c.obj(f"{w}.vanishing_points", lr.get("vanishing_points", {})).items():
        if v is not None:
            c.array(f"{w}.vanishing_points[{pid!r}]", v, (2,))
    for pid, v in c.obj(f"{w}.image_directions", lr.get("image_directions", {})).items():
        c.array(f"{w}.image_directions[{pid!r}]", v, (2,))
    normals = c.obj(f"{w}.line_normals", lr.get("line_normals", {}))
    for pid, dists in c.obj(f"{w}.residuals_px", lr.get("residuals_px", {})).items():
        if not isinstance(dists, list) or pid not in normals:
            c.fail(f"{w}.residuals_px[{pid!r}]", "expected a list of lines with their line_normals")
        c.array(f"{w}.line_normals[{pid!r}]", normals[pid], (len(dists), 2))
        for i, d in enumerate(dists):
            c.array(f"{w}.residuals_px[{pid!r}][{i}]", d, (len(d) if isinstance(d, list) else 1,))
    if "group" in lr:
        c.group(f"{w}.group", lr["group"])
    axis = lr.get("axis")
    if not (axis is None or axis in ("x", "y", "z") or (isinstance(axis, dict) and set(axis) == {"shape", "edge"}
                                                         and all(isinstance(v, str) for v in axis.values()))):
        c.fail(f"{w}.axis", f'expected "x", "y", "z", {{"shape", "edge"}} or null, got {_what(axis)}')


def _nested_numbers(value: Any, shape: tuple[int, ...]) -> tuple[np.ndarray | None, str]:
    """(`value` as a float array of `shape`, "") if it is nested lists of
    finite numbers (booleans are not numbers), else (None, what is wrong)."""

    def problem(v, dims, at) -> str:
        if not dims:
            if isinstance(v, BadNumber):  # its description already says it is not finite
                return f"{at or 'it'} is {v.describe()}"
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(float(v)):
                return f"{at or 'it'} is {_what(v)}, not a finite number"
            return ""
        if not isinstance(v, list) or len(v) != dims[0]:
            return f"{at or 'it'} is {_what(v)}, not a list of {dims[0]}"
        for n, x in enumerate(v):
            why = problem(x, dims[1:], f"{at}[{n}]")
            if why:
                return why
        return ""

    why = problem(value, shape, "")
    return (None, why) if why else (np.array(value, dtype=float), "")


def _what(value: Any) -> str:
    """A value in a message: its type, or a short rendering of a scalar."""
    if value is None:
        return "null"
    if isinstance(value, BadNumber):
        return value.describe()
    if isinstance(value, (dict, list)):
        return {dict: "an object", list: f"a list of {len(value)}"}[type(value)]
    text = repr(value)
    return text if len(text) <= 30 else text[:27] + "..."
