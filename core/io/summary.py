"""A Result as text for people: the lines the command line prints and the add-on's panel can show.

One formatter, so that both front ends state the same numbers the same way:
a value with its standard deviation (``950.3 ± 2.1``), ``(known)`` for a
value the project fixed (standard deviation 0), the bare value where no
standard deviation was computed. Pure Python: strings only, no printing, no bpy.
"""

from __future__ import annotations

from ..base.repeats import collapse_repeats
from ..model.result_model import describe_sigma

__all__ = ["contents", "describe_sigma", "distortion_text", "face_line", "headline", "KIND_WORDS", "lines_counts",
           "lines_direction", "lines_heading", "lines_line", "number", "one_line", "photo_line", "plural",
           "plus_minus", "point_line", "shape_line", "summary_lines", "warning_lines"]


def one_line(text) -> str:
    """A message as one line: newlines and runs of spaces become single spaces."""
    return " ".join(str(text).split())


def number(value: float, fmt: str) -> str:
    """`value` in `fmt`, but '120' where a 'g' format would write '1.2e+02' (a std of 120 px is no exponent)."""
    s = format(value, fmt)
    if "e+" in s and abs(value) < 1e15:
        s = format(float(s), ".0f")
    return s


def plus_minus(value: float, std, fmt: str, std_fmt: str) -> str:
    """'value ± std', or 'value (known)' when the std is 0, or 'value' when unknown."""
    s = number(value, fmt)
    if std is None:
        return s
    if std == 0:
        return s + " (known)"
    return f"{s} ± {number(std, std_fmt)}"


def plural(n: int, word: str, words: str | None = None) -> str:
    """'1 photo', '2 photos', '0 photos'; `words` where the plural is not `word` + 's' ('1 box', '2 boxes')."""
    return f"{n} {word if n == 1 else (words or word + 's')}"


#: What each kind of shape is called in a count, (one, several), in the order the counts are given
#: ("lines": a lines set, which a Result keeps apart from its shapes).
KIND_WORDS = {"parallelepiped": ("box", "boxes"), "trapezium": ("trapezium", "trapezia"),
              "lines": ("lines set", "lines sets"), "point": ("point", "points"), "face": ("face", "faces")}


def contents(result) -> str:
    """'2 photos, 1 box, 2 lines sets, 8 points, 5 faces': what a Result holds, counted by kind (the kinds it
    has none of left out; 'no shapes' when it has nothing but photos)."""
    kinds = [s.kind for s in result.shapes.values()] + ["lines"] * len(getattr(result, "lines", None) or {})
    counts = [plural(kinds.count(k), *words) for k, words in KIND_WORDS.items() if k in kinds]
    newer = sum(k not in KIND_WORDS for k in kinds)  # a kind this list does not know yet is still counted
    if newer:
        counts.append(plural(newer, "other shape"))
    return ", ".join([plural(len(result.photos), "photo")] + (counts or ["no shapes"]))


def headline(result) -> str:
    """'2 photos, 1 box, 8 points, 5 faces, <method>, RMS 0.312 px' (:func:`contents`, the method, the RMS)."""
    return f"{contents(result)}, {result.method}, RMS {result.rms_px:.3g} px"


def photo_line(pid: str, ph) -> str:
    """'photo front: f 950.3 ± 2.1 px, principal point (512.0, 384.0), RMS 0.31 px' (a PhotoResult)."""
    K, std = ph.K, ph.std
    fu, fv, s = float(K[0, 0]), float(K[1, 1]), float(K[0, 1])
    if abs(fu - fv) <= 1e-9 * abs(fu):
        focal = "f " + plus_minus(fu, std.get("fu"), ".1f", ".2g") + " px"
    else:
        focal = f"fu {plus_minus(fu, std.get('fu'), '.1f', '.2g')}, fv {plus_minus(fv, std.get('fv'), '.1f', '.2g')} px"
    pp = f"principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f})"
    su, sv = std.get("u0"), std.get("v0")
    if su or sv:
        pp += f" ± ({number(su or 0, '.2g')}, {number(sv or 0, '.2g')})"
    elif su == 0 and sv == 0:
        pp += " (known)"
    skew = f", skew {plus_minus(s, std.get('s'), '.3g', '.2g')}" if s != 0 else ""
    lens = f", {distortion_text(ph)}" if getattr(ph, "distortion", None) is not None else ""
    return f"photo {pid}: {focal}, {pp}{skew}{lens}, RMS {ph.rms_px:.3g} px"


def distortion_text(ph) -> str:
    """'k1 -0.2812 ± 0.0031, k2 0.091 ± 0.012': the lens distortion of a PhotoResult ('' for a pinhole camera)."""
    d = getattr(ph, "distortion", None)
    if d is None:
        return ""
    std = ph.std or {}
    return ", ".join(f"{name} {plus_minus(getattr(d, name), std.get(name), '.4g', '.2g')}" for name in ("k1", "k2"))


