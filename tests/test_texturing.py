"""core.scene without Blender: meshes, the shader's projection, which photo textures a face, baking.

Ground truth comes from independent routes: the projection through
``devkit.oracles.project_blender`` (Blender's view plane), polygon
areas by the shoelace formula, and for baking a "photo" made by ray casting
an analytic colour field, so the baked texel can be compared with the colour
of the 3D point it stands for.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from trapeze import core
from trapeze.core.camera import camera_conversion as cc
from trapeze.core.base.conventions import TRAPEZIUM_LABELS
from devkit import synthetic as syn
from trapeze.core import scene as tx
from trapeze.core.scene import visibility as vis  # its private sampling helpers, shared with the reference
from devkit.oracles import project_blender, ray_hits

LABELS = core.BOX_LABELS


def box_corners(lengths=(2.0, 1.5, 1.0), origin=(0.0, 0.0, 0.0), R=np.eye(3), flip_b=False):
    a, b, c = (np.asarray(R, float) @ np.diag(lengths)).T
    if flip_b:
        b = -b
    O = np.asarray(origin, float)
    return {lab: O + int(lab[0]) * a + int(lab[1]) * b + int(lab[2]) * c for lab in LABELS}


def view(pid, centre, target, f=800.0, size=(800, 600), group=0, usable=True, K=None):
    R, t = syn.look_at(np.asarray(centre, float), np.asarray(target, float))
    K = syn.K_matrix(f, u0=size[0] / 2, v0=size[1] / 2) if K is None else K
    return tx.View(pid, K, R, t, size, group=group, usable=usable)


# --------------------------------------------------------------------------- meshes


@pytest.mark.parametrize("flip_b", [False, True], ids=["right-handed", "left-handed"])
def test_box_mesh_vertices_and_outward_closed_faces(flip_b):
    corners = box_corners(flip_b=flip_b, R=syn.random_rotation(np.random.default_rng(3)))
    m = tx.box_mesh("b", corners)
    assert m.vertices.shape == (8, 3) and len(m.faces) == 6
    for lab in LABELS:
        i, j, k = map(int, lab)
        assert np.allclose(m.vertices[i + 2 * j + 4 * k], corners[lab])
    centre = m.vertices.mean(axis=0)
    for f in range(6):
        P = m.face_points(f)
        assert m.normal(f) @ (P.mean(axis=0) - centre) > 0.1  # outward
    # closed and consistently wound: every edge used once in each direction
    edges = [(f[i], f[(i + 1) % 4]) for f in m.faces for i in range(4)]
    assert len(set(edges)) == 24 and all((b, a) in edges for a, b in edges)


def test_trapezium_mesh_is_the_cyclic_quad_x1_x2_x4_x3():
    X = np.array([[0, 0, 0], [2, 0, 0], [0.3, 0, 1], [1.5, 0, 1.0]], float)  # X1..X4 (X3X4 parallel to X1X2)
    m = tx.trapezium_mesh("t", dict(zip(TRAPEZIUM_LABELS, X)))
    assert np.allclose(m.vertices, X[[0, 1, 3, 2]]) and m.faces == ((0, 1, 2, 3),) and m.two_sided
    # cyclic: the quad's edges do not cross (its Newell area equals the shoelace area of the trapezium)
    area = 0.5 * (2.0 + 1.2) * 1.0
    P = m.face_points(0)
    newell = 0.5 * np.linalg.norm(np.cross(P, np.roll(P, -1, axis=0)).sum(axis=0))
    assert newell == pytest.approx(area)


def test_meshes_from_result_follow_the_result():
    sc = syn.box_scene(5, n_photos=2, n_boxes=2)
    project, truth = sc.project()
    result = core.solve(project, uncertainty=False)
    meshes = tx.meshes_from_result(result)
    assert [m.id for m in meshes] == list(result.shapes)
    for m in meshes:
        assert np.allclose(m.vertices[1], result.shapes[m.id].corners["100"])
        assert np.allclose(m.vertices, tx.box_mesh(m.id, dict(zip(LABELS, truth.corners[m.id]))).vertices, atol=1e-6)


# --------------------------------------------------------------------------- the shader's projection


def texture_uv(K, size, x_blender_cam) -> np.ndarray:
    """The shader's (U, V) for points in Blender camera-local coordinates (... x 3): the
    add-on's node tree's arithmetic on :func:`texturing.projection_constants`, restated."""
    c = tx.projection_constants(K, size)
    x = np.asarray(x_blender_cam, float)
    xp = x[..., 0] / -x[..., 2]
    yp = x[..., 1] / x[..., 2]
    return np.stack([xp * c["u_x"] + (yp * c["u_y"] + c["u_c"]), yp * c["v_y"] + c["v_c"]], axis=-1)


@pytest.mark.parametrize(
    "K,size",
    [
        (syn.K_matrix(1100.0, u0=530.0, v0=370.0), (1024, 768)),  # landscape, off-centre
        (syn.K_matrix(1000.0, u0=370.0, v0=530.0), (768, 1024)),  # portrait
        (syn.K_matrix(950.0, fv=1140.0, u0=512.0, v0=384.0), (1024, 768)),  # fv != fu
    ],
    ids=["landscape", "portrait", "aniso"],
)
def test_texture_uv_is_the_blender_cameras_pixel(K, size):
    """The shader's (U, V) of a point = where the Blender camera (view plane) images it, in texture units."""
    rng = np.random.default_rng(0)
    R, t = syn.look_at((3.0, -4.0, 2.0), (0.2, 0.1, 0.4))
    bc = cc.blender_camera_from_opencv(K, R, t, size)
    X = rng.uniform(-1, 1, (50, 3))
    uv_px = project_blender(bc, X)  # Blender's route: matrix_world + view plane
    M = np.linalg.inv(bc.matrix_world)
    local = X @ M[:3, :3].T + M[:3, 3]  # what the Texture Coordinate node's Object output gives
    UV = texture_uv(K, size, local)
    W, H = size
    assert np.allclose(UV[:, 0] * W, uv_px[:, 0], atol=1e-8)
    assert np.allclose((1 - UV[:, 1]) * H, uv_px[:, 1], atol=1e-8)


