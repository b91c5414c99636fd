"""Lens distortion in the solve: synthetic photos through a known radial distortion, the refusal, the result.

Ground truth: `devkit.synthetic` scenes whose marks go through OpenCV's radial
model (the body's `lens`), solved with the prior ``distortion`` null
(estimate it) or a value (known).

- Without noise the solve is exact (K, k1, k2, poses, shapes to 1e-6): the
  marks lie on the model, every residual can be zero, and the minimum is
  unique.
- With 0.5 px of noise the estimator is the maximum-likelihood one, so to
  first order its error is the linear one, -(J^T J)^-1 J^T e for the noise e
  of that trial, whose spread is the Cramér-Rao bound sigma^2 (J^T J)^-1 of
  the model with distortion. Comparing each trial's focal error with its own
  linear prediction tests the efficiency in a few trials, up to the
  second-order terms (a Monte Carlo of the RMS error against the bound needs
  hundreds of trials for a 15 % resolution: bench section 2 has one); the
  reported std is compared with the bound.
"""

from __future__ import annotations

import copy
import os

import numpy as np
import pytest

from bench import datasets as ds
from trapeze import cli, core
from devkit import synthetic as syn
from trapeze.core.camera.distortion import distort_pixels, undistort_pixels
from trapeze.core.solving.distortion_start import DISTORTION_ADVICE
from trapeze.core.base.errors import UnderdeterminedError
from trapeze.core.io import RadialDistortion
from trapeze.core.solving.solver import _check_distortions, solve_full

from test_real_data import _need  # skips (or fails, where CI requires the data) without the dataset


def _scene(k1, k2, seed=5, n_photos=3, counts=None, **priors):
    """A box and lines along x, along its edge c and of a direction of their own, three photos through the lens."""
    sc = syn.lines_scene(seed, counts=counts or {"x": 3, "c": 2, None: 2}, box=True, n_photos=n_photos,
                         priors={"principal_point": None, "distortion": None, **priors},
                         K=syn.K_matrix(1000.0, u0=530, v0=370))
    sc.bodies[0].lens = (k1, k2)
    return sc


def _assert_exact(result, truth, k1, k2, tol=1e-6):
    for pid, p in result.photos.items():
        np.testing.assert_allclose(p.K, truth.K[pid], rtol=tol, atol=tol * 1000)
        assert abs(p.distortion.k1 - k1) < tol and abs(p.distortion.k2 - k2) < tol, p.distortion
        np.testing.assert_allclose(p.R, truth.R[pid], atol=tol)
        np.testing.assert_allclose(p.t, truth.t[pid], atol=tol)
    for sid, s in result.shapes.items():
        np.testing.assert_allclose(s.points(), truth.corners[sid], atol=tol)


@pytest.mark.parametrize("k1, k2", [(-0.3, 0.05), (-0.15, 0.0), (0.0, 0.0), (0.1, -0.02)])
def test_lines_and_a_box_through_a_radial_distortion_are_recovered_exactly(k1, k2):
    project, truth = _scene(k1, k2).project(noise_px=0.0, rng=1)
    result = core.solve(project)
    _assert_exact(result, truth, k1, k2)
    assert result.rms_px < 1e-8


def test_boxes_alone_measure_the_distortion_too():
    """Seven corners of a box are more than a homography fits: no line is needed."""
    sc = syn.box_scene(2, n_photos=3, n_boxes=2, priors={"principal_point": None, "distortion": None})
    sc.bodies[0].lens = (-0.2, 0.05)
    project, truth = sc.project(noise_px=0.0, rng=1)
    _assert_exact(core.solve(project), truth, -0.2, 0.05)


