"""The core's shared building blocks against ground truth: one DLT, one union-find."""

import numpy as np
import pytest

from trapeze.core.base.geometry import dlt
from trapeze.core.base.unionfind import UnionFind


def _camera(rng):
    K = np.array([[1200.0, 0.0, 640.0], [0.0, 1150.0, 360.0], [0.0, 0.0, 1.0]])
    a = rng.normal(size=3) * 0.3
    R = np.linalg.qr(np.eye(3) + np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]]))[0]
    R *= np.sign(np.linalg.det(R))
    return K, R, np.array([0.1, -0.2, 6.0])


def _unit_sign(P):
    P = P / np.linalg.norm(P)
    return P * np.sign(P[2, 3])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dlt_recovers_the_projection_exactly(seed):
    rng = np.random.default_rng(seed)
    K, R, t = _camera(rng)
    X = rng.uniform(-1, 1, size=(8, 3))
    x = (X @ R.T + t) @ K.T
    uv = x[:, :2] / x[:, 2:3]
    truth = _unit_sign(K @ np.column_stack([R, t]))
    P, s = dlt(X, uv)
    # Exact data: P is K [R | t] up to scale, to rounding (the system's
    # condition number is about f^2 ~ 1e6 in raw pixels, so 1e-9 is loose).
    assert np.abs(_unit_sign(P) - truth).max() < 1e-9
    assert s[-1] < 1e-9 * s[0] and s[-2] > 1e-6 * s[0]
    # Homogeneous image points with any scale per point give the same P.
    Ph, _ = dlt(X, x * rng.uniform(0.5, 2.0, size=(8, 1)))
    assert np.abs(_unit_sign(Ph) - truth).max() < 1e-9


def test_dlt_reports_coplanar_points_as_degenerate():
    rng = np.random.default_rng(3)
    K, R, t = _camera(rng)
    X = np.column_stack([rng.uniform(-1, 1, size=(8, 2)), np.zeros(8)])
    x = (X @ R.T + t) @ K.T
    _, s = dlt(X, x[:, :2] / x[:, 2:3])
    # One plane leaves P's third column free: a second null vector.
    assert s[-2] < 1e-9 * s[0]


def test_dlt_with_noise_stays_close():
    rng = np.random.default_rng(4)
    K, R, t = _camera(rng)
    X = rng.uniform(-1, 1, size=(40, 3))
    x = (X @ R.T + t) @ K.T
    uv = x[:, :2] / x[:, 2:3] + rng.normal(scale=0.5, size=(40, 2))
    P, _ = dlt(X, uv)
    proj = np.c_[X, np.ones(40)] @ P.T
    err = np.linalg.norm(proj[:, :2] / proj[:, 2:3] - uv, axis=1)
    # The fit cannot be worse than the truth by much: the true camera leaves
    # the noise itself (rms 0.5 px per coordinate, ~0.7 px per point).
    assert np.sqrt((err**2).mean()) < 1.0
    # negative control: a corrupted mark leaves a large residual somewhere
    uv[0] += 80.0
    P, _ = dlt(X, uv)
    proj = np.c_[X, np.ones(40)] @ P.T
    assert np.linalg.norm(proj[:, :2] / proj[:, 2:3] - uv, axis=1).max() > 20.0


def test_union_find_groups_in_first_seen_order():
    uf = UnionFind(["a", "b", "c", "d", "e"])
    assert uf.union("b", "d") is True
    assert uf.union("e", "a") is True
    assert uf.union("d", "b") is False  # already one set
    groups = list(uf.groups().values())
    assert groups == [["a", "e"], ["b", "d"], ["c"]]
    assert uf.find("b") == uf.find("d") != uf.find("c")
    assert uf.find("new") == "new"  # an unknown item is a set of its own


def test_union_find_ratios_multiply_along_the_tree():
    uf = UnionFind(["a", "b", "c", "d"])
    uf.union("a", "b", 2.0)  # a = 2 b
    uf.union("c", "d", 5.0)  # c = 5 d
    uf.union("b", "c", 3.0)  # b = 3 c  -> a = 6 c = 30 d
    assert uf.find("a") == uf.find("d")
    assert uf.ratio("a") / uf.ratio("c") == pytest.approx(6.0, rel=1e-15)
    assert uf.ratio("a") / uf.ratio("d") == pytest.approx(30.0, rel=1e-15)
    assert uf.ratio("b") / uf.ratio("d") == pytest.approx(15.0, rel=1e-15)
    assert uf.ratio(uf.find("a")) == 1.0
