"""Write ``examples/fspy/``: an fSpy project of the house example's first photo, from its known camera.

    python examples/fspy_example.py

``house.fspy`` is the file fSpy 1.x saves: the photo (``examples/house/images/photo0.png``, a Cycles render
from a known camera, ``synthetic_render.py house``) embedded, two vanishing points of two line segments each,
the origin and a reference distance, and fSpy's stored camera. Each segment runs along an edge the photo
shows, its ends the exact projections of the edge's ends through the known camera:

- first vanishing point, x axis: the front wall's foot and its eaves (y = 0, from x = 0 to 6 m);
- second vanishing point, y axis: the gable end's foot (x = 0) and a line of the ground's 1 m checker
  (x = -1);
- third (fSpy keeps one, used only in its "from third vanishing point" mode): the front wall's two vertical
  corners;
- the origin at the house's corner (0, 0, 0), the reference distance 6 m along x (the front wall's foot).

The principal point is fSpy's Default, the image centre, where the camera has it. So fSpy's own solution is
the known camera, and so is Trapeze's: ``trapeze import-fspy`` then ``trapeze solve`` give it back to
round-off (``tests/test_fspy_example.py``). ``truth.json`` holds that camera (K, R, t in the world frame of
the house example, x along the front wall, z up) and the segments' ends.

The file is written by the fSpy writer of the importer's tests and the fSpy benchmark
(``bench/fspy_files.py``, fSpy's field names and layout), which is not part of the installed package: this
script runs from a clone.
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
if REPO not in sys.path:
    sys.path.insert(0, REPO)

PHOTO = "photo0"
#: World segments (start, end) of each vanishing point, in metres; each along its axis, in the +axis order.
SEGMENTS = {
    "x": [((0, 0, 0), (6, 0, 0)), ((0, 0, 3), (6, 0, 3))],
    "y": [((0, 0, 0), (0, 4, 0)), ((-1, -2, 0), (-1, 3, 0))],
    "z": [((0, 0, 0), (0, 0, 3)), ((6, 0, 0), (6, 0, 3))],
}
#: The reference distance: along x from the origin, 0 to 6 m (the front wall's foot, 000 to 100).
REFERENCE = ("x", (0.0, 6.0), (0.0, 0.0, 0.0))


def scene():
    """The known camera of the photo as the fSpy writer's Scene (K, R, t from examples/house/truth.json)."""
    from bench import fspy_files as ff

    with open(os.path.join(HERE, "house", "truth.json"), encoding="utf-8") as f:
        truth = json.load(f)
    cam = truth["photos"][PHOTO]
    size = tuple(truth["cameras"][cam["camera"]]["size"])
    return ff.Scene(np.array(cam["K"], float), np.array(cam["R"], float), np.array(cam["t"], float), size,
                    axes=(("x", 1), ("y", 1)))


def fspy_bytes() -> bytes:
    """The .fspy file: fSpy's state for the known camera with the segments above, and the photo."""
    from bench import fspy_files as ff

    sc = scene()
    state = ff.make_state(sc, mode="2vp", pp_mode="Default", reference=REFERENCE)

    def segments(axis):
        return {"lineSegments": [[sc.relative(a), sc.relative(b)] for a, b in SEGMENTS[axis]]}

    state["controlPointsStateBase"]["firstVanishingPoint"] = segments("x")
    state["controlPointsState2VP"]["secondVanishingPoint"] = segments("y")
    state["controlPointsState2VP"]["thirdVanishingPoint"] = segments("z")
    with open(os.path.join(HERE, "house", "images", f"{PHOTO}.png"), "rb") as f:
        image = f.read()
    return ff.pack(state, image)


def truth() -> dict:
    sc = scene()
    return {
        "format": "trapeze.truth",
        "note": "the camera house.fspy was made from (examples/house/truth.json's photo0: K, R, t in the house "
                "example's world frame, metres) and the world segments its vanishing points' control points are "
                "the projections of; written by examples/fspy_example.py",
        "photo": PHOTO,
        "K": sc.K.tolist(), "R": sc.R.tolist(), "t": sc.t.tolist(), "size": list(sc.size),
        "segments": {axis: [[list(map(float, a)), list(map(float, b))] for a, b in pairs]
                     for axis, pairs in SEGMENTS.items()},
        "reference": {"axis": REFERENCE[0], "from": REFERENCE[1][0], "to": REFERENCE[1][1]},
    }


def write(dest: str = os.path.join(HERE, "fspy")) -> str:
    os.makedirs(dest, exist_ok=True)
    path = os.path.join(dest, "house.fspy")
    with open(path, "wb") as f:
        f.write(fspy_bytes())
    with open(os.path.join(dest, "truth.json"), "w", encoding="utf-8") as f:
        json.dump(truth(), f, indent=1)
        f.write("\n")
    return path


if __name__ == "__main__":
    print("wrote", write())
