"""One picture in every format a photographer exports bakes one texture (issue 22).

Blender hands a float image's pixels (a 16-bit PNG, an EXR) in linear
light with premultiplied alpha, and an 8-bit image's as its file holds them
(sRGB, straight alpha); written as they came into the byte image of a baked
texture, a 16-bit photo came out darker (sRGB read as linear: 0.49 mean
against 0.70). Here one sRGB picture is written as 8-bit RGB and RGBA PNGs,
16-bit RGB and RGBA PNGs, a float EXR (its linear light), and, as a grey
picture, 8- and 16-bit grey PNGs; each is the photo of a one-photo scene
with the exact solve, built with baked textures, pinhole and with lens
distortion (which also makes the undistorted copy). Every format must give
the texture computed from the picture's own values (within one 8-bit step,
the baked image's own rounding), and so must the undistorted copy. A photo
with transparent pixels bakes the neutral colour through them, as the
projected material shows it.
"""

from __future__ import annotations

import os
import struct
import zlib

import numpy as np
import pytest

import scenes
from trapeze import core
from trapeze.core.model.project_model import RadialDistortion
from trapeze.core.scene import linear_from_srgb
from trapeze.core.image.undistort_image import undistort_image

W, H = scenes.PHOTOS["land"][1]
BAKE = 96
STEP = 1 / 255  # one step of the baked (8-bit) image
K1 = -0.03  # the lensed solve's k1: a barrel distortion that moves the corners by some 8 px