def test_texture_uv_keeps_skew():
    """Skew has no Blender camera, but the texture lookup has it: U, V are K's projection."""
    K = np.array([[900.0, 12.0, 500.0], [0.0, 910.0, 380.0], [0, 0, 1]])
    x_cv = np.array([[0.3, -0.2, 4.0], [-1.0, 0.5, 6.0]])
    local = x_cv * np.array([1.0, -1.0, -1.0])  # OpenCV camera axes -> Blender camera's
    UV = texture_uv(K, (1000, 760), local)
    uvw = x_cv @ K.T
    assert np.allclose(UV[:, 0] * 1000, uvw[:, 0] / uvw[:, 2])
    assert np.allclose((1 - UV[:, 1]) * 760, uvw[:, 1] / uvw[:, 2])


# --------------------------------------------------------------------------- visibility and scores


def test_area_px_is_the_projected_area():
    m = tx.box_mesh("b", box_corners())
    v = view("p", (4.0, -5.0, 3.0), (1.0, 0.75, 0.5))
    fv = tx.face_views([m], [v])["b"]
    for f in range(6):
        s = fv[f]["p"]
        uv, _ = v.project(m.face_points(f))
        x, y = uv[:, 0], uv[:, 1]
        shoelace = 0.5 * abs(x @ np.roll(y, -1) - y @ np.roll(x, -1))
        if s.facing:
            assert s.area_px == pytest.approx(shoelace, rel=2e-3) and s.in_frame == 1.0 and s.hidden == 0.0
        else:
            assert s.area_px == 0.0
    assert sum(fv[f]["p"].facing for f in range(6)) == 3


def test_frontal_and_near_beats_oblique_and_far():
    m = tx.box_mesh("b", box_corners())
    j0 = m.face_names.index("j0")  # the face y = 0, normal -y
    frontal = view("frontal", (1.0, -6.0, 0.5), (1.0, 0.0, 0.5))
    oblique = view("oblique", (-5.0, -1.2, 0.5), (1.0, 0.0, 0.5))  # nearer than "far", but grazing (79 deg)
    far = view("far", (1.0, -12.0, 0.5), (1.0, 0.0, 0.5))
    a = tx.assign_faces([m], [oblique, far, frontal])
    assert a.photos["b"][j0] == "frontal"
    assert tx.assign_faces([m], [oblique, far]).photos["b"][j0] == "far"  # frontal beats nearer-but-grazing
    s = a.scores["b"][j0]
    assert s["frontal"].cos > 0.99 > s["oblique"].cos
    assert s["frontal"].area_px == pytest.approx(4 * s["far"].area_px, rel=0.05)  # area ~ 1/distance^2


def test_a_photo_that_sees_a_face_through_another_shape_loses():
    wall = tx.box_mesh("wall", box_corners((3.0, 0.5, 2.0)))
    j0 = wall.face_names.index("j0")
    pillar = tx.box_mesh("pillar", box_corners((0.4, 0.4, 2.5), origin=(1.3, -1.5, 0.0)))
    near = view("near", (1.5, -4.0, 1.0), (1.5, 0.0, 1.0))  # close, head-on, but the pillar is in the way
    aside = view("aside", (-6.0, -3.0, 1.0), (1.5, 0.0, 1.0))  # farther and oblique: the pillar hides none of it
    a = tx.assign_faces([wall, pillar], [near, aside])
    s = a.scores["wall"][j0]
    assert 0.05 < s["near"].hidden < 0.5 and s["aside"].hidden == 0.0
    assert s["near"].area_px * s["near"].cos > s["aside"].area_px * s["aside"].cos  # near would win unhidden
    assert a.photos["wall"][j0] == "aside"
    # control: without the pillar the near photo wins
    assert tx.assign_faces([wall], [near, aside]).photos["wall"][j0] == "near"
    # the pillar's own face towards the camera is not hidden by the wall behind it
    assert a.scores["pillar"][pillar.face_names.index("j0")]["near"].hidden == 0.0