def point_line(sid: str, sh, units: str) -> str:
    """'point ridge_w: (0.000 ± 0.0021, 2.000 ± 0.0044, 4.500 ± 0.0026) m' (a ShapeResult of kind "point")."""
    X = [float(v) for v in (sh.position if sh.position is not None else sh.corners["P"])]
    X = [0.0 if abs(v) <= 1e-12 * max(map(abs, X)) else v for v in X]  # round-off of a coordinate that is 0
    std = sh.position_std if sh.position_std is not None else [None] * 3
    # std 0: fixed by the point's constraint (on a face, along an axis) or its known position
    axes = [f"{v:.4g} (fixed)" if s == 0 else plus_minus(v, s, ".4g", ".2g") for v, s in zip(X, std)]
    return f"point {sid}: (" + ", ".join(axes) + f") {units}"


def face_line(sid: str, sh) -> str:
    """'face roof_s (planar): house:001, house:101, ridge_e, ridge_w' (a ShapeResult of kind "face")."""
    return f"face {sid}{' (planar)' if sh.planar else ''}: " + ", ".join(sh.corners)


def shape_line(sid: str, sh, units: str) -> str:
    """'shape house (parallelepiped): a 4.02 ± 0.03, ... m; angles ab 90.00 ± 0.4, ... deg' (a ShapeResult);
    a point's or a face's line for those kinds."""
    if sh.kind == "point":
        return point_line(sid, sh, units)
    if sh.kind == "face":
        return face_line(sid, sh)
    lstd = sh.std.get("lengths", {}) if isinstance(sh.std, dict) else {}
    astd = sh.std.get("angles_deg", {}) if isinstance(sh.std, dict) else {}
    items = []
    lengths = [f"{k} {plus_minus(v, lstd.get(k), '.4g', '.2g')}" for k, v in sh.lengths.items()]
    if lengths:
        items.append(", ".join(lengths) + f" {units}")
    if sh.kind == "trapezium":
        inv = [f"{n} {v:.4g}" for n, v in (("r", sh.r), ("t", sh.t)) if v is not None]
        if sh.angle_deg is not None and "X1" not in sh.angles_deg:  # the angle at X1, given below with its std
            inv.append(f"angle {sh.angle_deg:.2f} deg")
        if inv:
            items.append(", ".join(inv))
    angles = [f"{k} {plus_minus(v, astd.get(k), '.2f', '.2g')}" for k, v in sh.angles_deg.items()]
    if angles:
        items.append("angles " + ", ".join(angles) + " deg")
    return f"shape {sid} ({sh.kind}): " + "; ".join(items)


def lines_direction(lr) -> str:
    """'direction (1.000, 0.000, 0.000) (known axis)', or with its std '± (0.0012, ...)' (a LinesResult)."""
    d = "(" + ", ".join(f"{v:.3f}" for v in lr.direction) + ")"
    if isinstance(lr.axis, str):
        d += " (known axis)"
    elif lr.direction_std is not None and not any(lr.direction_std):
        d += " (fixed by the shape's priors)"
    elif lr.direction_std is not None:
        d += " ± (" + ", ".join(f"{v:.2g}" for v in lr.direction_std) + ")"
    return f"direction {d}"


def lines_heading(sid: str, lr) -> str:
    """'lines eaves (x)': the set and what its direction is (an axis, an edge of a shape, or free)."""
    what = lr.axis if isinstance(lr.axis, str) else (f"edge {lr.axis['edge']} of {lr.axis['shape']}" if lr.axis
                                                     else "free direction")
    return f"lines {sid} ({what})"


def lines_counts(lr) -> str:
    """'3 lines in 2 photos, RMS 0.21 px'."""
    n = sum(len(v) for v in lr.distances_px.values())
    return f"{plural(n, 'line')} in {plural(len(lr.distances_px), 'photo')}, RMS {lr.rms_px:.3g} px"


def lines_line(sid: str, lr) -> str:
    """'lines eaves (x): direction (1.000, 0.000, 0.000) (known axis), 3 lines in 2 photos, RMS 0.21 px'."""
    return f"{lines_heading(sid, lr)}: {lines_direction(lr)}, {lines_counts(lr)}"


def warning_lines(*warnings) -> list[str]:
    """'warning: ...' for each warning of the given lists, in order, each once, each on one line; repeats of one
    kind (the same but for the photo or shape named) folded into their first, with a count and the names."""
    unique = dict.fromkeys(w for ws in warnings for w in ws)
    return [f"warning: {one_line(w)}" for w in collapse_repeats(unique)]


def summary_lines(result, units: str, warnings=()) -> list[str]:
    """Every photo's line, every shape's line, then the warnings (`warnings` first, e.g. the project's,
    then the result's). The headline and :func:`describe_sigma` are separate: front ends place them."""
    return ([photo_line(pid, ph) for pid, ph in result.photos.items()]
            + [shape_line(sid, sh, units) for sid, sh in result.shapes.items()]
            + [lines_line(sid, lr) for sid, lr in getattr(result, "lines", {}).items()]
            + warning_lines(warnings, result.warnings))
