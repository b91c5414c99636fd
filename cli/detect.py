"""``trapeze detect``: a photo's straight edges found and written as detected lines sets, into a new project."""

from __future__ import annotations

import os
import sys
import warnings

import numpy as np

from .. import core
from ..core.image.detection.image import MAX_PIXELS
from .common import EXIT_OK, EXIT_REFUSED, add_subcommand, cannot_write, guarded, output_problem, refuse, same_file

DETECT_DESCRIPTION = """\
Find the straight edges of photos, group them into vanishing directions
(x, y, z: z the one nearest the photo's vertical; further directions as sets
of their own) and write them as lines sets marked "source": "detected":

  trapeze detect PROJECT.json -o DETECTED.json
      every photo of the project that has an image and no lines of its own
      gets detected sets, searched with its camera's priors (principal point,
      focal length); hand marks stay, and `trapeze solve` solves them together
  trapeze detect PHOTO.jpg [PHOTO.jpg ...] -o PROJECT.json
      a new project from the photos: photos with the same EXIF camera and
      focal length share one camera body (a photo without EXIF has its own);
      principal point at the centre, skew 0, aspect 1, written in the file

A camera body of 3 or more photos (one EXIF camera and size; in a project,
a body whose distortion is null) has its lens solved first from the detected
lines of up to 9 of them, and its photos are grouped again through it (one
line says so: "lens from N photos: k1 ..., k2 ..."); the body's distortion
is written null, for the solve to measure, and its lines carry 6 points.
A body whose distortion the project gives has its photos grouped through
it (with its focal length, or else the one the grouping finds).

One line a photo on stdout: segments found, directions, inliers, and the
focal length the grouping implies. The input is never changed, and -o may
not name it. Reading JPEG and PNG images needs Pillow (pip install pillow).

Exit status: 0 the project was written; 2 refused (an unreadable image, one
too small or over 100 MP, a photo with no two vanishing directions: mark its
lines by hand), nothing written; 70 an internal error (a bug in Trapeze).
"""


def add(sub) -> None:
    p = add_subcommand(sub, "detect", run, help="detect lines in photos (or a project's photos) and write a project",
                       description=DETECT_DESCRIPTION)
    p.add_argument("inputs", nargs="+", metavar="PROJECT.json | PHOTO", help="a project file, or photos")
    p.add_argument("-o", "--output", metavar="OUT.json", required=True, help="the project to write")


def read_photo(path: str):
    """(pixels, EXIF camera key or None), or a TrapezeError naming the problem; the size is checked from the
    file's header before its pixels are read (a 200 MP photo is refused without decoding it)."""
    try:
        # late import: Pillow is optional, needed only to read image files for `trapeze detect`
        from PIL import Image, UnidentifiedImageError
        from PIL.Image import DecompressionBombError, DecompressionBombWarning
    except ImportError:
        raise core.ImageRejected("reading images needs Pillow, which is not installed: pip install pillow") from None
    if not os.path.isfile(path):
        raise core.ImageRejected(f"image {path} does not exist: check the path")
    too_big = (f"image {path} is over the detector's {MAX_PIXELS // 1_000_000} MP; detect on a reduced copy")
    try:
        # Pillow's own guard (a warning past about 89 MP, an error past twice that) is left as it is, for every
        # other reader in this process; its warning is ours to give (the limit below), its error is over ours.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DecompressionBombWarning)
            im = Image.open(path)
        with im:
            W, H = im.size
            if W * H > MAX_PIXELS:
                raise core.ImageRejected(f"image {path} is {W} x {H} px ({W * H / 1e6:.0f} MP): over the detector's "
                                         f"{MAX_PIXELS // 1_000_000} MP; detect on a reduced copy")
            exif = im.getexif()
            im.load()
            grey = im.mode in ("1", "L", "LA", "I", "I;16", "F")
            arr = np.asarray(im.convert("F" if grey else "RGB"), dtype=np.float32 if grey else np.uint8)
    except DecompressionBombError:
        raise core.ImageRejected(too_big) from None
    except (OSError, UnidentifiedImageError, ValueError) as e:
        raise core.ImageRejected(f"image {path} cannot be read ({type(e).__name__}: {e}): give a PNG or JPEG file") from None
    if grey and arr.max(initial=0.0) > 1.0:  # 16-bit or 8-bit grey read as float: back to its own range
        arr = arr / (65535.0 if arr.max() > 255.0 else 255.0)
    make, model = exif.get(0x010F), exif.get(0x0110)  # Make, Model (IFD0)
    focal = exif.get_ifd(0x8769).get(0x920A)  # FocalLength (Exif IFD)
    key = (str(make).strip(), str(model).strip(), float(focal)) if make and model and focal else None
    return arr, key


