"""A camera body's lens from its photos' detected lines (issue 24): renders through a known barrel lens, the
lens from four photos within its reported std, then each photo's focal length with it known; York's 54."""

import numpy as np
import pytest

from devkit import line_renders as render
from trapeze import core

K1, K2 = -0.08, 0.0  # a barrel lens: about 10 px at the corners of 640 x 480 at f = 700
EYES = [(14.0, 11.0, 1.6), (16.0, 8.0, 2.5), (11.0, 14.0, 1.2), (15.0, 12.0, 4.0)]
SIZE = (640, 480)


def _photo(eye):
    K, R, t = render.camera(eye=eye)
    return K, render.render_through_lens(K, R, t, K1, K2, SIZE)


def _focal(image, K, pid, lens):
    """core.detect_lines (through `lens`, or pinhole) and core.solve with that lens known: fu and its std."""
    d = core.detect_lines(image, pid, principal_point=K[:2, 2], lens=lens)
    cam = {"id": "c", "skew": 0, "aspect": 1.0, "principal_point": K[:2, 2].tolist(), "focal_px": None}
    if lens is not None:
        cam["distortion"] = {"model": "radial", "k1": lens["k1"], "k2": lens["k2"]}
    doc = {"format": "trapeze.project", "version": 1, "photos": [{"id": pid, "size": list(SIZE), "camera": "c"}],
           "cameras": [cam], "shapes": d.sets}
    ph = core.solve(core.parse_project(doc)).photos[pid]
    return ph.K[0, 0], ph.std["fu"]


@pytest.fixture(scope="module")
def photos():
    return [_photo(e) for e in EYES]


@pytest.fixture(scope="module")
def lens(photos):
    dets = [core.detect_lines(img, f"p{i}", principal_point=K[:2, 2], points=core.LENS_POINTS)
            for i, (K, img) in enumerate(photos)]
    return core.lens_from_detections(dets, SIZE, photos[0][0][:2, 2])


def test_the_lens_from_four_photos_within_its_reported_std(lens):
    s = lens["std"]
    assert lens["photos"] == 4
    assert 0 < s["k1"] < 0.01 and 0 < s["k2"] < 0.02  # it measures the lens (measured 0.0017, 0.0047)
    # 3 std: a two-sided 99.7 % band for a Gaussian estimate (measured 2.4 std and 1.3 std off)
    assert abs(lens["k1"] - K1) <= 3 * s["k1"]
    assert abs(lens["k2"] - K2) <= 3 * s["k2"]
    assert abs(lens["K"][0, 0] / 700.0 - 1) <= 3 * s["fu"] / 700.0


def test_with_the_lens_known_each_photos_focal_is_within_half_a_percent(photos, lens):
    for i, (K, img) in enumerate(photos):
        f, _ = _focal(img, K, f"p{i}", lens)
        assert abs(f / K[0, 0] - 1) < 0.005  # measured 0.04 to 0.16 %


def test_through_the_lens_better_than_pinhole(photos, lens):
    # without it the pinhole grouping and solve of the same photos miss by 1.1 to 4.2 % (measured)
    K, img = photos[1]
    f_pin, _ = _focal(img, K, "p1", None)
    f_lens, _ = _focal(img, K, "p1", lens)
    assert abs(f_lens / K[0, 0] - 1) < abs(f_pin / K[0, 0] - 1) / 3


def test_lens_photos_every_kth_at_most_nine():
    assert core.lens_photos(list(range(54))) == list(range(0, 54, 6))
    assert core.lens_photos(list("abc")) == list("abc")
    assert len(core.lens_photos(list(range(100)))) <= 9


def test_photos_with_no_structure_fix_no_lens():
    no_lines = core.Detection("blank", [], 0, 0, 0.0, core.image.detection.Segments(
        np.zeros((0, 2)), np.zeros((0, 2)), [], [], None, SIZE))
    with pytest.raises(core.NoStructure, match="lens"):
        core.lens_from_detections([no_lines], SIZE, None)