def test_a_known_distortion_is_applied_not_estimated():
    project, truth = _scene(-0.25, 0.04, distortion=RadialDistortion(k1=-0.25, k2=0.04)).project(noise_px=0.0, rng=1)
    sol = solve_full(project)
    assert "k1" not in sol.bundle.layout.bodies[0].free
    _assert_exact(sol.result, truth, -0.25, 0.04)
    p = next(iter(sol.result.photos.values()))
    assert p.std["k1"] == 0.0 and p.std["k2"] == 0.0  # known: "(known)" in the summary
    assert "k1 -0.25 (known)" in core.io.summary.photo_line("p0", p)


def test_the_same_marks_solved_as_a_pinhole_camera_are_biased():
    """The reason for all this: the same marks solved as a pinhole camera miss the focal length."""
    sc = _scene(-0.3, 0.05)
    sc.bodies[0].priors.pop("distortion")
    project, truth = sc.project(noise_px=0.0, rng=1)
    pinhole = core.solve(project)
    f = next(iter(pinhole.photos.values())).K[0, 0]
    assert abs(f / 1000.0 - 1) > 0.005 and pinhole.rms_px > 0.2  # against 1e-6 and 1e-13 with the lens


def _noisy_residuals_at_truth(clean, noisy):
    """The residuals of the noisy marks at the true parameters, in the clean solve's parametrisation (the
    two projects differ only in where the marks are, so only the marks are swapped)."""
    b = copy.copy(clean.bundle)
    b.uv = noisy.bundle.uv
    b.lines = copy.copy(clean.bundle.lines)
    b.lines.bundle, b.lines.m = b, noisy.bundle.lines.m
    b._memo = None
    return b.residuals(clean.x)


def test_with_noise_the_focal_error_is_the_cramer_rao_one_and_the_std_are_honest():
    sigma = 0.5
    sc = _scene(-0.2, 0.03, n_photos=5, counts={"x": 5, "c": 4, None: 3})
    misses, stds = [], []
    for trial in range(6):
        seed = 100 + trial  # the same seed draws the same line points: the clean and noisy projects align
        clean = solve_full(sc.project(noise_px=0.0, rng=seed)[0])
        noisy = solve_full(sc.project(noise_px=sigma, rng=seed)[0], sigma_px=sigma)
        b, body = clean.bundle, clean.bundle.layout.bodies[0]
        col = b.layout.offsets[("body", body.id)] + body.free.index("f")
        J = b.jacobian(clean.x, sparse=False)
        bound = sigma * body.S * np.sqrt(np.linalg.inv(J.T @ J)[col, col])
        predicted = body.S * np.linalg.lstsq(J, -_noisy_residuals_at_truth(clean, noisy), rcond=None)[0][col]
        error = noisy.result.photos["p0"].K[0, 0] - 1000.0
        misses.append(abs(error - predicted) / bound)
        stds.append(noisy.result.photos["p0"].std["fu"] / bound)
    # Efficient to first order: each trial's error is its linear (Cramér-Rao) error, up to the second-order
    # terms, which at 0.5 px reach 0.2 of the bound (measured; the RMS over many trials: bench section 2).
    assert max(misses) < 0.3, misses
    # The std (sigma given) is the bound at the estimate: within 5 % of the bound at the truth.
    assert max(abs(s - 1) for s in stds) < 0.05, stds


def test_distortion_null_with_four_corners_a_photo_is_refused_with_advice(tmp_path, capsys):
    sc = syn.facade_scene(1, n_photos=4, priors={"principal_point": "center", "distortion": None})
    sc.bodies[0].lens = (-0.1, 0.0)
    project, _ = sc.project(noise_px=0.0, rng=1)
    with pytest.raises(UnderdeterminedError, match="lens distortion") as e:
        core.solve(project)
    assert DISTORTION_ADVICE in str(e.value)
    path = tmp_path / "p.json"
    core.save_project(project, str(path))
    out = tmp_path / "r.json"
    code = cli.main(["solve", str(path), "-o", str(out)])
    _, err = capsys.readouterr()
    assert code == 2 and len(err.strip().splitlines()) == 1 and DISTORTION_ADVICE in err
    assert not out.exists() and sorted(os.listdir(tmp_path)) == ["p.json"]


