"""``trapeze import-fspy``: an fSpy project (.fspy) in, a Trapeze project and its photo out."""

from __future__ import annotations

import os
import sys

import numpy as np

from .. import core
from ..core.io import fspy
from ..core.base.errors import carry_warnings
from ..core.io.jsonio import read_file_bytes, write_bytes_atomic
from ..core.io.summary import warning_lines
from .common import EXIT_OK, EXIT_REFUSED, add_subcommand, cannot_write, guarded, refuse, same_file

MAX_FSPY_BYTES = fspy.MAX_FSPY_BYTES

IMPORT_DESCRIPTION = """\
Turn an fSpy project file (.fspy, version 1) into a Trapeze project:

  trapeze import-fspy FILE.fspy -o PROJECT.json

writes PROJECT.json and the photo embedded in the .fspy beside it
(PROJECT.png, PROJECT.jpg, ... after the image's type), then prints (on
stderr, as the other commands do) what it imported: fSpy's mode, the vanishing-point segments (as lines sets of the
axes fSpy assigned), the priors (principal point, focal length), the origin
and reference distance (the photo's frame), and the camera fSpy stored, to
compare with `trapeze solve PROJECT.json`, and a warning for what it had to
assume (a camera preset it does not know) or doubts (a mark more than a pixel
off the photo, a reference handle past its axis's vanishing point).

A file that is not an fSpy project, of another version, truncated, with a
damaged state, or whose vanishing points or axes fSpy could not have used is
refused with one line; nothing is written. Both files are written under a
temporary name and moved into place.

Exit status: 0 imported; 2 refused (one line on stderr, nothing written);
70 an internal error (a bug: one line names the exception, TRAPEZE_DEBUG=1
adds the traceback).
"""


def add(sub) -> None:
    p = add_subcommand(sub, "import-fspy", run, help="turn an fSpy project (.fspy) into a Trapeze project",
                       description=IMPORT_DESCRIPTION)
    p.add_argument("fspy", metavar="FILE.fspy", help="the fSpy project file")
    p.add_argument("-o", "--output", metavar="PROJECT.json", required=True, help="the Trapeze project to write")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")


def _check_output(args, image_ext: str | None) -> tuple[str | None, str | None]:
    """(refusal message or None, the image path or None)."""
    out = args.output
    if out == "-" or not out.lower().endswith(".json"):
        return f"-o {out}: not a .json file name: give the project file to write, ending in .json", None
    if os.path.isdir(out):
        return f"-o {out}: is a folder: give a .json file name", None
    folder = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(folder):
        return f"-o {out}: the folder {folder} does not exist: create it or choose another path", None
    if same_file(out, args.fspy):
        return f"-o {out} would overwrite {args.fspy}: choose another output path", None
    image = None
    if image_ext is not None:
        image = os.path.splitext(out)[0] + "." + image_ext
        if os.path.isdir(image):
            return f"-o {out}: the photo would go to {image}, which is a folder: choose another project name", None
        if same_file(image, args.fspy):
            return f"-o {out}: the photo would overwrite {args.fspy}: choose another project name", None
    return None, image


def run(args, parser) -> int:
    def body() -> int:
        data = read_file_bytes(args.fspy, "fSpy project", max_bytes=MAX_FSPY_BYTES, hint="the .fspy file in it")
        parsed = fspy.read_fspy(data, args.fspy)
        problem, image_path = _check_output(args, parsed.image_ext)
        if problem:
            refuse(problem)
            return EXIT_REFUSED
        image_name = os.path.basename(image_path) if image_path else None
        imported = fspy.import_fspy(parsed, args.fspy, image_name)
        # The reader that `trapeze solve` uses checks the document before anything is written.
        with carry_warnings(imported.warnings):
            project = core.parse_project(imported.document, source=args.output)
        existed = image_path is not None and os.path.exists(image_path)
        try:
            if image_path is not None:
                write_bytes_atomic(image_path, imported.image)
            try:
                core.write_json_atomic(args.output, imported.document)
            except BaseException:
                if image_path is not None and not existed:
                    os.unlink(image_path)
                raise
        except OSError as e:
            return cannot_write(args.fspy, args.output, e)
        if not args.quiet:
            _print_summary(args, image_path, imported, project.warnings)
        return EXIT_OK

    return guarded("importing", args.fspy, body)


def say(line: str) -> None:
    """What the import did goes to stderr, as solve's, snap's and build's summaries do (stdout stays for data)."""
    print(line, file=sys.stderr)


def _print_summary(args, image_path, imported: fspy.Imported, reader_warnings) -> None:
    also = f" and {image_path}" if image_path else " (the .fspy holds no photo)"
    say(f"{args.fspy} -> {args.output}{also}")
    for line in imported.description:
        say(f"  {line}")
    _print_stored_camera(imported)
    for line in warning_lines(imported.warnings, reader_warnings):
        say(f"  {line}")


def _print_stored_camera(imported: fspy.Imported) -> None:
    cam = imported.stored
    if cam is None:
        say("  fSpy's stored camera: none (fSpy had no solution when the project was saved)")
        return
    units = imported.document["units"]
    C = cam.centre
    view = cam.R.T @ np.array([0.0, 0.0, 1.0])
    say(
        f"  fSpy's stored camera: f {cam.K[0, 0]:.6g} px, principal point ({cam.K[0, 2]:.6g}, {cam.K[1, 2]:.6g}) px, "
        f"position ({C[0]:.6g}, {C[1]:.6g}, {C[2]:.6g}) {units}, looking along ({view[0]:.4f}, {view[1]:.4f}, "
        f"{view[2]:.4f})"
    )
