"""Rotations, conics and the shape models: each checked against an independent computation."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from trapeze import core
from trapeze.core.base import geometry as G
from trapeze.core.camera import Camera
from trapeze.core.model import shapes
from devkit.synthetic import K_matrix, box_edges, random_rotation
from devkit.oracles import omega_from_K

RNG = np.random.default_rng(7)


def test_rodrigues_matches_scipy_in_batches_and_alone():
    r = RNG.normal(size=(20, 3)) * 1.5
    assert np.abs(G.rotvec_to_matrix(r) - Rotation.from_rotvec(r).as_matrix()).max() < 1e-14
    for v in (r[0], np.zeros(3), np.array([1e-9, 0, 0]), np.array([0, 0, math.pi - 1e-9])):
        assert np.abs(G.rotvec_to_matrix(v) - Rotation.from_rotvec(v).as_matrix()).max() < 1e-13
        assert np.abs(G.rotvec_to_matrix(G.matrix_to_rotvec(G.rotvec_to_matrix(v))) - G.rotvec_to_matrix(v)).max() < 1e-8


@pytest.mark.parametrize("scale", [1e-7, 0.3, 2.5])
def test_left_jacobian_gives_the_derivative_of_a_rotated_point(scale):
    for _ in range(5):
        r, q = RNG.normal(size=3) * scale, RNG.normal(size=3)
        num = np.zeros((3, 3))
        for i in range(3):
            h = np.zeros(3)
            h[i] = 1e-6
            num[:, i] = (G.rotvec_to_matrix(r + h) @ q - G.rotvec_to_matrix(r - h) @ q) / 2e-6
        ana = -G.skew(G.rotvec_to_matrix(r) @ q) @ G.left_jacobian(r)
        assert np.abs(num - ana).max() < 1e-8


def test_K_from_omega_inverts_omega_from_K_and_refuses_indefinite():
    K = K_matrix(1234.5, 1180.0, 500.2, 377.7, s=3.1)
    assert np.abs(G.K_from_omega(5.0 * omega_from_K(K)) - K).max() < 1e-7
    assert np.abs(G.K_from_omega(-5.0 * omega_from_K(K)) - K).max() < 1e-7  # either sign of the conic
    assert G.K_from_omega(np.diag([1.0, -1.0, 1.0])) is None


def test_sym_row_is_the_bilinear_form():
    a, b, om = RNG.normal(size=3), RNG.normal(size=3), RNG.normal(size=(3, 3))
    om = om + om.T
    w = np.array([om[0, 0], om[0, 1], om[0, 2], om[1, 1], om[1, 2], om[2, 2]])
    assert G.sym_row(a, b) @ w == pytest.approx(a @ om @ b, rel=1e-12)


@pytest.mark.parametrize("coplanar", [True, False])
def test_pose_from_points_is_exact_without_noise(coplanar):
    K = K_matrix(900.0, u0=320, v0=240)
    R = random_rotation(RNG)
    X = RNG.uniform(-1, 1, (8, 3))
    if coplanar:
        X[:, 2] = 0.0
    t = np.array([0.1, -0.2, 6.0]) - R @ X.mean(axis=0)
    uv = Camera(K, R, t).project(X)
    R2, t2 = G.pose_from_points(K, X, uv)
    assert np.abs(R2 - R).max() < 1e-9 and np.abs(t2 - t).max() < 1e-8


def _fd_jacobian(model, x, h=1e-6):
    J = np.zeros(model.points(x).shape + (len(x),))
    for i in range(len(x)):
        e = np.zeros(len(x))
        e[i] = h
        J[..., i] = (model.points(x + e) - model.points(x - e)) / (2 * h)
    return J


@pytest.mark.parametrize(
    "known",
    [
        {},
        {"angles_deg": {"ab": 90}},
        {"angles_deg": {"bc": 70, "ca": 100}, "ratios": {"c/a": 1.3}},
        {"lengths": {"b": 2.0}, "ratios": {"c/b": 0.5}},
    ],
)
@pytest.mark.parametrize("hand", [1.0, -1.0])
def test_box_model_corners_and_derivatives(known, hand):
    box = core.Parallelepiped(id="b", angles_deg=known.get("angles_deg", {}), lengths=known.get("lengths", {}), ratios=known.get("ratios", {}))
    m = shapes.BoxModel(box)
    lengths = {"a": 1.7, "b": 2.0, "c": 1.0 if "c/b" in known.get("ratios", {}) else 2.21}
    angles = {"ab": math.radians(80), "bc": math.radians(70), "ca": math.radians(100)}
    x = m.set_values(lengths, angles, hand)
    d = m.describe(x)
    for name, v in known.get("angles_deg", {}).items():
        assert d["angles_deg"][name] == pytest.approx(v)
    if "c/b" in known.get("ratios", {}):
        assert d["lengths"]["c"] / d["lengths"]["b"] == pytest.approx(0.5)
    P = m.points(x)
    a, b, c = P[4] - P[0], P[2] - P[0], P[1] - P[0]  # corners 100, 010, 001
    assert np.allclose([np.linalg.norm(a), np.linalg.norm(b), np.linalg.norm(c)], [d["lengths"][k] for k in "abc"])
    assert a[1] == a[2] == b[2] == 0 and c[2] > 0 and np.sign(b[1]) == hand  # the format's frame
    assert np.abs(_fd_jacobian(m, x) - m.jacobian(x)).max() < 1e-7


@pytest.mark.parametrize(
    "known",
    [
        dict(r=0.6),
        dict(r=0.6, angle_deg=90),
        dict(r=0.6, t=0.8),
        dict(r=0.6, t=0.8, angle_deg=75),
        dict(r=0.6, isosceles=True),
        dict(r=0.6, isosceles=True, t=0.8),
        dict(r=1.0, angle_deg=90, length=2.5),
    ],
)
def test_trapezium_model_corners_and_derivatives(known):
    tz = core.Trapezium(id="t", **known)
    m = shapes.TrapeziumModel(tz)
    x = m.set_values(2.5, 0.8, math.radians(75))
    P = m.points(x)
    assert np.allclose(P[3] - P[2], known["r"] * (P[1] - P[0]))  # X4 - X3 = r (X2 - X1)
    assert np.allclose(P[:, 1], 0) and P[2, 2] > 0  # the XZ plane, X3 on +Z
    if known.get("isosceles"):
        assert np.linalg.norm(P[2] - P[0]) == pytest.approx(np.linalg.norm(P[3] - P[1]))
    if "angle_deg" in known:
        assert m.describe(x)["invariants"]["angle_deg"] == pytest.approx(known["angle_deg"])
    if len(x):
        assert np.abs(_fd_jacobian(m, x) - m.jacobian(x)).max() < 1e-7


def test_box_edges_of_the_generator_agree_with_the_model():
    m = shapes.BoxModel(core.Parallelepiped(id="b"))
    lengths, angles = (1.2, 0.7, 2.0), (80.0, 65.0, 110.0)
    x = m.set_values(dict(zip("abc", lengths)), {k: math.radians(v) for k, v in zip(("ab", "bc", "ca"), angles)}, 1.0)
    P = m.points(x)
    assert np.allclose(np.array([P[4], P[2], P[1]]), box_edges(lengths, angles))