def test_the_result_file_keeps_the_distortion_and_its_std():
    project, _ = _scene(-0.15, 0.0).project(noise_px=0.3, rng=2)
    result = core.solve(project)
    d = core.result_to_dict(result)
    assert d["photos"]["p0"]["distortion"]["model"] == "radial"
    assert d["photos"]["p0"]["std"]["k1"] > 0 and d["photos"]["p0"]["std"]["k2"] > 0
    back = core.result_from_dict(d)
    assert back.photos["p0"].distortion == result.photos["p0"].distortion
    line = core.io.summary.photo_line("p0", back.photos["p0"])
    assert f"k1 {result.photos['p0'].distortion.k1:.4g} ± " in line and ", k2 " in line
    # A photo's projection is where it shows a point: through the lens.
    X = result.shapes["box"].points()
    p = back.photos["p0"]
    np.testing.assert_allclose(p.project(X), distort_pixels(p.project_pinhole(X), p.K, p.distortion.k1, p.distortion.k2))
    bad = core.result_to_dict(result)
    bad["photos"]["p0"]["distortion"]["k1"] = "x"
    with pytest.raises(core.ProjectFormatError, match=r"photos\['p0'\].distortion.k1"):
        core.result_from_dict(bad)


def test_a_solved_distortion_that_folds_among_the_marks_is_refused():
    """The check the solve ends with, on a result given a distortion that folds at a distorted radius of 0.35
    focal lengths, inside the marks (which reach 0.365)."""
    project, _ = _scene(-0.15, 0.0).project(noise_px=0.0, rng=1)
    sol = solve_full(project)
    result = sol.result
    _check_distortions(sol.problem, result)  # the solved one passes
    for p in result.photos.values():
        p.distortion = RadialDistortion(k1=-1.2, k2=0.0)
    with pytest.raises(core.TrapezeError, match="folds over among the marks"):
        _check_distortions(sol.problem, result)


def test_the_raw_chessboard_with_its_rows_and_columns_matches_opencvs_calibration_with_distortion():
    """The left chessboard's raw, distorted corners: its rectangles plus its rows and columns as lines (as a
    user marks a tiled wall). OpenCV's five-coefficient calibration of all 54 corners is the reference; the
    corners' own detection moves its f by 0.6 % (tests/test_real_data.py), hence 1 % and 5 px. The lens is
    compared by the displacement both models predict at the corners (up to 25 px at the board's far corners):
    within a pixel, a twentieth of the largest."""
    cv2 = pytest.importorskip("cv2")
    _need(ds.CHESSBOARD)
    ref = ds.chessboard_reference()
    result = core.solve(ds.chessboard_project(corners="raw", grid_lines=True))
    K = result.photos["01"].K
    assert abs(K[0, 0] / ref.K[0, 0] - 1) < 0.01, K
    assert np.hypot(K[0, 2] - ref.K[0, 2], K[1, 2] - ref.K[1, 2]) < 5.0, K
    K_cv = ref.K.copy()
    K_cv[:2, 2] -= 0.5  # OpenCV's pixel convention
    ours, theirs = [], []
    for pid, uv in ds.chessboard_corners("raw").items():
        p = result.photos[pid]
        ours.append(uv - undistort_pixels(uv, p.K, p.distortion.k1, p.distortion.k2))
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        und = cv2.undistortPointsIter((uv - 0.5).reshape(-1, 1, 2), K_cv, ref.dist, None, K_cv, criteria)
        theirs.append(uv - (und.reshape(-1, 2) + 0.5))
    ours, theirs = np.vstack(ours), np.vstack(theirs)
    assert np.linalg.norm(theirs, axis=1).max() > 20.0  # a strong barrel: the test means something
    gap = np.linalg.norm(ours - theirs, axis=1)
    assert np.sqrt(np.mean(gap**2)) < 0.5 and gap.max() < 2.0, (np.sqrt(np.mean(gap**2)), gap.max())