def test_york_per_photo_with_the_lens_from_nine_of_its_photos():
    """Tuned on these 54 (the issue's tuning set; the database's other photos are kept for evaluation)."""
    from bench import datasets as ds
    from bench import detect as bd
    from test_real_data import _need

    for name in (ds.YORK, ds.YORK_TRAIN):
        _need(name)
    ids = ds.york_ids((ds.YORK, ds.YORK_TRAIN))
    row = bd.measure_with_lens(ids, core.lens_photos(ids), joint=False)
    assert row["lens_photos"] == 9 and row["k1"] < 0  # a barrel lens (measured -0.049 +- 0.025, the photos' jackknife)
    assert row["refused"] == []
    assert row["median"] <= 2.0  # measured 1.49 % (1.40 % with P1040812's bright first column in the lens)
    assert row["within5"] >= 80.0 and row["rms_z"] <= 1.5  # measured 89 %, 1.01 (89 %, 1.04)


def test_trapeze_detect_solves_a_bodys_lens_first_and_keeps_its_distortion_free(photos, tmp_path, capsys):
    import json

    from PIL import Image

    from trapeze import cli

    shots = []
    for i, (K, img) in enumerate(photos[:3]):
        path = tmp_path / f"p{i}.png"
        Image.fromarray(img).save(path)
        shots.append({"id": f"p{i}", "image": str(path), "size": list(SIZE), "camera": "c"})
    src, out = tmp_path / "in.json", tmp_path / "out.json"
    pp = photos[0][0][:2, 2].tolist()
    src.write_text(json.dumps({"format": "trapeze.project", "version": 1, "photos": shots, "shapes": [],
                               "cameras": [{"id": "c", "principal_point": pp, "focal_px": None, "distortion": None}]}))
    assert cli.main(["detect", str(src), "-o", str(out)]) == 0
    said = capsys.readouterr().out
    assert "camera 'c': lens from 3 photos: k1 -0.0" in said
    data = json.loads(out.read_text())
    assert data["cameras"][0]["distortion"] is None  # the lens served the grouping; the solve measures it
    r = core.solve(core.parse_project(data, base_dir=str(tmp_path)))
    ph = r.photos["p0"]
    assert abs(ph.K[0, 0] / 700.0 - 1) < 0.005 and abs(ph.distortion.k1 - K1) <= 3 * ph.std["k1"]


