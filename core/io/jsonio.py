"""JSON files read and written safely: size and depth limits, numbers no double
holds kept to be named, duplicate keys refused, atomic writes. Shared by the
project and the result formats.
"""

from __future__ import annotations

import errno
import json
import math
import os
import re
import stat
import tempfile
from typing import Any

import numpy as np

from ..base.errors import ProjectFormatError

#: The largest file read as a project or result. A project of a hundred photos
#: with a thousand marks each is a few MiB; the cap only stops a device or a
#: runaway file from filling the memory.
MAX_FILE_BYTES = 64 * 1024 * 1024
#: JSON nested deeper than this is refused before it is decoded. A project is
#: at most six levels deep (shapes, a shape, marks, a photo's marks, a corner,
#: its coordinates); the limit leaves room for nested unknown fields while
#: staying far from Python's recursion limit, which the decoder (and every
#: walk over the tree) would otherwise hit with a RecursionError.
MAX_JSON_DEPTH = 64


def read_text_file(path: str, what: str = "project") -> str:
    """The UTF-8 text of a regular file of at most :data:`MAX_FILE_BYTES` (see :func:`read_file_bytes`)."""
    data = read_file_bytes(path, what, hint="the .json file in it")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ProjectFormatError(
            f"{path}: is not UTF-8 text (byte {e.start}): save the {what} as UTF-8 or re-export it"
        ) from None


