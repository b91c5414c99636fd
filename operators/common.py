"""Helpers every Trapeze operator shares: one-line error reports, lookups by id."""

from __future__ import annotations

import functools

from .. import core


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
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        except OSError as err:
            self.report({"ERROR"}, f"{getattr(err, 'filename', None) or 'file'}: {err.strerror or err}: check the path")
            return {"CANCELLED"}

    return wrapper


def fail(message: str):
    raise core.TrapezeError(message)


def tz_of(context):
    return context.scene.trapeze


def photo_or_active(context, photo_id: str):
    """The named photo, or the active one when ``photo_id`` is empty; raises TrapezeError."""
    tz = tz_of(context)
    if photo_id:
        p = tz.photos.get(photo_id)
        if p is None:
            fail(f"no photo {photo_id!r} in this scene: use one of {', '.join(x.name for x in tz.photos) or '(none)'}")
        return p
    p = tz.active()
    if p is None:
        fail("no active photo: add a photo or pick one in the Trapeze sidebar")
    return p


def shape_or_active(context, shape_id: str):
    tz = tz_of(context)
    if shape_id:
        s = tz.shapes.get(shape_id)
        if s is None:
            fail(f"no shape {shape_id!r} in this scene: use one of {', '.join(x.name for x in tz.shapes) or '(none)'}")
        return s
    i = tz.active_shape
    if not 0 <= i < len(tz.shapes):
        fail("no active shape: add a shape or pick one in the Trapeze sidebar")
    return tz.shapes[i]


def unique_id(base: str, taken) -> str:
    base = base or "item"
    if base not in taken:
        return base
    n = 2
    while f"{base}.{n}" in taken:
        n += 1
    return f"{base}.{n}"
