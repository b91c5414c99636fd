"""Read a synthetic project's ground truth (``truth.json``, format ``trapeze.truth``).

Two writers make such files: ``render.py`` here (per photo ``size``, ``K``,
``R``, ``t``; per shape ``kind``, ``corners`` by label, ``uv``) and the
shipped example's ``examples/synthetic_render.py`` (K and size per camera
body, ``R``, ``t`` per photo, corners by label). :func:`load` gives both the
same shape::

    {"photos": {id: {"size": (W, H), "K": 3x3, "R": 3x3, "t": (3,)}},
     "shapes": {id: {"kind": "parallelepiped" | "trapezium",
                     "corners": {label: (x, y, z)},
                     "uv": {photo id: {label: (u, v)}}}}}

in the project format's frame (x_cam = R X + t, pixels with the top-left
pixel's centre at 0.5); ``uv`` is every corner's true image position, hidden
ones included, computed here from K [R | t]. Standard library and numpy only:
usable in Blender and on the host.
"""

from __future__ import annotations

import json

import numpy as np

BOX_LABELS = tuple(f"{i}{j}{k}" for i in (0, 1) for j in (0, 1) for k in (0, 1))
TRAPEZIUM_LABELS = ("X1", "X2", "X3", "X4")


def _corners(value) -> dict:
    if isinstance(value, dict):
        return {k: tuple(map(float, v)) for k, v in value.items()}
    pts = [tuple(map(float, v)) for v in value]
    labels = BOX_LABELS if len(pts) == 8 else TRAPEZIUM_LABELS
    return dict(zip(labels, pts))


def project_uv(photo: dict, X) -> tuple[float, float]:
    K, R, t = (np.asarray(photo[k], float) for k in ("K", "R", "t"))
    x = K @ (R @ np.asarray(X, float) + t.reshape(3))
    return float(x[0] / x[2]), float(x[1] / x[2])


def load(path: str) -> dict:
    with open(path, encoding="utf-8") as f:
        doc = json.load(f)
    if doc.get("format") != "trapeze.truth":
        raise ValueError(f"{path}: not a trapeze.truth file (format {doc.get('format')!r})")
    bodies = doc.get("cameras", {})
    photos = {}
    for pid, p in doc["photos"].items():
        body = bodies.get(p.get("camera", ""), {})
        K = p.get("K", body.get("K"))
        size = p.get("size", body.get("size"))
        if K is None or size is None:
            raise ValueError(f"{path}: photo {pid} has no K or size")
        photos[pid] = {"size": tuple(int(s) for s in size), "K": np.asarray(K, float),
                       "R": np.asarray(p["R"], float), "t": np.asarray(p["t"], float).reshape(3)}
    shapes = {}
    for sid, s in doc["shapes"].items():
        corners = _corners(s["corners"])
        kind = s.get("kind") or ("parallelepiped" if len(corners) == 8 else "trapezium")
        uv = {pid: {lab: project_uv(ph, X) for lab, X in corners.items()} for pid, ph in photos.items()}
        shapes[sid] = {"kind": kind, "corners": corners, "uv": uv}
    return {"photos": photos, "shapes": shapes}
