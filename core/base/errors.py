"""Errors a user can act on.

Every failure that the user's input causes is a :class:`TrapezeError` whose
message names the field or the cause and says what to do about it. Front ends
(the command line, the Blender operators) show ``str(error)`` as one line and
never a traceback; anything else escaping the core is a bug.

The contract front ends rely on: for ANY input, these raise nothing but a
:class:`TrapezeError` (or a subclass) when they refuse it:

* ``load_project(path)`` / ``load_result(path)``: any path (missing, a folder,
  a FIFO, a device, a file over 64 MiB, not UTF-8);
* ``parse_project_text(text)`` / ``result_from_text(text)``: any text (not
  JSON, a key twice, nesting deeper than 64, numbers no double holds such as
  NaN, 1e999 or a 400-digit integer);
* ``parse_project(data)`` / ``result_from_dict(data)``: any Python value
  (wrong JSON types anywhere, booleans where numbers belong, a non-string
  key, a tree nested thousands deep, ids with a NUL or a lone surrogate,
  photo sizes of 2^31 pixels or more, a K that is not a camera matrix, an R
  that is not a rotation);
* ``solve(project)`` for a project those returned.

So a caller can validate first and change its state (a scene, a file) only
afterwards: a refusal leaves everything as it was. A refusal also carries, in
``error.warnings``, the warnings gathered before it (the reader's, then the
solver's), which front ends show before the refusal: a warning such as an
unknown field is often the refusal's real cause. ``tests/test_hostile_input.py``
mutates the shipped examples field by field to hold the core to this. No numpy
RuntimeWarning reaches the user from a solve either (same test).
"""

from __future__ import annotations

import contextlib


class TrapezeError(Exception):
    """A problem with the user's input, described in words the user can act on."""

    def __init__(self, message: str, *, field: str | None = None):
        super().__init__(printable(message))
        self.field = field
        #: The warnings gathered before this refusal, in order (see :func:`carry_warnings`).
        self.warnings: list[str] = []

    @property
    def message(self) -> str:
        return str(self)


@contextlib.contextmanager
def carry_warnings(warnings):
    """Attach `warnings` to a :class:`TrapezeError` raised inside, ahead of those it already carries.

    `warnings` is a list, or a function returning one; either is read when the
    error passes, so what the body has gathered by then is carried.
    """
    try:
        yield
    except TrapezeError as e:
        gathered = warnings() if callable(warnings) else warnings
        e.warnings[:0] = [w for w in gathered if w not in e.warnings]
        raise


class ProjectFormatError(TrapezeError):
    """The project file is not valid JSON, not this format, or a field is wrong."""


class DegenerateInputError(TrapezeError):
    """Marks that carry no information: collinear, coincident, a face seen edge-on."""


class UnderdeterminedError(TrapezeError):
    """The marks and priors do not fix every unknown; the message says what to add."""


class NoSolutionError(TrapezeError):
    """No camera fits the marks and priors: they contradict each other (a misplaced or mislabelled mark, a
    wrong prior). Not under-determined: adding priors does not help; the message says what to check."""


def printable(text: str) -> str:
    """`text` with what a terminal or a Blender report cannot show escaped:
    control characters other than newline and tab (a NUL would cut a C
    string short) and lone surrogates (which no encoder takes). Messages
    quote the user's keys and ids, which may hold either."""
    text = str(text)
    if text.isprintable():
        return text
    out = []
    for ch in text:
        code = ord(ch)
        if ch in "\n\t" or not (code < 0x20 or code == 0x7F or 0xD800 <= code <= 0xDFFF):
            out.append(ch)
        else:
            out.append(f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}")
    return "".join(out)


class DistortionRangeError(TrapezeError):
    """A lens distortion that folds the photo over: beyond some radius it would bend straight lines back
    (d r_d / d r <= 0), so points there have no undistorted position; the message says which radius."""


class ImageRejected(TrapezeError):
    """A photo the line detector cannot take (too small, too large, not an image array); the message names the limit."""


class NoStructure(TrapezeError):
    """A photo in which the line detector found no two vanishing directions: nothing is written, no camera invented."""


class DetectionCancelled(TrapezeError):
    """The line detection was cancelled by its caller (its progress callback returned False)."""
