"""The bundle adjustment's analytic Jacobian against central finite differences.

Every standard deviation is sigma^2 (J^T J)^-1 and every refinement step
follows J, so a wrong derivative of any block (intrinsics, photo pose, shape
pose, shape form) would give wrong std and slow or wrong convergence without
any other test noticing. The check runs over every shape kind and the
parameterisations their priors select, free and fixed intrinsics, one and
several photos and bodies, at a point off the solution (so no term vanishes
because a residual is zero).

Tolerance, from the arithmetic: a central difference with step h has a
truncation error h^2 |r'''| / 6 and a rounding error about eps |u| / h, with
|u| ~ 1e3 px (a projection) and eps ~ 1e-16: with h = 1e-6 (parameters are
scaled to order one) both are ~1e-7 px per unit, against entries of 1e0-1e4.
An entry must agree within 1e-6 of the largest entry of its column plus 1e-6:
a wrong term, a missing chain-rule factor or a swapped column is off by
orders of magnitude more.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from trapeze.core.io import RadialDistortion
from devkit import synthetic as syn
from trapeze.core.solving.solver import solve_full

H = 1e-6
RTOL, ATOL = 1e-6, 1e-6


def _cuboid(priors, K=None, **kw):
    return syn.box_scene(2, priors=priors, K=K, **kw)


def _parallelepiped_three_photos():
    sc = syn.Scene()
    sc.add_body("cam", syn.K_matrix(1000.0, u0=512, v0=384), (1024, 768), principal_point="center")
    sc.add_box("b", (1.0, 0.8, 0.6), angles_deg=(80.0, 75.0, 95.0), origin=(-0.5, -0.4, 0.0), known={})
    for j, az in enumerate((200.0, 250.0, 300.0)):
        R, t = syn.look_at(4.0 * np.array([math.cos(math.radians(az)), math.sin(math.radians(az)), 0.6]), (0, 0, 0.3))
        sc.add_photo(f"p{j}", "cam", R, t)
    return sc


def _ratio_and_length_box():
    sc = syn.box_scene(6, priors={"principal_point": None, "aspect": None},
                       K=syn.K_matrix(1050.0, 1120.0, 520.0, 380.0), n_photos=2)
    true = sc.shapes[0].params["lengths"]
    sc.shapes[0].known = {"angles_deg": {"ab": 90, "bc": 90, "ca": 90}, "ratios": {"b/a": true["b"] / true["a"]},
                          "lengths": {"c": true["c"]}}
    return sc


def _cohemline(priors):
    sc = syn.Scene()
    sc.add_body("cam", syn.K_matrix(1000.0, u0=530, v0=370), (1024, 768), **priors)
    sc.add_cohemline("ch", (1.2, 0.8, 0.7), angles_deg=(90, 90, 90), r1=0.6, r2=1.4, origin=(-0.6, -0.4, 0.0))
    for j, az in enumerate((215.0, 250.0, 290.0)):
        R, t = syn.look_at(4.0 * np.array([math.cos(math.radians(az)), math.sin(math.radians(az)), 0.5]), (0, 0, 0.3),
                           roll_deg=3.0 * j - 3)
        sc.add_photo(f"p{j}", "cam", R, t)
    return sc


def _trapezia(known_keys, priors, n_photos=3, isosceles=False):
    """Two trapezia on a facade; each knows the invariants in known_keys (true values)."""
    params = (dict(r=0.7, t=0.8, angle_deg=75.0), dict(r=1.0, t=0.6, angle_deg=90.0))
    if isosceles:  # |X1X3| = |X2X4|: cos(angle) = (1 - r) / (2 t)
        params = tuple(dict(p, angle_deg=math.degrees(math.acos((1 - p["r"]) / (2 * p["t"])))) for p in params)
    shapes = tuple((f"t{i}", p, dict({k: p[k] for k in known_keys}, **({"isosceles": True} if isosceles else {})))
                   for i, p in enumerate(params))
    return syn.facade_scene(4, n_photos=n_photos, shapes=shapes, priors=priors)


def _lines_on_two_boxes():
    """Lines of x, of an angle-free frame box's edge c, and of a second (movable, tilted) box's edge b, in
    three photos: every kind of direction a lines set has (an axis, an edge through form and pose, its own)."""
    sc = syn.lines_scene(5, counts={"x": 3, "c": 2, None: 2}, box=True, n_photos=3, priors={"principal_point": None},
                         K=syn.K_matrix(1000.0, u0=530, v0=370))
    sc.shapes[0].known = {"angles_deg": {"ab": 90}}
    a = math.radians(30.0)
    R = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    box2 = sc.add_box("box2", (0.6, 0.4, 0.3), angles_deg=(80.0, 90.0, 90.0), R=R, origin=(0.9, 0.4, 0.0))
    b = box2.points[2] - box2.points[0]  # corner 010 - 000: edge b
    b /= np.linalg.norm(b)
    rng = np.random.default_rng(3)
    segs = []
    while len(segs) < 2:
        c = rng.uniform(-1.2, 1.2, 3) + [0, 0, 0.5]
        if all(sc.segment_seen(p, c - 0.6 * b, c + 0.6 * b) for p in sc.photos):
            segs.append((c - 0.6 * b, c + 0.6 * b))
    sc.add_lines("edge_b2", {"shape": "box2", "edge": "b"}, segs)
    return sc


def _with_lens(scene, k1, k2, **priors):
    """The scene's photos taken through a radial distortion (k1, k2) that its body estimates (or knows)."""
    scene.bodies[0].lens = (k1, k2)
    scene.bodies[0].priors.update({"distortion": None}, **priors)
    return scene