def read_file_bytes(path: str, what: str, *, max_bytes: int = MAX_FILE_BYTES, hint: str = "the file in it") -> bytes:
    """The bytes of a regular file of at most `max_bytes`.

    Opened without blocking (a FIFO would otherwise wait forever for a
    writer) and checked to be a regular file before anything is read, so a
    device such as /dev/zero cannot fill the memory.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise ProjectFormatError(f"{path}: no such file: check the path") from None
    except IsADirectoryError:
        raise ProjectFormatError(f"{path}: is a folder, not a {what} file: give {hint}") from None
    except (OSError, ValueError) as e:  # ValueError: a NUL in the path
        raise ProjectFormatError(f"{path}: cannot be opened ({_os_reason(e)}): check the path") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ProjectFormatError(f"{path}: is a folder, not a {what} file: give {hint}")
        if not stat.S_ISREG(st.st_mode):
            raise ProjectFormatError(
                f"{path}: is not a regular file ({_file_type(st.st_mode)}): save the {what} to a file and give its path"
            )
        if st.st_size > max_bytes:
            raise ProjectFormatError(
                f"{path}: is {st.st_size:,} bytes, more than the {max_bytes // 2**20} MiB "
                f"({max_bytes:,} bytes) a {what} file may have: check that this is the right file"
            )
        chunks, n = [], 0
        while n <= max_bytes:  # the file may grow while it is read
            try:
                chunk = os.read(fd, min(1 << 20, max_bytes + 1 - n))
            except OSError as e:
                raise ProjectFormatError(f"{path}: cannot be read ({_os_reason(e)}): check the file") from None
            if not chunk:
                break
            chunks.append(chunk)
            n += len(chunk)
        if n > max_bytes:
            raise ProjectFormatError(
                f"{path}: is more than the {max_bytes // 2**20} MiB a {what} file may have: "
                "check that this is the right file"
            )
    finally:
        os.close(fd)
    return b"".join(chunks)


def _os_reason(e: Exception) -> str:
    return getattr(e, "strerror", None) or str(e)


def _file_type(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a pipe"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a plain file"


class BadNumber:
    """A JSON number that no double holds (NaN, Infinity, 1e999, a 400-digit
    integer), kept in the decoded tree so the reader can name its field."""

    __slots__ = ("text",)

    def __init__(self, text: str):
        self.text = text

    def describe(self) -> str:
        t = self.text.lstrip("+-")
        if t in ("NaN", "Infinity"):
            return f"{self.text}, not a finite number"
        digits = sum(c.isdigit() for c in t)
        shown = self.text if len(self.text) <= 24 else f"a number of {digits} digits"
        return f"{shown}, too large for a floating-point number"

    def __repr__(self) -> str:
        return self.text if len(self.text) <= 24 else f"<{len(self.text)}-character number>"


def _parse_int(s: str):
    # Python refuses to convert integers of more than 4300 digits (a guard
    # against slow conversions), and floats end near 1.8e308: anything past
    # 309 digits cannot be a coordinate, size or prior.
    if len(s.lstrip("-")) > 309:
        return BadNumber(s)
    i = int(s)
    try:
        float(i)
    except OverflowError:
        return BadNumber(s)
    return i


def _parse_float(s: str):
    f = float(s)
    return f if math.isfinite(f) else BadNumber(s)


def json_depth(text: str) -> int:
    """How deeply arrays and objects nest in JSON text (brackets in strings not counted)."""
    stripped = _JSON_STRING.sub("", text)
    brackets = stripped.encode("utf-8", "surrogatepass").translate(None, _NOT_BRACKETS)
    if not brackets:
        return 0
    steps = np.frombuffer(brackets, dtype=np.uint8)
    opens = (steps == ord("[")) | (steps == ord("{"))
    return int(np.cumsum(np.where(opens, 1, -1), dtype=np.int64).max())


# A JSON string: the "unrolled loop" form, one step per run of plain characters.
_JSON_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)
_NOT_BRACKETS = bytes(b for b in range(256) if b not in b"[]{}")


def decode_json(text: str, source: str):
    """JSON text as Python values, refusing what would crash or hang later.

    Raises :class:`ProjectFormatError` for invalid JSON, a key given twice in
    one object and nesting deeper than :data:`MAX_JSON_DEPTH`. Numbers no
    double holds become :class:`BadNumber` so the reader names their field.
    """
    if not isinstance(text, str):
        raise ProjectFormatError(f"{source}: expected JSON text, got {type(text).__name__}: give the file's text")
    depth = json_depth(text)
    if depth > MAX_JSON_DEPTH:
        raise ProjectFormatError(
            f"{source}: arrays and objects are nested {depth} levels deep, more than the {MAX_JSON_DEPTH} "
            "this format allows: remove the deeply nested field"
        )
    try:
        return json.loads(
            text,
            object_pairs_hook=_no_duplicate_keys,
            parse_int=_parse_int,
            parse_float=_parse_float,
            parse_constant=BadNumber,
        )
    except _DuplicateKey as e:
        raise ProjectFormatError(
            f"{source}: the key {short_repr(e.args[0])} appears twice in one object: keep only one of them"
        ) from None
    except json.JSONDecodeError as e:
        raise ProjectFormatError(
            f"{source}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg}): "
            "fix the syntax or re-export the project"
        ) from None
    except RecursionError:  # the depth check above should make this unreachable
        raise ProjectFormatError(
            f"{source}: nested too deeply to read: remove the deeply nested field"
        ) from None



class _DuplicateKey(ValueError):
    pass


def _no_duplicate_keys(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


def check_json_tree(data: Any, source: str, root: str = "project", *, numbers: bool = True) -> None:
    """Refuse a decoded tree that is nested too deeply, holds something JSON
    cannot (a non-string key, a set...) or, with `numbers`, a number that is
    not finite.

    Iterative, so a tree built in Python (the add-on's) that is nested
    thousands deep is refused rather than overflowing the stack. The reader
    checks the numbers of the fields it knows itself (to name them the way
    the format does); unknown fields are checked here, since they are
    written back as they came.
    """
    stack = [(data, root, 0)]
    while stack:
        value, where, depth = stack.pop()
        if isinstance(value, (dict, list, tuple)):
            if depth >= MAX_JSON_DEPTH:
                raise ProjectFormatError(
                    f"{source}: {where}: nested more than {MAX_JSON_DEPTH} levels deep: remove the deeply nested field",
                    field=where,
                )
            if isinstance(value, dict):
                for k, v in value.items():
                    if not isinstance(k, str):
                        raise ProjectFormatError(
                            f"{source}: {where}: has the key {k!r}, which is not a string: use string keys", field=where
                        )
                    stack.append((v, f"{where}.{k}", depth + 1))
            else:
                stack.extend((v, f"{where}[{n}]", depth + 1) for n, v in enumerate(value))
        elif not (value is None or isinstance(value, (str, int, float, BadNumber))):  # bool is an int
            raise ProjectFormatError(
                f"{source}: {where}: holds a {type(value).__name__}, which a JSON file cannot: "
                "give a string, number, true/false, null, list or object",
                field=where,
            )
        elif numbers and isinstance(value, BadNumber):
            raise ProjectFormatError(f"{source}: {where}: is {value.describe()}: give a finite number", field=where)
        elif numbers and isinstance(value, float) and not math.isfinite(value):
            raise ProjectFormatError(f"{source}: {where}: is {value}: give a finite number", field=where)



def json_kind(value: Any) -> str:
    """What a JSON value is, for a message: "null", "a number", "an object", ... (shared by the file readers)."""
    if value is None:
        return "null"
    if isinstance(value, BadNumber):
        return value.describe()
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(value), f"{type(value).__name__} {short_repr(value)}"
    )


def short_repr(value: Any, depth: int = 0) -> str:
    """A value as it reads in the file, cut to 40 characters (only its first
    levels are looked at: a large tree is not rendered to be cut)."""
    small = depth < 2 and isinstance(value, (list, tuple, dict)) and len(value) <= 8
    if isinstance(value, dict):
        s = "{" + ", ".join(f"{short_repr(k, 2)}: {short_repr(v, depth + 1)}" for k, v in value.items()) + "}" if small else "{...}"
    elif isinstance(value, (list, tuple)):
        s = "[" + ", ".join(short_repr(x, depth + 1) for x in value) + "]" if small else "[...]"
    elif isinstance(value, (float, BadNumber)):
        s = repr(value)
    elif isinstance(value, (str, int, type(None))):  # bool is an int
        s = json.dumps(value[:41] if isinstance(value, str) else value)
    else:
        s = type(value).__name__
    return s if len(s) <= 40 else s[:37] + "..."



def write_json_atomic(path: str, data: Any) -> None:
    """Write JSON next to `path` and move it into place: never a half-written file (see :func:`write_bytes_atomic`)."""
    text = json.dumps(data, indent=1, allow_nan=False) + "\n"  # before any file exists
    write_bytes_atomic(path, text.encode("utf-8"), suffix=".json.tmp")


def write_bytes_atomic(path: str, data: bytes, *, suffix: str = ".tmp") -> None:
    """Write `data` next to `path` and move it into place: never a half-written file.

    A symbolic link is written through: its target gets the new content and
    the link stays (what ``>`` in a shell does). Only a regular file (or a
    new name) is replaced; anything else raises OSError. The temporary file
    is removed on any exception, KeyboardInterrupt included; the command
    line turns SIGTERM into an exception too, so that it is removed then.
    """
    target = os.path.realpath(path)
    if os.path.exists(target) and not os.path.isfile(target):
        raise OSError(errno.EEXIST, "not a regular file", path)
    folder = os.path.dirname(target)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=".trapeze-", suffix=suffix, dir=folder)
        # mkstemp makes the file private (0600); give it the mode of the file
        # it replaces, or the mode a plain open would.
        try:
            mode = stat.S_IMODE(os.stat(target).st_mode)
        except OSError:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, target)
        tmp = None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
