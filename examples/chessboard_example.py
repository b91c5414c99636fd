"""Write ``examples/chessboard/``: four of OpenCV's sample chessboard photos as a Trapeze project.

    python examples/chessboard_example.py     # needs the shared data: README, "Testing" (TRAPEZE_SHARED_DATA)

The conversion (corner ids, +0.5 px for the project's pixel convention, the
rectangles of known aspect and size) is ``bench/datasets.py``'s
``chessboard_project_dict``, so the benchmarks and this example read the data
the same way. Marks: the UNDISTORTED corners (``undistorted_default_model``:
OpenCV's lens model removed, ideal pinhole pixels for the reference K). The
photos are copied unchanged (the JPEGs, with OpenCV's licence file beside
them), and so they are still distorted (k1 about -0.28): the solved pinhole
cameras agree with the marks, not with every pixel of the photos, and the
projected textures are off by up to a few pixels towards the photos' edges.

Shapes: the board's outer rectangle (8 x 5 squares of 25 mm: aspect 5/8,
side 0.2 m) and two sub-grids (``middle``, 4 x 1 squares; ``column``, 2 x 5),
all rectangles of known aspect and size, marked in photos 03, 06, 11 and 12,
which share one camera body (zero skew, square pixels, principal point
solved). The reference (``reference.json``) is OpenCV's ``calibrateCamera``
on all 54 corners of all 13 photos, ``default_5dist`` model, +0.5 px.
"""

from __future__ import annotations

import json
import os
import shutil
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
if REPO not in sys.path:
    sys.path.insert(0, REPO)

PHOTOS = ("03", "06", "11", "12")
RECTANGLES = ("outer", "middle", "column")
LICENCE = "LICENSE-opencv-debian-copyright.txt"


def write(dest: str = os.path.join(HERE, "chessboard")) -> str:
    from bench import datasets as ds

    from trapeze import core

    rects = tuple(r for r in ds.CHESSBOARD_RECTANGLES if r[0] in RECTANGLES)
    doc = ds.chessboard_project_dict(photos=PHOTOS, rectangles=rects, corners="undistorted", image_dir="images")
    for p in doc["photos"]:  # the photos as shipped (JPEG), not undistorted copies
        p["image"] = f"images/left{p['id']}.jpg"
    core.parse_project(doc, source="chessboard example")
    src = ds.dataset_dir(ds.CHESSBOARD)
    img_dir = os.path.join(dest, "images")
    os.makedirs(img_dir, exist_ok=True)
    for pid in PHOTOS:
        shutil.copyfile(os.path.join(src, "images", f"left{pid}.jpg"), os.path.join(img_dir, f"left{pid}.jpg"))
    shutil.copyfile(os.path.join(src, LICENCE), os.path.join(img_dir, LICENCE))
    with open(os.path.join(img_dir, "README.md"), "w", encoding="utf-8") as f:
        f.write(
            "# OpenCV sample chessboards (left camera)\n\n"
            "`left03.jpg`, `left06.jpg`, `left11.jpg`, `left12.jpg`: OpenCV's `samples/data/` photos (from Debian's\n"
            "`opencv-doc` 4.6.0 package), unchanged. Licence: OpenCV's (Apache-2.0 and BSD-3-Clause), see\n"
            f"`{LICENCE}` beside this file.\n\n"
            "The photos show the lens's barrel distortion; the project's marks are the corners with that\n"
            "distortion removed (see `../../chessboard_example.py`).\n"
        )
    ref = ds.chessboard_reference("default_5dist")
    with open(os.path.join(dest, "reference.json"), "w", encoding="utf-8") as f:
        json.dump({
            "format": "trapeze.reference",
            "note": "OpenCV calibrateCamera on all 54 corners of all 13 photos (default_5dist model), "
                    "principal point +0.5 px (project pixel convention); a measurement, trusted to about 1 % on f",
            "K": ref.K.tolist(),
            "rms_px": ref.rms,
        }, f, indent=1)
        f.write("\n")
    path = os.path.join(dest, "project.json")
    with open(path, "w", encoding="utf-8") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")
    return path


if __name__ == "__main__":
    print("wrote", write())