def test_photos_of_one_exif_camera_get_the_lens_line_and_a_free_distortion(photos, tmp_path, capsys):
    import json

    from PIL import Image

    from trapeze import cli

    paths = []
    for i, (_, img) in enumerate(photos[:3]):
        exif = Image.Exif()
        exif[0x010F], exif[0x0110] = "Maker", "Model 1"
        exif.get_ifd(0x8769)[0x920A] = 4.5
        paths.append(str(tmp_path / f"shot{i}.jpg"))
        Image.fromarray(img).save(paths[-1], quality=95, exif=exif)
    out = tmp_path / "p.json"
    assert cli.main(["detect", *paths, "-o", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and lines[-1].startswith("camera 'camera_1': lens from 3 photos: k1 -0.0")
    data = json.loads(out.read_text())
    assert [c["distortion"] for c in data["cameras"]] == [None]
    # its lines carry points along them (core.LENS_POINTS), so the solve measures the lens it left free
    r = core.solve(core.parse_project(data, base_dir=str(tmp_path)))
    ph = r.photos["shot0"]
    assert abs(ph.K[0, 0] / 700.0 - 1) < 0.03  # the prior's principal point is the centre, the render's (330, 236)
    assert ph.distortion.k1 < 0


# ----------------------------------------------------------------------------- a body's known lens

STRONG_K1 = -0.25  # a strong barrel (the chessboard's camera is -0.28): 35 px at the corners of 640 x 480 at f = 700


@pytest.fixture(scope="module")
def strong_photos():
    out = []
    for eye in EYES:
        K, R, t = render.camera(eye=eye)
        out.append((K, render.render_through_lens(K, R, t, STRONG_K1, 0.0, SIZE)))
    return out


def _solved_focal(image, K, lens):
    """The render detected (through `lens`, or pinhole), then solved with its true lens known: f / truth - 1, and
    the grouping's own f / truth - 1."""
    d = core.detect_lines(image, "p", principal_point=K[:2, 2], lens=lens)
    cam = {"id": "c", "skew": 0, "aspect": 1.0, "principal_point": K[:2, 2].tolist(), "focal_px": None,
           "distortion": {"model": "radial", "k1": STRONG_K1, "k2": 0.0}}
    doc = {"format": "trapeze.project", "version": 1, "photos": [{"id": "p", "size": list(SIZE), "camera": "c"}],
           "cameras": [cam], "shapes": d.sets}
    f = core.solve(core.parse_project(doc)).photos["p"].K[0, 0]
    return f / K[0, 0] - 1, d.focal_px / K[0, 0] - 1


def test_a_known_lens_without_its_focal_groups_through_it(strong_photos):
    """The format's k1 acts on coordinates normalised by the focal length, which the body need not know: the
    detector then takes the focal its own grouping finds, and groups again through the lens until it settles."""
    with_lens = [_solved_focal(img, K, {"k1": STRONG_K1, "k2": 0.0}) for K, img in strong_photos]
    pinhole = [_solved_focal(img, K, None) for K, img in strong_photos]
    # through the lens: the grouping's f within 0.5 % (measured 0.01 to 0.14 %), the solve's too (0.01 to 0.10 %)
    assert all(abs(g) < 0.005 and abs(f) < 0.005 for f, g in with_lens), with_lens
    # pinhole: the bend makes every grouping's f 9 to 16 % long, and one photo's solve 5.9 % off (measured)
    assert all(g > 0.05 for _, g in pinhole), pinhole
    assert max(abs(f) for f, _ in pinhole) > 0.03, pinhole


def test_trapeze_detect_groups_a_project_through_its_bodys_known_lens(strong_photos, tmp_path):
    import json

    from PIL import Image

    from trapeze import cli

    K, img = strong_photos[2]  # the photo whose pinhole grouping misleads the solve (5.9 %)
    Image.fromarray(img).save(tmp_path / "p.png")
    lens = {"model": "radial", "k1": STRONG_K1, "k2": 0.0}
    src, out = tmp_path / "in.json", tmp_path / "out.json"
    src.write_text(json.dumps({"format": "trapeze.project", "version": 1, "shapes": [],
                               "photos": [{"id": "p", "image": "p.png", "size": list(SIZE), "camera": "c"}],
                               "cameras": [{"id": "c", "principal_point": K[:2, 2].tolist(), "focal_px": None,
                                            "distortion": lens}]}))
    assert cli.main(["detect", str(src), "-o", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["cameras"][0]["distortion"]["k1"] == STRONG_K1  # the body's lens, as it was
    f = core.solve(core.parse_project(data, base_dir=str(tmp_path))).photos["p"].K[0, 0]
    assert abs(f / K[0, 0] - 1) < 0.005  # measured -0.07 % (pinhole grouping: +5.9 %)


def test_the_raw_chessboards_lens_from_detected_edges_alone():
    """Issue 24's bar: the raw OpenCV chessboards with `distortion: null`, from their detected edges alone, k1 within
    20 % of OpenCV's and the focal within 1 %: reached once the photos' black capture band is left out (lens.frame_edges;
    with it k1 was -0.346, +23 %). And the stds are honest: they cover the error against OpenCV's lens (the reference's
    corner window moves its f by 0.6 %; its k1 is one of five coefficients, the same lens as our two is k1 -0.314)."""
    from bench import datasets as ds
    from bench import detect as bd
    from test_real_data import _need

    _need(ds.CHESSBOARD)
    m = bd.chessboard_lens()
    assert m["photos"] == 7
    assert abs(m["f_err"]) < 1.0  # the bar (measured +0.61 %)
    assert abs(m["k1_err"]) < 20.0  # the bar (measured +17.3 %: -0.3294 against -0.2809)
    assert m["pp_off"] < 25.0  # measured 5.8 px (the image centre is 23.7 px off)
    # 3 std, a two-sided 99.7 % band: the focal against OpenCV's with its own 0.6 % (measured 0.61 % +- 2.06 %), k1
    # and k2 against OpenCV's lens as two coefficients (measured 1.0 and 1.2 std off; the solve's own std alone,
    # 0.0026, left k1 6 std off)
    assert abs(m["f_err"]) <= 3 * np.hypot(m["f_std"], 0.6)
    assert abs(m["k1"] - m["k1_two"]) <= 3 * m["k1_std"]
    assert abs(m["k2"] - m["k2_two"]) <= 3 * m["k2_std"]


# ----------------------------------------------------------------------------- the photo's own frame

def test_frame_edges_are_the_segments_along_a_side():
    from trapeze.core.image.detection.lens import frame_edges
    from trapeze.core.image.detection.segments_model import Segments

    p0 = np.array([[20.0, 4.9], [639.0, 10.0], [1.0, 300.0], [100.0, 6.0], [100.0, 100.0], [20.0, 478.5]])
    p1 = np.array([[600.0, 4.9], [639.0, 400.0], [1.2, 100.0], [300.0, 2.0], [300.0, 4.0], [600.0, 479.2]])
    found = frame_edges(Segments.from_endpoints(p0, p1, SIZE))
    # along the top, the right, the left and the bottom; not one that leans (4 px over 200) or leaves the side
    assert found.tolist() == [True, True, True, False, False, True]
    assert frame_edges(Segments.from_endpoints(np.zeros((0, 2)), np.zeros((0, 2)), SIZE)).shape == (0,)


@pytest.fixture(scope="module")
def framed_detections(strong_photos):
    """The strong-barrel renders with a black band along their border (as the OpenCV chessboards have: 5 rows at the
    top, one row and one column at the others), detected for a lens."""
    out = []
    for i, (K, img) in enumerate(strong_photos):
        img = img.copy()
        img[:5], img[-1:], img[:, :1], img[:, -1:] = 0, 0, 0, 0
        out.append(core.detect_lines(img, f"p{i}", principal_point=K[:2, 2], points=core.LENS_POINTS))
    return out


def test_the_lens_leaves_the_photos_own_frame_out(framed_detections, strong_photos, monkeypatch):
    from trapeze.core.image.detection import lens as lens_module

    assert all(lens_module.frame_edges(d.segments).sum() >= 4 for d in framed_detections)  # measured 9 to 25
    pp = strong_photos[0][0][:2, 2]
    lens = core.lens_from_detections(framed_detections, SIZE, pp)
    s = lens["std"]
    # 3 std: a two-sided 99.7 % band (measured k1 -0.2451 +- 0.0018, k2 -0.0095 +- 0.0050, f 700.0 +- 0.3)
    assert abs(lens["k1"] - STRONG_K1) <= 3 * s["k1"] and abs(lens["k2"]) <= 3 * s["k2"]
    assert abs(lens["K"][0, 0] - 700.0) <= 3 * s["fu"]
    # with the band's edges in (straight in the pixels: no bend at the border), k2 comes out +0.52 (measured)
    monkeypatch.setattr(lens_module, "FRAME_PX", -1.0)
    framed = core.lens_from_detections(framed_detections, SIZE, pp)
    assert framed["k2"] > 0.2


def test_the_lens_std_is_its_photos_jackknife_where_larger(lens):
    """The solve counts a segment's points as independent; the spread over the photos (each left out in turn) does
    not (lens_std.jackknife_std): the std reported is never under it, and it was measured over the four photos."""
    assert lens["std"]["jackknife_photos"] == 4
    assert all(lens["std"][key] > 0 for key in ("k1", "k2", "fu"))
    assert lens["std"].get("u0", 0.0) == 0.0  # the principal point given: held, not spread
