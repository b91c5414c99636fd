"""The ``trapeze`` command line (``trapeze ...`` or ``python -m trapeze ...``).

Subcommands are argparse subparsers, each added by one function listed in
:data:`SUBCOMMANDS`. A subcommand that needs Blender (``trapeze build``) must
import bpy inside its run function, never at the top of this module, so that
``trapeze solve`` keeps working without Blender::

    def _add_build(sub):
        p = sub.add_parser("build", help="...")
        p.add_argument("project")
        p.set_defaults(run=_run_build)

    def _run_build(args, parser) -> int:
        from .addon import scene_builder  # imports bpy: only here
        ...

    SUBCOMMANDS = (_add_solve, _add_build)

Exit status (every subcommand): 0 success; 2 the input or the command line was
refused (one line on stderr per refused project, nothing written); 1 an
internal error, i.e. a bug (a traceback is shown).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
import traceback

# Solves are many small matrix operations: numpy's multi-threaded BLAS only
# adds contention, several times slower on a busy machine and never faster
# here (docs/benchmarks.md, "Speed"). Set before numpy loads; a user's own
# setting wins. Inside Blender numpy is already loaded and this does nothing.
if "numpy" not in sys.modules:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from . import core  # noqa: E402

EXIT_OK = 0
EXIT_BUG = 1
EXIT_REFUSED = 2

PROG = "trapeze"


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("trapeze")
    except Exception:  # not installed (run from a copied folder)
        return "unknown"


def _one_line(text: str) -> str:
    """A message as one line: newlines and runs of spaces become single spaces."""
    return " ".join(str(text).split())


def _refuse(message: str) -> None:
    """The one stderr line for a refused project or a bad command line."""
    print(f"{PROG}: error: {_one_line(message)}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- solve

SOLVE_DESCRIPTION = """\
Solve one or more Trapeze project files (format trapeze.project, version 1)
and write their results (format trapeze.result).

Where the result goes:
  trapeze solve P.json -o R.json        write R.json
  trapeze solve P.json                  print the result JSON on stdout
  trapeze solve P.json -o -             the same
  trapeze solve A.json B.json --out-dir DIR
                                        write DIR/A.result.json, DIR/B.result.json
                                        (DIR is created if needed; also works
                                        with a single project)

A short summary of each solution (focal length ± one standard deviation,
principal point, RMS reprojection error per photo, warnings) goes to stderr,
unless --quiet. Stdout carries only result JSON, so `trapeze solve P.json | jq`
works; prefer -o to a shell redirect, since `> R.json` empties R.json even
when the project is refused.

Result files are written under a temporary name beside them and moved into
place, so a result is never half-written (an interrupted or killed solve
leaves no temporary file). If R.json is a symbolic link, the link stays and
the file it points to gets the result, as with a shell redirect. A device,
pipe or folder is not a result file: use -o - for stdout.

Project files must be regular files of at most 64 MiB; results of projects
whose names clash in --out-dir (x/a.json and y/a.json) are refused, naming
both, and the other projects are still solved.

A project that cannot be solved (not JSON, not this format, a malformed or
degenerate mark, an under-determined project, ...) is refused with ONE line
on stderr that names the field or the cause and what to do; its result file is
not written, and an existing one is left untouched (results are written
atomically, and only after a successful solve). In a batch, one refused
project does not stop the others.