def _priors(body):
    """(principal point, focal px) of a camera body's priors where known, else None each."""
    pp = body.principal_point if body is not None and isinstance(body.principal_point, tuple) else None
    return pp, (body.focal_px if body is not None else None)


def known_lens(body):
    """The body's known distortion as detect_lines' lens {"k1", "k2"} (its K left to the detector: the body's
    focal, or the grouping's), or None (a pinhole body, or a distortion to be solved)."""
    d = None if body is None else body.distortion
    return {"k1": float(d.k1), "k2": float(d.k2)} if hasattr(d, "k1") else None  # a RadialDistortion


def _detect(pixels, pid, path, body=None, **extra):
    """core.detect_lines with the body's priors (`extra`: lens, points; else the body's known lens, if any);
    its refusals name the file."""
    pp, f = _priors(body)
    extra.setdefault("lens", known_lens(body))
    try:
        return core.detect_lines(pixels, pid, principal_point=pp, focal_px=f, **extra)
    except core.ImageRejected as e:
        raise core.ImageRejected(f"photo {pid!r} ({path}): {e}") from None


def _lens_again(body_id: str, todo: list, body=None) -> dict:
    """A body's photos [(pid, path)] detected again through the lens their detected lines fix, when there are
    enough of them (core.LENS_MIN_PHOTOS): {pid: Detection}, or {} (too few photos; the first detections
    stand). The lens serves the grouping only: the file keeps the body's `distortion: null`, and the sets
    carry core.LENS_POINTS points a line, so that the user's solve measures the lens."""
    if len(todo) < core.LENS_MIN_PHOTOS:
        return {}
    pp, _ = _priors(body)
    chosen = core.lens_photos([pid for pid, _ in todo])
    paths = dict(todo)
    lens_dets = [_detect(read_photo(paths[pid])[0], pid, paths[pid], body, points=core.LENS_POINTS) for pid in chosen]
    size = lens_dets[0].segments.size
    if body is not None and body.principal_point == "center":  # the lens is solved with the body's own prior
        pp = (size[0] / 2.0, size[1] / 2.0)
    try:
        lens = core.lens_from_detections(lens_dets, size, pp)
    except core.TrapezeError as e:  # no lens from them: the first detections stand, and the line says why
        print(f"camera {body_id!r}: no lens from {len(chosen)} photos ({e}): photos grouped as pinhole")
        return {}
    s = lens["std"]
    print(f"camera {body_id!r}: lens from {len(chosen)} photos: k1 {lens['k1']:+.4f} +- {s.get('k1', 0.0):.4f}, "
          f"k2 {lens['k2']:+.4f} +- {s.get('k2', 0.0):.4f}; its {len(todo)} photos grouped through it "
          f"(distortion stays null: the solve measures it)")
    return {pid: _detect(read_photo(path)[0], pid, path, body, lens=lens, points=core.LENS_POINTS)
            for pid, path in todo}


def _unique(sets, taken: set) -> list:
    """The sets with ids no other shape has (a suffix where one does)."""
    for s in sets:
        base, k = s["id"], 2
        while s["id"] in taken:
            s["id"], k = f"{base}_{k}", k + 1
        taken.add(s["id"])
    return sets


