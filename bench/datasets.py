"""Real photographs with reference calibrations, as Trapeze projects.

The data live outside the repository, in ``<repo>/../shared/data`` or a
``shared/data`` further up (override with the environment variable
``TRAPEZE_SHARED_DATA``); see that folder's
README.md and each dataset's NOTES.md. Only the OpenCV chessboard images may
be copied into the repository (:func:`write_chessboard_example` does, with
their licence beside them); the VGG photos stay where they are.

Pixel conventions. A Trapeze project puts the centre of the top-left pixel at
(0.5, 0.5). OpenCV (the chessboard corners and reference) and VGG (Merton:
"the top-left pixel is (0,0)", i.e. OpenCV's convention) put it at (0, 0), so
every pixel read here gets +0.5, and every reference K returned here is
already shifted (u0 + 0.5, v0 + 0.5): compare like with like.

Used by the benchmarks (``bench/real_photos.py``) and by
``tests/test_real_data.py``; nothing here needs anything beyond numpy, except
:func:`write_chessboard_example` with ``images="undistorted"`` (OpenCV).
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass

import numpy as np

from trapeze import core

ENV_VAR = "TRAPEZE_SHARED_DATA"
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: OpenCV / VGG pixels -> project pixels.
HALF_PIXEL = 0.5

CHESSBOARD = "opencv-chessboard-left"
MERTON = "vgg-merton-college-1"


class DataMissing(RuntimeError):
    """The shared data folder (or one dataset in it) is not there; the message says where it was looked for."""


def data_root() -> str:
    """The shared data folder: ``$TRAPEZE_SHARED_DATA``, else ``shared/data`` beside the repository.

    "Beside" is looked for in the repository's parent first and then further
    up, so a clone one folder deeper (as a CI checkout may be) still finds it.
    """
    if os.environ.get(ENV_VAR):
        return os.environ[ENV_VAR]
    here = os.path.dirname(REPO)
    while True:
        candidate = os.path.join(here, "shared", "data")
        if os.path.isdir(candidate):
            return candidate
        up = os.path.dirname(here)
        if up == here:
            return os.path.normpath(os.path.join(REPO, "..", "shared", "data"))
        here = up


def dataset_dir(name: str) -> str:
    """Folder of one dataset; raises DataMissing (with the reason) when it is absent."""
    path = os.path.join(data_root(), name)
    if not os.path.isdir(path):
        raise DataMissing(
            f"dataset {name!r} not found at {path} (set {ENV_VAR} to the folder that holds it, "
            "the shared data is not part of the repository)"
        )
    return path


def available(name: str) -> tuple[bool, str]:
    """(True, "") when the dataset is there, else (False, why): for pytest skip reasons."""
    try:
        dataset_dir(name)
        return True, ""
    except DataMissing as e:
        return False, str(e)


def _load(name: str, *parts: str):
    with open(os.path.join(dataset_dir(name), *parts), encoding="utf-8") as f:
        return json.load(f)


def _K_shifted(K) -> np.ndarray:
    K = np.array(K, float)
    K[0, 2] += HALF_PIXEL
    K[1, 2] += HALF_PIXEL
    return K


# --------------------------------------------------------------------------- chessboard

CB_COLS, CB_ROWS = 9, 6  # inner corners
CB_SQUARE_M = 0.025
CB_SIZE = (640, 480)

#: Sub-grids of the board as (id, col0, row0, col1, row1) of inner corners:
#: the outer rectangle and five more, no two sharing a corner (so no mark is
#: counted twice), every one a rectangle of known aspect and size.
CHESSBOARD_RECTANGLES = (
    ("outer", 0, 0, 8, 5),
    ("wide", 0, 1, 8, 4),
    ("tall", 1, 0, 7, 5),
    ("inner", 1, 1, 7, 4),
    ("middle", 2, 2, 6, 3),
    ("column", 3, 0, 5, 5),
)


#: The shipped example (``examples/chessboard/``, written by ``examples/chessboard_example.py``): four photos
#: of one body and three of the rectangles, with the rows and columns as lines.
CHESSBOARD_EXAMPLE_PHOTOS = ("03", "06", "11", "12")
CHESSBOARD_EXAMPLE_RECTANGLES = tuple(r for r in CHESSBOARD_RECTANGLES if r[0] in ("outer", "middle", "column"))


def chessboard_corner_index(col: int, row: int) -> int:
    """Corner k of OpenCV's order: (col, row) = (k % 9, k // 9)."""
    return row * CB_COLS + col


