"""fSpy projects: the .fspy reader, the mapping to a Trapeze project, the world frame, parity with fSpy.

Every .fspy file is written here (tests/fspy_files.py) from a KNOWN camera:
its control points are projections of known 3D segments of the world axes,
its stored solution is the known camera. So the imported marks, priors and
frame are checked against projections of the truth, and Trapeze's solve of
the imported project against fSpy's stored camera.
"""

from __future__ import annotations

import copy
import json
import os
import warnings

import numpy as np
import pytest
import scipy.sparse

from bench import fspy_files as ff
from trapeze import core
from trapeze.cli import main
from trapeze.core.solving.covariance import MarginalCovariance
from trapeze.core.io import fspy
from trapeze.core.base.errors import DegenerateInputError, ProjectFormatError
from trapeze.core.solving.frame import DEFAULT_FRAME_DEPTH, centre_covariance, frame_points, new_centre, similarity, with_points
from trapeze.core.base.geometry import rotvec_to_matrix
from trapeze.core.model.project_model import Frame, FrameReference

SIZE = (1024, 768)


def scene(axes=(("x", 1), ("y", 1)), pp=(512.0, 384.0), size=SIZE, f=900.0, **kw) -> ff.Scene:
    K, R, t = ff.camera(f=f, pp=pp, size=size, axes=axes, **kw)
    return ff.Scene(K, R, t, size, axes=axes)


def imported(sc: ff.Scene, **kw) -> fspy.Imported:
    return fspy.import_fspy(fspy.read_fspy(ff.fspy_file(sc, **kw), "t.fspy"), "t.fspy", "t.png")


def lines_sets(imp: fspy.Imported) -> dict:
    return {s["direction"]: np.array(s["marks"][fspy.PHOTO_ID], float) for s in imp.document["shapes"]}


def expected_segments(sc: ff.Scene, pairs, direction: str) -> np.ndarray:
    """The projected segments, each from its point with the smaller to the larger coordinate along +direction."""
    e = ff.UNIT[direction]
    out = []
    for A, B in pairs:
        if (B - A) @ e < 0:
            A, B = B, A
        out.append([sc.project(A), sc.project(B)])
    return np.array(out)


# --------------------------------------------------------------------------- the file


def test_the_file_reads_back_its_state_and_image():
    sc = scene()
    state = ff.make_state(sc)
    png = ff.png_bytes(*SIZE)
    f = fspy.read_fspy(ff.pack(state, png), "t.fspy")
    assert f.state == json.loads(json.dumps(state))
    assert f.image == png and f.image_ext == "png" and f.image_size == SIZE


def test_image_types_and_sizes_come_from_the_header():
    jpeg = (b"\xff\xd8" + b"\xff\xe0\x00\x10" + b"JFIF\x00" + b"\x00" * 9
            + b"\xff\xc0\x00\x11\x08" + (480).to_bytes(2, "big") + (640).to_bytes(2, "big") + b"\x03" + b"\x00" * 9)
    assert fspy.image_info(jpeg) == ("jpg", (640, 480))
    assert fspy.image_info(b"GIF89a" + (300).to_bytes(2, "little") + (200).to_bytes(2, "little")) == ("gif", (300, 200))
    assert fspy.image_info(b"not an image at all") == (None, None)


def test_stored_camera_is_fspys_solution_in_opencv_conventions():
    # off-centre principal point and a tall image: the long side is the height then
    for size, pp in ((SIZE, (512.0, 384.0)), ((600, 900), (320.0, 430.0))):
        sc = scene(size=size, pp=pp)
        cam = fspy.stored_camera(ff.make_state(sc))
        np.testing.assert_allclose(cam.K, sc.K, atol=1e-9)
        np.testing.assert_allclose(cam.R, sc.R, atol=1e-12)
        np.testing.assert_allclose(cam.t, sc.t, atol=1e-12)
        assert cam.size == size
    assert fspy.stored_camera(ff.make_state(scene(), stored=False)) is None


# --------------------------------------------------------------------------- the mapping


