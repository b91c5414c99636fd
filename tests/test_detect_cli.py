"""`trapeze detect`: photos in, a project out (one line a photo); a project's photos detected; bad input refused
with exit 2 and nothing written."""

import json

import numpy as np
import pytest

from devkit import line_renders as render
from trapeze import cli, core

Image = pytest.importorskip("PIL.Image")
K, R, t = render.camera()


@pytest.fixture(scope="module")
def photo(tmp_path_factory):
    path = tmp_path_factory.mktemp("photos") / "corner.png"
    Image.fromarray(render.render(K, R, t)).save(path)
    return path


def test_photos_to_a_project_that_solves(photo, tmp_path, capsys):
    out = tmp_path / "p.json"
    assert cli.main(["detect", str(photo), "-o", str(out)]) == 0
    line = capsys.readouterr().out.strip().splitlines()
    assert len(line) == 1 and line[0].startswith("photo 'corner':") and "inliers" in line[0]
    data = json.loads(out.read_text())
    assert data["cameras"] == [{"id": "camera_1", "skew": 0, "aspect": 1.0, "principal_point": "center", "focal_px": None}]
    assert {s["source"] for s in data["shapes"]} == {"detected"}
    p = core.load_project(str(out))
    assert p.image_path(p.photos[0]) == str(photo)
    # the render's principal point is (330, 236), the project's prior the centre: the solve's focal is then
    # within a few percent (and warns of the contradicted prior); freed, within 0.5 %
    data["cameras"][0]["principal_point"] = None
    r = core.solve(core.parse_project(data))
    assert abs(r.photos["corner"].K[0, 0] / K[0, 0] - 1) < 0.005


def test_a_projects_photos_keep_their_hand_lines(photo, tmp_path, capsys):
    src = tmp_path / "in.json"
    doc = {"format": "trapeze.project", "version": 1, "photos": [
        {"id": "a", "image": str(photo), "size": [640, 480], "camera": "c"},
        {"id": "b", "image": str(photo), "size": [640, 480], "camera": "c"}],
        "cameras": [{"id": "c", "principal_point": [330.0, 236.0], "focal_px": None}],
        "shapes": [{"id": "hand", "kind": "lines", "direction": "z",
                    "marks": {"b": [[[100, 100], [101, 300]], [[200, 100], [202, 300]]]}}]}
    src.write_text(json.dumps(doc))
    before = src.read_text()
    out = tmp_path / "out.json"
    assert cli.main(["detect", str(src), "-o", str(out)]) == 0
    assert capsys.readouterr().out.count("photo 'a'") == 1  # b has lines of its own: not detected
    assert src.read_text() == before
    data = json.loads(out.read_text())
    assert any(s["id"] == "hand" and "source" not in s for s in data["shapes"])
    assert all("a" in s["marks"] for s in data["shapes"] if s.get("source") == "detected")


@pytest.mark.parametrize("what", ["unreadable", "one pixel", "blank", "missing"])
def test_bad_photos_exit_2_and_write_nothing(what, tmp_path, capsys):
    path = tmp_path / "x.png"
    if what == "unreadable":
        path.write_bytes(b"not a png")
    elif what == "one pixel":
        Image.new("L", (1, 1)).save(path)
    elif what == "blank":
        Image.fromarray(np.full((480, 640), 128, np.uint8)).save(path)
    out = tmp_path / "p.json"
    assert cli.main(["detect", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("trapeze: error:")
    assert not out.exists()


def test_over_100_megapixels_is_refused_from_the_header(tmp_path, capsys):
    path = tmp_path / "huge.png"
    Image.new("1", (10001, 10000)).save(path)  # 1 bit a pixel: a 12 MB file, refused before decoding
    out = tmp_path / "p.json"
    assert cli.main(["detect", str(path), "-o", str(out)]) == 2
    assert "100 MP" in capsys.readouterr().err and not out.exists()


def test_a_photo_past_pillows_own_guard_is_refused_with_our_limit_and_leaves_pillow_as_it_was(tmp_path, capsys):
    """Past twice Pillow's guard (about 179 MP) Pillow itself refuses at open: the line still names our limit;
    and reading photos never changes Pillow's guard for the other readers in the process (trapeze snap's)."""
    guard = Image.MAX_IMAGE_PIXELS
    path = tmp_path / "huger.png"
    Image.new("1", (14000, 13000)).save(path)  # 182 MP, 1 bit a pixel
    out = tmp_path / "p.json"
    assert cli.main(["detect", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "100 MP" in err[0] and not out.exists()
    assert Image.MAX_IMAGE_PIXELS == guard


def test_a_body_with_its_principal_point_at_the_centre_solves_its_lens_with_it(tmp_path, capsys):
    """Three raw chessboard photos (a flat board: two directions a photo, so a free principal point leaves the
    lens camera one condition short) in one body with `principal_point: "center"`: the lens is solved with that
    prior, a barrel as the lens is (k1 < 0). It used to be solved with the principal point free and refused,
    telling the user to set the "center" the body already had."""
    from bench import datasets as ds
    from test_real_data import _need

    _need(ds.CHESSBOARD)
    import pathlib

    photos = sorted(pathlib.Path(ds.dataset_dir(ds.CHESSBOARD)).glob("images/left*.jpg"))[:3]
    doc = {"format": "trapeze.project", "version": 1,
           "cameras": [{"id": "board", "skew": 0, "aspect": 1.0, "principal_point": "center", "focal_px": None,
                        "distortion": None}],
           "photos": [{"id": p.stem, "image": str(p), "size": [640, 480], "camera": "board"} for p in photos],
           "shapes": []}
    src = tmp_path / "board.json"
    src.write_text(json.dumps(doc))
    assert cli.main(["detect", str(src), "-o", str(tmp_path / "out.json")]) == 0
    out = capsys.readouterr().out
    assert "camera 'board': lens from 3 photos: k1 -" in out and "no lens" not in out
