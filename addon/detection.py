"""Detect Lines in Blender: a photo's pixels to ``core.detect_lines``, the sets it finds into the scene.

A detected set is an ordinary lines set of the scene (kind ``LINES``, its
points marks labelled "i.j", its points' covariances in ``mark_cov_px2`` as
snapping keeps them) whose ``line_source`` is "detected", the file's
``"source": "detected"``: the solver may drop its lines that miss their
direction, and Clear Detected removes it while hand-marked sets stay.

Which photos a run takes (``SCOPES``): the active one, or every photo with an
image and no hand-marked lines of its own (as ``trapeze detect`` does). A
photo detected again loses its earlier detected lines in the same step. The
priors are the photo's camera body's: a known principal point and focal
length narrow the search; a body whose principal point is free is searched
with the centre.

A run never changes the scene half-way: every photo is detected first
(:class:`DetectionRun`), the sets are then checked as a project file would be
(:func:`checked_sets`), and only then added (:func:`add_detected`).
"""

from __future__ import annotations

import json
import threading

import numpy as np

from .. import core
from ..core.base.conventions import MARK_COV_FIELD
from ..core.image.detection.image import MAX_PIXELS as DETECTOR_MAX_PIXELS
from .pixels import image_pixels
from .properties import get_exact, invalidate, json_get
from .snapping import photo_image, put_photo_covariances
from . import scene_io

#: What a Detect Lines run takes: (identifier, name, description), as the operator's enum.
SCOPES = [
    ("ACTIVE", "Active Photo", "Detect the lines of the active photo (its earlier detected lines are replaced)"),
    ("ALL", "All Photos", "Detect the lines of every photo with an image and no hand-marked lines"),
]
#: The line_source of a detected set (the file's `source`).
DETECTED = "detected"
#: core.detect_lines' largest image, checked here before the pixels are read, since reading them takes 16
#: bytes a pixel (the detector's own limit, not a copy of it).
MAX_PIXELS = DETECTOR_MAX_PIXELS


def fail(message: str):
    raise core.TrapezeError(message)


def is_detected(s) -> bool:
    return s.kind == "LINES" and s.line_source == DETECTED


def has_hand_lines(tz, photo_id: str) -> bool:
    """Whether a photo has lines marks placed by hand (a set of any other source marked in it)."""
    return any(s.kind == "LINES" and not is_detected(s) and s.marks_in(photo_id) for s in tz.shapes)


def photos_to_detect(tz, scope: str) -> list[str]:
    """The ids of the photos a run of ``scope`` takes, in the scene's order; refused when there is none."""
    if scope == "ACTIVE":
        p = tz.active()
        if p is None:
            fail("no active photo: pick a photo in the Trapeze sidebar, or detect all photos")
        return [p.name]
    ids = [p.name for p in tz.photos if p.filepath and not has_hand_lines(tz, p.name)]
    if not ids:
        fail("no photo to detect: every photo has hand-marked lines or no image (detect the active photo to "
             "add detected lines beside hand-marked ones)")
    return ids


class PhotoInput:
    """What the detector takes for one photo, read from Blender in the main thread: pixels and priors."""

    def __init__(self, photo_id: str, pixels: np.ndarray, principal_point, focal_px, lens=None):
        self.photo_id, self.pixels = photo_id, pixels
        self.principal_point, self.focal_px, self.lens = principal_point, focal_px, lens

    def detect(self, progress=None):
        # core.detect_lines looked up at call time: the tests stand in for it
        return core.detect_lines(self.pixels, self.photo_id, principal_point=self.principal_point,
                                 focal_px=self.focal_px, lens=self.lens, progress=progress)


def body_priors(tz, photo) -> tuple:
    """(principal point (u, v) or None, focal length or None, lens {"k1", "k2"} or None) the photo's camera
    body knows: the detector's priors. A principal point at the centre or free is None (the detector's centre).
    The lens: a known distortion (the scene keeps it in the body's extra fields, as the file had it); an
    unknown (null) or absent one is None, the photo's segments grouped as they are."""
    c = tz.cameras.get(photo.camera)
    if c is None:
        return None, None, None
    pp = tuple(get_exact(c, "principal_point_px")) if c.principal_point == "KNOWN" else None
    extra = json_get(c, "extra")
    d = extra.get("distortion") if isinstance(extra, dict) else None
    lens = {"k1": float(d["k1"]), "k2": float(d.get("k2", 0.0))} if isinstance(d, dict) and "k1" in d else None
    return pp, (get_exact(c, "focal_px") if c.focal_known else None), lens