@pytest.mark.parametrize("axes", [(("x", 1), ("y", 1)), (("x", -1), ("z", 1)), (("y", 1), ("x", -1)), (("z", -1), ("y", -1))])
def test_two_vp_segments_become_lines_sets_ordered_by_fspys_axis_signs(axes):
    sc = scene(axes=axes)
    imp = imported(sc, seed=3)
    sets = lines_sets(imp)
    (d1, _), (d2, _) = axes
    assert sorted(sets) == sorted([d1, d2])
    # Each segment runs from first to last point towards +axis: the sign rule the solver reads.
    np.testing.assert_allclose(sets[d1], expected_segments(sc, sc.segments[1], d1), atol=1e-9)
    np.testing.assert_allclose(sets[d2], expected_segments(sc, sc.segments[2], d2), atol=1e-9)
    cam = imp.document["cameras"][0]
    assert cam["principal_point"] == "center" and cam["focal_px"] is None
    assert cam["skew"] == 0 and cam["aspect"] == 1


def test_principal_point_modes_become_priors():
    sc = scene(pp=(540.0, 360.0))
    manual = imported(sc, pp_mode="Manual").document["cameras"][0]
    np.testing.assert_allclose(manual["principal_point"], [540.0, 360.0], atol=1e-9)
    third = imported(sc, pp_mode="FromThirdVanishingPoint")
    assert third.document["cameras"][0]["principal_point"] is None
    sets = lines_sets(third)
    assert sorted(sets) == ["x", "y", "z"]
    np.testing.assert_allclose(sets["z"], expected_segments(sc, sc.segments[3], "z"), atol=1e-9)


@pytest.mark.parametrize("axes", [(("x", 1), ("y", -1)), (("y", -1), ("z", -1))])
def test_the_third_set_follows_the_right_hand_rule(axes):
    sc = scene(axes=axes)
    sets = lines_sets(imported(sc, pp_mode="FromThirdVanishingPoint", seed=5))
    d3 = ({"x", "y", "z"} - {axes[0][0], axes[1][0]}).pop()
    np.testing.assert_allclose(sets[d3], expected_segments(sc, sc.segments[3], d3), atol=1e-9)


def test_quad_mode_joins_the_first_vanishing_points_end_points():
    sc = scene()
    imp = imported(sc, quad=True)
    sets = lines_sets(imp)
    A, B = sc.segments[1][0]
    D, C = sc.segments[1][1]
    np.testing.assert_allclose(sets["y"], expected_segments(sc, [(A, D), (B, C)], "y"), atol=1e-9)
    np.testing.assert_allclose(sets["x"], expected_segments(sc, sc.segments[1], "x"), atol=1e-9)


@pytest.mark.parametrize("axes", [(("x", 1), ("y", 1)), (("z", -1), ("x", 1))])
def test_one_vp_gives_the_focal_length_and_one_line_through_the_second_vanishing_point(axes):
    for pp_mode, expected_pp in (("Default", None), ("Manual", [500.0, 400.0])):
        sc = scene(axes=axes, pp=(512.0, 384.0) if expected_pp is None else expected_pp)
        imp = imported(sc, mode="1vp", pp_mode=pp_mode)
        cam = imp.document["cameras"][0]
        assert cam["focal_px"] == pytest.approx(sc.K[0, 0], rel=1e-12)
        assert cam["principal_point"] == ("center" if expected_pp is None else pytest.approx(expected_pp, abs=1e-9))
        sets = lines_sets(imp)
        (d2, s2) = axes[1]
        (line,) = sets[d2]
        v2 = sc.vanishing_point(ff.UNIT[d2])
        n = np.array([line[1, 1] - line[0, 1], line[0, 0] - line[1, 0]])
        n /= np.linalg.norm(n)
        assert abs((v2 - line[0]) @ n) < 1e-6 * np.linalg.norm(v2 - line[0])  # the line passes through v2
        # first -> last runs towards v2: +axis is in front of the camera (the truth's v2 has a positive depth)
        depth = (sc.R @ ff.UNIT[d2])[2]
        towards = np.linalg.norm(line[1] - v2) < np.linalg.norm(line[0] - v2)
        assert towards == (depth > 0)
        assert np.all((line >= 0) & (line <= np.array(sc.size)))


def test_one_vp_focal_length_from_a_tall_sensor_and_image():
    sc = scene(size=(600, 900), pp=(300.0, 450.0), f=1100.0)
    cam = imported(sc, mode="1vp", sensor=(24.0, 36.0)).document["cameras"][0]
    assert cam["focal_px"] == pytest.approx(1100.0, rel=1e-12)