Exit status: 0 every project solved; 2 a project or the command line was
refused; 1 an internal error (a bug in Trapeze: a traceback is shown, please
report it with the project file).
"""


def _add_solve(sub) -> None:
    p = sub.add_parser(
        "solve",
        help="solve project files into result files",
        description=SOLVE_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("projects", nargs="+", metavar="PROJECT.json", help="project file(s) to solve")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "-o",
        "--output",
        metavar="RESULT.json",
        help="result file for a single project ('-' for stdout, the default for a single project)",
    )
    where.add_argument(
        "--out-dir",
        metavar="DIR",
        help="write DIR/<stem>.result.json for each project (needed for several projects)",
    )
    p.add_argument(
        "--no-refine",
        action="store_true",
        help="linear solution only: skip the maximum-likelihood refinement",
    )
    p.add_argument(
        "--no-uncertainty",
        action="store_true",
        help="skip the covariance: no standard deviations in the result (faster)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no summary on stderr (errors are still shown)")
    p.set_defaults(run=_run_solve)


def _result_path(out_dir: str, project_path: str) -> str:
    stem = os.path.basename(project_path)
    if stem.lower().endswith(".json"):
        stem = stem[: -len(".json")]
    return os.path.join(out_dir, f"{stem}.result.json")


def _same_file(a: str, b: str) -> bool:
    if os.path.abspath(a) == os.path.abspath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _output_problem(out: str, flag: str = "-o") -> str | None:
    """Why a result cannot be written to `out`, or None.

    Checked before solving, so that a solve is not wasted on a path that
    cannot take its result. A symbolic link is written through (the link
    stays, its target gets the result), so the checks are on the target.
    """
    target = os.path.realpath(out)
    via = "" if target == os.path.abspath(out) else f" (a link to {target})"
    if os.path.isdir(target):
        fix = f"give a file name, or use --out-dir {out}" if flag == "-o" else "rename or remove that folder"
        return f"{flag} {out}{via}: is a folder: {fix}"
    if os.path.exists(target) and not os.path.isfile(target):
        return (
            f"{flag} {out}{via}: is not a regular file (a device, pipe or socket): give a file name "
            "(results are written to a temporary file and moved into place; `-o -` prints to stdout)"
        )
    folder = os.path.dirname(target)
    if not os.path.isdir(folder):
        return f"{flag} {out}{via}: the folder {folder} does not exist: create it or choose another path"
    problem = _folder_problem(folder)
    if problem:
        return f"{flag} {out}{via}: cannot create files in {folder} ({problem}): choose another path"
    if os.path.exists(target) and not os.access(target, os.W_OK):
        return f"{flag} {out}{via}: is read-only: make it writable or choose another path"
    return None


def _folder_problem(folder: str) -> str | None:
    """Why no file can be created in `folder` (which exists), or None; found
    by creating and removing a temporary file, the one test that cannot lie."""
    import errno
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(prefix=".trapeze-probe-", dir=folder)
    except OSError as e:
        reasons = {
            "EACCES": "no permission to write there",
            "EPERM": "no permission to write there",
            "EROFS": "a read-only file system",
            "ENOSPC": "the disk is full",
            "EDQUOT": "the disk quota is used up",
            # A folder that exists but refuses new names: a virtual file system.
            "ENOENT": "it does not accept new files",
        }
        return reasons.get(errno.errorcode.get(e.errno, ""), e.strerror or str(e))
    try:
        os.close(fd)
    finally:  # even when a signal arrives here
        os.unlink(probe)
    return None


def _plan_outputs(args, parser) -> list[tuple[str, str | None, str | None]] | None:
    """(project, output path or None for stdout, refusal or None) per project,
    or None after refusing the command line (the error line is already printed).

    A refusal here concerns one project only (its result would overwrite a
    project, or clash with another project's); the others are still solved.
    """
    projects = args.projects
    if len(projects) > 1 and args.out_dir is None:
        if args.output is not None:
            parser.error("-o names one result file: for several projects use --out-dir DIR")
        parser.error("several projects need --out-dir DIR (each result goes to DIR/<stem>.result.json)")
    if args.out_dir is None:
        out = None if args.output in (None, "-") else args.output
        problem = None if out is None else _output_problem(out)
        if problem is None and out is not None and _same_file(out, projects[0]):
            problem = f"-o {out} would overwrite the project {projects[0]}: choose another output path"
        if problem:
            _refuse(problem)
            return None
        return [(projects[0], out, None)]
    out_dir = args.out_dir
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        _refuse(f"--out-dir {out_dir}: is a file, not a folder: choose a folder for the results")
        return None
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as e:
        _refuse(f"--out-dir {out_dir}: cannot create it ({e.strerror or e}): choose another folder")
        return None
    problem = _folder_problem(out_dir)
    if problem:
        _refuse(f"--out-dir {out_dir}: cannot create files in it ({problem}): choose another folder")
        return None
    outs = [_result_path(out_dir, p) for p in projects]
    by_name: dict[str, list[str]] = {}
    for p, out in zip(projects, outs):
        by_name.setdefault(os.path.normcase(os.path.abspath(out)), []).append(p)
    plan = []
    for p, out in zip(projects, outs):
        problem = None
        others = [q for q in by_name[os.path.normcase(os.path.abspath(out))] if q != p]
        overwritten = [q for q in projects if _same_file(out, q)]
        if others:
            problem = (
                f"{p}: its result {out} would also be the result of {' and '.join(others)}: "
                "rename one of them or solve them in separate batches"
            )
        elif overwritten:
            problem = f"{p}: its result {out} would overwrite the project {overwritten[0]}: rename one of them"
        else:
            problem = _output_problem(out, "result")
            problem = problem and f"{p}: {problem}"
        plan.append((p, out, problem))
    return plan


def _run_solve(args, parser) -> int:
    plan = _plan_outputs(args, parser)
    if plan is None:
        return EXIT_REFUSED
    statuses = []
    for path, out, problem in plan:
        if problem:
            _refuse(problem)
            statuses.append(EXIT_REFUSED)
        else:
            statuses.append(_solve_one(path, out, args))
    failed = sum(s != EXIT_OK for s in statuses)
    if len(plan) > 1 and not args.quiet:
        print(
            f"{PROG}: {len(plan) - failed} of {len(plan)} projects solved"
            + (f", {failed} failed" if failed else ""),
            file=sys.stderr,
        )
    if EXIT_BUG in statuses:
        return EXIT_BUG
    return EXIT_REFUSED if failed else EXIT_OK


def _with_source(path: str, message: str) -> str:
    """Messages from load_project start with the path; others get it in front."""
    return message if message.startswith(f"{path}:") else f"{path}: {message}"


def _solve_one(path: str, out: str | None, args) -> int:
    """Load, solve and write one project; returns its exit status."""
    try:
        t0 = time.perf_counter()
        try:
            project = core.load_project(path)
            result = core.solve(project, refine=not args.no_refine, uncertainty=not args.no_uncertainty)
        except core.TrapezeError as e:
            _refuse(_with_source(path, str(e)))
            return EXIT_REFUSED
        elapsed = time.perf_counter() - t0
        data = core.result_to_dict(result)
        if out is None:
            text = json.dumps(data, indent=1, allow_nan=False)  # all of it, before printing any
            try:
                sys.stdout.write(text + "\n")
                sys.stdout.flush()
            except BrokenPipeError:
                # The reader went away (`| head`): say so once, and point stdout
                # at nothing so that the exit's own flush does not fail again.
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
                _refuse(f"{path}: stdout was closed before the whole result was written: use -o RESULT.json")
                return EXIT_REFUSED
        else:
            try:
                core.write_json_atomic(out, data)
            except OSError as e:
                _refuse(f"{path}: cannot write {out} ({e.strerror or e}): check the folder's permissions or choose another path")
                return EXIT_REFUSED
        if not args.quiet:
            _print_summary(path, out, project, result, elapsed)
        return EXIT_OK
    except Exception:
        traceback.print_exc()
        print(
            f"{PROG}: internal error while solving {path}: this is a bug in Trapeze; "
            "please report it with the project file",
            file=sys.stderr,
            flush=True,
        )
        return EXIT_BUG


# --------------------------------------------------------------------------- summary


def _pm(value: float, std, fmt: str, std_fmt: str) -> str:
    """'value ± std', or 'value (known)' when the std is 0, or 'value' when unknown."""
    s = format(value, fmt)
    if std is None:
        return s
    if std == 0:
        return s + " (known)"
    return f"{s} ± {format(std, std_fmt)}"


def _print_summary(path, out, project, result, elapsed) -> None:
    err = sys.stderr
    dest = "stdout" if out is None else out
    n_ph, n_sh = len(result.photos), len(result.shapes)
    print(
        f"{path} -> {dest}: {n_ph} photo{'s' * (n_ph != 1)}, {n_sh} shape{'s' * (n_sh != 1)}, "
        f"{result.method}, RMS {result.rms_px:.3g} px, {elapsed * 1e3:.0f} ms; {core.result.describe_sigma(result)}",
        file=err,
    )
    for pid, ph in result.photos.items():
        K = ph.K
        std = ph.std
        fu, fv, s = float(K[0, 0]), float(K[1, 1]), float(K[0, 1])
        if abs(fu - fv) <= 1e-9 * abs(fu):
            focal = "f " + _pm(fu, std.get("fu"), ".1f", ".2g") + " px"
        else:
            focal = f"fu {_pm(fu, std.get('fu'), '.1f', '.2g')}, fv {_pm(fv, std.get('fv'), '.1f', '.2g')} px"
        pp = f"principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f})"
        su, sv = std.get("u0"), std.get("v0")
        if su or sv:
            pp += f" ± ({su or 0:.2g}, {sv or 0:.2g})"
        skew = f", skew {_pm(s, std.get('s'), '.3g', '.2g')}" if s != 0 else ""
        print(f"  photo {pid}: {focal}, {pp}{skew}, RMS {ph.rms_px:.3g} px", file=err)
    units = project.units
    for sid, sh in result.shapes.items():
        lstd = sh.std.get("lengths", {}) if isinstance(sh.std, dict) else {}
        astd = sh.std.get("angles_deg", {}) if isinstance(sh.std, dict) else {}
        items = []
        lengths = [f"{k} {_pm(v, lstd.get(k), '.4g', '.2g')}" for k, v in sh.lengths.items()]
        if lengths:
            items.append(", ".join(lengths) + f" {units}")
        if sh.kind == "trapezium":
            inv = [f"{n} {v:.4g}" for n, v in (("r", sh.r), ("t", sh.t)) if v is not None]
            if sh.angle_deg is not None:
                inv.append(f"angle {sh.angle_deg:.2f} deg")
            if inv:
                items.append(", ".join(inv))
        angles = [f"{k} {_pm(v, astd.get(k), '.2f', '.2g')}" for k, v in sh.angles_deg.items()]
        if angles:
            items.append("angles " + ", ".join(angles) + " deg")
        print(f"  shape {sid} ({sh.kind}): " + "; ".join(items), file=err)
    for w in dict.fromkeys(list(project.warnings) + list(result.warnings)):  # ordered, no duplicates
        print(f"  warning: {_one_line(w)}", file=err)


# --------------------------------------------------------------------------- build

BUILD_DESCRIPTION = """\
Solve a Trapeze project and build the Blender scene: the "Trapeze"
collection with each photo's camera (photo as background), a mesh per solved
shape and the photos projected onto the faces (each face from the photo that
sees it best; faces no photo sees are neutral grey). Needs Blender's Python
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
A missing photo is a warning (its faces are textured from other photos or
left neutral).

Exit status: 0 built; 2 the project or the command line was refused (one line
on stderr, nothing written); 1 an internal error (a bug: a traceback is shown).
"""


def _add_build(sub) -> None:
    p = sub.add_parser(
        "build",
        help="solve a project and build the Blender scene (.blend); needs bpy or Blender",
        description=BUILD_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("project", metavar="PROJECT.json", help="the project file")
    p.add_argument("-o", "--output", metavar="SCENE.blend", required=True, help="the .blend file to write")
    p.add_argument("--render", metavar="DIR", help="write DIR/<photo>.png: photo and render side by side")
    p.add_argument("--bake", action="store_true", help="bake textures into one image per object (UVs)")
    p.add_argument("--bake-size", type=int, default=1024, metavar="PX", help="side of each baked image (default 1024)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress or summary on stderr (errors are still shown)")
    p.set_defaults(run=_run_build)


def _check_build_args(args) -> str | None:
    """The refusal message for a bad build command line, or None."""
    out = args.output
    if not out.lower().endswith(".blend"):
        return f"-o {out}: not a .blend file name: give a name ending in .blend"
    if os.path.isdir(out):
        return f"-o {out}: is a folder: give a .blend file name"
    folder = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(folder):
        return f"-o {out}: the folder {folder} does not exist: create it or choose another path"
    if _same_file(out, args.project):
        return f"-o {out} would overwrite the project {args.project}: choose another output path"
    if args.render is not None and os.path.exists(args.render) and not os.path.isdir(args.render):
        return f"--render {args.render}: is a file, not a folder: choose a folder for the renders"
    if not 16 <= args.bake_size <= 16384:
        return f"--bake-size {args.bake_size}: use 16 to 16384 pixels"
    return None


def _import_bpy():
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


def _run_build(args, parser) -> int:
    message = _check_build_args(args)
    if message:
        _refuse(message)
        return EXIT_REFUSED
    path = args.project
    try:
        core.load_project(path)  # refuse a bad project before the (slow) bpy import
    except core.TrapezeError as e:
        _refuse(_with_source(path, str(e)))
        return EXIT_REFUSED
    if _import_bpy() is None:
        _refuse(
            "trapeze build needs Blender's Python module: pip install bpy==5.0.1 (Python 3.11), or run it in Blender: "
            'blender --background --python-expr "import bl_ext.user_default.trapeze.cli as t, sys; '
            f'sys.exit(t.blender_main())" -- {path} -o {args.output}'
        )
        return EXIT_REFUSED
    try:
        from .addon import batch  # imports bpy: only here

        t0 = time.perf_counter()
        try:
            report = batch.build_project(
                path, args.output, render_dir=args.render, bake=args.bake, bake_size=args.bake_size,
                progress=_progress_printer(args.quiet),
            )
        except core.TrapezeError as e:
            _refuse(_with_source(path, str(e)))
            return EXIT_REFUSED
        except OSError as e:
            _refuse(f"{path}: cannot write {args.output} ({e.strerror or e}): check the folder's permissions or choose another path")
            return EXIT_REFUSED
        if not args.quiet:
            _print_build_summary(report, time.perf_counter() - t0)
        return EXIT_OK
    except Exception:
        traceback.print_exc()
        print(
            f"{PROG}: internal error while building {path}: this is a bug in Trapeze; "
            "please report it with the project file",
            file=sys.stderr,
            flush=True,
        )
        return EXIT_BUG


def _print_build_summary(report, elapsed: float) -> None:
    err = sys.stderr
    b = report.build
    print(
        f"{report.project} -> {report.blend}: {len(b.cameras)} cameras, {len(b.objects)} shapes, "
        f"RMS {report.result.rms_px:.3g} px, {elapsed:.1f} s",
        file=err,
    )
    for pid, ph in report.result.photos.items():
        K = ph.K
        print(f"  photo {pid}: f {K[0, 0]:.1f} px, principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f}), "
              f"textures {b.photo_faces.get(pid, 0)} faces", file=err)
    if any(b.neutral_faces.values()):
        faces = "; ".join(f"{sid}: {', '.join(v)}" for sid, v in b.neutral_faces.items() if v)
        print(f"  neutral (no photo sees them): {faces}", file=err)
    for r in report.renders:
        fit = "no photo to compare" if r.mad_255 is None else f"render vs photo {r.mad_255:.2f}/255 mean abs difference"
        print(f"  {r.path}: {fit} over the {100 * r.coverage:.0f} % of the image the meshes cover", file=err)
    for w in dict.fromkeys(report.warnings):
        print(f"  warning: {_one_line(w)}", file=err)


def blender_main(argv: list[str] | None = None) -> int:
    """The command line inside Blender: the arguments after ``--`` (``build`` unless a command is named).

    ``blender --background --python-expr "import bl_ext.user_default.trapeze.cli as t, sys;
    sys.exit(t.blender_main())" -- PROJECT.json -o SCENE.blend``
    """
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    if not argv or argv[0] not in ("build", "solve", "-h", "--help", "--version"):
        argv = ["build", *argv]
    try:
        return main(argv)
    except SystemExit as e:  # argparse's usage errors and --help
        return e.code if isinstance(e.code, int) else EXIT_REFUSED


# --------------------------------------------------------------------------- main

#: One function per subcommand: adds its parser and sets ``run``.
SUBCOMMANDS = (_add_solve, _add_build)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Trapeze: camera calibration and 3D reconstruction from parallel lines in photos.",
        epilog="Run `trapeze COMMAND --help` for a command's options.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (argparse exits with 2 on usage errors)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    run = getattr(args, "run", None)
    if run is None:
        parser.print_help(sys.stderr)
        return EXIT_REFUSED
    try:
        with _terminate_as_exception():
            return run(args, parser)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except _Terminated as e:
        print(f"{PROG}: terminated", file=sys.stderr)
        return 128 + e.signum


class _Terminated(BaseException):
    """SIGTERM or SIGHUP, raised where the program is, like KeyboardInterrupt
    for SIGINT: cleanup runs (the atomic writer removes its temporary file)
    instead of the process vanishing. A BaseException, so that the solve's
    `except Exception` does not report it as a bug."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def _terminate_as_exception():
    """Turn SIGTERM/SIGHUP into :class:`_Terminated` while the command runs.

    Only where the default action (die at once) is in force, and only in the
    main thread (the only one Python lets set handlers): a host program's
    own handlers (Blender's) are left alone. The old handlers come back
    afterwards, so calling main() in-process changes nothing for the caller.
    """
    import signal
    import threading

    def raise_terminated(signum, frame):
        raise _Terminated(signum)

    old = {}
    if threading.current_thread() is threading.main_thread():
        for name in ("SIGTERM", "SIGHUP"):
            sig = getattr(signal, name, None)
            if sig is not None and signal.getsignal(sig) == signal.SIG_DFL:
                old[sig] = signal.signal(sig, raise_terminated)
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


if __name__ == "__main__":  # pragma: no cover - `python -m trapeze` goes through __main__.py
    sys.exit(main())
