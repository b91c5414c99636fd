"""Helpers every Trapeze operator shares: one-line error reports, the file-input boundary, polls, lookups by id."""

from __future__ import annotations

import contextlib
import functools
import os
import stat

import bpy

from .. import core
from ..core.base.repeats import collapse_repeats

#: Project and result files above this size are refused unread (a project of a thousand photos is a few MB).
MAX_INPUT_BYTES = 64 * 2**20


def reports_errors(execute):
    """Turn a core.TrapezeError (or an OSError writing a file) into one report and CANCELLED.

    The operator must not have changed the scene before raising (each one
    validates first, then changes), so CANCELLED leaves the scene as it was.
    """

    @functools.wraps(execute)
    def wrapper(self, context, *args):
        try:
            return execute(self, context, *args)
        except core.TrapezeError as err:
            # the warnings gathered before the refusal first: one of them (a field ignored) is often its cause
            report_warnings(self, err.warnings)
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        except OSError as err:
            self.report({"ERROR"}, f"{getattr(err, 'filename', None) or 'file'}: {err.strerror or err}: check the path")
            return {"CANCELLED"}

    return wrapper


def fail(message: str):
    raise core.TrapezeError(message)


def report_warnings(op, warnings) -> None:
    """Each warning as one WARNING report, repeats of one kind folded into one line with a count (a thousand
    photos without marks say so once, not a thousand times)."""
    for w in collapse_repeats(warnings):
        op.report({"WARNING"}, w)


def absolute_path(filepath: str, what: str = "a Trapeze file (.json)") -> str:
    """The operator's file path made absolute as Blender does, refused when it cannot be: empty, or relative
    to the .blend ("//name") while the .blend is not saved (it would land in Blender's working folder)."""
    if not filepath:
        fail(f"no file given: pick {what}")
    if filepath.startswith("//") and not bpy.data.filepath:
        fail(f"{filepath}: the path is relative to the .blend file, which is not saved yet: save the .blend "
             "first, or give the full path")
    return bpy.path.abspath(filepath)


def check_input_file(path: str) -> None:
    """Refuse, before opening it, a path that is not a readable-sized regular file (a FIFO would block, /dev/zero never end)."""
    if not path:
        fail("no file given: pick a Trapeze file (.json)")
    try:
        st = os.stat(path)
    except FileNotFoundError:
        fail(f"{path}: no such file: check the path")
    except (OSError, ValueError) as e:
        fail(f"{path}: cannot be read ({getattr(e, 'strerror', None) or e}): check the path")
    if not stat.S_ISREG(st.st_mode):
        fail(f"{path}: not a regular file: pick the .json file itself")
    if st.st_size > MAX_INPUT_BYTES:
        fail(f"{path}: {st.st_size / 2**20:.0f} MB is too large for a Trapeze file "
             f"(at most {MAX_INPUT_BYTES // 2**20} MB): is this the right file?")


def unreadable(path: str, err: BaseException) -> core.TrapezeError:
    """The one line for a file the core could not read for a reason it did not foresee.

    Only for the file-input boundary: there any failure is the file's, so it
    becomes a refusal rather than a traceback.
    """
    if isinstance(err, RecursionError):
        reason = "it is nested too deeply"
    elif isinstance(err, MemoryError):
        reason = "it does not fit in memory"
    else:
        text = str(err).strip()
        reason = f"{type(err).__name__}: {text}" if text else type(err).__name__
    if len(reason) > 160:
        reason = reason[:157] + "..."
    return core.ProjectFormatError(f"could not read {path}: {reason}: check the file or write it again")


@contextlib.contextmanager
def reading_input(path: str):
    """The file-input boundary around reading a file and preparing it for the scene.

    A core.TrapezeError passes as it is; any other failure is the file's and
    becomes :func:`unreadable`'s one line. The scene must not change inside.
    """
    try:
        yield
    except core.TrapezeError:
        raise
    except Exception as e:  # whatever the file makes fail is the file's
        raise unreadable(path, e) from None


def poll_requires(cls, *requirements: tuple[bool, str]) -> bool:
    """An operator's poll: True when every (condition, message) holds, else False with the first failing
    message shown as the reason the button is greyed out."""
    for condition, message in requirements:
        if not condition:
            cls.poll_message_set(message)
            return False
    return True


def tz_of(context):
    return context.scene.trapeze


def named_or_active(collection, name: str, active_index: int, what: str):
    """The item ``name`` of a scene collection, or its active one (at ``active_index``) when ``name`` is empty.

    ``what`` names the item in the messages ("photo", "camera body"); raises TrapezeError.
    """
    if name:
        item = collection.get(name)
        if item is None:
            fail(f"no {what} {name!r} in this scene: use one of {', '.join(x.name for x in collection) or '(none)'}")
        return item
    if not 0 <= active_index < len(collection):
        fail(f"no active {what}: add a {what} or pick one in the Trapeze sidebar")
    return collection[active_index]


def photo_or_active(context, photo_id: str):
    """The named photo, or the active one when ``photo_id`` is empty; raises TrapezeError."""
    tz = tz_of(context)
    return named_or_active(tz.photos, photo_id, tz.active_photo, "photo")


def shape_or_active(context, shape_id: str):
    """The named shape, or the active one when ``shape_id`` is empty; raises TrapezeError."""
    tz = tz_of(context)
    return named_or_active(tz.shapes, shape_id, tz.active_shape, "shape")


def camera_or_active(context, name: str):
    """The named camera body, or the active one when ``name`` is empty; raises TrapezeError."""
    tz = tz_of(context)
    return named_or_active(tz.cameras, name, tz.active_camera, "camera body")
