"""The project file's writer: :func:`project_to_dict` and :func:`save_project`."""

from __future__ import annotations

import os

from typing import Any

from ..base.conventions import PROJECT_FORMAT as FORMAT
from ..base.conventions import PROJECT_VERSION as VERSION
from ..base.errors import ProjectFormatError
from .jsonio import write_json_atomic
from ..model.project_model import NO_DISTORTION, CoHemline, Face, Lines, Point, Project, RadialDistortion, Trapezium, points_to_file


def _add_extra(d: dict, extra: Any, where: str) -> None:
    """Write an item's unknown fields back beside its own. They are an object of fields (the reader keeps them
    so); anything else, set by a caller, is refused with the item named rather than failing inside ``update``."""
    if not isinstance(extra, dict):
        raise ProjectFormatError(
            f"{where}: the unknown fields to write back are {type(extra).__name__} {extra!r:.40}, not an object of "
            "fields: give a dict (or none)", field=f"{where}.extra")
    d.update(extra)


def distortion_to_file(distortion: RadialDistortion | None) -> dict | None:
    """A camera body's ``distortion`` as the file writes it (``None``: estimate it)."""
    if distortion is None:
        return None
    return dict({"model": distortion.model, "k1": distortion.k1, "k2": distortion.k2}, **distortion.extra)


def _image_relative_to(project: Project, photo, base_dir: str | None) -> str:
    """The photo's image path as a file in `base_dir` names it (unchanged without a new folder or when absolute)."""
    if base_dir is None or os.path.isabs(photo.image) or project.base_dir is None:
        return photo.image
    # forward slashes, as the format's paths are written on every platform
    return os.path.relpath(project.image_path(photo), os.path.abspath(base_dir)).replace(os.sep, "/")


def project_to_dict(project: Project, base_dir: str | None = None) -> dict:
    """The project as the JSON object of the file format (implicit bodies omitted).

    `base_dir`: the folder the file will be written in, when it is not the one the
    project was read from: each photo's relative ``image`` is written relative to
    it, so that a project written elsewhere (``trapeze snap -o other/p.json``) still
    finds its photos.
    """
    cameras = []
    for c in project.cameras:
        if c.implicit:
            continue
        d: dict[str, Any] = {"id": c.id, "skew": c.skew, "aspect": c.aspect}
        pp = c.principal_point
        d["principal_point"] = [pp[0], pp[1]] if isinstance(pp, tuple) else pp
        d["focal_px"] = c.focal_px
        if c.distortion != NO_DISTORTION:
            d["distortion"] = distortion_to_file(c.distortion)
        _add_extra(d, c.extra, f"cameras[{c.id!r}]")
        cameras.append(d)
    implicit = {c.id for c in project.cameras if c.implicit}
    photos = []
    for p in project.photos:
        d = {"id": p.id}
        if p.image is not None:
            d["image"] = _image_relative_to(project, p, base_dir)
        d["size"] = [p.width, p.height]
        if p.camera not in implicit:
            d["camera"] = p.camera
        if p.frame is not None:
            d["frame"] = _frame_to_dict(p.frame, f"photos[{p.id!r}].frame")
        _add_extra(d, p.extra, f"photos[{p.id!r}]")
        photos.append(d)
    shapes = []
    for s in project.shapes:
        if isinstance(s, Lines):
            d = {"id": s.id, "kind": s.kind, "direction": dict(s.direction) if isinstance(s.direction, dict) else s.direction,
                 "marks": {pid: [[[float(u), float(v)] for u, v in line] for line in lines] for pid, lines in s.marks.items()}}
            if s.source is not None:
                d["source"] = s.source
            _add_extra(d, s.extra, f"shapes[{s.id!r}]")
            shapes.append(d)
            continue
        if isinstance(s, Face):
            d = {"id": s.id, "kind": s.kind, "points": list(s.points)}
            if s.planar:
                d["planar"] = True
            _add_extra(d, s.extra, f"shapes[{s.id!r}]")
            shapes.append(d)
            continue
        if isinstance(s, Point):
            known = {"position": None if s.position is None else [float(v) for v in s.position]}
            _add_extra(known, s.known_extra, f"shapes[{s.id!r}].known")
            d = {"id": s.id, "kind": s.kind, "known": known}
            if s.on is not None:
                d["on"] = dict(s.on)
            d["marks"] = {pid: points_to_file(s.kind, pts) for pid, pts in s.marks.items()}
            _add_extra(d, s.extra, f"shapes[{s.id!r}]")
            shapes.append(d)
            continue
        if isinstance(s, Trapezium):
            known: dict[str, Any] = {"r": s.r, "angle_deg": s.angle_deg, "t": s.t, "isosceles": s.isosceles}
            if s.length is not None:
                known["length"] = s.length
        elif isinstance(s, CoHemline):
            known = {"r1": s.r1, "r2": s.r2, "angles_deg": dict(s.angles_deg), "lengths": dict(s.lengths), "ratios": dict(s.ratios)}
        else:
            known = {"angles_deg": dict(s.angles_deg), "lengths": dict(s.lengths), "ratios": dict(s.ratios)}
        marks = {pid: points_to_file(s.kind, pts) for pid, pts in s.marks.items()}
        _add_extra(known, s.known_extra, f"shapes[{s.id!r}].known")
        d = {"id": s.id, "kind": s.kind, "known": known, "marks": marks}
        _add_extra(d, s.extra, f"shapes[{s.id!r}]")
        shapes.append(d)
    out: dict[str, Any] = {"format": FORMAT, "version": VERSION, "units": project.units}
    if project.marking_sigma_px is not None:
        out["marking_sigma_px"] = project.marking_sigma_px
    out.update({"photos": photos, "cameras": cameras, "shapes": shapes})
    _add_extra(out, project.extra, "project")
    return out


def _frame_to_dict(frame, where: str) -> dict:
    d: dict[str, Any] = {"origin": [float(v) for v in frame.origin]}
    ref = frame.reference
    if ref is not None:
        d["reference"] = {"axis": ref.axis, "anchor": [float(v) for v in ref.anchor],
                          "handles": [[float(u), float(v)] for u, v in ref.handles], "distance": ref.distance}
    _add_extra(d, frame.extra, where)
    return d


def save_project(project: Project, path: str) -> None:
    """Write the project to `path`, its photos' relative image paths re-expressed from there."""
    write_json_atomic(path, project_to_dict(project, base_dir=os.path.dirname(os.path.abspath(path))))