SCENES = {
    "boxes through a barrel distortion, k1, k2 free, three photos": lambda: _with_lens(
        syn.box_scene(2, n_photos=3, n_boxes=2, priors={"principal_point": None}), -0.2, 0.05),
    "lines and boxes through a pincushion distortion, every intrinsic free": lambda: _with_lens(
        syn.lines_scene(5, counts={"x": 3, "c": 2, None: 2}, box=True, n_photos=3,
                        priors={"principal_point": None, "aspect": None, "skew": None},
                        K=syn.K_matrix(1000.0, u0=530, v0=370)), 0.1, -0.02),
    "lines through a known distortion": lambda: _with_lens(
        syn.lines_scene(3, counts={"x": 3, "y": 3, "z": 3}, priors={"principal_point": None},
                        K=syn.K_matrix(1000.0, u0=530, v0=370)), -0.25, 0.04,
        distortion=RadialDistortion(k1=-0.25, k2=0.04)),

    "lines of three axes, principal point free, one photo": lambda: syn.lines_scene(
        3, counts={"x": 3, "y": 3, "z": 3}, priors={"principal_point": None}, K=syn.K_matrix(1000.0, u0=530, v0=370)),
    "lines of two axes and a direction of their own, aspect free, two photos": lambda: syn.lines_scene(
        4, counts={"x": 3, "y": 3, None: 2}, n_photos=2, priors={"principal_point": "center", "aspect": None}),
    "lines along edges of two boxes, three photos": _lines_on_two_boxes,
    "cuboid, principal point free, one photo": lambda: _cuboid({"principal_point": None}),
    "cuboid, focal known, principal point centre": lambda: _cuboid(
        {"principal_point": "center", "focal_px": 1126.4}),
    "cuboids, skew and aspect free, three photos of one body": lambda: _cuboid(
        {"principal_point": None, "aspect": None, "skew": None}, n_photos=3, n_boxes=2),
    "cuboids, one body per photo": lambda: _cuboid({"principal_point": "center"}, n_photos=3, n_boxes=2,
                                                   shared_body=False),
    "parallelepiped, angles free, three photos": _parallelepiped_three_photos,
    "box with a known ratio and length, aspect free": _ratio_and_length_box,
    "cohemline, principal point free": lambda: _cohemline({"principal_point": None}),
    "cohemline, aspect free, principal point centre": lambda: _cohemline({"principal_point": "center", "aspect": None}),
    "trapezia, r known only (t and angle free), four photos": lambda: _trapezia(
        ["r"], {"principal_point": "center"}, n_photos=4),
    "trapezia, r and angle known, two photos": lambda: _trapezia(["r", "angle_deg"], {"principal_point": "center"},
                                                                 n_photos=2),
    "isosceles trapezia, r known, principal point free": lambda: _trapezia(["r"], {"principal_point": None},
                                                                           n_photos=4, isosceles=True),
    "rectangle of known aspect, five photos": lambda: syn.facade_scene(
        1, n_photos=5, shapes=(("rect", dict(r=1.0, t=0.7, angle_deg=90.0), {"r": 1.0, "angle_deg": 90.0, "t": 0.7}),),
        priors={"principal_point": None}),
}


def numeric_jacobian(bundle, x):
    J = np.empty((bundle.m, len(x)))
    for j in range(len(x)):
        xp, xm = x.copy(), x.copy()
        xp[j] += H
        xm[j] -= H
        J[:, j] = (bundle.residuals(xp) - bundle.residuals(xm)) / (2 * H)
    return J


@pytest.mark.parametrize("name", list(SCENES))
def test_the_analytic_jacobian_matches_finite_differences(name):
    project, _ = SCENES[name]().project(noise_px=0.3, rng=1)
    sol = solve_full(project, uncertainty=False)
    bundle = sol.bundle
    # Off the solution: a residual of zero would hide a wrong second-order term.
    x = sol.x + 1e-3 * np.random.default_rng(7).standard_normal(len(sol.x))
    J = bundle.jacobian(x, sparse=False)
    Jn = numeric_jacobian(bundle, x)
    assert J.shape == Jn.shape == (bundle.m, bundle.layout.n)
    scale = np.abs(Jn).max(axis=0)
    assert np.all(scale > 0), "a parameter no residual depends on"
    bad = np.abs(J - Jn) > RTOL * scale[None, :] + ATOL
    if bad.any():
        i, j = np.argwhere(bad)[0]
        pytest.fail(f"{bad.sum()} entries differ, first at row {i}, column {j}: {J[i, j]} vs {Jn[i, j]}")


def test_the_sparse_jacobian_equals_the_dense_one():
    project, _ = SCENES["cuboids, skew and aspect free, three photos of one body"]().project(noise_px=0.3, rng=2)
    sol = solve_full(project, uncertainty=False)
    x = sol.x + 1e-3
    dense = sol.bundle.jacobian(x, sparse=False)
    sparse = sol.bundle.jacobian(x, sparse=True).toarray()
    assert np.array_equal(dense, sparse)


def test_a_wrong_derivative_would_be_caught():
    """The check itself can fail: a 1e-4 relative error in one column is far outside the tolerance."""
    project, _ = SCENES["cuboid, principal point free, one photo"]().project(noise_px=0.3, rng=1)
    sol = solve_full(project, uncertainty=False)
    J = sol.bundle.jacobian(sol.x, sparse=False)
    Jn = numeric_jacobian(sol.bundle, sol.x)
    J[:, 0] *= 1 + 1e-4
    scale = np.abs(Jn).max(axis=0)
    assert (np.abs(J - Jn) > RTOL * scale[None, :] + ATOL).any()