def chessboard_corners(kind: str = "undistorted") -> dict[str, np.ndarray]:
    """Photo id ("01" ... "14") -> (54, 2) corners in project pixels.

    kind: "undistorted" (the lens distortion of the reference's
    ``default_5dist`` model removed: ideal pinhole pixels for its K) or "raw".
    """
    key = {"undistorted": "undistorted_default_model", "raw": "raw"}[kind]
    data = _load(CHESSBOARD, "chessboard_corners.json")["corners"]["left"]
    return {pid: np.asarray(v[key], float) + HALF_PIXEL for pid, v in data.items()}


@dataclass
class ChessboardReference:
    K: np.ndarray  # 3x3, project pixels
    dist: np.ndarray
    rms: float
    R: dict[str, np.ndarray]  # board frame (metres) -> camera
    t: dict[str, np.ndarray]
    model: str


def chessboard_reference(model: str = "default_5dist") -> ChessboardReference:
    """OpenCV's calibration of the 13 photos from all 54 corners (``reference_calibration.json``)."""
    ref = _load(CHESSBOARD, "reference_calibration.json")["left"][model]
    ext = ref["extrinsics"]
    return ChessboardReference(
        K=_K_shifted(ref["K"]),
        dist=np.asarray(ref["dist"], float),
        rms=float(ref["rms"]),
        R={k: np.asarray(v["R"], float) for k, v in ext.items()},
        t={k: np.asarray(v["t"], float) for k, v in ext.items()},
        model=model,
    )


def chessboard_photo_ids() -> list[str]:
    return sorted(_load(CHESSBOARD, "chessboard_corners.json")["corners"]["left"])


def chessboard_project_dict(
    photos=None,
    rectangles=CHESSBOARD_RECTANGLES,
    corners: str = "undistorted",
    aspect: float | None = 1.0,
    principal_point=None,
    known_size: bool = True,
    image_dir: str | None = None,
    grid_lines: bool = False,
) -> dict:
    """The chessboard as a Trapeze project (a dict in the file format).

    With `grid_lines`, also its rows and columns as lines (:func:`chessboard_grid_lines`) and the camera's
    lens distortion estimated (the prior ``distortion`` null): the raw, distorted corners' project.

    Every rectangle of `rectangles` is one trapezium (r = 1, angle 90°, its
    aspect t = rows / cols known, and, with `known_size`, its side X1X2 in
    metres) marked in every photo of `photos` (default: all 13), all photos
    sharing one camera body ``"left"`` with zero skew, the given `aspect`
    (None: solved) and `principal_point` (None: solved). Corners are clicked
    in cyclic order (col0,row0) (col1,row0) (col1,row1) (col0,row1) and put in
    the paper's order by ``core.trapezium_from_cyclic``.
    """
    pts = chessboard_corners(corners)
    photos = chessboard_photo_ids() if photos is None else list(photos)
    shapes = []
    for sid, c0, r0, c1, r1 in rectangles:
        cyc = [(c0, r0), (c1, r0), (c1, r1), (c0, r1)]
        known = {"r": 1.0, "angle_deg": 90.0, "t": (r1 - r0) / (c1 - c0), "isosceles": False}
        if known_size:
            known["length"] = (c1 - c0) * CB_SQUARE_M
        marks = {}
        for pid in photos:
            uv = np.array([pts[pid][chessboard_corner_index(c, r)] for c, r in cyc])
            marks[pid] = [[float(u), float(v)] for u, v in core.trapezium_from_cyclic(uv)]
        shapes.append({"id": sid, "kind": "trapezium", "known": known, "marks": marks})
    photo_list = []
    for pid in photos:
        d = {"id": pid, "size": list(CB_SIZE), "camera": "left"}
        if image_dir is not None:
            d["image"] = f"{image_dir}/left{pid}.{'png' if corners == 'undistorted' else 'jpg'}"
        photo_list.append(d)
    pp = list(principal_point) if isinstance(principal_point, (tuple, list)) else principal_point
    camera = {"id": "left", "skew": 0.0, "aspect": aspect, "principal_point": pp, "focal_px": None}
    if grid_lines:
        shapes += chessboard_grid_lines(pts, photos, rectangles[0][0], rectangles)
        camera["distortion"] = None  # the lines measure it: estimate it
    return {
        "format": "trapeze.project",
        "version": 1,
        "units": "m",
        "photos": photo_list,
        "cameras": [camera],
        "shapes": shapes,
    }


