"""Real photos against someone else's calibration.

The data are not in the repository: they are read from ``<repo>/../shared/data``
(or ``$TRAPEZE_SHARED_DATA``) by ``bench/datasets.py``, and every test here
skips, saying where it looked, when its dataset is absent. All pixels are in
the project's convention (+0.5 px from OpenCV's and VGG's).

References and how far to trust them (each dataset's NOTES.md):
- OpenCV chessboard: ``calibrateCamera`` on all 54 corners with 5 distortion
  coefficients (``default_5dist``); the corner window alone moves f by 0.6 %:
  expect the focal within 1 % and the principal point within 5 px.
- VGG Merton College I: metric cameras fitted per view; their own spread is
  about 2-3 % on f and 17 px on the principal point.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from trapeze import core
from bench import datasets as ds


#: CI sets this where the shared data lies beside the clone: a missing dataset then fails instead of skipping.
REQUIRE_ENV = "TRAPEZE_REQUIRE_SHARED_DATA"


def _need(name: str) -> None:
    ok, why = ds.available(name)
    if not ok:
        if os.environ.get(REQUIRE_ENV):
            pytest.fail(f"{why} ({REQUIRE_ENV} is set: the real-data tests must run here)")
        pytest.skip(why)


@pytest.fixture(scope="module")
def chessboard_ref():
    _need(ds.CHESSBOARD)
    return ds.chessboard_reference("default_5dist")


@pytest.fixture(scope="module")
def merton_ref():
    _need(ds.MERTON)
    return ds.merton_reference()


def _df(K, K_ref) -> float:
    return K[0, 0] / K_ref[0, 0] - 1.0


def _dpp(K, K_ref) -> float:
    return float(np.hypot(K[0, 2] - K_ref[0, 2], K[1, 2] - K_ref[1, 2]))


# --------------------------------------------------------------------------- chessboard


def test_data_root_follows_the_environment_variable(monkeypatch, tmp_path):
    monkeypatch.setenv(ds.ENV_VAR, str(tmp_path))
    assert ds.data_root() == str(tmp_path)
    ok, why = ds.available(ds.CHESSBOARD)
    assert not ok and str(tmp_path) in why and ds.ENV_VAR in why


def test_chessboard_reference_is_shifted_to_project_pixels(chessboard_ref):
    # default_5dist in OpenCV pixels: cx 342.487, cy 233.856
    assert chessboard_ref.K[0, 2] == pytest.approx(342.48714073508785 + 0.5)
    assert chessboard_ref.K[1, 2] == pytest.approx(233.85622157486264 + 0.5)


@pytest.mark.parametrize("aspect", [1.0, None], ids=["square-pixels", "aspect-free"])
def test_chessboard_rectangles_alone_match_opencv_within_1_percent_and_5_px(chessboard_ref, aspect):
    """13 photos, one body, the outer rectangle and five sub-grids of known aspect, undistorted corners."""
    r = core.solve(ds.chessboard_project(aspect=aspect))
    assert r.method == "linear+bundle"
    assert set(r.photos) == set(ds.chessboard_photo_ids())
    K = r.photos["01"].K
    assert abs(_df(K, chessboard_ref.K)) < 0.01, K
    assert abs(K[1, 1] / chessboard_ref.K[1, 1] - 1.0) < 0.01, K
    assert _dpp(K, chessboard_ref.K) < 5.0, K
    assert r.rms_px < 0.5  # the corners' own scatter is about 0.2 px


def test_chessboard_outer_rectangle_alone_is_enough(chessboard_ref):
    r = core.solve(ds.chessboard_project(rectangles=ds.CHESSBOARD_RECTANGLES[:1]))
    K = r.photos["01"].K
    assert abs(_df(K, chessboard_ref.K)) < 0.01 and _dpp(K, chessboard_ref.K) < 5.0, K


def test_chessboard_reported_std_covers_the_difference(chessboard_ref):
    """The reference is itself ~0.6 % uncertain, so this is loose: the difference is within 3 std + 1 %."""
    r = core.solve(ds.chessboard_project())
    p = r.photos["01"]
    assert abs(p.K[0, 0] - chessboard_ref.K[0, 0]) < 3 * p.std["fu"] + 0.01 * chessboard_ref.K[0, 0]


def test_chessboard_example_project_is_written_with_images_and_licence(chessboard_ref, tmp_path):
    pytest.importorskip("cv2")
    path = ds.write_chessboard_example(str(tmp_path / "chessboard"))
    folder = os.path.dirname(path)
    for pid in ds.chessboard_photo_ids():
        assert os.path.getsize(os.path.join(folder, "images", f"left{pid}.png")) > 1000
    assert os.path.exists(os.path.join(folder, "images", "LICENSE-opencv.txt"))
    project = core.load_project(path)
    assert project.image_path(project.photos[0]).endswith(os.path.join("images", "left01.png"))
    r = core.solve(project)
    K = r.photos["01"].K
    assert abs(_df(K, chessboard_ref.K)) < 0.01 and _dpp(K, chessboard_ref.K) < 5.0, K


# --------------------------------------------------------------------------- Merton College


def test_merton_box_is_two_adjacent_faces_sharing_the_edge_21_143(merton_ref):
    labels = ds.merton_box_labels()
    assert (labels["000"], labels["001"]) == ds.MERTON_BOX_EDGE
    assert len(set(labels.values())) == 6
    shape = ds.merton_box_shape()
    assert set(shape["marks"]) == {"001"} and len(shape["marks"]["001"]) == 6


def test_merton_corner_alone_with_the_centred_principal_point_is_within_the_reference_spread(merton_ref):
    project = ds.merton_box_project()
    d = core.project_to_dict(project)
    d["cameras"][0]["principal_point"] = "center"
    r = core.solve(core.parse_project(d))
    assert abs(_df(r.photos["001"].K, merton_ref["001"].K)) < 0.03, r.photos["001"].K


def test_merton_corner_alone_with_its_measured_angles_matches_vgg(merton_ref):
    """The corner is not a cuboid (bc = 92.5 deg in VGG's 3D points); given its angles, pp free, f is within 3 %."""
    project = ds.merton_box_project()
    d = core.project_to_dict(project)
    p3d = np.loadtxt(os.path.join(ds.dataset_dir(ds.MERTON), "3D", "p3d"))
    X = {lab: p3d[pid] for lab, pid in ds.merton_box_labels().items()}
    a, b, c = X["100"] - X["000"], X["010"] - X["000"], X["001"] - X["000"]

    def ang(u, v):
        return float(np.degrees(np.arccos(u @ v / np.linalg.norm(u) / np.linalg.norm(v))))

    d["shapes"][0]["known"]["angles_deg"] = {"ab": ang(a, b), "bc": ang(b, c), "ca": ang(c, a)}
    assert d["shapes"][0]["known"]["angles_deg"]["bc"] == pytest.approx(92.5, abs=0.2)
    r = core.solve(core.parse_project(d))
    K = r.photos["001"].K
    assert abs(_df(K, merton_ref["001"].K)) < 0.03, K
    assert _dpp(K, merton_ref["001"].K) < 50.0, K


def test_merton_noise_free_replica_is_recovered_exactly(merton_ref):
    """Regression: rectangles seen by photos of different rigid clusters were never triangulated; each got a
    cluster of its own whose size the bundle held fixed (over-constrained: rms 3.2 px, f +5.7 % on exact marks)."""
    project, K, _ = ds.merton_replica_project()
    r = core.solve(project)
    assert r.rms_px < 1e-6
    for v in ds.MERTON_VIEWS:
        assert np.abs(r.photos[v].K - K).max() < 1e-6 * K[0, 0]
    # Compare matrices and unit vectors, not angles: arccos near 1 resolves only about 1e-6 degrees.
    ref = ds.merton_reference()
    for i, a in enumerate(ds.MERTON_VIEWS):
        for b in ds.MERTON_VIEWS[i + 1 :]:
            Rr, dr = ds.relative_pose(ref[a].R, ref[a].t, ref[b].R, ref[b].t)
            Rt, dt = ds.relative_pose(r.photos[a].R, r.photos[a].t, r.photos[b].R, r.photos[b].t)
            assert np.abs(Rt - Rr).max() < 1e-6, (a, b)
            assert np.abs(dt - dr).max() < 1e-6, (a, b)


def test_merton_three_photos_jointly_match_vgg(merton_ref):
    """Rectangles seen in 2-3 photos tie the photos; one body, square pixels: VGG's mean K and relative poses."""
    r = core.solve(ds.merton_joint_project())
    Km = ds.merton_mean_K()
    assert r.rms_px < 2.0
    for v in ds.MERTON_VIEWS:
        K = r.photos[v].K
        assert abs(_df(K, Km)) < 0.03, (v, K)
        assert _dpp(K, Km) < 50.0, (v, K)
    rel = ds.relative_pose_errors(r.photos)
    assert max(e[0] for e in rel.values()) < 1.5, rel


# --------------------------------------------------------------------------- York Urban: lines (issue 12)


def test_york_urban_lines_alone_calibrate_the_camera():
    """8 photos of labelled Manhattan segments, one calibrated camera (f = 674.9 px): each photo alone with the
    principal point known within 3 % (hand-labelled segments, no distortion model: measured 2.3 % at worst),
    all 8 jointly with it free within 1 % and 10 px (measured -0.4 %, 3.8 px)."""
    _need(ds.YORK)
    ref = ds.york_reference()
    for pid in ds.york_ids():
        K = core.solve(ds.york_project([pid], principal_point=ref[:2, 2])).photos[pid].K
        assert abs(K[0, 0] / ref[0, 0] - 1) < 0.03, (pid, K[0, 0])
    joint = core.solve(ds.york_project())
    for ph in joint.photos.values():
        assert abs(ph.K[0, 0] / ref[0, 0] - 1) < 0.01
        assert np.hypot(*(ph.K[:2, 2] - ref[:2, 2])) < 10.0