def _from_project(path: str, out: str) -> dict:
    project = core.load_project(path)
    marked = {pid for s in project.shapes if s.kind == "lines" for pid in s.marks}
    bodies = {b.id: b for b in project.cameras}
    data = core.project_to_dict(project, base_dir=os.path.dirname(os.path.abspath(out)))
    taken = {s.id for s in project.shapes}
    todo = [p for p in project.photos if p.image and p.id not in marked]
    if not todo:
        raise core.UnderdeterminedError(f"no photo of {path} has an image and no lines of its own: nothing to detect")
    found = {}
    for p in todo:
        image_path = project.image_path(p)
        pixels, _ = read_photo(image_path)
        if (pixels.shape[1], pixels.shape[0]) != (p.width, p.height):
            raise core.ImageRejected(f"photo {p.id!r}: its image {image_path} is {pixels.shape[1]} x {pixels.shape[0]} "
                                     f"px, the project says {p.width} x {p.height}: fix the photo's size")
        found[p.id] = _detect(pixels, p.id, image_path, bodies.get(p.camera))
        print(found[p.id].summary())
    for b in project.cameras:  # a body whose distortion is unknown (null) and one photo size: its lens first
        mine = [p for p in todo if p.camera == b.id]
        if b.distortion is None and len({(p.width, p.height) for p in mine}) == 1:
            found.update(_lens_again(b.id, [(p.id, project.image_path(p)) for p in mine], b))
    for p in todo:
        data["shapes"] += _unique(found[p.id].sets, taken)
    return data


def _from_photos(paths, out: str) -> dict:
    photos, cameras, found, bodies, taken = [], [], {}, {}, set()
    base = os.path.dirname(os.path.abspath(out))
    for path in paths:
        pixels, key = read_photo(path)
        H, W = pixels.shape[:2]
        pid = os.path.splitext(os.path.basename(path))[0]
        while pid in {p["id"] for p in photos}:
            pid += "_"
        d = _detect(pixels, pid, path)
        group = (key, W, H) if key is not None else pid
        if group not in bodies:
            bodies[group] = f"camera_{len(bodies) + 1}"
            cameras.append({"id": bodies[group], "skew": 0, "aspect": 1.0, "principal_point": "center",
                            "focal_px": None})
        photos.append({"id": pid, "image": os.path.relpath(os.path.abspath(path), base), "size": [W, H],
                       "camera": bodies[group], "path": path})
        found[pid] = d
        print(d.summary())
    for cam in cameras:  # a body of several photos (one EXIF camera, one size): its lens first, distortion null
        again = _lens_again(cam["id"], [(p["id"], p["path"]) for p in photos if p["camera"] == cam["id"]])
        found.update(again)
        if again:
            cam["distortion"] = None
    shapes = []
    for p in photos:
        del p["path"]
        shapes += _unique(found[p["id"]].sets, taken)
    return {"format": "trapeze.project", "version": 1, "units": "m", "photos": photos, "cameras": cameras,
            "shapes": shapes}


def run(args, parser) -> int:
    inputs, out = args.inputs, args.output
    is_project = len(inputs) == 1 and inputs[0].lower().endswith(".json")
    problem = output_problem(out, "-o", folder_fix="give a file name for the project",
                             device_fix="give a file name (the project is written to a temporary file and moved into place)")
    if problem is None and any(same_file(out, p) for p in inputs):
        problem = f"-o {out} would overwrite an input: choose another output path"
    if problem is None and not is_project and any(p.lower().endswith(".json") for p in inputs):
        problem = "give either one project file or photos, not both"
    if problem:
        refuse(problem)
        return EXIT_REFUSED

    def body() -> int:
        data = _from_project(inputs[0], out) if is_project else _from_photos(inputs, out)
        core.parse_project(data, base_dir=os.path.dirname(os.path.abspath(out)))  # the file reads back, or nothing is written
        try:
            core.write_json_atomic(out, data)
        except OSError as e:
            return cannot_write(inputs[0], out, e)
        print(f"{', '.join(inputs) if len(inputs) <= 3 else f'{len(inputs)} photos'} -> {out}: "
              f"{sum(1 for s in data['shapes'] if s.get('source') == 'detected')} detected lines sets", file=sys.stderr)
        return EXIT_OK

    return guarded("detecting lines in", inputs[0], body)