def chessboard_grid_lines(pts: dict, photos, along: str, rectangles=()) -> list[dict]:
    """The board's rows (9 corners each) and columns (6) as two lines sets along the edges X1X2 and X1X3 of
    the rectangle `along` (as a user marks a tiled wall: every straight run of corners, which measures the
    lens distortion by its curvature).

    The corners of `rectangles` are left out of the lines: a corner already marked as a rectangle's corner
    is one measurement, and marking it again as a line point would count its detection error twice (the
    std would come out optimistic). A row or column left with fewer than two points is dropped."""
    taken = {(c, r) for _sid, c0, r0, c1, r1 in rectangles for c in (c0, c1) for r in (r0, r1)}

    def lines(uv, runs):
        kept = ([[float(u), float(v)] for u, v in (uv[chessboard_corner_index(c, r)] for c, r in run if (c, r) not in taken)]
                for run in runs)
        return [pl for pl in kept if len(pl) >= 2]

    row_runs = [[(c, r) for c in range(CB_COLS)] for r in range(CB_ROWS)]
    col_runs = [[(c, r) for r in range(CB_ROWS)] for c in range(CB_COLS)]
    rows = {pid: lines(pts[pid], row_runs) for pid in photos}
    cols = {pid: lines(pts[pid], col_runs) for pid in photos}
    return [{"id": "rows", "kind": "lines", "direction": {"shape": along, "edge": "X1X2"}, "marks": rows},
            {"id": "columns", "kind": "lines", "direction": {"shape": along, "edge": "X1X3"}, "marks": cols}]


def chessboard_project(**kw) -> core.Project:
    """:func:`chessboard_project_dict` validated into a ``core.Project``."""
    return core.parse_project(chessboard_project_dict(**kw), source="chessboard")


def chessboard_object_points(rectangles=CHESSBOARD_RECTANGLES) -> dict[str, np.ndarray]:
    """Board-frame 3D corners (metres, z = 0) of each rectangle, X1..X4 order (for OpenCV peers)."""
    out = {}
    for sid, c0, r0, c1, r1 in rectangles:
        cyc = [(c0, r0), (c1, r0), (c1, r1), (c0, r1)]
        X = np.array([[c * CB_SQUARE_M, r * CB_SQUARE_M, 0.0] for c, r in cyc])
        out[sid] = core.trapezium_from_cyclic(X)
    return out