def test_origin_and_reference_distance_become_the_photos_frame():
    sc = scene()
    plain = imported(sc).document
    assert plain["photos"][0]["frame"] == {"origin": pytest.approx(list(sc.project(np.zeros(3))), abs=1e-9)}
    assert plain["units"] == "m"
    anchor = np.array([1.0, 0.5, 0.0])
    doc = imported(sc, reference=("z", (0.3, 1.3), anchor)).document
    ref = doc["photos"][0]["frame"]["reference"]
    assert ref["axis"] == "z" and ref["distance"] == pytest.approx(1.0)
    np.testing.assert_allclose(ref["anchor"], sc.project(anchor), atol=1e-9)
    np.testing.assert_allclose(ref["handles"], [sc.project(anchor + h * ff.UNIT["z"]) for h in (0.3, 1.3)], atol=1e-7)
    assert doc["photos"][0]["image"] == "t.png" and doc["photos"][0]["size"] == list(SIZE)


# --------------------------------------------------------------------------- bad input


def good_state():
    return ff.make_state(scene())


def refused(data: bytes, *words):
    with pytest.raises(ProjectFormatError) as e:
        fspy.import_fspy(fspy.read_fspy(data, "bad.fspy"), "bad.fspy")
    message = str(e.value)
    assert "\n" not in message and message.startswith("bad.fspy: ")
    for w in words:
        assert w in message, message
    return message


def test_other_versions_truncated_files_and_bad_json_are_refused_in_one_line():
    good = ff.fspy_file(scene())
    refused(ff.fspy_file(scene(), version=2), "version 2", "only version 1")
    refused(good[:10], "truncated", "header")
    refused(good[:-5], "truncated", f"the file has {len(good) - 5}")
    refused(b"PK\x03\x04" + good[4:], "not an fSpy project")
    text = json.dumps(good_state()).encode()
    broken = text[:-1]
    refused(b"fspy" + (1).to_bytes(4, "little") + len(broken).to_bytes(4, "little") + (0).to_bytes(4, "little") + broken,
            "not valid JSON")
    refused(ff.pack([1, 2], None), "not a JSON object")
    refused(ff.pack(good_state(), b"no image type"), "embedded image")


def test_unusable_axes_and_vanishing_points_are_refused_in_one_line():
    state = good_state()
    state["calibrationSettingsBase"]["secondVanishingPointAxis"] = "xNegative"
    refused(ff.pack(state, None), "both have the x axis")
    state = good_state()
    state["calibrationSettingsBase"]["firstVanishingPointAxis"] = "wPositive"
    refused(ff.pack(state, None), "firstVanishingPointAxis", "'wPositive'")
    state = good_state()
    segs = state["controlPointsStateBase"]["firstVanishingPoint"]["lineSegments"]
    segs[1] = [{"x": p["x"] + 0.1, "y": p["y"]} for p in segs[0]]  # parallel to the first
    refused(ff.pack(state, None), "first vanishing point", "parallel")
    state = good_state()
    del state["controlPointsStateBase"]["origin"]
    refused(ff.pack(state, None), "controlPointsStateBase.origin", "missing")
    state = good_state()
    state["controlPointsStateBase"]["origin"] = {"x": 2.5, "y": 0.5}  # 1.5 widths out: no photo holds it
    refused(ff.pack(state, None), "controlPointsStateBase.origin", "right of the 1024x768 image", "move the point")
    state = good_state()
    state["cameraParameters"] = None
    refused(ff.pack(state, None), "image size is unknown")


def _paths(node, pre=()):
    if isinstance(node, dict):
        items = node.items()
    elif isinstance(node, list):
        items = enumerate(node)
    else:
        return
    for k, v in items:
        yield (*pre, k)
        yield from _paths(v, (*pre, k))


