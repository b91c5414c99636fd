"""The one rule for a mark on or beyond the border of its photo.

A mark's position is used as it is, wherever it lies: the geometry does not
stop at the border. Edge detectors and careful clicks put points on the
border and a fraction of a pixel either side of it (York Urban's labelled
segments end up to 0.5 px out, some 1.2 px), a corner hidden by the frame
is marked where it must be, and a line's points may run past the photo.
What a mark's place can still say is that the file is wrong:

- within :data:`SILENT_PX` of the image (the rectangle [0, W] x [0, H] of
  the format's pixels): used, silently;
- further outside: used, with a warning that names the mark, so that a mark
  put there by mistake is seen;
- farther out than the image's own width (left or right of it) or height
  (above or below): refused. No photo of that size shows anything there, so
  the size is wrong or the marks are in another pixel convention (a resized
  copy's pixels, coordinates from 0 to 1, from the centre).

Every reader of marks applies it through :func:`border_verdict`: the project
reader (every kind's marks, a frame's origin and anchor) and the fSpy
importer (its control points that become marks).
"""

from __future__ import annotations

import math
from typing import NamedTuple

#: Marks at most this far outside the image (pixels) are used without a word.
SILENT_PX = 1.0


class BorderVerdict(NamedTuple):
    """What the rule says of one mark: a warning, a refusal, or neither; each says where the mark lies
    ("lies 3.2 px outside the 640x480 image..."), for the caller to put after the mark's name and position."""

    warning: str | None = None
    refusal: str | None = None


def border_verdict(uv, size) -> BorderVerdict:
    """The rule's verdict on a mark at `uv` (pixels) in a photo of `size` (width, height)."""
    u, v = float(uv[0]), float(uv[1])
    w, h = size
    du = max(-u, u - w, 0.0)
    dv = max(-v, v - h, 0.0)
    outside = math.hypot(du, dv)
    if outside <= SILENT_PX:
        return BorderVerdict()
    image = f"the {w}x{h} image"
    if du > w or dv > h:
        if du / w >= dv / h:
            side, far, extent = ("left of" if u < 0 else "right of"), du, "wide"
        else:
            side, far, extent = ("above" if v < 0 else "below"), dv, "high"
        return BorderVerdict(refusal=f"lies {far:.6g} px {side} {image}, farther out than it is {extent}: "
                                     "no photo of that size holds it")
    return BorderVerdict(warning=f"lies {outside:.3g} px outside {image}: it is used where it is")


#: What a refusal of :func:`border_verdict` asks of a project file's author.
SIZE_OR_CONVENTION = ("check the photo's size, and that the marks are pixels of the full-size photo from its "
                      "top-left corner (not of a resized copy, not from 0 to 1 or from the centre)")