def write_chessboard_example(
    dest: str,
    photos=None,
    rectangles=CHESSBOARD_RECTANGLES,
    images: str = "undistorted",
    name: str = "chessboard.json",
    grid_lines: bool = False,
) -> str:
    """Write a ready-to-open chessboard project with its images; returns the project's path.

    Writes ``dest/<name>``, ``dest/images/left<NN>.{png,jpg}`` and
    ``dest/images/LICENSE-opencv.txt`` (OpenCV's licence: Apache-2.0 and
    BSD-3-Clause; these are OpenCV's sample photos, the only shared data that
    may be copied into the repository) and ``dest/images/README.md`` saying
    where they come from.

    images:
        "undistorted" (default): the photos with the lens distortion of the
        reference calibration removed (``cv2.undistort`` with its K and
        ``default_5dist`` coefficients, same K), written as PNG, and the
        undistorted corners as marks: marks and pixels agree and a pinhole
        solve recovers the reference K (f within 1 %). Needs OpenCV (the
        ``bench`` extra).
        "original": the JPEGs as shipped, with the raw (distorted) corners as
        marks: they sit on the image, but a pinhole model is biased by the
        barrel distortion (f about 555 instead of 533 px).
    """
    if images not in ("undistorted", "original"):
        raise ValueError(f"images must be 'undistorted' or 'original', got {images!r}")
    corners = "undistorted" if images == "undistorted" else "raw"
    src = dataset_dir(CHESSBOARD)
    photos = chessboard_photo_ids() if photos is None else list(photos)
    img_dir = os.path.join(dest, "images")
    os.makedirs(img_dir, exist_ok=True)
    if images == "undistorted":
        import cv2  # benchmark-only dependency

        ref = chessboard_reference("default_5dist")
        K_cv = ref.K.copy()
        K_cv[0, 2] -= HALF_PIXEL
        K_cv[1, 2] -= HALF_PIXEL
        for pid in photos:
            img = cv2.imread(os.path.join(src, "images", f"left{pid}.jpg"), cv2.IMREAD_UNCHANGED)
            cv2.imwrite(os.path.join(img_dir, f"left{pid}.png"), cv2.undistort(img, K_cv, ref.dist))
    else:
        for pid in photos:
            shutil.copyfile(os.path.join(src, "images", f"left{pid}.jpg"), os.path.join(img_dir, f"left{pid}.jpg"))
    shutil.copyfile(os.path.join(src, "LICENSE-opencv-debian-copyright.txt"), os.path.join(img_dir, "LICENSE-opencv.txt"))
    how = (
        "undistorted with cv2.undistort (OpenCV's default_5dist calibration of reference_calibration.json, same K)"
        if images == "undistorted"
        else "unchanged"
    )
    with open(os.path.join(img_dir, "README.md"), "w", encoding="utf-8") as f:
        f.write(
            "# OpenCV sample chessboards (left camera)\n\n"
            f"OpenCV's `samples/data/left*.jpg` (Debian's opencv-doc 4.6.0), {how}.\n"
            "Licence: OpenCV's (Apache-2.0 and BSD-3-Clause), see LICENSE-opencv.txt beside this file.\n"
            "Marks: the inner corners found by cv2.findChessboardCorners + cornerSubPix, "
            f"{'undistorted' if corners == 'undistorted' else 'raw'}, +0.5 px (project pixel convention).\n"
        )
    doc = chessboard_project_dict(photos=photos, rectangles=rectangles, corners=corners, image_dir="images",
                                  grid_lines=grid_lines)
    core.parse_project(doc, source="chessboard example")  # the file we write is valid
    path = os.path.join(dest, name)
    core.write_json_atomic(path, doc)
    return path


# --------------------------------------------------------------------------- Merton College

MERTON_VIEWS = ("001", "002", "003")
MERTON_SIZE = (1024, 768)
#: The two derived rectangles that share the edge of 3D points 21 and 143: two
#: adjacent faces of the building's corner, seen in photo 001.
MERTON_BOX_EDGE = (21, 143)


@dataclass
class MertonView:
    K: np.ndarray  # project pixels
    R: np.ndarray  # dataset world -> camera
    t: np.ndarray

    @property
    def C(self) -> np.ndarray:
        return -self.R.T @ self.t