def photo_input(scene, photo_id: str) -> PhotoInput:
    """The photo's pixels (row 0 at the top, RGB) and its body's priors; raises TrapezeError naming the photo
    when its image is not there or not the photo's size."""
    photo = scene.trapeze.photos[photo_id]
    image = photo_image(photo)
    where = f"photo {photo_id!r}"
    if image is None:
        fail(f"{where} has no image in its camera's background: add the photo's image (Add Photo) to detect lines")
    w, h = (int(x) for x in image.size)
    if w * h == 0 or image.channels < 1:
        fail(f"{where}: its image {image.filepath or image.name} could not be read: check the file")
    if (w, h) != (int(photo.size[0]), int(photo.size[1])):
        fail(f"{where}: its image is {w} x {h} px, the photo {photo.size[0]} x {photo.size[1]}: "
             "load the photo's own image")
    if w * h > MAX_PIXELS:
        fail(f"{where}: its image is {w} x {h} px ({w * h / 1e6:.0f} MP), over the detector's "
             f"{MAX_PIXELS // 1_000_000} MP: detect on a reduced copy of the photo")
    return PhotoInput(photo_id, image_pixels(image)[..., :3], *body_priors(scene.trapeze, photo))


class DetectionRun:
    """The photos of one Detect Lines run, detected one after another.

    :meth:`run` detects them all in the caller's thread (a script's call);
    :meth:`poll`, called from a modal operator's timer, detects each in a
    worker thread so that Blender stays responsive and :meth:`cancel` (Esc) is
    heard while a large photo is searched: the detector's ``progress``
    callback returns False once cancelled. Pixels are read from Blender in the
    main thread only. ``detections`` and ``failures`` ({photo id: one line})
    fill in as photos end; a failing photo does not stop the others.
    """

    def __init__(self, scene, photo_ids):
        self.scene_name = scene.name
        self.pending = list(photo_ids)
        self.total = len(self.pending)
        self.detections: dict = {}
        self.failures: dict = {}
        self.current: str | None = None
        self.fraction = 0.0  # of the current photo
        self._cancelled = threading.Event()
        self._worker: threading.Thread | None = None
        self._outcome = None

    @property
    def cancelled(self) -> bool:
        return self._cancelled.is_set()

    def cancel(self) -> None:
        self._cancelled.set()

    def progress(self) -> float:
        """How far the run is, 0..1 (photos done, and the fraction of the current one)."""
        done = self.total - len(self.pending) - (self.current is not None)
        return (done + (self.fraction if self.current is not None else 0.0)) / max(self.total, 1)

    def _progress(self, fraction: float) -> bool:
        self.fraction = float(fraction)
        return not self.cancelled

    def _detect(self, inp: PhotoInput):
        try:
            return ("ok", inp.detect(progress=self._progress))
        except core.TrapezeError as err:  # NoStructure, ImageRejected, DetectionCancelled: the photo's line
            text, where = str(err), f"photo {inp.photo_id!r}"
            return ("failed", text if where in text else f"{where}: {text}")  # NoStructure names it already
        except Exception as err:  # a fault of the detector's, raised again in the main thread
            return ("error", err)

    def _record(self, photo_id: str, outcome) -> None:
        kind, value = outcome
        if kind == "error":
            raise value
        if kind == "ok":
            self.detections[photo_id] = value
        elif not self.cancelled:
            self.failures[photo_id] = value

    def _next_input(self, scene) -> PhotoInput | None:
        """The next photo's input, or None when it cannot be read (recorded as its failure)."""
        pid = self.pending.pop(0)
        try:
            return photo_input(scene, pid)
        except core.TrapezeError as err:
            self.failures[pid] = str(err)
            return None

    def run(self, scene) -> None:
        """Every photo, one after another, in this thread."""
        while self.pending and not self.cancelled:
            inp = self._next_input(scene)
            if inp is not None:
                self._record(inp.photo_id, self._detect(inp))

    def poll(self, scene) -> bool:
        """One timer tick: collect a finished photo, start the next one. True when the run has ended."""
        if self._worker is not None:
            if self._worker.is_alive():
                return False
            self._worker = None
            self._record(self.current, self._outcome)
            self.current, self.fraction = None, 0.0
        while self.pending and not self.cancelled:
            inp = self._next_input(scene)
            if inp is None:
                continue
            self.current, self._outcome = inp.photo_id, None

            def work(inp=inp):
                self._outcome = self._detect(inp)

            self._worker = threading.Thread(target=work, name="trapeze-detect", daemon=True)
            self._worker.start()
            return False
        return True

    def status(self) -> str:
        """The header's line while running."""
        n = self.total - len(self.pending)
        return (f"Detecting lines: photo {n} of {self.total} ({self.current or ''!s}), "
                f"{100 * self.progress():.0f} % - Esc cancels")