def test_a_window_on_a_wall_does_not_hide_it():
    wall = tx.box_mesh("wall", box_corners((3.0, 0.5, 2.0)))
    window = tx.trapezium_mesh("window", dict(zip(TRAPEZIUM_LABELS, np.array([[1, 0, 0.5], [2, 0, 0.5], [1, 0, 1.5], [2, 0, 1.5]], float))))
    v = view("p", (1.5, -5.0, 1.0), (1.5, 0.0, 1.0))
    a = tx.assign_faces([wall, window], [v])
    assert a.scores["wall"][wall.face_names.index("j0")]["p"].hidden == 0.0
    assert a.photos["window"] == ["p"] and a.photos["wall"][wall.face_names.index("j0")] == "p"


def test_unseen_faces_and_unusable_photos_stay_neutral():
    m = tx.box_mesh("b", box_corners())
    front = view("front", (1.0, -6.0, 3.0), (1.0, 0.75, 0.5))
    back = view("back", (1.0, 7.5, 3.0), (1.0, 0.75, 0.5))
    names = m.face_names
    a = tx.assign_faces([m], [front, back])
    assert a.photos["b"][names.index("k0")] is None  # the bottom: no camera below the ground
    assert a.photos["b"][names.index("j0")] == "front" and a.photos["b"][names.index("j1")] == "back"
    missing = tx.View(back.id, back.K, back.R, back.t, back.size, usable=False)
    b = tx.assign_faces([m], [front, missing])
    assert b.photos["b"][names.index("j1")] is None  # only the missing photo sees it
    assert b.photos["b"][names.index("k1")] == "front"  # seen by both: the usable one
    assert "back" not in b.used_photos()


def test_faces_outside_the_frame_or_behind_the_camera_are_not_seen():
    m = tx.box_mesh("b", box_corners())
    behind = view("behind", (1.0, -3.0, 0.5), (1.0, -10.0, 0.5))  # looking away
    a = tx.assign_faces([m], [behind])
    assert a.photos["b"] == [None] * 6
    assert all(s["behind"].in_frame == 0.0 for s in a.scores["b"])


def test_photos_texture_only_their_own_group():
    m0 = tx.box_mesh("b0", box_corners())
    m1 = tx.box_mesh("b1", box_corners(), group=1)  # same place, another frame
    v0 = view("v0", (4.0, -5.0, 3.0), (1.0, 0.75, 0.5), group=0)
    a = tx.assign_faces([m0, m1], [v0])
    assert a.photos["b1"] == [None] * 6 and any(a.photos["b0"])
    assert a.scores["b0"][1]["v0"].hidden == 0.0  # b1 (another group) hides nothing


def test_ray_hits():
    tri = np.array([[[0, -1, -1], [0, 1, -1], [0, 0, 1]]], float)  # the plane x = 0
    O = np.array([-1.0, 0.0, 0.0])
    assert ray_hits(O, [[1.0, 0.0, 0.0]], tri).tolist() == [True]
    assert ray_hits(O, [[0.0, 0.0, 0.0]], tri).tolist() == [False]  # ends on the triangle: not hidden
    assert ray_hits(O, [[1.0, 5.0, 0.0]], tri).tolist() == [False]  # misses it
    assert ray_hits(O, [[-0.5, 0.0, 0.0]], tri).tolist() == [False]  # stops before it


# --------------------------------------------------------------------------- baking


def _colour(X):
    """A smooth colour field on 3D points (values in 0.1..0.9)."""
    return np.stack([0.5 + 0.4 * np.sin(3 * X[:, 0]), 0.5 + 0.4 * np.sin(2.5 * X[:, 1] + 1),
                     0.5 + 0.4 * np.cos(2 * X[:, 2]), np.ones(len(X))], axis=1)


def _ray_cast_photo(v, meshes):
    """The photo a pinhole camera takes of the meshes painted with _colour (H x W x 4, row 0 at top)."""
    tris, _ = tx.mesh_triangles(meshes)
    d = tx.pixel_rays(v)
    hit, s = tx.first_hits(v.center, d, tris)
    W, H = v.size
    img = np.zeros((H * W, 4))
    ok = hit >= 0
    img[ok] = _colour(v.center + s[ok, None] * d[ok])
    return img.reshape(H, W, 4)