def merton_reference() -> dict[str, MertonView]:
    """VGG's metric cameras P = K [R | t] per view (RQ of the P files), K in project pixels."""
    views = _load(MERTON, "reference_KRt.json")["views"]
    return {
        v: MertonView(K=_K_shifted(d["K"]), R=np.asarray(d["R"], float), t=np.asarray(d["t"], float))
        for v, d in views.items()
    }


def merton_rectangles() -> list[dict]:
    """``derived_rectangles.json``'s rectangles, image corners in project pixels (cyclic order)."""
    rects = _load(MERTON, "derived_rectangles.json")["rectangles"]
    out = []
    for i, r in enumerate(rects):
        out.append(
            {
                "index": i,
                "point_ids": list(r["point_ids"]),
                "X": np.asarray(r["X"], float),
                "side_lengths": list(r["side_lengths"]),
                "image_corners": {v: np.asarray(c, float) + HALF_PIXEL for v, c in r["image_corners"].items()},
            }
        )
    return out


def _merton_box_faces():
    """The two rectangles that contain both points of MERTON_BOX_EDGE."""
    a, b = MERTON_BOX_EDGE
    faces = [r for r in merton_rectangles() if a in r["point_ids"] and b in r["point_ids"]]
    if len(faces) != 2:
        raise ValueError(f"expected two derived rectangles sharing points {a} and {b}, found {len(faces)}")
    return faces


def merton_box_labels() -> dict[str, tuple[int, str]]:
    """Box corner label -> (3D point id, view) for the building's corner.

    Corner 000 is point 21, edge c runs up the shared edge to point 143 (the
    dataset's +x is up), edges a and b along the two facades, chosen so that
    a x b points along c (a right-handed box standing on the ground).
    """
    lo, hi = MERTON_BOX_EDGE
    faces = _merton_box_faces()
    pts = {}
    for f in faces:
        for pid, X in zip(f["point_ids"], f["X"]):
            pts[pid] = X
    up = pts[hi] - pts[lo]
    other = []
    for f in faces:
        ids = f["point_ids"]
        k = ids.index(lo)
        # the neighbour of `lo` in cyclic order that is not `hi` is the far end of the bottom edge
        nb = [ids[(k - 1) % 4], ids[(k + 1) % 4]]
        far = next(p for p in nb if p != hi)
        top = next(p for p in ids if p not in (lo, hi, far))
        other.append((far, top))
    (a_far, a_top), (b_far, b_top) = other
    if np.cross(pts[a_far] - pts[lo], pts[b_far] - pts[lo]) @ up < 0:
        (a_far, a_top), (b_far, b_top) = (b_far, b_top), (a_far, a_top)
    return {"000": lo, "001": hi, "100": a_far, "101": a_top, "010": b_far, "011": b_top}


def merton_box_shape(views=("001",)) -> dict:
    """The building's corner as a parallelepiped (cuboid, lengths unknown), marked in `views`."""
    labels = merton_box_labels()
    faces = _merton_box_faces()
    uv_of: dict[str, dict[int, np.ndarray]] = {}
    for f in faces:
        for v, c in f["image_corners"].items():
            for pid, p in zip(f["point_ids"], c):
                uv_of.setdefault(v, {})[pid] = p
    marks = {}
    for v in views:
        if v not in uv_of or not all(p in uv_of[v] for p in labels.values()):
            raise ValueError(f"the building's corner is not marked in view {v}")
        marks[v] = {lab: [float(x) for x in uv_of[v][p]] for lab, p in labels.items()}
    return {
        "id": "corner",
        "kind": "parallelepiped",
        "known": {"angles_deg": {"ab": 90.0, "bc": 90.0, "ca": 90.0}, "lengths": {}, "ratios": {}},
        "marks": marks,
    }


