"""Repeated messages collapsed into one with a count, for front ends that show warnings one a line.

A project of a thousand photos with no marks gives a thousand warnings that
differ only in the photo's id ("photo 'p17' has no marks: it was not
solved"); shown one a line they bury everything else. :func:`collapse_repeats`
keeps the first of each kind and says how many more there are and which
(their names, up to a few): two messages are of one kind when they are the
same but for what is quoted in them ('ids', "ids") or indexed (photos[12]).
"""

from __future__ import annotations

import re

#: What differs between repeats of one message: a quoted name, or an index in brackets.
_VARYING = re.compile(r"'(?:[^'\\]|\\.)*'|\"(?:[^\"\\]|\\.)*\"|\[[^\[\]]*\]")


def collapse_repeats(messages, names_shown: int = 5) -> list[str]:
    """The messages with each kind's repeats folded into its first, in the order each kind first appears.

    A kind met once is kept as it is; one met n > 1 times becomes its first
    message followed by ``(and n - 1 more like it: A, B, C and 2 others)``,
    A, B, ... the quoted or indexed parts of the others that differ from the
    first's (at most ``names_shown`` of them).
    """
    kinds: dict[str, list[str]] = {}
    for msg in messages:
        kinds.setdefault(_VARYING.sub("…", msg), []).append(msg)
    out = []
    for group in kinds.values():
        first = group[0]
        if len(group) == 1:
            out.append(first)
            continue
        own = _VARYING.findall(first)
        names = [" ".join(p for i, p in enumerate(_VARYING.findall(m)) if i >= len(own) or p != own[i])
                 for m in group[1:]]
        names = [n for n in names if n]  # the same message again adds no name
        shown = ", ".join(names[:names_shown])
        rest = len(names) - names_shown
        if rest > 0:
            shown += f" and {rest:,} other{'s' if rest != 1 else ''}"
        out.append(f"{first} (and {len(group) - 1:,} more like it{': ' + shown if shown else ''})")
    return out
