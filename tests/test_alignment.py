"""core.image.alignment: the photo's shift against a render, per textured tile, blind to gain and offset.

Ground truth: a smooth random texture (features of a few pixels, values in 0..1) is the "render"; the
"photo" is that texture moved by a known sub-pixel shift (scipy.ndimage.shift, cubic splines) or a known
displacement field, with another gain and offset and Gaussian noise. The bound of each tile's error is its
Cramér-Rao bound, ``noise / (gain * sqrt(sum over the tile of the weaker direction's squared gradient))``
(Lucas-Kanade reaches it), times 5, plus the cubic interpolation's own error (measured below without
noise: under 0.01 px for this texture).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from trapeze.core.image import alignment as al

NOISE = 0.01
GAIN, OFFSET = 0.7, 0.12
INTERPOLATION_PX = 0.01


def _texture(shape=(240, 320), seed=1):
    rng = np.random.default_rng(seed)
    t = ndimage.gaussian_filter(rng.normal(size=shape), 2.0)
    return (t - t.min()) / (t.max() - t.min())


def _crb(texture, tile=al.TILE_PX):
    """The largest per-tile Cramér-Rao bound (px) of a shift of `texture` seen with NOISE at GAIN."""
    gy, gx = np.gradient(texture)
    H, W = texture.shape
    worst = 0.0
    for y in range(0, H - tile, tile):
        for x in range(0, W - tile, tile):
            sl = np.s_[y:y + tile, x:x + tile]
            J = np.array([[np.sum(gx[sl] ** 2), np.sum(gx[sl] * gy[sl])], [np.sum(gx[sl] * gy[sl]), np.sum(gy[sl] ** 2)]])
            worst = max(worst, NOISE / (GAIN * np.sqrt(np.linalg.eigvalsh(J)[0])))
    return worst


def _mask(shape, border=10):
    m = np.zeros(shape, bool)
    m[border:-border, border:-border] = True
    return m


@pytest.mark.parametrize("shift_uv", [(0.0, 0.0), (0.3, -0.7), (1.25, 2.6), (-3.4, 0.45)])
def test_a_known_subpixel_shift_is_measured_despite_gain_offset_and_noise(shift_uv):
    tex = _texture()
    rng = np.random.default_rng(7)
    du, dv = shift_uv
    photo = GAIN * ndimage.shift(tex, (dv, du), order=3, mode="reflect") + OFFSET + rng.normal(0, NOISE, tex.shape)
    a = al.measure_alignment(tex, photo, _mask(tex.shape))
    assert a.tiles >= 60  # nearly every tile of this texture counts (88 fit inside the mask)
    bound = 5 * _crb(tex) + INTERPOLATION_PX
    err = np.abs(a.shifts - [du, dv]).max()
    assert err < bound, (err, bound)
    assert a.median_px == pytest.approx(np.hypot(du, dv), abs=bound)
    assert np.all(a.correlation > 0.95)


def test_without_noise_the_shift_is_exact_to_the_interpolation():
    tex = _texture()
    photo = GAIN * ndimage.shift(tex, (0.37, -1.61), order=3, mode="reflect") + OFFSET
    a = al.measure_alignment(tex, photo, _mask(tex.shape))
    assert np.abs(a.shifts - [-1.61, 0.37]).max() < INTERPOLATION_PX


def test_a_known_displacement_field_is_measured_at_each_tile_centre():
    """A smooth field (a constant, a linear part and a sine: up to 2.5 px): each tile reports the field at
    its centre. Over a tile the field varies by at most 0.8 px; its curvature moves a tile's mean away from
    the centre value by (2 pi / 200)^2 * 1.0 * 12^2 / 6 = 0.02 px at most, added to the bound."""
    tex = _texture((300, 400), seed=3)
    H, W = tex.shape
    v, u = np.mgrid[0:H, 0:W] + 0.5

    def field(u, v):
        du = 0.4 + 0.004 * (u - 200) + 1.0 * np.sin(2 * np.pi * v / 200)
        dv = -0.6 + 0.003 * (v - 150) + 1.0 * np.cos(2 * np.pi * u / 200)
        return du, dv

    # photo(x) = texture(x - d(x)): content found at x + d relative to the texture (to first order in the field's gradient)
    du, dv = field(u, v)
    rng = np.random.default_rng(11)
    photo = ndimage.map_coordinates(tex, [v - 0.5 - dv, u - 0.5 - du], order=3, mode="reflect")
    photo = GAIN * photo + OFFSET + rng.normal(0, NOISE, tex.shape)
    a = al.measure_alignment(tex, photo, _mask(tex.shape, 8))
    assert a.tiles >= 100
    # the tile sits at x0 in the render; its content is at x0 + d(x0 + d) in the photo: solve the fixed point
    x = a.centres.copy()
    for _ in range(20):
        x = a.centres + np.stack(field(x[:, 0], x[:, 1]), axis=1)
    truth = x - a.centres
    bound = 5 * _crb(tex) + INTERPOLATION_PX + 0.02 + 0.02  # + curvature, + the field's gradient across a tile
    err = np.abs(a.shifts - truth).max()
    assert err < bound, (err, bound)
    assert a.p95_px > 1.5  # the field is large: the summary shows it


def test_flat_areas_edges_and_tiles_outside_the_mask_are_not_measured():
    tex = _texture()
    flat = np.full_like(tex, 0.5)
    a = al.measure_alignment(flat, flat, np.ones(tex.shape, bool))
    assert a.tiles == 0 and np.isnan(a.median_px)
    # a bare vertical edge: texture in one direction only (the aperture problem)
    edge = np.zeros_like(tex)
    edge[:, 160:] = 1.0
    edge = ndimage.gaussian_filter(edge, 1.0)
    assert al.measure_alignment(edge, edge, np.ones(tex.shape, bool)).tiles == 0
    # the edge over faint texture (gradients about 0.01 per pixel: above MIN_GRADIENT, so the tiles away
    # from the edge are measured) is still an edge where it crosses a tile: those tiles are dropped
    faint = 0.3 * (_texture(seed=5) - 0.5)
    a = al.measure_alignment(edge + faint, edge + faint, np.ones(tex.shape, bool))
    assert a.tiles > 20
    assert np.all(np.abs(a.centres[:, 0] - 160) > al.TILE_PX / 2 - 3), a.centres
    m = np.zeros(tex.shape, bool)
    m[:, :100] = True
    a = al.measure_alignment(tex, tex, m)
    assert 0 < a.tiles and np.all(a.centres[:, 0] + al.TILE_PX / 2 <= 100)
    assert np.abs(a.shifts).max() < 1e-6


def test_a_different_picture_is_not_measured_as_a_shift():
    """Where the photo shows something else (an occluder), the correlation stays low and the tile is dropped."""
    a = al.measure_alignment(_texture(seed=1), _texture(seed=2), np.ones((240, 320), bool))
    assert a.tiles <= 2


def test_images_of_different_sizes_are_refused():
    with pytest.raises(ValueError, match="same size"):
        al.measure_alignment(np.zeros((10, 10)), np.zeros((10, 11)), np.ones((10, 10), bool))
