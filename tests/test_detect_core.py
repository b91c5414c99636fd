"""core.detect_lines on renders of known cameras: the focal length from detection alone, clutter, noise,
photos without structure refused, images refused, cancelling, and the format's `source` field."""

import json
import os

import numpy as np
import pytest

from devkit import line_renders as render
from trapeze import core
from trapeze.core.image import detection

K, R, t = render.camera()
SIZE = (640, 480)


def _project(detection, pp, size=SIZE):
    return {"format": "trapeze.project", "version": 1, "photos": [{"id": detection.photo_id, "size": list(size),
            "camera": "c"}], "cameras": [{"id": "c", "skew": 0, "aspect": 1.0, "principal_point": pp,
                                          "focal_px": None}], "shapes": detection.sets}


def _solve(img, pp):
    d = core.detect_lines(img, "p", principal_point=pp)
    return d, core.solve(core.parse_project(_project(d, [float(x) for x in pp])))


@pytest.fixture(scope="module")
def clean():
    return _solve(render.render(K, R, t), K[:2, 2])


def test_render_focal_within_half_a_percent_and_sets_marked_detected(clean):
    d, r = clean
    assert abs(r.photos["p"].K[0, 0] / K[0, 0] - 1) < 0.005
    assert {s["direction"] for s in d.sets} >= {"x", "y", "z"}
    assert all(s["kind"] == "lines" and s["source"] == "detected" for s in d.sets)
    assert r.robust is not None and r.robust.lines == sum(len(s["marks"]["p"]) for s in d.sets)
    # z is the direction nearest the photo's vertical: its vanishing point is far above or below the photo
    z = next(dd for dd in d.directions.directions if dd.axis == "z")
    assert abs(z.vector[1]) > max(abs(z.vector[0]), abs(z.vector[2]))
    assert d.segments_found >= d.inliers > 0 and str(d.photo_id) in d.summary()


def test_clutter_half_of_all_segments_moves_the_focal_under_0_2_percent(clean):
    _, r0 = clean
    _, r = _solve(render.render(K, R, t, clutter=60), K[:2, 2])  # ~120 edges in random directions against ~136
    assert abs(r.photos["p"].K[0, 0] / r0.photos["p"].K[0, 0] - 1) < 0.002


def test_render_with_noise_is_within_its_std():
    _, r = _solve(render.render(K, R, t, noise=3.0, seed=2), K[:2, 2])
    f, s = r.photos["p"].K[0, 0], r.photos["p"].std["fu"]
    assert abs(f - K[0, 0]) < 3 * s and abs(f / K[0, 0] - 1) < 0.01


def test_colour_and_dtypes_give_the_same_segments():
    grey = render.render(K, R, t)
    rgb = np.repeat(grey[:, :, None], 3, axis=2)
    a = core.detect_lines(grey, "p").segments_found
    assert core.detect_lines(rgb, "p").segments_found == a
    assert core.detect_lines(grey.astype(np.uint16) * 257, "p").segments_found == a
    assert core.detect_lines(grey / 255.0, "p").segments_found == a


