"""``trapeze build``: solve a project and build the Blender scene (.blend); needs the bpy module or Blender.

bpy is imported only when a build runs (:func:`import_bpy`), never when this
module loads, so that ``trapeze solve`` keeps working without Blender.
"""

from __future__ import annotations

import os
import sys
import time

from .. import core
from ..core.io.summary import contents, photo_line, plural, warning_lines
from .common import EXIT_OK, EXIT_REFUSED, PROG, add_subcommand, cannot_write, guarded, output_problem, refuse, same_file

BUILD_DESCRIPTION = """\
Solve a Trapeze project and build the Blender scene: the "Trapeze"
collection with each photo's camera (photo as background), a mesh per solved
shape and the photos projected onto the faces (each face from the photo that
sees it best; faces no photo sees are neutral grey). A project of lines
only (an imported fSpy file) builds its cameras alone. Needs Blender's Python
module (pip install bpy==5.0.1, Python 3.11), or run it inside Blender:

  blender --background --python-expr \\
    "import bl_ext.user_default.trapeze.cli as t, sys; sys.exit(t.blender_main())" \\
    -- PROJECT.json -o SCENE.blend

  trapeze build P.json -o S.blend              solve, build, save S.blend
  trapeze build P.json -o S.blend --render D   and write D/<photo>.png: the photo
                                               and a render from its camera, side by side
  trapeze build P.json -o S.blend --bake       bake each object's texture into an image
                                               with UVs (exports to glTF/FBX)

Progress goes to stderr. The .blend is written under a temporary name beside
S.blend and moved into place at the end, so a failure never leaves a
half-written file and an existing S.blend is replaced only by a complete one.
A symbolic link is written through (its target gets the scene); a folder, a
device, a pipe, or a link to one, is refused.
A missing photo is a warning (its faces are textured from other photos or
left neutral).

Exit status: 0 built; 2 the project or the command line was refused (one line
on stderr, nothing written); 70 an internal error (a bug: one line names the
exception, TRAPEZE_DEBUG=1 adds the traceback).
"""


def add(sub) -> None:
    help = "solve a project and build the Blender scene (.blend); needs bpy or Blender"
    p = add_subcommand(sub, "build", run, help=help, description=BUILD_DESCRIPTION)
    p.add_argument("project", metavar="PROJECT.json", help="the project file")
    p.add_argument("-o", "--output", metavar="SCENE.blend", required=True, help="the .blend file to write")
    p.add_argument("--render", metavar="DIR", help="write DIR/<photo>.png: photo and render side by side")
    p.add_argument("--bake", action="store_true", help="bake textures into one image per object (UVs)")
    p.add_argument("--bake-size", type=int, default=1024, metavar="PX", help="side of each baked image (default 1024)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress or summary on stderr (errors are still shown)")


def _check_build_args(args) -> str | None:
    """The refusal message for a bad build command line, or None."""
    out = args.output
    if not out.lower().endswith(".blend"):
        return f"-o {out}: not a .blend file name: give a name ending in .blend"
    problem = output_problem(out, "-o", folder_fix="give a .blend file name", device_fix=(
        "give a .blend file name (the scene is written to a temporary file and moved into place)"))
    if problem:
        return problem
    if same_file(out, args.project):
        return f"-o {out} would overwrite the project {args.project}: choose another output path"
    if args.render is not None and os.path.exists(args.render) and not os.path.isdir(args.render):
        return f"--render {args.render}: is a file, not a folder: choose a folder for the renders"
    if not 16 <= args.bake_size <= 16384:
        return f"--bake-size {args.bake_size}: use 16 to 16384 pixels"
    return None


def import_bpy():
    """bpy, or None when it is not installed.

    The bpy module reads BLENDER_USER_RESOURCES once, when imported: it is
    pointed at a temporary folder (removed at exit) so that a batch run never
    writes into the user's own Blender configuration.
    """
    if "bpy" in sys.modules:
        return sys.modules["bpy"]
    import importlib.util

    try:
        if importlib.util.find_spec("bpy") is None:
            return None
    except (ImportError, ValueError):
        return None
    if "BLENDER_USER_RESOURCES" not in os.environ:
        import atexit
        import shutil
        import tempfile

        folder = tempfile.mkdtemp(prefix="trapeze-blender-")
        os.environ["BLENDER_USER_RESOURCES"] = folder
        atexit.register(shutil.rmtree, folder, True)
    import bpy

    return bpy