def test_any_field_of_the_state_changed_to_any_value_is_imported_or_refused_in_one_line():
    """Hostile states: every field of a 1-VP and a 2-VP state with a reference, set to values of every JSON type
    (and beyond a photo's numbers): a project the reader takes, or a one-line refusal; no other exception and no
    numpy warning."""
    bases = [ff.make_state(scene(), mode="1vp"),
             ff.make_state(scene(), pp_mode="FromThirdVanishingPoint", reference=("z", (0.3, 1.3), np.array([1.0, 0.5, 0.0])))]
    values = [None, True, -1, 0, 1e308, "xPositive", [], {}, {"x": 0.5}]
    n = 0
    for base in bases:
        for path in _paths(base):
            for value in values:
                state = copy.deepcopy(base)
                node = state
                for key in path[:-1]:
                    node = node[key]
                node[path[-1]] = value
                with warnings.catch_warnings():
                    warnings.simplefilter("error")
                    try:
                        core.parse_project(fspy.import_fspy(fspy.read_fspy(ff.pack(state, None), "h.fspy"), "h.fspy").document)
                    except core.TrapezeError as e:  # the fSpy reader's ProjectFormatError, or the project reader's
                        assert "\n" not in str(e)
                n += 1
    assert n > 1000


# --------------------------------------------------------------------------- the frame


def _old_frame(sc: ff.Scene, scale: float, shift) -> tuple[np.ndarray, np.ndarray]:
    """The truth's camera in another frame: X_old = X_true / scale + shift (what the solver has before the frame)."""
    C_true = -sc.R.T @ sc.t
    return sc.R, C_true / scale + np.asarray(shift, float)


def test_the_frame_puts_the_origin_and_scale_where_fspy_does():
    sc = scene()
    origin_px = sc.project(np.zeros(3))
    R, C_old = _old_frame(sc, 0.37, (2.0, -1.0, 0.5))
    got = new_centre(Frame(origin=origin_px), sc.K, R, C_old, C_old)
    # the truth's camera has the world origin DEFAULT_FRAME_DEPTH in front of it (ff.camera's distance)
    np.testing.assert_allclose(got, -sc.R.T @ sc.t, atol=1e-9)
    # with a reference distance the scale comes from the handles, whatever the depth
    K, R0, t = ff.camera(distance=6.5)
    sc = ff.Scene(K, R0, t, SIZE)
    A = np.array([0.8, -0.4, 0.0])
    ref = FrameReference(axis="z", anchor=sc.project(A), handles=np.array([sc.project(A + h * ff.UNIT["z"]) for h in (0.2, 1.7)]),
                         distance=1.5)
    R, C_old = _old_frame(sc, 2.9, (-3.0, 0.2, 1.0))
    got = new_centre(Frame(origin=sc.project(np.zeros(3)), reference=ref), sc.K, R, C_old, C_old)
    np.testing.assert_allclose(got, -sc.R.T @ sc.t, atol=1e-9)
    sim = similarity(Frame(origin=sc.project(np.zeros(3)), reference=ref), sc.K, R, C_old)
    # a similarity keeps every projection: the truth's world points, mapped to the old frame, project the same
    X = np.array([0.3, 0.9, 0.4])
    x_old = X / 2.9 + np.array([-3.0, 0.2, 1.0])
    t_old = -R @ C_old
    t_new = sim.translation(R, t_old)
    p_old = sc.K @ (R @ x_old + t_old)
    p_new = sc.K @ (R @ sim.point(x_old) + t_new)
    np.testing.assert_allclose(p_old[:2] / p_old[2], p_new[:2] / p_new[2], atol=1e-9)
    assert DEFAULT_FRAME_DEPTH == fspy.DEFAULT_CAMERA_DISTANCE


def test_a_reference_whose_rays_miss_is_refused():
    sc = scene()
    R, C = _old_frame(sc, 1.0, (0, 0, 0))
    on_horizon = sc.vanishing_point(ff.UNIT["x"])  # its ray runs parallel to the ground (z = 0)
    far = Frame(origin=sc.project(np.zeros(3)),
                reference=FrameReference(axis="z", anchor=on_horizon, handles=np.array([[100.0, 100.0], [200.0, 200.0]]),
                                         distance=1.0))
    with pytest.raises(DegenerateInputError, match="reference.anchor"):
        similarity(far, sc.K, R, C, "photos['photo'].frame")