def picture() -> np.ndarray:
    """An 8-bit sRGB picture (H, W, 3): gradients with a grid of blocks, every channel its own."""
    y, x = np.mgrid[0:H, 0:W]
    r = 30 + 200 * x / W
    g = 20 + 210 * y / H
    b = np.where(((x // 64) + (y // 48)) % 2 == 0, 40.0, 215.0)
    return np.round(np.stack([r, g, b], axis=-1)).astype(np.uint8)


def write_png16(path: str, a: np.ndarray) -> None:
    """A 16-bit PNG of ``a`` (H, W, C uint16; C = 1 grey, 3 RGB, 4 RGBA): Pillow writes 16-bit grey only."""
    h, w, c = a.shape
    raw = b"".join(b"\x00" + row.astype(">u2").tobytes() for row in a)  # filter type 0 on every row

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", w, h, 16, {1: 0, 3: 2, 4: 6}[c], 0, 0, 0)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def write_exr(path: str, srgb: np.ndarray) -> None:
    """A float EXR (RGBA) of the 8-bit sRGB picture ``srgb``: its linear light, as a raw converter writes it."""
    import bpy

    lin = linear_from_srgb(srgb / 255.0)
    rgba = np.concatenate([lin, np.ones(lin.shape[:2] + (1,))], axis=-1)
    img = bpy.data.images.new("exr", W, H, alpha=True, float_buffer=True)
    if bpy.app.version < (5, 0, 0):
        # Blender 4.x's Image.save() writes a float image through the display transform (0.2 linear lands in
        # the file as 0.4845); numbers marked as data are written as they are. 5.x writes them as they are
        # and would label the file Non-Color, so there the image stays a colour one.
        img.colorspace_settings.is_data = True
    img.pixels.foreach_set(np.ascontiguousarray(rgba[::-1], np.float32).ravel())
    img.filepath_raw, img.file_format = path, "OPEN_EXR"
    img.save()
    bpy.data.images.remove(img)
    back = bpy.data.images.load(path)  # the fixture itself: the file holds the picture's linear light
    a = np.empty(W * H * 4, np.float32)
    back.pixels.foreach_get(a)
    bpy.data.images.remove(back)
    assert np.max(np.abs(a.reshape(H, W, 4)[::-1] - rgba)) < 1e-4, "the EXR fixture does not hold linear light"


def _with_alpha(a8: np.ndarray, alpha8: np.ndarray) -> np.ndarray:
    return np.concatenate([a8, alpha8[..., None]], axis=-1)


def write_format(folder: str, fmt: str, rgb8: np.ndarray, alpha8: np.ndarray) -> str:
    """The picture (or its grey, or with ``alpha8``) written as ``fmt``; returns the file's name."""
    from PIL import Image

    grey8 = rgb8[..., 1]
    name = f"land.{fmt}." + ("exr" if fmt == "exr" else "png")
    path = os.path.join(folder, name)
    if fmt == "rgb8":
        Image.fromarray(rgb8).save(path)
    elif fmt == "rgba8":
        Image.fromarray(_with_alpha(rgb8, alpha8)).save(path)
    elif fmt == "grey8":
        Image.fromarray(grey8).save(path)
    elif fmt == "rgb16":
        write_png16(path, rgb8.astype(np.uint16) * 257)
    elif fmt == "rgba16":
        write_png16(path, _with_alpha(rgb8, alpha8).astype(np.uint16) * 257)
    elif fmt == "grey16":
        write_png16(path, grey8[..., None].astype(np.uint16) * 257)
    else:
        write_exr(path, rgb8)
    return name


def expected_rgba(fmt: str, rgb8: np.ndarray, alpha8: np.ndarray) -> np.ndarray:
    """What the photo holds (H, W, 4), sRGB-encoded straight RGBA in 0..1: the picture's own numbers."""
    rgb = np.repeat(rgb8[..., 1:2], 3, axis=-1) if fmt.startswith("grey") else rgb8
    alpha = alpha8 if fmt.startswith("rgba") else np.full(rgb8.shape[:2], 255)
    return np.concatenate([rgb, alpha[..., None]], axis=-1) / 255.0


def _scene(tmp_path, fmt, alpha8):
    """A one-photo scene whose photo is the picture in ``fmt``, with the exact solve loaded; its truth."""
    import bpy

    sc = scenes.box_scene(photos=("land",))
    project, truth = sc.project(noise_px=0.0)
    folder = str(tmp_path)
    project.photos[0].image = write_format(folder, fmt, picture(), alpha8)
    path = os.path.join(folder, "project.json")
    core.save_project(project, path)
    scenes.import_project(path)
    return project, truth


def _load(tmp_path, project, truth, k1):
    import bpy

    result = scenes.truth_result(project, truth)
    if k1 is not None:
        result.photos["land"].distortion = RadialDistortion(k1=k1)
    res = str(tmp_path / f"truth.{k1}.result.json")
    scenes.write_result(res, result)
    assert bpy.ops.trapeze.load_result(filepath=res) == {"FINISHED"}
    return result


def _image(name) -> np.ndarray:
    import bpy

    img = bpy.data.images[name]
    w, h = img.size
    a = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(a)
    return a.reshape(h, w, 4)[::-1]


def _opaque_alpha():
    return np.full((H, W), 255, np.uint8)


@pytest.mark.parametrize("fmt", ["rgb8", "rgba8", "grey8", "rgb16", "rgba16", "grey16", "exr"])
@pytest.mark.parametrize("k1", [None, K1], ids=["pinhole", "lensed"])
def test_every_format_of_one_picture_bakes_the_picture_s_own_texture(bscene, extmod, tmp_path, fmt, k1):
    import bpy

    alpha8 = _opaque_alpha()
    project, truth = _scene(tmp_path, fmt, alpha8)
    result = _load(tmp_path, project, truth, k1)
    assert bpy.ops.trapeze.build_scene(bake=True, bake_size=BAKE) == {"FINISHED"}
    photo = expected_rgba(fmt, picture(), alpha8)
    if k1 is not None:  # the undistorted copy: the picture's own numbers through the lens, whatever the format
        copy = _image("Trapeze Undistorted land")
        want = undistort_image(photo, result.photos["land"].K, k1, 0.0)
        assert np.max(np.abs(copy - np.clip(want, 0, 1))) <= STEP, fmt
        photo = want
    # the texture computed from the picture's numbers, laid out and assigned as the build did
    builder = extmod("addon.scene_builder")
    plan = builder.plan_build(bscene, options=builder.BuildOptions(bake=True, bake_size=BAKE))
    ext_tx = extmod("core.scene")
    for m in plan.meshes:
        cells, _ = plan.baked[m.id]
        want = ext_tx.bake_atlas(m, cells, BAKE, plan.assignment.photos[m.id], plan.views, {"land": photo})
        got = _image(f"Trapeze Baked {m.id}")
        textured = np.any(np.abs(want[..., :3] - ext_tx.NEUTRAL_RGBA[0]) > 0.05, axis=-1)
        assert textured.mean() > 0.1, m.id  # the photo textures much of the atlas: a darker bake would show
        err = np.abs(got - np.clip(want, 0, 1))
        assert err.max() <= STEP + 1e-6, (fmt, m.id, float(err.max()), float(got[textured, :3].mean()),
                                          float(want[textured, :3].mean()))


@pytest.mark.parametrize("fmt", ["rgba8", "rgba16"])
def test_transparent_pixels_bake_the_neutral_colour(bscene, extmod, tmp_path, fmt):
    """Straight alpha in the file (premultiplied in a 16-bit one's float buffer): where the photo is transparent
    the baked texture is the neutral colour, where half transparent halfway to it, as the projected material."""
    import bpy

    y, x = np.mgrid[0:H, 0:W]
    alpha8 = np.where(x < W // 2, 255, np.where(y < H // 2, 0, 128)).astype(np.uint8)
    project, truth = _scene(tmp_path, fmt, alpha8)
    _load(tmp_path, project, truth, None)
    assert bpy.ops.trapeze.build_scene(bake=True, bake_size=BAKE) == {"FINISHED"}
    builder, ext_tx = extmod("addon.scene_builder"), extmod("core.scene")
    plan = builder.plan_build(bscene, options=builder.BuildOptions(bake=True, bake_size=BAKE))
    photo = expected_rgba(fmt, picture(), alpha8)
    neutral = np.array(ext_tx.NEUTRAL_RGBA[:3])
    for m in plan.meshes:
        cells, _ = plan.baked[m.id]
        want = ext_tx.bake_atlas(m, cells, BAKE, plan.assignment.photos[m.id], plan.views, {"land": photo})
        assert np.max(np.abs(_image(f"Trapeze Baked {m.id}") - want)) <= STEP + 1e-6, (fmt, m.id)
    # and that texture is the picture's colour over the neutral one, texel by texel: where the photo is clear,
    # half clear and opaque (sampled at each texel's photo pixel, away from the alpha's edges)
    m = plan.meshes[0]
    cells, _ = plan.baked[m.id]
    got = _image(f"Trapeze Baked {m.id}")
    seen = 0
    for f, cell in enumerate(cells):
        if plan.assignment.photos[m.id][f] != "land":
            continue
        px = cell.origin_px + cell.q_size * cell.scale / 2  # the cell's middle
        uv, _z = plan.views["land"].project(cell.world(px[None]))
        u, v = (int(c) for c in uv[0])
        if not (8 <= u < W - 8 and 8 <= v < H - 8) or abs(u - W // 2) < 8 or abs(v - H // 2) < 8:
            continue
        a = alpha8[v, u] / 255.0
        texel = got[BAKE - 1 - int(px[1]), int(px[0]), :3]
        want = photo[v, u, :3] * a + neutral * (1 - a)
        assert np.allclose(texel, want, atol=0.06), (f, a, texel, want)  # bilinear over a gradient: close
        seen += 1
    assert seen >= 2
