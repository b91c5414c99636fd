"""Errors a user can act on.

Every failure that the user's input causes is a :class:`TrapezeError` whose
message names the field or the cause and says what to do about it. Front ends
(the command line, the Blender operators) show ``str(error)`` as one line and
never a traceback; anything else escaping the core is a bug.
"""

from __future__ import annotations


class TrapezeError(Exception):
    """A problem with the user's input, described in words the user can act on."""

    def __init__(self, message: str, *, field: str | None = None):
        super().__init__(message)
        self.field = field

    @property
    def message(self) -> str:
        return str(self)


class ProjectFormatError(TrapezeError):
    """The project file is not valid JSON, not this format, or a field is wrong."""


class DegenerateInputError(TrapezeError):
    """Marks that carry no information: collinear, coincident, a face seen edge-on."""


class UnderdeterminedError(TrapezeError):
    """The marks and priors do not fix every unknown; the message says what to add."""


class NoSolutionError(TrapezeError):
    """No camera fits the marks and priors: they contradict each other (a misplaced or mislabelled mark, a
    wrong prior). Not under-determined: adding priors does not help; the message says what to check."""