#: What each build stage counts: ``trapeze: <stage>: <unit> i of n (name)``.
_UNITS = {"checking images": "photo", "reading photos": "photo", "cameras": "photo", "materials": "photo",
          "rendering": "photo", "shapes": "shape", "baking": "shape"}


def _progress_printer(quiet: bool):
    last = {"stage": None}

    def progress(stage: str, i: int, n: int, name: str) -> None:
        if quiet:
            return
        unit = _UNITS.get(stage)
        if unit is not None:
            print(f"{PROG}: {stage}: {unit} {i} of {n}" + (f" ({name})" if name else ""), file=sys.stderr, flush=True)
        elif stage != last["stage"]:
            print(f"{PROG}: {stage}" + (f" {name}" if name else ""), file=sys.stderr, flush=True)
        last["stage"] = stage

    return progress


def run(args, parser) -> int:
    message = _check_build_args(args)
    if message:
        refuse(message)
        return EXIT_REFUSED
    path = args.project

    def body() -> int:
        core.load_project(path)  # refuse a bad project before the (slow) bpy import
        if import_bpy() is None:
            refuse(
                "trapeze build needs Blender's Python module: pip install bpy==5.0.1 (Python 3.11), or run it in "
                'Blender: blender --background --python-expr "import bl_ext.user_default.trapeze.cli as t, sys; '
                f'sys.exit(t.blender_main())" -- {path} -o {args.output}'
            )
            return EXIT_REFUSED
        # Imported here, not at the top: addon imports bpy, which `trapeze solve` must not need.
        from ..addon import batch

        t0 = time.perf_counter()
        try:
            report = batch.build_project(
                path, args.output, render_dir=args.render, bake=args.bake, bake_size=args.bake_size,
                progress=_progress_printer(args.quiet),
            )
        except OSError as e:
            return cannot_write(path, args.output, e)
        if not args.quiet:
            _print_build_summary(report, time.perf_counter() - t0)
        return EXIT_OK

    return guarded("building", path, body)


def _print_build_summary(report, elapsed: float) -> None:
    err = sys.stderr
    b, result = report.build, report.result
    meshes = (plural(len(b.objects), "mesh", "meshes") if b.objects
              else "no meshes (no box, trapezium or face to make one of)")
    print(f"{report.project} -> {report.blend}: {contents(result)}; built {plural(len(b.cameras), 'camera')} and "
          f"{meshes}, RMS {result.rms_px:.3g} px, {elapsed:.1f} s", file=err)
    for pid, ph in result.photos.items():
        faces = b.photo_faces.get(pid, 0)
        textures = f"; textures {plural(faces, 'face') if faces else 'no faces'}" if b.objects else ""
        print(f"  {photo_line(pid, ph)}{textures}", file=err)
    if any(b.neutral_faces.values()):
        faces = "; ".join(f"{sid}: {', '.join(v)}" for sid, v in b.neutral_faces.items() if v)
        print(f"  left neutral grey (no photo with a readable image sees them): {faces}", file=err)
    for r in report.renders:
        print(f"  {r.path}: {_render_check(r)}", file=err)
    for line in warning_lines(report.warnings):
        print("  " + line, file=err)


def _render_check(r) -> str:
    """What the render check of one photo found (a PhotoCheck of addon.batch), or why it compared nothing."""
    if r.photo_size is None:
        return "the render alone: the photo's image is missing or unreadable, so nothing was compared"
    if r.render_size is not None and tuple(r.photo_size) != tuple(r.render_size):
        return (f"not compared: the photo's image is {r.photo_size[0]}x{r.photo_size[1]}, the render from its camera "
                f"{r.render_size[0]}x{r.render_size[1]} (the photo's size in the project)")
    if r.mad_255 is None:
        return ("the photo beside the render from its camera: no mesh is in view, so nothing was compared"
                if r.coverage == 0 else f"not compared: the meshes cover only {100 * r.coverage:.2g} % of the image")
    fit = (f"render vs photo {r.mad_255:.2f}/255 mean absolute difference over the {100 * r.coverage:.0f} % of the "
           "image the meshes cover")
    if r.align_tiles:
        return fit + (f"; the other photos' textures {r.align_median_px:.2f} px from the photo (median; 95 % within "
                      f"{r.align_p95_px:.2f} px, {plural(r.align_tiles, 'tile')})")
    # A face textured from this photo gives its pixels back whatever the geometry: only the others' test it.
    return fit + "; too little of it is textured from the other photos to measure how well they align"
