"""What every subcommand shares: exit statuses, the refusal line, the internal-error line, output paths.

A subcommand's work on one project runs inside :func:`guarded`: a
:class:`~trapeze.core.TrapezeError` (bad input) becomes one refusal line and
exit status 2; any other exception is a bug in Trapeze and becomes one line
naming it, exit status 70. A traceback is printed too only when the
environment variable TRAPEZE_DEBUG is set (to anything but "" or "0"), so that
a user sees one line and a developer can still see where it came from.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback

from .. import core
from ..core.summary import one_line

PROG = "trapeze"

EXIT_OK = 0
EXIT_REFUSED = 2
#: An internal error, i.e. a bug: EX_SOFTWARE of sysexits.h, never confused with a refusal.
EXIT_BUG = 70


def refuse(message: str) -> None:
    """The one stderr line for a refused project or a bad command line."""
    print(f"{PROG}: error: {one_line(message)}", file=sys.stderr, flush=True)


def with_source(path: str, message: str) -> str:
    """Messages from load_project start with the path; others get it in front."""
    return message if message.startswith(f"{path}:") else f"{path}: {message}"


def debugging() -> bool:
    return os.environ.get("TRAPEZE_DEBUG", "") not in ("", "0")


def internal_error(doing: str, exc: BaseException) -> int:
    """The one line for a bug (and its traceback under TRAPEZE_DEBUG); returns EXIT_BUG.

    `doing` completes "internal error while ...", e.g. "solving house.json".
    """
    if debugging():
        traceback.print_exception(type(exc), exc, exc.__traceback__)
    hint = "" if debugging() else " (TRAPEZE_DEBUG=1 shows the traceback)"
    print(
        f"{PROG}: internal error while {doing}: {type(exc).__name__}: {one_line(exc)}: this is a bug in Trapeze; "
        f"please report it with the project file{hint}",
        file=sys.stderr,
        flush=True,
    )
    return EXIT_BUG


def guarded(doing: str, path: str, body) -> int:
    """``body()``'s exit status; a TrapezeError refuses `path`, any other exception is an internal error."""
    try:
        return body()
    except core.TrapezeError as e:
        refuse(with_source(path, str(e)))
        return EXIT_REFUSED
    except Exception as e:
        return internal_error(f"{doing} {path}", e)


def same_file(a: str, b: str) -> bool:
    if os.path.abspath(a) == os.path.abspath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def cannot_write(path: str, out: str, e: OSError) -> int:
    """The refusal for a result or scene that the system would not let us write."""
    refuse(f"{path}: cannot write {out} ({e.strerror or e}): check the folder's permissions or choose another path")
    return EXIT_REFUSED


def add_subcommand(sub, name: str, run, help: str, description: str) -> argparse.ArgumentParser:
    """A subcommand's parser (its description printed as written) whose ``run`` is `run`."""
    p = sub.add_parser(name, help=help, description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.set_defaults(run=run)
    return p