def merton_rectangle_shape(rect: dict, views=None, known_aspect: bool = False) -> dict:
    """One derived rectangle as a trapezium (r = 1, angle 90°; with `known_aspect`, t from VGG's 3D points)."""
    views = sorted(rect["image_corners"]) if views is None else [v for v in views if v in rect["image_corners"]]
    known = {"r": 1.0, "angle_deg": 90.0, "t": None, "isosceles": False}
    if known_aspect:
        X = rect["X"]
        known["t"] = float(np.linalg.norm(X[3] - X[0]) / np.linalg.norm(X[1] - X[0]))
    marks = {v: [[float(x), float(y)] for x, y in core.trapezium_from_cyclic(rect["image_corners"][v])] for v in views}
    return {"id": f"rect{rect['index']}", "kind": "trapezium", "known": known, "marks": marks}


def _merton_doc(shapes, views, shared_body=True, aspect=1.0, principal_point=None) -> dict:
    if shared_body:
        cams = [{"id": "cam", "skew": 0.0, "aspect": aspect, "principal_point": principal_point, "focal_px": None}]
        photos = [{"id": v, "size": list(MERTON_SIZE), "camera": "cam"} for v in views]
    else:
        cams = [
            {"id": f"cam{v}", "skew": 0.0, "aspect": aspect, "principal_point": principal_point, "focal_px": None}
            for v in views
        ]
        photos = [{"id": v, "size": list(MERTON_SIZE), "camera": f"cam{v}"} for v in views]
    return {"format": "trapeze.project", "version": 1, "units": "m", "photos": photos, "cameras": cams, "shapes": shapes}


def merton_box_project(view: str = "001", aspect: float | None = 1.0) -> core.Project:
    """Photo `view` calibrated from the building's corner alone (six corners of a cuboid)."""
    doc = _merton_doc([merton_box_shape((view,))], [view], aspect=aspect)
    return core.parse_project(doc, source="merton box")


def merton_joint_project(
    min_views: int = 2, include_box: bool = True, shared_body: bool = True, aspect: float | None = 1.0,
    known_aspect: bool = False,
) -> core.Project:
    """All three photos jointly: the rectangles seen in at least `min_views` photos (they tie the
    photos together), plus the building's corner in 001 (first, so it fixes the world frame)."""
    shapes = [merton_box_shape(("001",))] if include_box else []
    for r in merton_rectangles():
        if len(r["image_corners"]) >= min_views:
            shapes.append(merton_rectangle_shape(r, known_aspect=known_aspect))
    doc = _merton_doc(shapes, list(MERTON_VIEWS), shared_body=shared_body, aspect=aspect)
    return core.parse_project(doc, source="merton joint")


def merton_mean_K() -> np.ndarray:
    """VGG's K averaged over the three views, with square pixels (the model a shared body can represent)."""
    ref = merton_reference()
    K = np.mean([ref[v].K for v in MERTON_VIEWS], axis=0)
    f = 0.5 * (K[0, 0] + K[1, 1])
    return np.array([[f, 0.0, K[0, 2]], [0.0, f, K[1, 2]], [0.0, 0.0, 1.0]])


def _fit_rectangle(X: np.ndarray) -> np.ndarray:
    """The rectangle (cyclic corners) nearest four 3D points: edge p0p1, the part of p0p3 orthogonal to it."""
    e1 = X[1] - X[0]
    w = np.linalg.norm(e1)
    e1 = e1 / w
    e2 = X[3] - X[0]
    e2 = e2 - (e2 @ e1) * e1
    h = np.linalg.norm(e2)
    e2 = e2 / h
    return np.array([X[0], X[0] + w * e1, X[0] + w * e1 + h * e2, X[0] + h * e2])