def test_bake_gives_each_texel_the_colour_of_its_3d_point():
    m = tx.box_mesh("b", box_corners((1.2, 0.8, 1.0), R=syn.look_at((0, 0, 0), (1, 0.3, 0))[0].T @ syn.look_at((0, 0, 0), (1, 0, 0))[0]))
    v = view("p", (3.5, -4.0, 3.0), (0.6, 0.4, 0.5), f=700.0, size=(640, 480))
    photo = _ray_cast_photo(v, [m])
    a = tx.assign_faces([m], [v])
    size = 256
    cells = tx.atlas_layout(m, size)
    atlas = tx.bake_atlas(m, cells, size, a.photos["b"], {"p": v}, {"p": photo})
    checked = 0
    for f, cell in enumerate(cells):
        # texel centres well inside the face's cell
        xs, ys = np.meshgrid(np.arange(size) + 0.5, np.arange(size) + 0.5)
        px = np.stack([xs.ravel(), ys.ravel()], axis=1)
        q = (px - cell.origin_px) / cell.scale + cell.q_min
        inside = np.all((q > cell.q_min + 0.05) & (q < cell.q_min + cell.q_size - 0.05), axis=1)
        texels = atlas[::-1].reshape(-1, 4)[inside]  # atlas rows run top-down; px has y up
        if a.photos["b"][f] is None:
            assert np.allclose(texels, tx.NEUTRAL_RGBA)
            continue
        X = cell.world(px[inside])
        err = np.abs(texels[:, :3] - _colour(X)[:, :3])
        assert err.mean() < 2e-3 and np.percentile(err, 99) < 1.5e-2  # bilinear on a ray-cast photo
        checked += 1
    assert checked == 3  # the three faces the photo sees


def test_atlas_cells_keep_proportions_and_do_not_overlap():
    m = tx.box_mesh("b", box_corners((3.0, 0.5, 1.2)))
    size, margin = 512, 4
    cells = tx.atlas_layout(m, size, margin_px=margin)
    uvs = tx.face_uvs(m, cells, size)
    scale = cells[0].scale
    rects = []
    for f, uv in enumerate(uvs):
        assert np.all((uv >= 0) & (uv <= 1))
        P = m.face_points(f)
        # one scale for the whole object: UV distances are 3D distances times it
        for i in range(4):
            d3 = np.linalg.norm(P[(i + 1) % 4] - P[i])
            assert np.linalg.norm((uv[(i + 1) % 4] - uv[i]) * size) == pytest.approx(d3 * scale, rel=1e-9)
        rects.append(np.concatenate([uv.min(axis=0), uv.max(axis=0)]) * size)
    for i in range(6):
        for j in range(i + 1, 6):
            a, b = rects[i], rects[j]
            gap = max(b[0] - a[2], a[0] - b[2], b[1] - a[3], a[1] - b[3])
            assert gap >= margin - 1e-9
    area = sum((r[2] - r[0]) * (r[3] - r[1]) for r in rects)
    assert area > 0.4 * size * size  # the packing uses the texture


def test_sample_bilinear_at_pixel_centres_and_outside():
    img = np.random.default_rng(1).uniform(size=(4, 5, 3))
    centres = np.array([[c + 0.5, r + 0.5] for r in range(4) for c in range(5)])
    assert np.allclose(tx.sample_bilinear(img, centres, (9, 9, 9)), img.reshape(-1, 3))
    assert np.allclose(tx.sample_bilinear(img, [[1.0, 0.5]], (9, 9, 9)), 0.5 * (img[0, 0] + img[0, 1]))
    assert np.allclose(tx.sample_bilinear(img, [[-0.1, 1.0], [2.0, 4.01], [np.nan, 1.0]], (9, 9, 9)), 9)


# --------------------------------------------------------------------------- render comparison helpers


def test_erode_and_masked_difference():
    mask = np.zeros((20, 20), bool)
    mask[5:15, 5:15] = True
    assert tx.erode(mask, 2).sum() == 36 and tx.erode(mask, 0).sum() == 100
    a = np.zeros((20, 20, 3))
    b = np.zeros((20, 20, 3))
    b[5, 5:15] = 1.0  # a bad silhouette row: eroded away
    b[10, 10] = 0.3
    mad, n = tx.masked_mean_abs_diff(a, b, mask, erode_px=2)
    assert n == 36 and mad == pytest.approx(0.3 / 36)


def test_texturing_map_names_the_photo_behind_each_pixel():
    m = tx.box_mesh("b", box_corners())
    front = view("front", (1.0, -6.0, 3.0), (1.0, 0.75, 0.5), size=(160, 120), f=160.0)
    side = view("side", (8.0, 0.75, 2.0), (1.0, 0.75, 0.5), size=(160, 120), f=160.0)
    a = tx.assign_faces([m], [front, side])
    tm = tx.texturing_map(front, [m], a)
    assert tm.shape == (120, 160) and tm[0, 0] == ""  # background in the corner
    seen = set(tm[tm != ""].tolist())
    assert seen == {a.photos["b"][m.face_names.index(n)] for n in ("j0", "k1")} | (
        {a.photos["b"][m.face_names.index("i1")]} if front.center[0] > 2.0 else set())


