"""A photo's detected lines as the Lines tool edits them: one line taken out of its set or put into another (the
marking tool's actions in ``addon.mark_edits`` call these), and which one a hand-drawn segment lies on.

A line of a set in a photo is its marks "i.j" (line i, point j) with their snap covariances in the set's
``mark_cov_px2`` (``MARK_COV_FIELD``) under the same labels. Every edit here keeps the two together and the
numbering dense (lines 1..n, points 1..m, as docs/project-format.md has them), and keeps a set's sign: when
its first line goes, the next one is turned, if need be, to run the way the first did (the format takes the
set's positive direction from its first line).
"""

from __future__ import annotations

import numpy as np

from ..core.base.conventions import MARK_COV_FIELD
from ..core.tool import segments
from . import scene_io
from .detection import DETECTED, is_detected
from .properties import get_exact, invalidate, json_get
from .snapping import put_photo_covariances

#: Where a Shift+click sends a detected line: the next direction of the cycle.
NEXT_DIRECTION = {"X": "Y", "Y": "Z", "Z": "FREE", "FREE": "X", "EDGE": "X"}


def _photo_covs(s, photo_id: str) -> dict:
    """{label: [xx, xy, yy]} of the set's points in one photo (empty when it has none or a script broke them)."""
    covs = json_get(s, "extra").get(MARK_COV_FIELD)
    per_photo = covs.get(photo_id) if isinstance(covs, dict) else None
    return dict(per_photo) if isinstance(per_photo, dict) else {}


def _line_marks(s, photo_id: str, line: int) -> list:
    """The marks of line ``line`` of ``s`` in a photo, in point order."""
    marks = [m for m in s.marks if m.photo == photo_id and scene_io.line_of(m) == line]
    return sorted(marks, key=lambda m: scene_io.parse_line_label(m.label)[1])


def line_points(s, photo_id: str, line: int) -> list:
    """[((u, v) exact, covariance [xx, xy, yy] or None)] of the line's points in order."""
    covs = _photo_covs(s, photo_id)
    return [(tuple(get_exact(m, "co")), covs.get(m.label)) for m in _line_marks(s, photo_id, line)]


def detected_lines(tz, photo_id: str) -> list:
    """[(set name, line number, points n x 2)] of every detected line in the photo."""
    out = []
    for s in tz.shapes:
        if is_detected(s):
            out += [(s.name, line, np.asarray(pts, float)) for line, pts in scene_io.lines_in_photo(s, photo_id).items()]
    return out


def inner_points(tz, photo_id: str) -> set:
    """{(set name, mark index)} of the detected lines' points in the photo that are not a line's ends."""
    out = set()
    for s in tz.shapes:
        if not is_detected(s):
            continue
        numbers = {i: scene_io.parse_line_label(m.label) for i, m in enumerate(s.marks) if m.photo == photo_id}
        last = {}
        for n in numbers.values():
            if n is not None:
                last[n[0]] = max(last.get(n[0], 0), n[1])
        out |= {(s.name, i) for i, n in numbers.items() if n is not None and 1 < n[1] < last[n[0]]}
    return out


def has_detected(tz, photo_id: str) -> bool:
    return any(is_detected(s) and s.marks_in(photo_id) for s in tz.shapes)


def _relabel(s, photo_id: str, mapping: dict) -> None:
    """Marks (and covariances) of the photo renamed by ``mapping`` {old label: new label}, in place (their exact
    doubles stay)."""
    covs = _photo_covs(s, photo_id)
    for m in s.marks:
        if m.photo == photo_id and m.label in mapping:
            m.label = mapping[m.label]
    put_photo_covariances(s, photo_id, {mapping.get(lab, lab): c for lab, c in covs.items()})


def _keep_sign(s, photo_id: str, first_direction) -> None:
    """Line 1 turned to run along ``first_direction`` (the removed first line's) when it runs against it."""
    pts = scene_io.lines_in_photo(s, photo_id).get(1)
    if pts is None or (np.subtract(pts[-1], pts[0]) @ first_direction) >= 0:
        return
    n = len(pts)
    _relabel(s, photo_id, {scene_io.line_label(1, j): scene_io.line_label(1, n + 1 - j) for j in range(1, n + 1)})


def remove_line(tz, name: str, photo_id: str, line: int) -> bool:
    """Line ``line`` of set ``name`` out of a photo, the later lines numbered down; the set removed when it has no
    marks left. True when the set went."""
    s = tz.shapes[name]
    pts = scene_io.lines_in_photo(s, photo_id)
    first_direction = np.subtract(pts[line][-1], pts[line][0]) if line == min(pts) else None
    gone = {m.label for m in _line_marks(s, photo_id, line)}
    for i in reversed(range(len(s.marks))):
        if s.marks[i].photo == photo_id and s.marks[i].label in gone:
            s.marks.remove(i)
    put_photo_covariances(s, photo_id, {lab: c for lab, c in _photo_covs(s, photo_id).items() if lab not in gone})
    later = sorted(n for n in pts if n != line)
    _relabel(s, photo_id, {scene_io.line_label(old, j): scene_io.line_label(new, j)
                           for new, old in enumerate(later, start=1) for j in range(1, len(pts[old]) + 1)})
    if first_direction is not None:
        _keep_sign(s, photo_id, first_direction)
    invalidate(tz)
    if not len(s.marks):
        scene_io.remove_shape(tz, s)
        return True
    return False


def append_line(s, photo_id: str, points) -> int:
    """``points`` [(uv, covariance or None)] as a new last line of ``s`` in a photo; returns its number."""
    line = scene_io.add_line(s, photo_id, [uv for uv, _ in points])
    covs = _photo_covs(s, photo_id)
    covs.update({scene_io.line_label(line, j): c for j, (_, c) in enumerate(points, start=1) if c is not None})
    put_photo_covariances(s, photo_id, covs)
    return line


def target_set(tz, photo_id: str, direction: str):
    """The detected set of ``direction`` in the photo a moved line goes to, made when there is none (FREE: always
    a new one, as each free set is its own direction)."""
    if direction != "FREE":
        for s in tz.shapes:
            if is_detected(s) and s.line_direction == direction and s.marks_in(photo_id):
                return s
    s = scene_io.add_shape(tz, "LINES", f"detected_{photo_id}_{direction.lower()}", direction=direction)
    s.line_source = DETECTED
    return s


def move_line(tz, name: str, photo_id: str, line: int, direction: str | None = None) -> tuple[str, int, str]:
    """Detected line ``line`` of set ``name`` into the detected set of ``direction`` (by default the next one,
    ``NEXT_DIRECTION``): (the set it went to, its number there, that direction)."""
    s = tz.shapes[name]
    direction = direction or NEXT_DIRECTION[s.line_direction]
    points = line_points(s, photo_id, line)
    to = target_set(tz, photo_id, direction)  # may move `s` in memory: found again by name below
    to_name = to.name
    new_line = append_line(to, photo_id, points)
    remove_line(tz, name, photo_id, line)
    return to_name, new_line, direction


def under_hand_segment(tz, photo_id: str, p, q):
    """(set name, line number, its points) of the detected line hand segment p-q lies on
    (``core.tool.segments.segment_under``: within 2 px and 2 degrees), or None. A segment drawn at the photo's
    border matches as any other: nothing is written from its ends moved onto the line (they may fall outside)."""
    lines = detected_lines(tz, photo_id)
    i = segments.segment_under(p, q, [pts for _, _, pts in lines])
    return None if i is None else lines[i]