def merton_replica_project(min_views: int = 2) -> tuple[core.Project, np.ndarray, dict]:
    """The joint Merton project with every mark replaced by an exact, noise-free projection.

    Same photos, shapes, priors and views as :func:`merton_joint_project`, but
    the shapes are made ideal (each derived rectangle's 3D points squared into
    a rectangle, the building's corner into a cuboid) and projected with VGG's
    poses and one shared square-pixel K (:func:`merton_mean_K`). A solver must
    recover that K and those poses exactly: it isolates the solver from the
    data's own errors. Returns (project, K, {view: (R, t)} in the dataset frame).
    """
    ref = merton_reference()
    K = merton_mean_K()
    p3d = np.loadtxt(os.path.join(dataset_dir(MERTON), "3D", "p3d"))
    labels = merton_box_labels()
    X = {lab: p3d[pid] for lab, pid in labels.items()}
    O = X["000"]
    a, b, c = X["100"] - O, X["010"] - O, X["001"] - O
    ea = a / np.linalg.norm(a)
    eb = b - (b @ ea) * ea
    eb /= np.linalg.norm(eb)
    ec = np.cross(ea, eb)
    La, Lb, Lc = np.linalg.norm(a), np.linalg.norm(b), abs(c @ ec)

    def project_points(v, P):
        V = ref[v]
        x = (K @ (V.R @ np.asarray(P, float).T + V.t[:, None])).T
        return x[:, :2] / x[:, 2:3]

    doc = core.project_to_dict(merton_joint_project(min_views=min_views))
    rect_by_id = {f"rect{r['index']}": r for r in merton_rectangles()}
    for sh in doc["shapes"]:
        for v in sh["marks"]:
            if sh["kind"] == "parallelepiped":
                for lab in sh["marks"][v]:
                    i, j, k = (int(ch) for ch in lab)
                    P = O + i * La * ea + j * Lb * eb + k * Lc * ec
                    sh["marks"][v][lab] = [float(x) for x in project_points(v, [P])[0]]
            else:
                P = core.trapezium_from_cyclic(_fit_rectangle(rect_by_id[sh["id"]]["X"]))
                sh["marks"][v] = [[float(x), float(y)] for x, y in project_points(v, P)]
    poses = {v: (ref[v].R, ref[v].t) for v in MERTON_VIEWS}
    return core.parse_project(doc, source="merton replica"), K, poses


def relative_pose_errors(photos: dict, views=MERTON_VIEWS) -> dict[tuple[str, str], tuple[float, float]]:
    """(rotation error deg, baseline direction error deg) of every pair of views against VGG.

    `photos`: view -> object with R, t (a ``core.PhotoResult``). Gauge-free:
    relative rotations and the direction of one camera's centre in the
    other's frame (the scale is arbitrary in both).
    """
    ref = merton_reference()
    out = {}
    for i, a in enumerate(views):
        for b in views[i + 1 :]:
            if a not in photos or b not in photos:
                continue
            Rr, dr = relative_pose(ref[a].R, ref[a].t, ref[b].R, ref[b].t)
            Rt, dt = relative_pose(photos[a].R, photos[a].t, photos[b].R, photos[b].t)
            out[(a, b)] = (rotation_angle_deg(Rt @ Rr.T), float(np.degrees(np.arccos(np.clip(dr @ dt, -1.0, 1.0)))))
    return out


def relative_pose(R1, t1, R2, t2) -> tuple[np.ndarray, np.ndarray]:
    """Pose of camera 2 relative to camera 1: (R21, unit direction of camera 2's centre in camera 1)."""
    R21 = R2 @ R1.T
    C1, C2 = -R1.T @ t1, -R2.T @ t2
    d = R1 @ (C2 - C1)
    return R21, d / np.linalg.norm(d)


def rotation_angle_deg(R) -> float:
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


# --------------------------------------------------------------------------- York Urban (lines)

YORK = "york-urban-subset"
#: The database's training split less the subset's photos: 46 more photos of the same camera.
YORK_TRAIN = "york-urban-train"
YORK_SIZE = (640, 480)
#: MATLAB pixels (centre of the top-left pixel at (1, 1)) to the project's ((0.5, 0.5)).
YORK_SHIFT = -0.5
#: the labelled segments' three vanishing-point families, as the world axes of each photo's own frame
YORK_AXES = ("x", "y", "z")