def test_the_propagated_position_covariance_matches_monte_carlo():
    """Intrinsics, rotation and the frame's clicks all noisy: first-order covariance vs 4000 samples."""
    sc = scene()
    A = np.array([0.8, -0.4, 0.0])
    frame = Frame(origin=sc.project(np.zeros(3)),
                  reference=FrameReference(axis="z", anchor=sc.project(A),
                                           handles=np.array([sc.project(A + h * ff.UNIT["z"]) for h in (0.2, 1.7)]), distance=1.5))
    R0, C0 = sc.R, np.zeros(3)

    def centre_of(fr, theta):
        f, u0, v0 = theta[:3]
        K = np.array([[f, 0, u0], [0, f, v0], [0, 0, 1.0]])
        R = rotvec_to_matrix(theta[3:6]) @ R0
        return new_centre(fr, K, R, C0, C0)

    theta0 = np.array([sc.K[0, 0], sc.K[0, 2], sc.K[1, 2], 0.0, 0.0, 0.0])
    rng = np.random.default_rng(11)
    L = rng.normal(size=(6, 6)) * np.array([4.0, 2.0, 2.0, 2e-3, 2e-3, 2e-3])[:, None]
    cov = L @ L.T * 0.25
    sigma = 0.3
    C = centre_covariance(frame, theta0, cov, centre_of, sigma)
    p0 = frame_points(frame)
    samples = []
    for _ in range(4000):
        th = rng.multivariate_normal(theta0, cov)
        q = p0 + sigma * rng.normal(size=p0.shape)
        samples.append(centre_of(with_points(frame, q), th))
    emp = np.cov(np.array(samples).T)
    np.testing.assert_allclose(np.sqrt(np.diag(emp)), np.sqrt(np.diag(C)), rtol=0.06)


def test_the_frame_reads_and_writes_back_and_refuses_bad_fields():
    with open(os.path.join(os.path.dirname(__file__), "..", "examples", "minimal", "project.json")) as fh:
        doc = json.load(fh)
    frame = {"origin": [320.0, 250.0],
             "reference": {"axis": "z", "anchor": [300.0, 300.0], "handles": [[300.0, 280.0], [300.0, 180.0]], "distance": 2.0}}
    doc["photos"][0]["frame"] = frame
    project = core.parse_project(copy.deepcopy(doc))
    assert not project.warnings
    written = core.project_to_dict(project)
    assert written["photos"][0]["frame"] == frame
    for change, words in (
        (lambda fr: fr.pop("origin"), "frame.origin: is missing"),
        (lambda fr: fr["reference"].update(axis="w"), "frame.reference.axis"),
        (lambda fr: fr["reference"].update(handles=[[300.0, 280.0], [300.2, 280.0]]), "handles: the two handles coincide"),
        (lambda fr: fr["reference"].update(distance=-1), "frame.reference.distance"),
        (lambda fr: fr.update(origin=[9000.0, 1.0]), "right of the 640x480 image"),
    ):
        bad = copy.deepcopy(doc)
        change(bad["photos"][0]["frame"])
        with pytest.raises(ProjectFormatError, match=words.replace("[", r"\[")) as e:
            core.parse_project(bad)
        assert "\n" not in str(e.value)


def test_the_joint_covariance_block_of_a_body_and_one_photo_is_the_inverse_normal_matrix():
    rng = np.random.default_rng(0)
    n_rest = 310  # past the dense limit: the Schur path
    blocks = [np.arange(n_rest + 4 * i, n_rest + 4 * i + 4) for i in range(3)]
    n = n_rest + 12
    J = rng.normal(size=(2 * n, n))
    for r in range(2 * n):  # each row sees one photo block only, as a mark does
        for b in range(3):
            if b != r % 3:
                J[r, blocks[b]] = 0
    A = J.T @ J
    cov = MarginalCovariance(scipy.sparse.csr_matrix(A), blocks)
    idx = np.array([5, blocks[1][2], 17, blocks[1][0], 200])
    inv = np.linalg.inv(A)
    np.testing.assert_allclose(cov.joint_block(idx), inv[np.ix_(idx, idx)], atol=1e-12 * np.abs(inv).max())
    with pytest.raises(ValueError):
        cov.joint_block([blocks[0][0], blocks[1][0]])


# --------------------------------------------------------------------------- parity with fSpy (the lines solver)

MODES = {
    "2vp centre": dict(),
    "2vp manual": dict(pp_mode="Manual"),
    "2vp third": dict(pp_mode="FromThirdVanishingPoint"),
    "2vp quad": dict(quad=True),
    "1vp": dict(mode="1vp"),
    "1vp manual": dict(mode="1vp", pp_mode="Manual"),
    "2vp reference": dict(reference=("z", (0.3, 1.3), np.array([1.0, 0.5, 0.0]))),
}


