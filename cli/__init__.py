"""The ``trapeze`` command line (``trapeze ...`` or ``python -m trapeze ...``).

One module per subcommand (:mod:`.solve`, :mod:`.build`, :mod:`.snap`, :mod:`.import_fspy`), each with ``add(sub)``
that adds its argparse subparser and sets ``run``, listed in
:data:`SUBCOMMANDS`. A subcommand that needs Blender (``trapeze build``) imports
bpy inside its run function, never at the top of its module, so that
``trapeze solve`` keeps working without Blender. Every subcommand refuses and
reports bugs through :mod:`.common`.

Exit status (every subcommand): 0 success; 2 the input or the command line was
refused (one line on stderr per refused project, nothing written); 70 an
internal error, i.e. a bug (one line naming the exception; the traceback too
when TRAPEZE_DEBUG is set); 130/143/129 interrupted (SIGINT/SIGTERM/SIGHUP).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys

# Solves are many small matrix operations: numpy's multi-threaded BLAS only
# adds contention, several times slower on a busy machine and never faster
# here (docs/benchmarks.md, "Speed"). Set before numpy loads; a user's own
# setting wins. Inside Blender numpy is already loaded and this does nothing.
if "numpy" not in sys.modules:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from . import build, detect, import_fspy, snap, solve  # noqa: E402  (after the BLAS setting: they import numpy)
from .common import EXIT_BUG, EXIT_OK, EXIT_REFUSED, PROG, internal_error  # noqa: E402

__all__ = ["EXIT_BUG", "EXIT_OK", "EXIT_REFUSED", "SUBCOMMANDS", "blender_main", "build_parser", "main"]


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("trapeze")
    except Exception:  # not installed (run from a copied folder)
        return "unknown"


def blender_main(argv: list[str] | None = None) -> int:
    """The command line inside Blender: the arguments after ``--`` (``build`` unless a command is named).

    ``blender --background --python-expr "import bl_ext.user_default.trapeze.cli as t, sys;
    sys.exit(t.blender_main())" -- PROJECT.json -o SCENE.blend``
    """
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    if not argv or argv[0] not in (*COMMANDS, "-h", "--help", "--version"):
        argv = ["build", *argv]
    try:
        return main(argv)
    except SystemExit as e:  # argparse's usage errors and --help
        return e.code if isinstance(e.code, int) else EXIT_REFUSED


# --------------------------------------------------------------------------- main

#: One function per subcommand: adds its parser and sets ``run``.
SUBCOMMANDS = (solve.add, build.add, snap.add, detect.add, import_fspy.add)
#: Their names, as typed after ``trapeze``.
COMMANDS = ("solve", "build", "snap", "detect", "import-fspy")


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
    except Exception as e:  # outside any one project's guard: still one line, still a bug
        return internal_error(f"running {PROG} {' '.join(argv if argv is not None else sys.argv[1:])}", e)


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
