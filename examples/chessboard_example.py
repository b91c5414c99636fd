"""Write ``examples/chessboard/``: four of OpenCV's sample chessboard photos as a Trapeze project.

    python examples/chessboard_example.py     # needs the shared data: README, "Testing" (TRAPEZE_SHARED_DATA)

The conversion (corner ids, +0.5 px for the project's pixel convention, the
rectangles of known aspect and size, the rows and columns as lines) is
``bench/datasets.py``'s ``chessboard_project_dict``, so the benchmarks and
this example read the data the same way. The photos are OpenCV's JPEGs,
unchanged (OpenCV's licence file beside them), and the marks are the RAW
corners where the photos show them (cv2.findChessboardCorners +
cornerSubPix): the lens's barrel distortion (k1 about -0.29) is in both, and
the camera's ``distortion`` prior is null, so the solve estimates it from the
rows and columns, which the lens bends. Build Scene then writes undistorted
copies of the photos and textures the meshes from them, so renders line up
with the photos (``make demo`` measures by how many pixels).

Shapes: the board's outer rectangle (8 x 5 squares of 25 mm: aspect 5/8,
side 0.2 m) and two sub-grids (``middle``, 4 x 1 squares; ``column``, 2 x 5),
all rectangles of known aspect and size, and two lines sets, the board's 6
rows and 9 columns along the outer rectangle's edges (as a user with a photo
of a tiled wall would mark them; the rectangles' own corners are left out of
the lines, so no corner is counted twice), marked in photos 03, 06, 11 and 12,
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

LICENCE = "LICENSE-opencv-debian-copyright.txt"


def write(dest: str = os.path.join(HERE, "chessboard")) -> str:
    from bench import datasets as ds

    from trapeze import core

    doc = ds.chessboard_project_dict(photos=ds.CHESSBOARD_EXAMPLE_PHOTOS, rectangles=ds.CHESSBOARD_EXAMPLE_RECTANGLES,
                                     corners="raw", image_dir="images", grid_lines=True)
    core.parse_project(doc, source="chessboard example")
    src = ds.dataset_dir(ds.CHESSBOARD)
    img_dir = os.path.join(dest, "images")
    os.makedirs(img_dir, exist_ok=True)
    for pid in ds.CHESSBOARD_EXAMPLE_PHOTOS:
        shutil.copyfile(os.path.join(src, "images", f"left{pid}.jpg"), os.path.join(img_dir, f"left{pid}.jpg"))
    shutil.copyfile(os.path.join(src, LICENCE), os.path.join(img_dir, LICENCE))
    with open(os.path.join(img_dir, "README.md"), "w", encoding="utf-8") as f:
        f.write(
            "# OpenCV sample chessboards (left camera)\n\n"
            "`left03.jpg`, `left06.jpg`, `left11.jpg`, `left12.jpg`: OpenCV's `samples/data/` photos (from Debian's\n"
            "`opencv-doc` 4.6.0 package), unchanged. Licence: OpenCV's (Apache-2.0 and BSD-3-Clause), see\n"
            f"`{LICENCE}` beside this file.\n\n"
            "The photos show the lens's barrel distortion, and so do the project's marks (the raw corners);\n"
            "the solve estimates the distortion (see `../../chessboard_example.py`).\n"
        )
    ref = ds.chessboard_reference("default_5dist")
    with open(os.path.join(dest, "reference.json"), "w", encoding="utf-8") as f:
        json.dump({
            "format": "trapeze.reference",
            "note": "OpenCV calibrateCamera on all 54 corners of all 13 photos (default_5dist model), "
                    "principal point +0.5 px (project pixel convention); a measurement, trusted to about 1 % on f",
            "K": ref.K.tolist(),
            "dist": ref.dist.tolist(),
            "dist_note": "OpenCV's order (k1, k2, p1, p2, k3): k3 and the tangential p1, p2 are not in Trapeze's "
                         "radial model, so its k2 absorbs part of k3 and differs from OpenCV's",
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