@pytest.mark.parametrize("kind", ["blank", "noise", "clouds"])
def test_no_structure_is_refused_naming_the_photo(kind):
    import scipy.ndimage as ndi
    rng = np.random.default_rng(1)
    img = {"noise": lambda: rng.integers(0, 256, (480, 640, 3)).astype(np.uint8),
           "blank": lambda: np.full((480, 640, 3), 128, np.uint8),
           "clouds": lambda: np.clip(128 + 40 * sum(  # fractal noise: smooth blobs at every scale, no straight edge
               ndi.zoom(rng.normal(size=(480 // s, 640 // s)), s, order=3)[:480, :640] * s**0.7 / 8
               for s in (2, 4, 8, 16, 32)), 0, 255).astype(np.uint8)}[kind]()
    with pytest.raises(core.NoStructure) as e:
        core.detect_lines(img, "wall")
    assert str(e.value) == "found no two vanishing directions in photo 'wall': mark lines by hand"


def test_random_segments_have_no_two_directions():
    rng = np.random.default_rng(5)
    c, a, L = rng.uniform([0, 0], [640, 480], (300, 2)), rng.uniform(0, np.pi, 300), rng.uniform(20, 120, 300)
    d = np.column_stack([np.cos(a), np.sin(a)]) * L[:, None] / 2
    segs = detection.Segments.from_endpoints(c - d, c + d, (640, 480))
    with pytest.raises(detection.NoDirections):
        detection.find_directions(segs, detection.CameraPrior((640, 480), "center"))


@pytest.mark.parametrize("shape, words", [((1, 1), "16 px a side"), ((15, 400), "16 px a side"),
                                          ((10, 10, 2), "H x W")])
def test_bad_images_are_refused(shape, words):
    with pytest.raises(core.ImageRejected, match=words):
        core.detect_lines(np.zeros(shape, np.uint8), "p")


def test_over_100_megapixels_is_refused_naming_the_limit():
    img = np.broadcast_to(np.zeros(1, np.uint8), (10001, 10000))  # a view: no 100 MB allocated
    with pytest.raises(core.ImageRejected, match="100 MP"):
        core.detect_lines(img, "p")


def test_progress_reports_and_cancels():
    img = render.render(K, R, t)
    seen = []
    core.detect_lines(img, "p", progress=lambda f: seen.append(f) or True)
    assert seen[0] == 0.0 and seen[-1] == 1.0 and seen == sorted(seen)
    with pytest.raises(core.DetectionCancelled):
        core.detect_lines(img, "p", progress=lambda f: f < 0.5)


def test_source_field_read_kept_written_and_refused_when_unknown(clean):
    d, _ = clean
    doc = _project(d, K[:2, 2].tolist())
    p = core.parse_project(doc)
    assert not p.warnings and all(s.source == "detected" for s in p.shapes)
    back = core.project_to_dict(p)
    assert [s["source"] for s in back["shapes"]] == ["detected"] * len(d.sets)
    hand = json.loads(json.dumps(doc))
    for s in hand["shapes"]:
        del s["source"]
    assert all(s.source is None for s in core.parse_project(hand).shapes)
    assert all("source" not in s for s in core.project_to_dict(core.parse_project(hand))["shapes"])
    hand["shapes"][0]["source"] = "robot"
    with pytest.raises(core.ProjectFormatError, match="'hand' or 'detected'"):
        core.parse_project(hand)


def test_robust_mode_drops_an_outlying_detected_line_and_keeps_hand_lines(clean):
    d, r0 = clean
    doc = _project(d, K[:2, 2].tolist())
    zset = next(s for s in doc["shapes"] if s["direction"] == "z")
    zset["marks"]["p"].append([[100.0, 100.0], [160.0, 300.0]])  # a line of no direction: 20 deg off the vertical
    r = core.solve(core.parse_project(doc))
    assert len(zset["marks"]["p"]) in r.robust.dropped[zset["id"]]["p"]
    assert abs(r.photos["p"].K[0, 0] / r0.photos["p"].K[0, 0] - 1) < 0.002
    # the same line by hand is not dropped: it is a mark to show, and it pulls the answer
    hand = {**doc, "shapes": doc["shapes"] + [{"id": "hand", "kind": "lines", "direction": "z",
                                               "marks": {"p": [[[100.0, 100.0], [160.0, 300.0]],
                                                               [[400.0, 100.0], [402.0, 300.0]]]}}]}
    r2 = core.solve(core.parse_project(hand))
    assert "hand" not in r2.robust.dropped and len(r2.lines["hand"].distances_px["p"]) == 2


EXAMPLE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples", "synthetic")


@pytest.mark.parametrize("pid", ["front", "left", "right"])
def test_example_cycles_renders_focal_within_half_a_percent(pid):
    Image = pytest.importorskip("PIL.Image")
    truth = json.load(open(os.path.join(EXAMPLE, "truth.json")))
    Kt = np.array(truth["photos"][pid]["K"])
    img = np.asarray(Image.open(os.path.join(EXAMPLE, "images", pid + ".png")).convert("RGB"))
    _, r = _solve(img, Kt[:2, 2])
    assert abs(r.photos["p"].K[0, 0] / Kt[0, 0] - 1) < 0.005