def test_texturing_imports_no_blender():
    code = "import sys, trapeze.core.scene; print(sorted(m for m in ('bpy', 'mathutils', 'gpu') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_a_box_seen_from_below_textures_its_underside():
    """A frieze above the camera: its underside (k0, normal -z) is the face the photo sees best."""
    frieze = tx.box_mesh("frieze", box_corners((4.0, 0.6, 0.4), origin=(0.0, -0.6, 3.0)))
    k0 = frieze.face_names.index("k0")
    below = view("below", (2.0, -2.5, 1.6), (2.0, 0.0, 3.2))
    straight_up = tx.View("up", below.K, *syn.look_at((2.0, -0.3, 1.0), (2.0, -0.3, 3.0), up=(0.0, 1.0, 0.0)),
                          below.size)
    for v in (below, straight_up):
        a = tx.assign_faces([frieze], [v])
        s = a.scores["frieze"][k0][v.id]
        assert s.facing and s.hidden == 0.0 and s.in_frame >= 0.5
        assert a.photos["frieze"][k0] == v.id
    assert tx.assign_faces([frieze], [straight_up]).scores["frieze"][k0]["up"].cos == pytest.approx(1.0)


def test_the_part_of_a_face_inside_another_box_is_not_hidden_but_left_out():
    """A frieze box reaching into the wall it hangs on (its back corners are unseen, so a solve may
    put them inside): the underside's part inside the wall is seen from nowhere, so it neither
    counts as hidden (which left the whole underside neutral) nor as visible area."""
    wall = tx.box_mesh("wall", box_corners((6.0, 0.5, 4.0), origin=(-1.0, 0.0, 0.0)))
    # 0.6 deep, 0.4 of it inside the wall (y from -0.2 to 0.4; the wall's front is y = 0)
    frieze = tx.box_mesh("frieze", box_corners((4.0, 0.6, 0.4), origin=(0.0, -0.2, 3.0)))
    out_front = tx.box_mesh("front", box_corners((4.0, 0.2, 0.4), origin=(0.0, -0.2, 3.0)))  # the part outside
    k0 = frieze.face_names.index("k0")
    v = view("below", (2.0, -3.0, 1.6), (2.0, 0.0, 2.5))
    a = tx.assign_faces([wall, frieze], [v])
    s = a.scores["frieze"][k0]["below"]
    assert s.hidden == 0.0 and a.photos["frieze"][k0] == "below"
    # the visible area is that of the part outside the wall (the sampling grid puts 5 of 16 rows
    # there against the true 1/3 of the depth: the areas agree to the grid's resolution)
    alone = tx.face_views([out_front], [v])["front"][k0]["below"]
    assert s.area_px == pytest.approx(alone.area_px, rel=0.1)
    # the wall's own front face is not buried in the frieze where they meet: only the samples inside
    # the frieze are left out, and the wall's front is still seen and textured
    j0 = wall.face_names.index("j0")
    assert a.photos["wall"][j0] == "below"


# --------------------------------------------------------------------------- the visibility stage's culling


def _reference_image_boxes(view, tris):
    """The image boxes as before the culling (issue 15): every triangle reaching behind the camera unbounded."""
    uv, z = view.project(tris.reshape(-1, 3))
    uv, z = uv.reshape(-1, 3, 2), z.reshape(-1, 3)
    box = np.concatenate([uv.min(axis=1), uv.max(axis=1), z.min(axis=1)[:, None]], axis=1)
    behind = np.any(z <= 1e-9, axis=1) | ~np.all(np.isfinite(box[:, :4]), axis=1)
    box[behind, :2], box[behind, 2:4], box[behind, 4] = -np.inf, np.inf, -np.inf
    return box


def _reference_ray_hits(O, targets, tri, t_max=1.0 - 1e-4, t_min=1e-6):
    """Möller-Trumbore, every segment against every triangle at once (the kernel before issue 15)."""
    d = targets - O
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    s0 = O - tri[:, 0]
    q = np.cross(s0, e1)
    pvec = np.cross(d[:, None, :], e2[None, :, :])
    det = np.einsum("ptk,tk->pt", pvec, e1)
    ok = np.abs(det) > 1e-14
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(ok, 1.0 / det, 0.0)
        u = np.einsum("ptk,tk->pt", pvec, s0) * inv
        v = np.einsum("pk,tk->pt", d, q) * inv
        tt = np.einsum("tk,tk->t", e2, q)[None, :] * inv
    return (ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (tt > t_min) & (tt < t_max)).any(axis=1)


