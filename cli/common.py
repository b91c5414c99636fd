"""What every subcommand shares: exit statuses, the refusal line, the internal-error line, output paths.

A subcommand's work on one project runs inside :func:`guarded`: a
:class:`~trapeze.core.TrapezeError` (bad input) becomes one refusal line and
exit status 2, after a line for each warning gathered before it (an unknown
field, a mark outside the photo: often the refusal's real cause); any other exception is a bug in Trapeze and becomes one line
naming it, exit status 70. A traceback is printed too only when the
environment variable TRAPEZE_DEBUG is set (to anything but "" or "0"), so that
a user sees one line and a developer can still see where it came from.
"""

from __future__ import annotations

import argparse
import errno
import os
import sys
import tempfile
import traceback

from .. import core
from ..core.io.summary import one_line, warning_lines

PROG = "trapeze"

EXIT_OK = 0
EXIT_REFUSED = 2
#: An internal error, i.e. a bug: EX_SOFTWARE of sysexits.h, never confused with a refusal.
EXIT_BUG = 70


def refuse(message: str, warnings=()) -> None:
    """The one stderr line for a refused project or a bad command line, after one for each of `warnings`
    (those gathered before the refusal)."""
    for line in warning_lines(warnings):
        print(f"{PROG}: {line}", file=sys.stderr)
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
        refuse(with_source(path, str(e)), e.warnings)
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


def output_problem(out: str, flag: str, folder_fix: str, device_fix: str) -> str | None:
    """Why a file (a result, a .blend) cannot be written to `out`, or None; `flag` names it in the message.

    Checked before the work, so that a solve or a build is not wasted on a
    path that cannot take its output. A symbolic link is written through (the
    link stays, its target gets the file), so the checks are on the target: a
    link to a folder or a device is refused like the folder or the device.
    """
    target = os.path.realpath(out)
    via = "" if target == os.path.abspath(out) else f" (a link to {target})"
    if os.path.isdir(target):
        return f"{flag} {out}{via}: is a folder: {folder_fix}"
    if os.path.exists(target) and not os.path.isfile(target):
        return f"{flag} {out}{via}: is not a regular file (a device, pipe or socket): {device_fix}"
    folder = os.path.dirname(target)
    if not os.path.isdir(folder):
        return f"{flag} {out}{via}: the folder {folder} does not exist: create it or choose another path"
    problem = folder_problem(folder)
    if problem:
        return f"{flag} {out}{via}: cannot create files in {folder} ({problem}): choose another path"
    if os.path.exists(target) and not os.access(target, os.W_OK):
        return f"{flag} {out}{via}: is read-only: make it writable or choose another path"
    return None


def folder_problem(folder: str) -> str | None:
    """Why no file can be created in `folder` (which exists), or None; found
    by creating and removing a temporary file, the one test that cannot lie."""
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


def cannot_write(path: str, out: str, e: OSError) -> int:
    """The refusal for a result or scene that the system would not let us write."""
    refuse(f"{path}: cannot write {out} ({e.strerror or e}): check the folder's permissions or choose another path")
    return EXIT_REFUSED


def add_subcommand(sub, name: str, run, help: str, description: str) -> argparse.ArgumentParser:
    """A subcommand's parser (its description printed as written) whose ``run`` is `run`."""
    p = sub.add_parser(name, help=help, description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.set_defaults(run=run)
    return p
