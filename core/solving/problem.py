"""A project as the solver sees it: observations, groups, and what each photo says.

An observation is one shape marked in one photo. Photos and shapes linked by
observations form groups (connected components); each group has its own world
frame, fixed by its first shape in the project's order (the file format's
rule). Camera bodies may span groups.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..base.errors import DegenerateInputError
from ..base.unionfind import UnionFind
from ..base.geometry import homogeneous, normalizer
from .lines import LineObservation, line_observation
from .invariants import BoxView, PlanarView, box_face_view, box_view_dlt, cohemline_view, planar_view
from ..model.project_model import CameraBody, Photo, Project


@dataclass
class Observation:
    photo: Photo
    shape: object  # Trapezium | Parallelepiped
    labels: list[str]
    uv: np.ndarray  # n x 2 pixels
    point_index: np.ndarray  # indices into the shape model's labels
    N: np.ndarray  # the photo's normaliser
    box: BoxView | None = None  # a box with >= 6 corners (normalised coordinates)
    planar: PlanarView | None = None  # a trapezium, or a box seen by one face
    planar_edges: str | None = None  # for a box face: "ab", "ac" or "bc"

    @property
    def where(self) -> str:
        return f"shapes[{self.shape.id!r}].marks[{self.photo.id!r}]"


@dataclass
class Group:
    index: int
    photos: list[Photo]
    shapes: list  # boxes and trapezia in project order; shapes[0] fixes the frame
    observations: list[Observation] = field(default_factory=list)
    lines: list = field(default_factory=list)  # lines sets in project order


@dataclass
class Problem:
    project: Project
    observations: list[Observation]
    groups: list[Group]
    bodies: list[CameraBody]  # bodies of solvable photos, project order
    photos: list[Photo]  # photos with at least one observation
    shapes: list  # shapes with at least one observation (boxes and trapezia)
    warnings: list[str]
    line_observations: list[LineObservation] = field(default_factory=list)
    points: list = field(default_factory=list)  # kind "point", project order (placed after the cameras: core.solving.points)
    faces: list = field(default_factory=list)  # kind "face", project order

    def body_of(self, photo: Photo) -> CameraBody:
        return self.project.camera(photo.camera)


def build_problem(project: Project) -> Problem:
    warnings = list(project.warnings)
    observations: list[Observation] = []
    norms = {p.id: normalizer(p.size) for p in project.photos}
    photos_by_id = {p.id: p for p in project.photos}
    line_observations: list[LineObservation] = []
    for shape in project.shapes:
        if shape.kind in ("point", "face"):
            continue  # points place no photo, so they tie none into a group (core.solving.points takes them)
        if not shape.marks:
            warnings.append(f"shape {shape.id!r} is not marked in any photo: it was not placed")
            continue
        if shape.kind == "lines":
            line_observations += [line_observation(photos_by_id[pid], shape, norms[pid]) for pid in shape.marks]
            continue
        for pid in shape.marks:
            photo = photos_by_id[pid]
            labels, uv = shape.marked_points(pid)
            index = np.array([shape.labels().index(lab) for lab in labels])
            obs = Observation(photo=photo, shape=shape, labels=labels, uv=uv, point_index=index, N=norms[pid])
            m = homogeneous(uv) @ obs.N.T
            if shape.kind == "trapezium":
                obs.planar = planar_view(m, shape.r)
                if obs.planar is None:
                    raise DegenerateInputError(
                        f"{obs.where}: these four corners cannot be a trapezium with r = {shape.r:g} seen from "
                        "the front: check the order (X1->X2 and X3->X4 are the parallel sides, pointing the same "
                        "way; X1X3 and X2X4 are the legs) and the ratio r",
                        field=obs.where,
                    )
            elif shape.kind == "cohemline":
                obs.box = cohemline_view(m, shape.r1, shape.r2)
                if obs.box is None:
                    raise DegenerateInputError(
                        f"{obs.where}: these six corners cannot be two trapezia with r1 = {shape.r1:g}, "
                        f"r2 = {shape.r2:g} seen from the front: check the order (X1->X2, X3->X4 and X5->X6 are the "
                        "parallel sides, pointing the same way) and the ratios",
                        field=obs.where,
                    )
            elif len(labels) >= 6:
                obs.box = box_view_dlt(labels, m, where=obs.where)
            else:
                face = box_face_view(labels, m)
                if face is None:
                    raise DegenerateInputError(
                        f"{obs.where}: the four corners of one face do not form a parallelogram seen from the "
                        "front: check the corner labels",
                        field=obs.where,
                    )
                obs.planar_edges, obs.planar = face
            observations.append(obs)

    links = [(o.photo.id, o.shape.id) for o in observations + line_observations]
    groups, photos, shapes = group_structure(project, links)
    for obs in observations:
        next(g for g in groups if obs.shape in g.shapes).observations.append(obs)
    for p in project.photos:
        if p.id not in {q.id for q in photos}:
            warnings.append(f"photo {p.id!r} has no marks: it was not solved")
    if len(groups) > 1:
        for g in groups[1:]:
            warnings.append(
                f"photos {', '.join(repr(p.id) for p in g.photos)} share no shape with the photos of "
                f"{_frame_name(groups[0])!r}: their poses are in the frame of their own first shape "
                f"{_frame_name(g)!r} (group {g.index + 1})"
            )
    body_ids = {p.camera for p in photos}
    bodies = [c for c in project.cameras if c.id in body_ids]
    return Problem(
        project=project,
        observations=observations,
        groups=groups,
        bodies=bodies,
        photos=photos,
        shapes=[s for s in shapes if s.kind != "lines"],
        warnings=warnings,
        line_observations=line_observations,
        points=[s for s in project.shapes if s.kind == "point"],
        faces=[s for s in project.shapes if s.kind == "face"],
    )


def _frame_name(group: Group) -> str:
    """The shape that fixes a group's frame: its first box or trapezium, else its first lines set."""
    return (group.shapes or group.lines)[0].id


def group_structure(project: Project, links: list[tuple[str, str]]) -> tuple[list[Group], list[Photo], list]:
    """Groups (connected components of photos and shapes linked by marks), in project order.

    Groups are ordered by their first shape, as the format's frame rule reads;
    returns the groups, the photos and the shapes that take part. A lines set
    along another shape's edge is in that shape's group.
    """
    uf = UnionFind()
    for pid, sid in links:
        uf.union("s:" + sid, "p:" + pid)
    for s in project.shapes:
        if s.kind == "lines" and isinstance(s.direction, dict):
            uf.union("s:" + s.id, "s:" + s.direction["shape"])
    find = uf.find
    seen_photos = {p for p, _ in links}
    seen_shapes = {s for _, s in links}
    photos = [p for p in project.photos if p.id in seen_photos]
    shapes = [s for s in project.shapes if s.id in seen_shapes]
    roots: dict[str, Group] = {}
    groups: list[Group] = []
    for s in shapes:
        root = find("s:" + s.id)
        if root not in roots:
            roots[root] = Group(index=len(groups), photos=[], shapes=[])
            groups.append(roots[root])
        (roots[root].lines if s.kind == "lines" else roots[root].shapes).append(s)
    for p in photos:
        roots[find("p:" + p.id)].photos.append(p)
    return groups, photos, shapes