def _reference_face_views(meshes, views, samples=16):
    """``face_views`` as it was before issue 15 (every view x every face, rays against every triangle
    reaching behind the camera): the reference the culled one must agree with exactly."""
    out = {m.id: [dict() for _ in m.faces] for m in meshes}
    for g in sorted({m.group for m in meshes}):
        gm = [m for m in meshes if m.group == g]
        tris, owner = tx.mesh_triangles(gm)
        face_list = []
        solids = [(mi, vis._solid_slabs(m)) for mi, m in enumerate(gm) if not m.two_sided]
        solid_boxes = np.array([sl[2] for _, sl in solids]).reshape(-1, 2, 3)
        for mi, m in enumerate(gm):
            for fi in range(len(m.faces)):
                P = m.face_points(fi)
                X, w = tx.quad_samples(P, samples) if len(P) == 4 else vis._poly_samples(P, samples)
                if not m.two_sided:
                    lo, hi = X.min(axis=0), X.max(axis=0)
                    near = np.all(solid_boxes[:, 0] <= hi, axis=1) & np.all(solid_boxes[:, 1] >= lo, axis=1)
                    w = np.where(vis._buried(X, [solids[k][1] for k in np.flatnonzero(near) if solids[k][0] != mi]), 0.0, w)
                face_list.append((mi, fi, X, w, m.normal(fi), P.mean(axis=0), P[0]))
        for v in (v for v in views if v.group == g):
            C, K, (W, H) = v.center, np.asarray(v.K, float), v.size
            jac = abs(K[0, 0] * K[1, 1])
            tri_box = _reference_image_boxes(v, tris)
            for mi, fi, X, w, n, centre, P0 in face_list:
                m = gm[mi]
                side = float(n @ (C - P0))
                facing = side > 0 or (m.two_sided and side != 0)
                nn = n if side >= 0 else -n
                dist = np.linalg.norm(C - centre)
                cos = float(abs(n @ (C - centre)) / dist) if dist > 0 else 0.0
                facing_out = False
                if facing:
                    cuv, cz = v.project(m.face_points(fi))
                    facing_out = bool(np.all(cz > 1e-9) and (np.all(cuv[:, 0] < 0) or np.all(cuv[:, 0] > W)
                                                              or np.all(cuv[:, 1] < 0) or np.all(cuv[:, 1] > H)))
                if not facing or facing_out:
                    out[m.id][fi][v.id] = tx.FaceView(0.0, cos, 0.0, 0.0, facing)
                    continue
                uv, z = v.project(X)
                inside = (z > 1e-9) & np.all(np.isfinite(uv), axis=1) & (w > 0)
                inside &= (uv[:, 0] >= 0) & (uv[:, 0] <= W) & (uv[:, 1] >= 0) & (uv[:, 1] <= H)
                total, frame_w = float(w.sum()), float(w[inside].sum())
                if not inside.any():
                    out[m.id][fi][v.id] = tx.FaceView(0.0, cos, 0.0, frame_w / total if total else 0.0, facing)
                    continue
                lo, hi = uv[inside].min(axis=0), uv[inside].max(axis=0)
                near = (owner != mi) & (tri_box[:, 0] <= hi[0]) & (tri_box[:, 2] >= lo[0])
                near &= (tri_box[:, 1] <= hi[1]) & (tri_box[:, 3] >= lo[1]) & (tri_box[:, 4] < z[inside].max())
                blocked = np.zeros(len(X), bool)
                if near.any():
                    blocked[inside] = _reference_ray_hits(C, X[inside], tris[near])
                seen = inside & ~blocked
                J = jac * np.abs((X - C) @ nn) / np.where(z > 1e-9, z, np.inf) ** 3
                area = float((w * J)[seen].sum())
                hidden = float(w[inside & blocked].sum() / frame_w) if frame_w > 0 else 0.0
                out[m.id][fi][v.id] = tx.FaceView(area, cos, hidden, frame_w / total if total else 0.0, True)
    return out


def _reference_choice(meshes, views, fv, min_area_px=4.0, max_hidden=0.5, min_cos=0.05):
    """``assign_faces``' rule on the reference scores, written out: per face the usable photo of highest score."""
    usable = {v.id for v in views if v.usable}
    out = {}
    for m in meshes:
        out[m.id] = []
        for per_view in fv[m.id]:
            ok = {vid: s.score for vid, s in per_view.items() if vid in usable and s.area_px >= min_area_px
                  and s.hidden <= max_hidden and s.cos >= min_cos}
            out[m.id].append(max(ok, key=ok.get) if ok and max(ok.values()) > 0 else None)
    return out


def _street(seed, n_photos, n_boxes, per_photo=2):
    sc = syn.street_scene(seed, n_photos=n_photos, n_boxes=n_boxes, per_photo=per_photo)
    body = sc.bodies[0]
    meshes = [tx.box_mesh(s.id, dict(zip(LABELS, s.points))) for s in sc.shapes]
    return meshes, [tx.View(p.id, body.K, p.R, p.t, body.size, usable=(j % 7 != 3)) for j, p in enumerate(sc.photos)]


