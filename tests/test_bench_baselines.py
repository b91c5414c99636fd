"""The benchmark baselines: normalised DLT, and fSpy's two-vanishing-point closed form.

Synthetic cameras and scenes are generated here from seeded numpy Generators
(small local helpers: the shared generator ``devkit/synthetic.py`` did not exist
when these were written). Camera model: x_cam = R X + t, [u, v, 1] ~ K x_cam.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench import baselines
from trapeze.core.base.errors import DegenerateInputError, TrapezeError

LABELS = [f"{i}{j}{k}" for i in (0, 1) for j in (0, 1) for k in (0, 1)]
SEVEN = [lab for lab in LABELS if lab != "111"]  # the corners a camera above the box sees
W, H = 1024, 768
K_PAPER = np.array([[1000.0, 0.0, 512.0], [0.0, 1000.0, 384.0], [0.0, 0.0, 1.0]])  # the paper's §3.1


# --------------------------------------------------------------------------- helpers


def look_at(centre, target, roll=0.0):
    """(R, t) of a camera at `centre` looking at `target`, world +Z up in the image."""
    z = np.asarray(target, float) - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # image down
    c, s = np.cos(roll), np.sin(roll)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.array([x, y, z])
    return R, -R @ centre


def project(K, R, t, X):
    x = (K @ (R @ np.asarray(X, float).T + t[:, None])).T
    assert np.all(x[:, 2] > 0), "a synthetic point is behind the camera"
    return x[:, :2] / x[:, 2:3]


def random_camera(rng):
    """A general K (skew, aspect, off-centre principal point) and a pose looking
    at the unit cube around the origin from 4-8 units away."""
    f = rng.uniform(800, 1600)
    K = np.array(
        [
            [f, rng.uniform(-5, 5), rng.uniform(400, 600)],
            [0.0, f * rng.uniform(0.9, 1.1), rng.uniform(300, 450)],
            [0.0, 0.0, 1.0],
        ]
    )
    d = rng.normal(size=3)
    centre = rng.uniform(4, 8) * d / np.linalg.norm(d)
    R, t = look_at(centre, rng.uniform(-0.2, 0.2, 3), roll=rng.uniform(-0.5, 0.5))
    return K, R, t


def rel(a, b):
    return np.linalg.norm(np.asarray(a) - b) / np.linalg.norm(b)


def rotation_error_deg(Ra, Rb):
    c = (np.trace(Ra @ Rb.T) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def paper_scene(rng, L=(2.0, 1.5, 1.2)):
    """The paper's simulation: two right trapezia on each of two adjacent faces
    (j = 0 and i = 0) of a box, 16 vertices in all."""
    L = np.asarray(L)
    pts = []
    for face in range(2):
        for _ in range(2):
            u0, u1 = rng.uniform(0.05, 0.4), rng.uniform(0.6, 0.95)
            w0, w1 = rng.uniform(0.05, 0.4), rng.uniform(0.6, 0.95)
            ub = rng.uniform(u0 + 0.1, u1)  # X1 X2 on w0, X3 X4 on w1, X1 X3 perpendicular
            for s, h in ((u0, w0), (u1, w0), (u0, w1), (ub, w1)):
                pts.append([s * L[0], 0.0, h * L[2]] if face == 0 else [0.0, s * L[1], h * L[2]])
    return np.array(pts)


PAPER_POSE = look_at(np.array([1 + 6 * np.cos(np.radians(225)), 0.75 + 6 * np.sin(np.radians(225)), 3.0]),
                     [0.5, 0.5, 0.6])


def box_points(labels, a=(2.0, 0, 0), b=(0, 1.5, 0), c=(0, 0, 1.2), origin=(0, 0, 0)):
    a, b, c, o = (np.asarray(v, float) for v in (a, b, c, origin))
    return np.array([o + int(lab[0]) * a + int(lab[1]) * b + int(lab[2]) * c for lab in labels])


def box_marks(K, R, t, labels=LABELS, **edges):
    return dict(zip(labels, project(K, R, t, box_points(labels, **edges))))


BOX_L = np.array([2.0, 1.5, 1.2])
# Looking down at the box from the -x -y side: both a and b vanishing points finite.
BOX_POSE = look_at(np.array([1 + 7 * np.cos(np.radians(235)), 0.75 + 7 * np.sin(np.radians(235)), 4.0]), BOX_L / 2)


def noisy(rng, uv, sigma):
    return uv + rng.normal(0.0, sigma, np.shape(uv))


def numeric_jacobian(fun, x0, h=1e-4):
    x0 = np.asarray(x0, float).ravel()
    cols = []
    for i in range(x0.size):
        e = np.zeros_like(x0)
        e[i] = h
        cols.append((fun(x0 + e) - fun(x0 - e)) / (2 * h))
    return np.array(cols)


# --------------------------------------------------------------------------- DLT: exact


@pytest.mark.parametrize("seed", range(6))
def test_dlt_recovers_a_general_camera_exactly(seed):
    rng = np.random.default_rng(seed)
    K, R, t = random_camera(rng)
    X = rng.uniform(-1, 1, (int(rng.integers(6, 40)), 3))
    K2, R2, t2 = baselines.dlt_calibrate(X, project(K, R, t, X))
    assert rel(K2, K) < 1e-6
    assert np.abs(R2 - R).max() < 1e-6
    assert rel(t2, t) < 1e-6
    assert np.linalg.det(R2) == pytest.approx(1.0, abs=1e-12)
    assert K2[2, 2] == 1.0 and np.all(np.diag(K2) > 0)
    assert np.allclose(np.tril(K2, -1), 0.0)


def test_dlt_on_the_papers_sixteen_vertices_is_exact_without_noise():
    rng = np.random.default_rng(10)
    X = paper_scene(rng)
    R, t = PAPER_POSE
    K2, R2, t2 = baselines.dlt_calibrate(X, project(K_PAPER, R, t, X))
    assert rel(K2, K_PAPER) < 1e-6 and np.abs(R2 - R).max() < 1e-6 and rel(t2, t) < 1e-6


def test_dlt_is_unaffected_by_world_units_and_offset():
    """Normalisation: coordinates in millimetres, far from the origin, give the
    same camera (t in the same units)."""
    rng = np.random.default_rng(11)
    K, R, t = random_camera(rng)
    X = rng.uniform(-1, 1, (12, 3))
    uv = project(K, R, t, X)
    offset = np.array([5.0e3, -2.0e3, 7.0e3])
    Xmm = 1000.0 * X + offset  # X = (Xmm - offset) / 1000
    K2, R2, t2 = baselines.dlt_calibrate(Xmm, uv)
    assert rel(K2, K) < 1e-6 and np.abs(R2 - R).max() < 1e-6
    assert rel(t2, 1000.0 * t - R @ offset) < 1e-6


def test_dlt_with_noise_is_invariant_to_similarities_of_both_point_sets():
    """The point of normalising (H&Z §4.4.4): with noisy data the result does not
    depend on the units or origin of the world or of the image coordinates."""
    rng = np.random.default_rng(13)
    X = paper_scene(rng)
    R, t = PAPER_POSE
    uv = noisy(rng, project(K_PAPER, R, t, X), 1.0)
    K1, R1, t1 = baselines.dlt_calibrate(X, uv)
    assert rel(K1, K_PAPER) > 1e-4  # the noise matters...
    offset = np.array([300.0, -200.0, 50.0])
    K2, R2, t2 = baselines.dlt_calibrate(250.0 * X + offset, uv)
    assert rel(K2, K1) < 1e-9 and np.abs(R2 - R1).max() < 1e-9  # ...but not the world's units
    assert rel(t2, 250.0 * t1 - R1 @ offset) < 1e-9
    S = np.array([[0.01, 0.0, -3.0], [0.0, 0.01, 7.0], [0.0, 0.0, 1.0]])  # pixels -> other image units
    K3, R3, _ = baselines.dlt_calibrate(X, 0.01 * uv + [-3.0, 7.0])
    assert rel(np.linalg.solve(S, K3), K1) < 1e-9 and np.abs(R3 - R1).max() < 1e-9


def test_dlt_puts_the_points_in_front_of_the_camera():
    rng = np.random.default_rng(12)
    for _ in range(5):
        K, R, t = random_camera(rng)
        X = rng.uniform(-1, 1, (10, 3))
        _, R2, t2 = baselines.dlt_calibrate(X, project(K, R, t, X))
        assert np.all((R2 @ X.T).T[:, 2] + t2[2] > 0)


# --------------------------------------------------------------------------- DLT: noise


def _dlt_focal_errors(rng, sigma, trials):
    R, t = PAPER_POSE
    errs = []
    for _ in range(trials):
        X = paper_scene(rng)
        K2, _, _ = baselines.dlt_calibrate(X, noisy(rng, project(K_PAPER, R, t, X), sigma))
        errs.append(K2[0, 0] / K_PAPER[0, 0] - 1.0)
    return np.array(errs)


def test_dlt_error_under_noise_on_the_papers_setting():
    """0.5 px on the 16 vertices: the median relative focal error is about 2 %
    (math-notes: "stayed under 2 %"), and it grows linearly with the noise."""
    rng = np.random.default_rng(20)
    e05 = _dlt_focal_errors(rng, 0.5, 200)
    e10 = _dlt_focal_errors(rng, 1.0, 200)
    med05 = np.median(np.abs(e05))
    assert 0.005 < med05 < 0.03
    ratio = np.sqrt(np.mean(e10**2) / np.mean(e05**2))
    assert 1.6 < ratio < 2.8


def test_dlt_spread_matches_first_order_error_propagation():
    """At small noise the observed spread of fu equals sigma * |d fu / d uv|."""
    rng = np.random.default_rng(21)
    X = paper_scene(rng)
    R, t = PAPER_POSE
    uv = project(K_PAPER, R, t, X)
    J = numeric_jacobian(lambda p: np.array([baselines.dlt_calibrate(X, p.reshape(-1, 2))[0][0, 0]]), uv)
    sigma = 0.1
    predicted = sigma * np.linalg.norm(J)
    fs = np.array([baselines.dlt_calibrate(X, noisy(rng, uv, sigma))[0][0, 0] for _ in range(400)])
    observed = np.sqrt(np.mean((fs - K_PAPER[0, 0]) ** 2))
    assert 0.85 < observed / predicted < 1.18


def test_dlt_one_bad_point_leaves_a_large_residual():
    """Negative control: a point moved by 40 px cannot be fitted away."""
    rng = np.random.default_rng(22)
    K, R, t = random_camera(rng)
    X = rng.uniform(-1, 1, (12, 3))
    uv = project(K, R, t, X)
    uv[3] += [40.0, -25.0]
    K2, R2, t2 = baselines.dlt_calibrate(X, uv)
    res = np.linalg.norm(project(K2, R2, t2, X) - uv, axis=1)
    assert res.max() > 5.0


# --------------------------------------------------------------------------- DLT: bad input


def test_dlt_needs_six_points():
    rng = np.random.default_rng(30)
    K, R, t = random_camera(rng)
    X = rng.uniform(-1, 1, (5, 3))
    with pytest.raises(DegenerateInputError, match="at least 6 points"):
        baselines.dlt_calibrate(X, project(K, R, t, X))


@pytest.mark.parametrize("flatten", ["plane", "tilted plane", "line", "nearly plane"])
def test_dlt_refuses_coplanar_points(flatten):
    rng = np.random.default_rng(31)
    K, R, t = random_camera(rng)
    X = rng.uniform(-1, 1, (20, 3))
    if flatten == "plane":
        X[:, 2] = 0.3
    elif flatten == "tilted plane":
        n = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
        X -= np.outer(X @ n - 0.2, n)
    elif flatten == "line":
        X = np.outer(rng.uniform(-1, 1, 20), [0.3, 0.5, -0.2])
    else:
        X[:, 2] = 0.3 + 1e-9 * rng.normal(size=20)
    with pytest.raises(DegenerateInputError, match="one plane"):
        baselines.dlt_calibrate(X, project(K, R, t, X))


def test_dlt_accepts_two_planes():
    """The positive twin of the coplanarity check: two faces of a box are fine."""
    rng = np.random.default_rng(32)
    X = paper_scene(rng)
    R, t = PAPER_POSE
    K2, _, _ = baselines.dlt_calibrate(X, project(K_PAPER, R, t, X))
    assert rel(K2, K_PAPER) < 1e-6


def test_dlt_refuses_non_finite_and_malformed_input():
    rng = np.random.default_rng(33)
    K, R, t = random_camera(rng)
    X = rng.uniform(-1, 1, (8, 3))
    uv = project(K, R, t, X)
    bad = uv.copy()
    bad[4, 1] = np.nan
    with pytest.raises(DegenerateInputError, match=r"uv\[4\]"):
        baselines.dlt_calibrate(X, bad)
    Xbad = X.copy()
    Xbad[2, 0] = np.inf
    with pytest.raises(DegenerateInputError, match=r"X_world\[2\]"):
        baselines.dlt_calibrate(Xbad, uv)
    with pytest.raises(ValueError):
        baselines.dlt_calibrate(X[:, :2], uv)
    with pytest.raises(ValueError):
        baselines.dlt_calibrate(X, uv[:-1])


def test_baseline_errors_are_trapeze_errors():
    """Front ends show TrapezeErrors as one line; the baselines use the same type."""
    assert issubclass(DegenerateInputError, TrapezeError)


# --------------------------------------------------------------------------- two vanishing points: exact


@pytest.mark.parametrize("labels", [LABELS, SEVEN, ["000", "100", "010", "110", "001", "101"]])
def test_two_vp_from_box_is_exact_for_a_cuboid(labels):
    R, t = BOX_POSE
    marks = box_marks(K_PAPER, R, t, labels, a=(BOX_L[0], 0, 0), b=(0, BOX_L[1], 0), c=(0, 0, BOX_L[2]))
    K2, R2 = baselines.two_vp_from_box(marks, (W, H))
    assert rel(K2, K_PAPER) < 1e-6
    assert np.abs(R2 - R).max() < 1e-6


@pytest.mark.parametrize("seed", range(5))
def test_two_vp_calibrate_exact_for_random_views(seed):
    """Vanishing points K r1, K r2 of two orthogonal world axes give f and R back."""
    rng = np.random.default_rng(40 + seed)
    f = rng.uniform(500, 3000)
    K = np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1.0]])
    az, el = np.radians(rng.uniform(20, 70)), np.radians(rng.uniform(15, 45))
    centre = 8 * np.array([-np.cos(el) * np.cos(az), -np.cos(el) * np.sin(az), np.sin(el)])
    R, _ = look_at(centre, [0, 0, 0], roll=rng.uniform(-0.3, 0.3))
    vp1, vp2 = K @ R[:, 0], K @ R[:, 1]
    # (2,) pixels and (3,) homogeneous give the same answer
    K2, R2 = baselines.two_vp_calibrate(vp1[:2] / vp1[2], vp2[:2] / vp2[2], (W, H))
    K3, R3 = baselines.two_vp_calibrate(-2.0 * vp1, 3.0 * vp2, (W, H))
    assert rel(K2, K) < 1e-6 and rel(K3, K) < 1e-6
    # X, Y point into the scene: the world axes whose rays have z > 0
    expect = R * np.sign([R[2, 0], R[2, 1], 1.0])
    expect[:, 2] = np.cross(expect[:, 0], expect[:, 1])
    assert np.abs(R2 - expect).max() < 1e-6 and np.abs(R3 - expect).max() < 1e-6


def test_box_vanishing_points_are_the_images_of_the_edge_directions():
    R, t = BOX_POSE
    marks = box_marks(K_PAPER, R, t, SEVEN, a=(BOX_L[0], 0, 0), b=(0, BOX_L[1], 0), c=(0, 0, BOX_L[2]))
    vpa, vpb = baselines.box_vanishing_points(marks, (W, H))
    for vp, axis in ((vpa, 0), (vpb, 1)):
        true = K_PAPER @ R[:, axis]
        assert np.abs(vp[:2] - true[:2] / true[2]).max() < 1e-6 * np.linalg.norm(true[:2] / true[2])
        assert vp[2] == 1.0


@pytest.mark.parametrize(
    "a, b, c",
    [
        ((2.0, 0, 0), (0, 1.5, 0), (0, 0, 1.2)),  # right-handed (the usual labelling)
        ((2.0, 0, 0), (0, 1.5, 0), (0, 0, -1.2)),  # c below: left-handed labels
        ((-2.0, 0, 0), (0, 1.5, 0), (0, 0, 1.2)),  # a pointing the other way
        ((2.0, 0, 0), (0, -1.5, 0), (0, 0, 1.2)),  # b towards the camera: left-handed
        ((-2.0, 0, 0), (0, -1.5, 0), (0, 0, 1.2)),  # a and b towards the camera
        ((0, 1.5, 0), (2.0, 0, 0), (0, 0, 1.2)),  # a and b swapped: left-handed
        ((0, 0, 1.2), (2.0, 0, 0), (0, 1.5, 0)),  # a up
    ],
)
def test_two_vp_from_box_follows_the_box_frame_of_the_contract(a, b, c):
    """World +X along a (000 -> 100), ab face in XY, c on the +Z side."""
    R, t = BOX_POSE
    origin = np.array([1.0, 0.75, 0.6]) - (np.array(a) + np.array(b) + np.array(c)) / 2  # same box, other labels
    marks = box_marks(K_PAPER, R, t, LABELS, a=a, b=b, c=c, origin=origin)
    K2, R2 = baselines.two_vp_from_box(marks, (W, H))
    ah, bh = np.array(a) / np.linalg.norm(a), np.array(b) / np.linalg.norm(b)
    z = np.cross(ah, bh)
    y = bh if np.dot(z, c) > 0 else -bh
    frame = np.column_stack([ah, y, np.cross(ah, y)])  # box axes in world coordinates
    assert rel(K2, K_PAPER) < 1e-6
    assert np.abs(R2 - R @ frame).max() < 1e-6
    assert np.linalg.det(R2) == pytest.approx(1.0)


@pytest.mark.parametrize("b", [(0, 1.5, 0), (0, -1.5, 0)])
def test_two_vp_from_one_face_takes_y_along_b(b):
    """With no edge along c marked, the frame is (a, b, a x b)."""
    R, t = BOX_POSE
    marks = box_marks(K_PAPER, R, t, ["000", "100", "110", "010"], a=(2.0, 0, 0), b=b, origin=(0, 0.75, 0))
    K2, R2 = baselines.two_vp_from_box(marks, (W, H))
    bh = np.array(b) / np.linalg.norm(b)
    frame = np.column_stack([[1.0, 0, 0], bh, np.cross([1.0, 0, 0], bh)])
    assert rel(K2, K_PAPER) < 1e-6
    assert np.abs(R2 - R @ frame).max() < 1e-6


# --------------------------------------------------------------------------- two vanishing points: noise


def _two_vp_errors(rng, sigma, trials):
    R, t = BOX_POSE
    clean = box_marks(K_PAPER, R, t, SEVEN, a=(BOX_L[0], 0, 0), b=(0, BOX_L[1], 0), c=(0, 0, BOX_L[2]))
    ef, er = [], []
    for _ in range(trials):
        K2, R2 = baselines.two_vp_from_box({k: noisy(rng, v, sigma) for k, v in clean.items()}, (W, H))
        ef.append(K2[0, 0] / K_PAPER[0, 0] - 1.0)
        er.append(rotation_error_deg(R2, R))
    return np.array(ef), np.array(er)


def test_two_vp_error_under_noise():
    """Seven corners at 0.5 px: median focal error about 2 %, rotation within a
    degree or so; twice the noise, about twice the error."""
    rng = np.random.default_rng(50)
    f05, r05 = _two_vp_errors(rng, 0.5, 300)
    f10, r10 = _two_vp_errors(rng, 1.0, 300)
    assert 0.008 < np.median(np.abs(f05)) < 0.04
    assert 0.2 < np.sqrt(np.mean(r05**2)) < 2.0
    assert 1.6 < np.sqrt(np.mean(f10**2) / np.mean(f05**2)) < 2.8
    assert 1.5 < np.sqrt(np.mean(r10**2) / np.mean(r05**2)) < 2.6


def test_two_vp_spread_matches_first_order_error_propagation():
    rng = np.random.default_rng(51)
    R, t = BOX_POSE
    clean = box_marks(K_PAPER, R, t, SEVEN, a=(BOX_L[0], 0, 0), b=(0, BOX_L[1], 0), c=(0, 0, BOX_L[2]))
    uv = np.array([clean[k] for k in SEVEN])

    def focal(p):
        return np.array([baselines.two_vp_from_box(dict(zip(SEVEN, p.reshape(-1, 2))), (W, H))[0][0, 0]])

    sigma = 0.1
    predicted = sigma * np.linalg.norm(numeric_jacobian(focal, uv))
    fs = np.array([focal(noisy(rng, uv, sigma))[0] for _ in range(400)])
    observed = np.sqrt(np.mean((fs - K_PAPER[0, 0]) ** 2))
    assert 0.85 < observed / predicted < 1.18


def test_two_vp_is_biased_when_the_principal_point_is_off_centre():
    """Negative control for the model assumption: with the true principal point
    60 px off the centre, the closed form cannot be exact."""
    R, t = BOX_POSE
    K = K_PAPER.copy()
    K[0, 2] += 60.0
    marks = box_marks(K, R, t, SEVEN, a=(BOX_L[0], 0, 0), b=(0, BOX_L[1], 0), c=(0, 0, BOX_L[2]))
    K2, _ = baselines.two_vp_from_box(marks, (W, H))
    assert K2[0, 2] == W / 2
    assert abs(K2[0, 0] / K[0, 0] - 1.0) > 1e-3


# --------------------------------------------------------------------------- two vanishing points: bad input


def test_two_vp_refuses_vanishing_points_on_the_same_side():
    with pytest.raises(DegenerateInputError, match="same side"):
        baselines.two_vp_calibrate([900.0, 400.0], [1500.0, 300.0], (W, H))
    with pytest.raises(DegenerateInputError, match="same side"):  # one on the principal point: f = 0
        baselines.two_vp_calibrate([W / 2, H / 2], [1500.0, 300.0], (W, H))


def test_two_vp_refuses_vanishing_points_at_infinity():
    with pytest.raises(DegenerateInputError, match="infinity.*head-on"):
        baselines.two_vp_calibrate([1.0, 0.2, 0.0], [100.0, 300.0], (W, H))
    with pytest.raises(DegenerateInputError, match="infinity"):
        baselines.two_vp_calibrate([np.inf, 300.0], [100.0, 300.0], (W, H))
    with pytest.raises(DegenerateInputError, match="infinity"):
        baselines.two_vp_calibrate([1e15, 300.0], [100.0, 300.0], (W, H))


def test_two_vp_from_box_refuses_a_face_seen_head_on():
    """Camera looking along b: the edges along a are parallel in the image."""
    centre = np.array([1.0, -7.0, 3.0])
    R, t = look_at(centre, [1.0, 0.75, 0.6])  # the view direction has no x component: a ⟂ optical axis
    marks = box_marks(K_PAPER, R, t, SEVEN, a=(BOX_L[0], 0, 0), b=(0, BOX_L[1], 0), c=(0, 0, BOX_L[2]))
    with pytest.raises(DegenerateInputError, match="along a .*parallel.*head-on"):
        baselines.two_vp_from_box(marks, (W, H))


def test_two_vp_from_box_needs_two_edges_per_direction():
    R, t = BOX_POSE
    marks = box_marks(K_PAPER, R, t, ["000", "100", "010", "001", "011"])  # one a edge only
    with pytest.raises(DegenerateInputError, match="fewer than two edges along a"):
        baselines.two_vp_from_box(marks, (W, H))
    marks = box_marks(K_PAPER, R, t, ["000", "100", "001", "101", "010"])  # one b edge only
    with pytest.raises(DegenerateInputError, match="fewer than two edges along b"):
        baselines.two_vp_from_box(marks, (W, H))


def test_two_vp_from_box_refuses_coincident_and_non_finite_marks():
    R, t = BOX_POSE
    marks = box_marks(K_PAPER, R, t, SEVEN)
    same = dict(marks, **{"100": marks["000"].copy()})
    with pytest.raises(DegenerateInputError, match="same point"):
        baselines.two_vp_from_box(same, (W, H))
    nan = dict(marks, **{"110": np.array([np.nan, 3.0])})
    with pytest.raises(DegenerateInputError, match="110"):
        baselines.two_vp_from_box(nan, (W, H))