def _inside(p) -> bool:
    """A labelled end point inside the photo (a few lie half a pixel past its border)."""
    u, v = p[0] + YORK_SHIFT, p[1] + YORK_SHIFT
    return 0.0 <= u <= YORK_SIZE[0] and 0.0 <= v <= YORK_SIZE[1]


def york_ids(datasets=(YORK,)) -> list[str]:
    """The photos of the York Urban `datasets` (folder names: YORK, YORK_TRAIN), sorted."""
    return sorted(d for name in datasets for d in os.listdir(os.path.join(dataset_dir(name), "YorkUrbanDB"))
                  if d.startswith("P"))


def _york_dataset(pid: str) -> str:
    """The York Urban folder that holds photo `pid` (the subset's first)."""
    for name in (YORK, YORK_TRAIN):
        if os.path.isdir(os.path.join(data_root(), name, "YorkUrbanDB", pid)):
            return name
    raise DataMissing(f"York Urban photo {pid!r} is in neither {YORK!r} nor {YORK_TRAIN!r} under {data_root()}")


def york_image_path(pid: str) -> str:
    """The JPEG of York Urban photo `pid`."""
    return os.path.join(dataset_dir(_york_dataset(pid)), "YorkUrbanDB", pid, f"{pid}.jpg")


def york_reference() -> np.ndarray:
    """The calibrated camera of every York Urban photo, in the project's pixel convention."""
    cam = _load(YORK, "reference_summary.json")["camera"]
    K = np.array(cam["K_pixels_matlab_frame"], float)
    K[0, 2] += YORK_SHIFT
    K[1, 2] += YORK_SHIFT
    return K


def york_labelled(pid: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p0, p1, family 1..3) of photo `pid`'s labelled segments, in the project's pixels."""
    segs = _load(_york_dataset(pid), "YorkUrbanDB", pid, f"{pid}_lines.json")["segments"]
    p0 = np.array([s["p0"] for s in segs], float) + YORK_SHIFT
    p1 = np.array([s["p1"] for s in segs], float) + YORK_SHIFT
    return p0, p1, np.array([s["vp"] for s in segs], int)


def york_project(ids=None, principal_point=None, shared_body: bool = True) -> core.Project:
    """Lines sets of the labelled segments (end points), one set per VP family and photo; each photo its
    own group (no shape is seen twice), one camera body for all photos when `shared_body`."""
    ids = york_ids() if ids is None else list(ids)
    pp = principal_point.tolist() if isinstance(principal_point, np.ndarray) else principal_point
    photos, cameras, shapes = [], [], []
    for pid in ids:
        body = "cam" if shared_body else f"cam_{pid}"
        if not shared_body or not cameras:
            cameras.append({"id": body, "skew": 0, "aspect": 1.0, "principal_point": pp, "focal_px": None})
        photos.append({"id": pid, "size": list(YORK_SIZE), "camera": body})
        segs = _load(_york_dataset(pid), "YorkUrbanDB", pid, f"{pid}_lines.json")["segments"]
        for family, axis in enumerate(YORK_AXES, start=1):
            lines = [[[a + YORK_SHIFT for a in s["p0"]], [a + YORK_SHIFT for a in s["p1"]]] for s in segs
                     if s["vp"] == family and np.hypot(*np.subtract(s["p0"], s["p1"])) >= 2.0
                     and _inside(s["p0"]) and _inside(s["p1"])]
            if lines:
                shapes.append({"id": f"{pid}_{axis}", "kind": "lines", "direction": axis, "marks": {pid: lines}})
    doc = {"format": "trapeze.project", "version": 1, "units": "m", "photos": photos, "cameras": cameras,
           "shapes": shapes}
    return core.parse_project(doc, source=YORK)