def _town(seed):
    """Boxes on a 4 x 4 grid of plots with windows on their walls, free-standing panels, and photos taken
    from the streets between them, wide-angle and looking every way: most of the town is behind or
    beside each camera, boxes cross the camera's plane, walls hide walls. Two groups (a second, smaller
    town in its own frame), one photo unusable."""
    rng = np.random.default_rng(seed)
    meshes, views = [], []
    for group, plots in ((0, 4), (1, 2)):
        for i in range(plots):
            for j in range(plots):
                lengths = rng.uniform([1.5, 1.5, 1.5], [3.0, 3.0, 5.0])
                yaw = rng.uniform(-0.2, 0.2)
                R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
                origin = np.array([6.0 * i, 6.0 * j, 0.0])
                b = tx.box_mesh(f"g{group}b{i}{j}", box_corners(lengths, origin=origin, R=R), group=group)
                meshes.append(b)
                # a window on the box's j0 wall (in its plane: not hidden by it) and a panel in the street
                a_, c_ = R @ np.array([lengths[0], 0, 0]), np.array([0, 0, lengths[2]])
                win = origin + 0.3 * a_ + 0.3 * c_, origin + 0.6 * a_ + 0.3 * c_, origin + 0.3 * a_ + 0.6 * c_, origin + 0.6 * a_ + 0.6 * c_
                meshes.append(tx.trapezium_mesh(f"g{group}w{i}{j}", dict(zip(TRAPEZIUM_LABELS, win)), group=group))
                if (i + j) % 2 == 0:
                    p0 = origin + np.array([-1.2, -1.2, 0.0])
                    panel = p0, p0 + [1.0, 0.3, 0.0], p0 + [0.0, 0.0, 1.8], p0 + [1.0, 0.3, 1.8]
                    meshes.append(tx.trapezium_mesh(f"g{group}p{i}{j}", dict(zip(TRAPEZIUM_LABELS, panel)), group=group))
        for k in range(12 if group == 0 else 4):
            C = np.array([rng.uniform(-2, 6.0 * plots), rng.uniform(-2, 6.0 * plots), rng.uniform(1.2, 8.0)])
            C[rng.integers(2)] = 6.0 * rng.integers(plots) - 1.0  # on a street, not inside a box
            az, el = rng.uniform(0, 2 * np.pi), rng.uniform(-0.5, 0.3)
            target = C + [np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)]
            views.append(view(f"g{group}v{k}", C, target, f=rng.uniform(300, 900), group=group,
                              usable=(group, k) != (0, 5)))
    return meshes, views


def _occlusion_cases():
    wall = tx.box_mesh("wall", box_corners((3.0, 0.5, 2.0)))
    pillar = tx.box_mesh("pillar", box_corners((0.4, 0.4, 2.5), origin=(1.3, -1.5, 0.0)))
    window = tx.trapezium_mesh("window", dict(zip(TRAPEZIUM_LABELS, np.array(
        [[1, 0, 0.5], [2, 0, 0.5], [1, 0, 1.5], [2, 0, 1.5]], float))))
    frieze = tx.box_mesh("frieze", box_corners((2.0, 0.6, 0.4), origin=(0.5, -0.2, 2.2)))  # half inside the wall
    views = [view("near", (1.5, -4.0, 1.0), (1.5, 0.0, 1.0)), view("aside", (-6.0, -3.0, 1.0), (1.5, 0.0, 1.0)),
             view("below", (1.5, -2.5, 1.2), (1.5, 0.0, 2.4)), view("inside", (1.45, -1.3, 1.0), (1.5, 5.0, 1.0)),
             view("back", (1.5, 6.0, 2.5), (1.5, 0.0, 1.0)), view("wide", (1.5, -1.0, 1.5), (-3.0, -1.0, 1.0), f=200.0)]
    return [wall, pillar, window, frieze], views


def _alley():
    """A photo taken beside a long block (x from -3 to -0.5, y from -2 to 4) that reaches behind the
    camera: the block's sides cross the camera's plane, and they alone hide the far wall's left part
    (a ray to x < -6 on the wall enters and leaves the block through its sides)."""
    block = tx.box_mesh("block", box_corners((2.5, 6.0, 3.0), origin=(-3.0, -2.0, 0.0)))
    far = tx.box_mesh("far", box_corners((13.0, 1.0, 3.0), origin=(-10.0, 8.0, 0.0)))
    views = [view("alley", (0.0, 0.0, 1.0), (-3.0, 8.0, 1.2), f=300.0),
             view("street", (2.0, -1.0, 1.5), (-2.0, 8.0, 1.5), f=300.0),
             view("above", (-4.0, 1.0, 9.0), (-4.0, 8.0, 1.0), f=400.0)]
    return [block, far], views


