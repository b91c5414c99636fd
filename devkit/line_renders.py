"""Synthetic photos with known cameras for the line detector: filled polygons (a building corner, its windows,
paving) projected through K [R | t], anti-aliased by supersampling; and random-direction clutter."""

from __future__ import annotations

import numpy as np

SUPER = 4


def camera(f=700.0, pp=(330.0, 236.0), eye=(14.0, 11.0, 1.6), target=(0.0, 0.0, 3.5)):
    """K, R (camera <- world, OpenCV axes: x right, y down, z forward), t; world z up."""
    K = np.array([[f, 0, pp[0]], [0, f, pp[1]], [0, 0, 1.0]])
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.array([x, y, z])
    return K, R, -R @ eye


def _rect(origin, u, v, a0, a1, b0, b1):
    o, u, v = map(np.asarray, (origin, u, v))
    return [o + a * u + b * v for a, b in ((a0, b0), (a1, b0), (a1, b1), (a0, b1))]


def scene():
    """[(grey value, 3D polygon)] painted in order: ground, paving stripes, two walls, windows."""
    X, Y, Z = np.eye(3)
    polys = [(90.0, _rect([0, 0, 0], X, Y, 0, 13, 0, 13))]
    for k in range(1, 6):
        polys.append((60.0, _rect([0, 0, 0], X, Y, 0, 13, 2.2 * k, 2.2 * k + 0.25)))
        polys.append((60.0, _rect([0, 0, 0], X, Y, 2.2 * k, 2.2 * k + 0.25, 0, 13)))
    polys.append((170.0, _rect([0, 0, 0], Y, Z, 0, 10, 0, 8)))  # wall x = 0
    polys.append((200.0, _rect([0, 0, 0], X, Z, 0, 10, 0, 8)))  # wall y = 0
    for i in range(4):
        for j in range(3):
            polys.append((40.0, _rect([0, 0, 0], Y, Z, 1 + 2.2 * i, 2.4 + 2.2 * i, 1 + 2.4 * j, 2.6 + 2.4 * j)))
            polys.append((30.0, _rect([0, 0, 0], X, Z, 1 + 2.2 * i, 2.4 + 2.2 * i, 1 + 2.4 * j, 2.6 + 2.4 * j)))
    return polys


def _fill(acc, poly_px, value):
    """Paint a convex polygon (pixels) into the supersampled canvas `acc` (painter's algorithm)."""
    H, W = acc.shape
    P = np.asarray(poly_px) * SUPER
    j0, i0 = np.floor(P.min(0)).astype(int)
    j1, i1 = np.ceil(P.max(0)).astype(int)
    i0, j0, i1, j1 = max(i0, 0), max(j0, 0), min(i1, H), min(j1, W)
    if i0 >= i1 or j0 >= j1:
        return
    ii, jj = np.mgrid[i0:i1, j0:j1]
    x, y = jj + 0.5, ii + 0.5
    inside = np.ones(x.shape, bool)
    sign = np.sign(np.cross(P[1] - P[0], P[2] - P[1]))
    for a, b in zip(P, np.roll(P, -1, axis=0)):
        inside &= sign * ((b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])) >= 0
    acc[i0:i1, j0:j1][inside] = value


def render(K, R, t, size=(640, 480), clutter=0, seed=0, noise=0.0):
    """The scene through K [R | t] as a uint8 grey image (H, W); `clutter` random dark bars (each two
    edges in a random direction); `noise`: Gaussian grey-level noise std."""
    W, H = size
    acc = np.full((H * SUPER, W * SUPER), 150.0)
    for value, poly in scene():
        Xc = (R @ np.asarray(poly).T).T + t
        if np.any(Xc[:, 2] <= 0.1):
            continue
        uv = (K @ Xc.T).T
        _fill(acc, uv[:, :2] / uv[:, 2:3], value)
    rng = np.random.default_rng(seed)
    for _ in range(clutter):
        c = rng.uniform([0, 0], [W, H])
        a = rng.uniform(0, np.pi)
        d, n = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
        L, w = rng.uniform(25, 70), rng.uniform(2.5, 5)
        _fill(acc, [c - d * L / 2 - n * w / 2, c + d * L / 2 - n * w / 2, c + d * L / 2 + n * w / 2,
                    c - d * L / 2 + n * w / 2], rng.uniform(0, 255))
    img = acc.reshape(H, SUPER, W, SUPER).mean(axis=(1, 3))
    if noise:
        img = img + rng.normal(0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def step_image(size=(200, 160), line=((20.3, 10.0), (180.7, 150.2)), lo=60.0, hi=190.0, blur=0.0):
    """A straight step edge through `line` (pixels), anti-aliased: left of it `lo`, right `hi`."""
    W, H = size
    a, b = np.asarray(line[0]), np.asarray(line[1])
    ii, jj = np.mgrid[0:H * SUPER, 0:W * SUPER]
    x, y = (jj + 0.5) / SUPER, (ii + 0.5) / SUPER
    side = (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]) > 0
    img = np.where(side, hi, lo).reshape(H, SUPER, W, SUPER).mean(axis=(1, 3))
    return img


def render_through_lens(K, R, t, k1, k2, size=(640, 480), margin=48, **kw):
    """The scene as `render` draws it, seen through the radial lens k1, k2 (trapeze.core's model): a pinhole
    render `margin` px wider on every side (the lens's undistorted view reaches past the photo), sampled at
    each photo pixel's undistorted position (cubic spline)."""
    from scipy.ndimage import map_coordinates

    from trapeze.core.camera.distortion import undistort_pixels

    W, H = size
    Kw = np.array(K, float)
    Kw[:2, 2] += margin
    wide = render(Kw, R, t, (W + 2 * margin, H + 2 * margin), **kw).astype(float)
    jj, ii = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    uv = undistort_pixels(np.column_stack([jj.ravel(), ii.ravel()]), np.asarray(K, float), k1, k2) + margin
    img = map_coordinates(wide, [uv[:, 1] - 0.5, uv[:, 0] - 0.5], order=3, mode="nearest").reshape(H, W)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)