@pytest.mark.parametrize("axes", [(("x", 1), ("y", -1)), (("z", -1), ("x", 1))])
@pytest.mark.parametrize("mode", list(MODES))
def test_trapeze_reproduces_fspys_stored_camera(mode, axes):
    """fSpy's closed form is exactly determined: Trapeze's solve of the import is fSpy's camera to round-off,
    and the frame puts the camera where fSpy does."""
    kw = MODES[mode]
    off_centre = kw.get("pp_mode") in ("Manual", "FromThirdVanishingPoint")
    sc = scene(axes=axes, pp=(540.0, 360.0) if off_centre else (512.0, 384.0),
               distance=7.3 if "reference" in kw else DEFAULT_FRAME_DEPTH)
    assert_reproduces_fspy(imported(sc, **kw))


def assert_reproduces_fspy(imp: fspy.Imported) -> core.Result:
    """Trapeze's solve of an import is fSpy's stored camera to round-off, the frame's position included."""
    result = core.solve(core.parse_project(imp.document))
    got, fspys = result.photos[fspy.PHOTO_ID], imp.stored
    np.testing.assert_allclose(got.K, fspys.K, atol=1e-7)
    np.testing.assert_allclose(got.R, fspys.R, atol=1e-10)
    np.testing.assert_allclose(got.position, fspys.centre, atol=1e-9 * np.linalg.norm(fspys.centre))
    assert got.position_std is not None and all(s > 0 for s in got.position_std)
    assert result.groups[got.group]["frame_photo"] == fspy.PHOTO_ID
    return result


# --------------------------------------------------------------------------- files fSpy writes and opens


def test_a_camera_preset_given_by_its_id_alone_is_fspys_preset():
    """1-VP mode with cameraData {"presetId": "iphone_6s", ...} and no presetData (fSpy's solver reads the
    preset's sensor from its own list by id; presetData is a copy for importers): the iPhone 6S's 4.8 x 3.6 mm
    sensor gives the focal length, whatever the custom sensor says, and the solve is fSpy's camera."""
    sc = scene(distance=7.3)
    kw = dict(mode="1vp", sensor=(4.8, 3.6), reference=("z", (0.3, 1.3), np.array([1.0, 0.5, 0.0])),
              camera_data={"presetId": "iphone_6s", "customSensorWidth": 36, "customSensorHeight": 24})
    imp = imported(sc, **kw)
    assert imp.document["cameras"][0]["focal_px"] == pytest.approx(sc.K[0, 0], rel=1e-12)
    assert not imp.warnings
    assert "on a 4.8 x 3.6 mm sensor: fSpy's iPhone 6S preset)" in imp.description[0]
    assert fspy.CAMERA_PRESETS["iphone_6s"] == ("iPhone 6S", 4.8, 3.6, 4.15)
    assert_reproduces_fspy(imp)


def test_an_unknown_camera_preset_falls_back_to_the_sensor_the_file_gives_with_a_warning():
    """An id not in fSpy's list (a newer fSpy's): the sensor fSpy copied into presetData when there is one,
    else the custom sensor; either way a warning says which."""
    sc = scene()
    truth = dict(mode="1vp", sensor=(6.17, 4.55))
    imp = imported(sc, **truth, camera_data={"presetId": "phone_2031", "customSensorWidth": 6.17, "customSensorHeight": 4.55})
    assert imp.document["cameras"][0]["focal_px"] == pytest.approx(sc.K[0, 0], rel=1e-12)
    (warning,) = imp.warnings
    assert "'phone_2031' is not one this Trapeze knows" in warning and "custom sensor size (6.17 x 4.55 mm)" in warning
    assert_reproduces_fspy(imp)
    copied = {"presetId": "phone_2031", "presetData": {"displayName": "Phone", "sensorWidth": 6.17, "sensorHeight": 4.55},
              "customSensorWidth": 36, "customSensorHeight": 24}
    imp = imported(sc, **truth, camera_data=copied)
    assert imp.document["cameras"][0]["focal_px"] == pytest.approx(sc.K[0, 0], rel=1e-12)
    assert "taken from the file's presetData (6.17 x 4.55 mm)" in imp.warnings[0]
    state = ff.make_state(sc, **truth, camera_data={**copied, "presetId": {"id": 3}})
    refused(ff.pack(state, None), "cameraData.presetId", "not a camera preset's id")


