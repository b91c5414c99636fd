"""``trapeze solve``: project files in, a summary on stderr, result files (or stdout) out where asked."""

from __future__ import annotations

import json
import os
import sys
import time

from .. import core
from ..core.io import summary
from .common import EXIT_BUG, EXIT_OK, EXIT_REFUSED, PROG, add_subcommand, cannot_write, folder_problem, guarded, output_problem
from .common import refuse, same_file

SOLVE_DESCRIPTION = """\
Solve one or more Trapeze project files (format trapeze.project, version 1),
print a summary of each, and write their results (format trapeze.result)
where asked.

Where the result goes:
  trapeze solve P.json                  solve and print the summary only:
                                        no result is written
  trapeze solve P.json -o R.json        write R.json
  trapeze solve P.json -o -             print the result JSON on stdout
  trapeze solve A.json B.json --out-dir DIR
                                        write DIR/A.result.json, DIR/B.result.json
                                        (DIR is created if needed; also works
                                        with a single project)
  trapeze solve A.json B.json           solve both, print their summaries

A short summary of each solution (what was solved, focal length ± one
standard deviation, principal point, RMS reprojection error per photo,
warnings) goes to stderr, unless --quiet. Stdout carries only result JSON,
and only with -o -, so `trapeze solve P.json -o - | jq` works; prefer -o R.json
to a shell redirect, since `> R.json` empties R.json even when the project is
refused.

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
refused; 70 an internal error (a bug in Trapeze: one line names the
exception, TRAPEZE_DEBUG=1 adds the traceback; please report it with the
project file).
"""


def add(sub) -> None:
    p = add_subcommand(sub, "solve", run, description=SOLVE_DESCRIPTION,
                       help="solve project files: a summary of each, and its result file with -o or --out-dir")
    p.add_argument("projects", nargs="+", metavar="PROJECT.json", help="project file(s) to solve")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "-o",
        "--output",
        metavar="RESULT.json",
        help="result file for a single project ('-' for stdout; without -o or --out-dir no result is written)",
    )
    where.add_argument(
        "--out-dir",
        metavar="DIR",
        help="write DIR/<stem>.result.json for each project (how several projects' results are written)",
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


def _result_path(out_dir: str, project_path: str) -> str:
    stem = os.path.basename(project_path)
    if stem.lower().endswith(".json"):
        stem = stem[: -len(".json")]
    return os.path.join(out_dir, f"{stem}.result.json")


_DEVICE_FIX = "give a file name (results are written to a temporary file and moved into place; `-o -` prints to stdout)"


#: The output "path" of a result printed on stdout (``-o -``).
STDOUT = "-"


def _plan_outputs(args, parser) -> list[tuple[str, str | None, str | None]] | None:
    """(project, where its result goes: a path, STDOUT or None for nowhere, refusal or None) per project,
    or None after refusing the command line (the error line is already printed).

    A refusal here concerns one project only (its result would overwrite a
    project, or clash with another project's); the others are still solved.
    """
    projects = args.projects
    if args.out_dir is None and args.output is None:
        return [(p, None, None) for p in projects]  # solved and summarised, nothing written
    if len(projects) > 1 and args.out_dir is None:
        parser.error("-o names one result file: for several projects use --out-dir DIR")
    if args.out_dir is None:
        out = args.output
        problem = None if out == STDOUT else output_problem(
            out, "-o", folder_fix=f"give a file name, or use --out-dir {out}", device_fix=_DEVICE_FIX)
        if problem is None and out != STDOUT and same_file(out, projects[0]):
            problem = f"-o {out} would overwrite the project {projects[0]}: choose another output path"
        if problem:
            refuse(problem)
            return None
        return [(projects[0], out, None)]
    out_dir = args.out_dir
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        refuse(f"--out-dir {out_dir}: is a file, not a folder: choose a folder for the results")
        return None
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as e:
        refuse(f"--out-dir {out_dir}: cannot create it ({e.strerror or e}): choose another folder")
        return None
    problem = folder_problem(out_dir)
    if problem:
        refuse(f"--out-dir {out_dir}: cannot create files in it ({problem}): choose another folder")
        return None
    outs = [_result_path(out_dir, p) for p in projects]
    by_name: dict[str, list[str]] = {}
    for p, out in zip(projects, outs):
        by_name.setdefault(os.path.normcase(os.path.abspath(out)), []).append(p)
    plan = []
    for p, out in zip(projects, outs):
        problem = None
        others = [q for q in by_name[os.path.normcase(os.path.abspath(out))] if q != p]
        overwritten = [q for q in projects if same_file(out, q)]
        if others:
            problem = (
                f"{p}: its result {out} would also be the result of {' and '.join(others)}: "
                "rename one of them or solve them in separate batches"
            )
        elif overwritten:
            problem = f"{p}: its result {out} would overwrite the project {overwritten[0]}: rename one of them"
        else:
            problem = output_problem(out, "result", folder_fix="rename or remove that folder", device_fix=_DEVICE_FIX)
            problem = problem and f"{p}: {problem}"
        plan.append((p, out, problem))
    return plan


def run(args, parser) -> int:
    plan = _plan_outputs(args, parser)
    if plan is None:
        return EXIT_REFUSED
    statuses = []
    for path, out, problem in plan:
        if problem:
            refuse(problem)
            statuses.append(EXIT_REFUSED)
        else:
            statuses.append(_solve_one(path, out, args))
    failed = sum(s != EXIT_OK for s in statuses)
    if len(plan) > 1 and not args.quiet:
        print(f"{PROG}: {len(plan) - failed} of {len(plan)} projects solved" + (f", {failed} failed" if failed else ""),
              file=sys.stderr)
    if args.output is None and args.out_dir is None and not args.quiet and failed < len(plan):
        several = "--out-dir DIR for several projects, " if len(plan) > 1 else ""
        print(f"{PROG}: no result file written: -o RESULT.json writes one ({several}-o - prints it on stdout)",
              file=sys.stderr)
    if EXIT_BUG in statuses:
        return EXIT_BUG
    return EXIT_REFUSED if failed else EXIT_OK


def _solve_one(path: str, out: str | None, args) -> int:
    """Load, solve and write one project; returns its exit status."""

    def body() -> int:
        t0 = time.perf_counter()
        project = core.load_project(path)
        result = core.solve(project, refine=not args.no_refine, uncertainty=not args.no_uncertainty)
        elapsed = time.perf_counter() - t0
        data = core.result_to_dict(result)
        if out == STDOUT:
            text = json.dumps(data, indent=1, allow_nan=False)  # all of it, before printing any
            try:
                sys.stdout.write(text + "\n")
                sys.stdout.flush()
            except BrokenPipeError:
                # The reader went away (`| head`): say so once, and point stdout
                # at nothing so that the exit's own flush does not fail again.
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
                refuse(f"{path}: stdout was closed before the whole result was written: use -o RESULT.json")
                return EXIT_REFUSED
        elif out is not None:
            try:
                core.write_json_atomic(out, data)
            except OSError as e:
                return cannot_write(path, out, e)
        if not args.quiet:
            _print_summary(path, out, project, result, elapsed)
        return EXIT_OK

    return guarded("solving", path, body)


def _print_summary(path, out, project, result, elapsed) -> None:
    dest = "" if out is None else " -> stdout" if out == STDOUT else f" -> {out}"
    print(f"{path}{dest}: {summary.headline(result)}, {elapsed * 1e3:.0f} ms; {summary.describe_sigma(result)}",
          file=sys.stderr)
    for line in summary.summary_lines(result, project.units, project.warnings):
        print("  " + line, file=sys.stderr)