# ----------------------------------------------------------------------------- into the scene


def _without_photo(doc_shape: dict, photo_ids) -> dict | None:
    """A detected set's file form without its marks in ``photo_ids`` (None when nothing is left)."""
    marks = {pid: m for pid, m in doc_shape.get("marks", {}).items() if pid not in photo_ids}
    if not marks:
        return None
    out = dict(doc_shape, marks=marks)
    if MARK_COV_FIELD in out:
        out[MARK_COV_FIELD] = {pid: c for pid, c in out[MARK_COV_FIELD].items() if pid not in photo_ids}
    return out


def checked_sets(scene, detections: dict):
    """The detected sets, read and checked as a project file would be with the scene's project, before the scene
    changes: [(core Lines, its prepared extras)]; the photos' earlier detected lines are left out of the check,
    as :func:`add_detected` replaces them. Raises TrapezeError naming the field."""
    tz = scene.trapeze
    doc = scene_io.project_dict_from_scene(scene)
    detected = {s.name for s in tz.shapes if is_detected(s)}
    shapes = []
    for d in doc["shapes"]:
        kept = _without_photo(d, detections) if d["id"] in detected else d
        if kept is not None:
            shapes.append(kept)
    taken = {d["id"] for d in shapes}
    new_ids = []
    for det in detections.values():
        for st in det.sets:
            sid = scene_io.unique_id(st["id"], taken)
            taken.add(sid)
            shapes.append(dict(st, id=sid))
            new_ids.append(sid)
    doc = dict(doc, shapes=shapes)
    project = core.parse_project(json.loads(json.dumps(doc)), source="detected lines", base_dir=tz.project_dir or None)
    prepared = scene_io.prepare_project_for_scene(project, source="detected lines")
    return [(project.shape(sid), prepared["shapes"][sid]) for sid in new_ids]


def forget_photo(s, photo_id: str) -> None:
    """A set's marks in one photo removed, with their covariances."""
    scene_io.set_marks(s, photo_id, {})
    extra = json_get(s, "extra")
    covs = extra.get(MARK_COV_FIELD) if isinstance(extra, dict) else None
    if isinstance(covs, dict) and photo_id in covs:  # (a field a script broke is left for Solve to name)
        put_photo_covariances(s, photo_id, {})


def clear_detected(tz, photo_ids=None) -> int:
    """Remove the detected lines (of ``photo_ids``, or of every photo): a set left without marks goes, hand-marked
    sets stay. Returns how many sets were removed."""
    removed = 0
    for name in [s.name for s in tz.shapes if is_detected(s)]:  # by name: a removal moves the others in memory
        s = tz.shapes[name]
        photos = [pid for pid in s.photos_marked() if photo_ids is None or pid in photo_ids]
        for pid in photos:
            forget_photo(s, pid)
        if photos:
            invalidate(tz)
        if not len(s.marks):
            scene_io.remove_shape(tz, s)
            removed += 1
    return removed


def add_detected(scene, detections: dict) -> list[str]:
    """The run's sets into the scene (checked first: a refusal changes nothing), replacing the detected lines
    those photos had. Returns the new sets' names."""
    checked = checked_sets(scene, detections)
    tz = scene.trapeze
    clear_detected(tz, set(detections))
    names = []
    for shape, extras in checked:
        s = scene_io.add_project_shape(tz, shape, extras)
        s.line_source = DETECTED  # the detector's sets, whether the core reads the file's `source` or not
        names.append(s.name)
    if names:
        tz.active_shape = len(tz.shapes) - 1
    invalidate(tz)
    return names