def test_a_reference_handle_off_the_photo_is_used_where_it_is():
    """fSpy's handles are points of the axis's line through the anchor, off the photo if dragged there: imported
    as they are, without a word, and the scale they give is fSpy's."""
    sc = scene(distance=7.3)
    anchor = np.array([1.0, 0.5, 0.0])
    top = sc.project(anchor + 4.0 * ff.UNIT["z"])
    assert top[1] < -50  # the upper handle's point is well above the photo
    imp = imported(sc, reference=("z", (0.3, 4.0), anchor))
    assert not imp.warnings
    ref = imp.document["photos"][0]["frame"]["reference"]
    np.testing.assert_allclose(ref["handles"][1], top, atol=1e-7)
    assert not core.parse_project(imp.document).warnings
    assert_reproduces_fspy(imp)


def test_a_handle_past_its_axiss_vanishing_point_is_imported_with_a_warning():
    sc = scene(distance=7.3)
    state = ff.make_state(sc, reference=("z", (0.3, 1.3), np.array([1.0, 0.5, 0.0])))
    base = state["controlPointsStateBase"]
    a = np.array([base["referenceDistanceAnchor"]["x"], base["referenceDistanceAnchor"]["y"]])
    vp = sc.vanishing_point(ff.UNIT["z"]) / np.array(SIZE)
    base["referenceDistanceHandleOffsets"][1] = 1.2 * float(np.linalg.norm(vp - a))
    imp = fspy.import_fspy(fspy.read_fspy(ff.pack(state, None), "t.fspy"), "t.fspy")
    (warning,) = imp.warnings
    assert "handle 2 lies beyond the z axis's vanishing point" in warning and "means nothing" in warning


def test_control_points_that_become_marks_follow_the_border_rule(tmp_path, capsys):
    """A segment's end 0.2 px past the border: silent; 3 px: the project reader's warning names the mark it
    became; past the image's own width: refused naming fSpy's field."""
    for dx, warned in ((0.2, False), (3.0, True)):
        state = good_state()
        state["controlPointsStateBase"]["firstVanishingPoint"]["lineSegments"][0][0] = {"x": 1 + dx / SIZE[0], "y": 0.5}
        src = tmp_path / "edge.fspy"
        src.write_bytes(ff.pack(state, ff.png_bytes(*SIZE)))
        assert run_cli(src, "-o", tmp_path / "edge.json") == 0
        out = capsys.readouterr().err
        assert ("warning: shapes['vanishing point 1'].marks['photo'] point 1." in out) == warned, out
        assert ("lies 3 px outside the 1024x768 image" in out) == warned
    state["controlPointsStateBase"]["firstVanishingPoint"]["lineSegments"][0][0] = {"x": 2.2, "y": 0.5}
    refused(ff.pack(state, None), "controlPointsStateBase.firstVanishingPoint.lineSegments.0.0", "right of the 1024x768")


def test_the_position_std_after_the_frame_is_honest():
    """Noisy marks and frame clicks (0.2 px): the position errors over 100 solves, in units of their std, have
    an RMS near 1 on each axis (measured 0.90, 0.99, 0.92 over 150)."""
    sigma = 0.2
    sc = scene(axes=(("x", 1), ("y", -1)), distance=7.3)
    exact = imported(sc, reference=("z", (0.3, 1.3), np.array([1.0, 0.5, 0.0]))).document
    truth = -sc.R.T @ sc.t
    rng = np.random.default_rng(1)

    def jitter(p):
        return [p[0] + sigma * rng.normal(), p[1] + sigma * rng.normal()]

    z = []
    for _ in range(100):
        doc = copy.deepcopy(exact)
        doc["marking_sigma_px"] = sigma
        for s in doc["shapes"]:
            s["marks"][fspy.PHOTO_ID] = [[jitter(p) for p in line] for line in s["marks"][fspy.PHOTO_ID]]
        fr = doc["photos"][0]["frame"]
        fr["origin"] = jitter(fr["origin"])
        fr["reference"]["anchor"] = jitter(fr["reference"]["anchor"])
        fr["reference"]["handles"] = [jitter(h) for h in fr["reference"]["handles"]]
        photo = core.solve(core.parse_project(doc)).photos[fspy.PHOTO_ID]
        z.append((photo.position - truth) / np.array(photo.position_std))
    rms = np.sqrt(np.mean(np.square(z), axis=0))
    assert np.all((rms > 0.7) & (rms < 1.3)), rms


