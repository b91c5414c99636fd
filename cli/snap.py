"""``trapeze snap``: a project in, the same project with every mark snapped to its photo's corner out."""

from __future__ import annotations

import os
import sys

import numpy as np

from .. import core
from ..core.image import snap as snapping
from ..core.image.snap_project import image_problem, snap_project
from .common import EXIT_OK, EXIT_REFUSED, add_subcommand, cannot_write, guarded, output_problem, refuse, same_file

SNAP_DESCRIPTION = """\
Refine every mark of a Trapeze project to the corner it was meant to be on
(where the photo's edges meet: an L, a Y of three box faces, a chessboard's
X), and the points of every marked line onto the edge it lies on (they move
across it only), and write the refined project to a new file:

  trapeze snap P.json -o P.snapped.json

Each photo's `image` (relative to the project file) is read; a mark moves at
most --max-move pixels. A line moves as a whole onto the one straight edge
its points lie on, or stays (two parallel edges of a thin band in reach, no
single straight edge); a photo's lines also stay when snapping them does not
make each set's lines meet better at their vanishing point (they were on
their edges already). A table on stdout says how far each mark moved and how
precisely it is now known (a line's point: across its edge); a mark that
stays where it was gets one line saying why. The written project holds each
snapped mark's covariance in its shape's `mark_cov_px2` field.

The project file is never changed, and -o may not name it. The output is
written under a temporary name and moved into place.

Reading JPEG and PNG images needs Pillow (pip install pillow).

A photo whose image cannot be used gets one line for all its marks, which
stay. When no photo's image can be used nothing is snapped, and the command
refuses (exit status 2) saying why for each photo.

Exit status: 0 the project was written (marks that stayed are noted, not
errors); 2 the project or the command line was refused, or no photo's image
could be used (nothing written); 70 an internal error (a bug in Trapeze).
"""


def add(sub) -> None:
    p = add_subcommand(sub, "snap", run, help="snap a project's marks to the corners (and lines to the edges) in its photos",
                       description=SNAP_DESCRIPTION)
    p.add_argument("project", metavar="PROJECT.json", help="project file whose marks to snap")
    p.add_argument("-o", "--output", metavar="SNAPPED.json", required=True, help="the snapped project to write")
    p.add_argument("--max-move", type=float, default=snapping.DEFAULT_MAX_MOVE_PX, metavar="PX",
                   help=f"the farthest a mark may move, in pixels (default {snapping.DEFAULT_MAX_MOVE_PX:g})")
    p.add_argument("--radius", type=float, default=snapping.DEFAULT_RADIUS_PX, metavar="PX",
                   help=f"half-size of the window whose edges define a corner (default {snapping.DEFAULT_RADIUS_PX:g})")
    p.add_argument("-q", "--quiet", action="store_true", help="no table, only the summary line")


def read_image(path: str):
    """The image file as a float array (H x W grey, or H x W x 3), or a string saying why it cannot be read."""
    try:
        # late import: Pillow is optional, needed only to read image files for `trapeze snap`
        from PIL import Image, UnidentifiedImageError
        from PIL.Image import DecompressionBombError
    except ImportError:
        return "reading images needs Pillow, which is not installed: pip install pillow"
    if not os.path.isfile(path):
        return f"its image {path} does not exist: check the photo's `image` path"
    try:
        with Image.open(path) as im:
            im.load()
            grey = im.mode in ("1", "L", "LA", "I", "I;16", "F")
            arr = np.asarray(im.convert("F" if grey else "RGB"), dtype=np.float64)
    except (OSError, UnidentifiedImageError, ValueError, DecompressionBombError) as e:
        return f"its image {path} cannot be read ({type(e).__name__}: {e}): give a PNG or JPEG file"
    return arr


def run(args, parser) -> int:
    path, out = args.project, args.output
    if not (0 < args.max_move <= 50) or not (2 <= args.radius <= 50):
        refuse("--max-move must be above 0 and at most 50 px, --radius from 2 to 50 px")
        return EXIT_REFUSED
    problem = output_problem(out, "-o", folder_fix="give a file name for the snapped project",
                             device_fix="give a file name (the project is written to a temporary file and moved into place)")
    if problem is None and same_file(out, path):
        problem = f"-o {out} would overwrite the project {path}: choose another output path"
    if problem:
        refuse(problem)
        return EXIT_REFUSED

    def body() -> int:
        project = core.load_project(path)
        images = {}
        for photo in project.photos:
            image_path = project.image_path(photo)
            if image_path is not None:
                images[photo.id] = read_image(image_path)
        snapped, snaps = snap_project(project, images, radius_px=args.radius, max_move_px=args.max_move)
        marked = {s.photo for s in snaps}
        # Photos whose image cannot be used: one line each (their marks all stay, for that one reason).
        blocked = {p.id: why for p in project.photos if p.id in marked
                   for why in [image_problem(p, images.get(p.id))] if why is not None}
        if marked and len(blocked) == len(marked):
            refuse(f"{path}: nothing snapped: no photo's image could be used ("
                   + "; ".join(f"photo {pid!r}: {why}" for pid, why in blocked.items())
                   + f"); {out} was not written")
            return EXIT_REFUSED
        data = core.project_to_dict(snapped, base_dir=os.path.dirname(os.path.abspath(out)))
        try:
            core.write_json_atomic(out, data)
        except OSError as e:
            return cannot_write(path, out, e)
        if not args.quiet:
            order = {p.id: i for i, p in enumerate(project.photos)}
            try:
                # photo by photo, shapes in file order
                _print_table(sorted(snaps, key=lambda s: order[s.photo]), blocked, [p.id for p in project.photos])
                sys.stdout.flush()
            except BrokenPipeError:
                # The reader went away (`| head`); the project is written all the same. Point stdout at
                # nothing so that the exit's own flush does not fail again.
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        moved = [s.result.moved_px for s in snaps if s.result.ok]
        kept = len(snaps) - len(moved)
        median = f" (median move {np.median(moved):.2f} px)" if moved else ""
        unread = (f"; nothing snapped in {len(blocked)} photo{'s' if len(blocked) > 1 else ''} whose image could not "
                  f"be used ({', '.join(blocked)})" if blocked else "")
        print(f"{path} -> {out}: {len(moved)} of {len(snaps)} marks snapped{median}, {kept} kept{unread}",
              file=sys.stderr)
        return EXIT_OK

    return guarded("snapping", path, body)


def _print_table(snaps, blocked: dict, photo_ids: list) -> None:
    """One row a mark, and one a photo in `blocked` (photo id -> why none of its marks could be snapped)."""
    rows = [("photo", "shape", "mark", "moved px", "sigma px", "")]
    for pid in photo_ids:
        if pid in blocked:
            count = sum(1 for s in snaps if s.photo == pid)
            rows.append((pid, "-", f"{count} marks", "-", "-", f"nothing snapped in this photo: {blocked[pid]}"))
            continue
        for s in snaps:
            if s.photo != pid:
                continue
            r = s.result
            if r.ok:
                rows.append((s.photo, s.shape, s.label, f"{r.moved_px:.2f}", f"{s.sigma_px:.2f}", ""))
            else:
                rows.append((s.photo, s.shape, s.label, "-", "-", f"kept: {r.note}"))
    widths = [max(len(row[i]) for row in rows) for i in range(5)]
    for row in rows:
        print("  ".join(c.ljust(w) for c, w in zip(row[:5], widths)) + ("  " + row[5] if row[5] else ""))