@pytest.mark.parametrize("scene", ["street-0", "street-1-x3", "town-0", "town-1", "occlusion", "alley"])
def test_culled_visibility_agrees_with_the_reference(scene):
    """The culling (faces out of view skipped before any ray, triangles behind the camera hiding nothing)
    changes no score and no photo choice: compared with the old every-face-every-triangle algorithm."""
    if scene.startswith("street"):
        _, seed, *x = scene.split("-")
        meshes, views = _street(int(seed), 24, 12, per_photo=3 if x else 2)
    elif scene.startswith("town"):
        meshes, views = _town(int(scene.split("-")[1]))
    elif scene == "alley":
        meshes, views = _alley()
    else:
        meshes, views = _occlusion_cases()
    ref = _reference_face_views(meshes, views)
    a = tx.assign_faces(meshes, views)
    for m in meshes:
        for fi in range(len(m.faces)):
            assert a.scores[m.id][fi].keys() == ref[m.id][fi].keys()
            for vid, r in ref[m.id][fi].items():
                s = a.scores[m.id][fi][vid]
                assert (s.facing, s.in_frame, s.hidden) == (r.facing, r.in_frame, r.hidden), (m.id, fi, vid)
                assert s.area_px == pytest.approx(r.area_px, rel=1e-12, abs=1e-9)
                assert s.cos == pytest.approx(r.cos, rel=1e-12, abs=1e-15)
    assert a.photos == _reference_choice(meshes, views, ref)
    # the scenes exercise what the culling must not change: photos that see faces partly hidden,
    # faces textured, and faces left neutral
    pairs = [s for m in meshes for per in ref[m.id] for s in per.values()]
    assert sum(0 < s.hidden < 1 for s in pairs) >= 2
    chosen = [p for faces in a.photos.values() for p in faces]
    assert sum(p is not None for p in chosen) >= 5 and None in chosen


def test_segment_pair_hits_agree_with_every_segment_against_every_triangle():
    rng = np.random.default_rng(7)
    tris = rng.normal(size=(40, 3, 3)) * 2.0
    O = np.array([0.3, -0.2, 0.1])
    targets = rng.normal(size=(300, 3)) * 4.0
    dense = np.array([[_reference_ray_hits(O, targets[i:i + 1], tris[j:j + 1])[0] for j in range(len(tris))]
                      for i in range(len(targets))])
    assert 50 < dense.sum() < dense.size - 50  # hits and misses both
    pr, pt = np.meshgrid(np.arange(len(targets)), np.arange(len(tris)), indexing="ij")
    got = vis.segment_pair_hits(O, targets, tris, pr.ravel(), pt.ravel())
    assert np.array_equal(got.reshape(dense.shape), dense)
    assert np.array_equal(ray_hits(O, targets, tris), dense.any(axis=1))
    some = rng.choice(pr.size, 500, replace=False)  # any subset of pairs, in any order
    assert np.array_equal(vis.segment_pair_hits(O, targets, tris, pr.ravel()[some], pt.ravel()[some]), dense.ravel()[some])


def test_image_box_of_a_triangle_reaching_behind_the_camera_holds_its_part_in_front():
    v = view("p", (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))  # looking along +y: depth is y
    rng = np.random.default_rng(3)
    tris = rng.uniform(-3, 3, size=(200, 3, 3))
    z_near = 0.05
    box = vis._image_boxes(v, tris, z_near)
    bary = rng.dirichlet(np.ones(3), size=2000)
    crossing = 0
    for T, b in zip(tris, box):
        corner_z = v.camera.to_camera(T)[:, 2]
        if np.all(corner_z < z_near):
            assert b[0] > b[2] and b[4] == np.inf  # nothing at that depth or more: an empty box
            continue
        crossing += bool(corner_z.min() < z_near)
        P = np.vstack([T, bary @ T])
        uv, z = v.project(P)
        front = z >= z_near
        u, w = uv[front, 0], uv[front, 1]
        tol = 1e-9 * (1 + np.abs(uv[front]).max())
        assert np.all(u >= b[0] - tol) and np.all(u <= b[2] + tol) and np.all(w >= b[1] - tol) and np.all(w <= b[3] + tol)
        assert np.all(z[front] >= b[4] - 1e-12)
        assert b[4] == pytest.approx(max(z_near, corner_z.min()), abs=1e-12)  # its nearest depth
        if corner_z.min() >= z_near:  # wholly at that depth or more: the box of its corners' pixels
            assert np.allclose(b[:4], [*uv[:3].min(axis=0), *uv[:3].max(axis=0)], rtol=1e-12, atol=1e-9)
    assert crossing >= 50


def test_a_bake_too_small_for_the_faces_is_a_trapeze_error_naming_the_fix():
    """Six faces cannot share a 4 x 4 texture with their margins: core says so as a TrapezeError (one line)."""
    m = tx.box_mesh("b", box_corners((1.2, 0.8, 1.0)))
    with pytest.raises(core.TrapezeError, match="do not fit a 4x4 texture: use a larger bake size"):
        tx.atlas_layout(m, 4)
    assert len(tx.atlas_layout(m, 64)) == 6  # and a texture large enough holds them