def test_a_frame_in_a_group_with_a_box_is_ignored_with_a_warning():
    with open(os.path.join(os.path.dirname(__file__), "..", "examples", "minimal", "project.json")) as fh:
        doc = json.load(fh)
    plain = core.solve(core.parse_project(copy.deepcopy(doc)))
    doc["photos"][0]["frame"] = {"origin": [320.0, 250.0]}
    framed = core.solve(core.parse_project(doc))
    np.testing.assert_allclose(framed.photos["front"].t, plain.photos["front"].t)
    assert any("its frame is ignored" in w and "shape 'long'" in w for w in framed.warnings)


# --------------------------------------------------------------------------- the command line


def run_cli(*argv):
    return main(["import-fspy", *map(str, argv)])


def test_import_fspy_writes_the_project_and_the_photo_and_prints_fspys_camera(tmp_path, capsys):
    sc = scene()
    src = tmp_path / "room.fspy"
    src.write_bytes(ff.fspy_file(sc))
    out = tmp_path / "out" / "room.json"
    out.parent.mkdir()
    assert run_cli(src, "-o", out) == 0
    project = core.load_project(str(out))
    assert project.photos[0].image == "room.png"
    assert (tmp_path / "out" / "room.png").read_bytes() == ff.png_bytes(*SIZE)
    said = capsys.readouterr()
    text = said.err
    assert said.out == ""  # the summary is on stderr, as solve's and snap's are
    assert "fSpy mode: 2 vanishing points (xPositive, yPositive), principal point Default" in text
    assert "vanishing point 1 (x): 2 segments" in text and "principal point the image centre" in text
    assert "fSpy's stored camera: f 900 px, principal point (512, 384) px" in text
    result = core.solve(project)
    np.testing.assert_allclose(result.photos[fspy.PHOTO_ID].K, sc.K, atol=1e-7)


def test_import_fspy_refuses_bad_input_in_one_line_and_writes_nothing(tmp_path, capsys):
    good = ff.fspy_file(scene())
    state = good_state()
    state["calibrationSettingsBase"]["secondVanishingPointAxis"] = "xNegative"
    cases = {
        "version.fspy": ff.fspy_file(scene(), version=2),
        "short.fspy": good[: len(good) // 2],
        "json.fspy": b"fspy" + (1).to_bytes(4, "little") + (5).to_bytes(4, "little") + (0).to_bytes(4, "little") + b"{oops",
        "axes.fspy": ff.pack(state, ff.png_bytes(*SIZE)),
    }
    out = tmp_path / "project.json"
    out.write_text("keep me")
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        before = sorted(os.listdir(tmp_path))
        assert run_cli(tmp_path / name, "-o", out) == 2, name
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("trapeze: error: "), err
        assert sorted(os.listdir(tmp_path)) == before and out.read_text() == "keep me"
    (tmp_path / "good.fspy").write_bytes(good)
    (tmp_path / "folder.json").mkdir()
    for bad_out, words in ((tmp_path / "missing" / "p.json", "does not exist"), (tmp_path / "p.txt", "not a .json"),
                           (tmp_path / "folder.json", "is a folder")):
        before = sorted(os.listdir(tmp_path))
        assert run_cli(tmp_path / "good.fspy", "-o", bad_out) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1
        assert sorted(os.listdir(tmp_path)) == before


def test_a_photo_whose_header_says_zero_pixels_is_named_damaged_not_missing():
    """A 0 x 0 header is a damaged photo; the file's stored solution is there, so "no stored fSpy solution"
    would name the wrong cause."""
    import struct

    zero = ff.png_bytes(1, 1).replace(struct.pack(">II", 1, 1), struct.pack(">II", 0, 0), 1)
    message = refused(ff.pack(ff.make_state(scene()), zero), "the embedded photo is damaged", "0x0", "in fSpy again")
    assert "stored fSpy solution" not in message
