"""`make demo`: solve and build the three shipped examples, and show what was recovered.

1. ``examples/synthetic/``: two boxes in three photos rendered from known
   cameras (``synthetic_render.py``); the recovered intrinsics and box sizes
   are printed against ``truth.json``.
2. ``examples/chessboard/``: four of OpenCV's chessboard photos as taken
   (barrel distortion included), the raw corners as marks, the lens
   estimated; the recovered intrinsics and k1, k2 against OpenCV's own
   calibration (``reference.json``).
3. ``examples/house/``: a house with a gable roof (points and faces, rendered
   like the synthetic example); the recovered points against ``truth.json``,
   then its build (``out/demo-house.blend``) and render check.

Each is built the way ``trapeze build --render`` builds it, writing
``out/demo.blend`` (synthetic), ``out/demo-chessboard.blend``, ``out/demo-house.blend`` and
``out/demo/<example>-<photo>.png`` (the photo and a render from its solved
camera, side by side), and the mean absolute difference between render and
photo over the meshes is printed per photo, with the alignment (how many
pixels the textures from the other photos sit from the photo, blind to
exposure: ``core.image.alignment``). Needs the bpy module (the dev extra that
``make demo`` installs).
"""

from __future__ import annotations

import json
import os
import sys
import time

from trapeze.core.io.summary import contents

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)


def _table(rows, header):
    widths = [max(len(str(r[i])) for r in [header] + rows) for i in range(len(header))]
    line = "  ".join(f"{{:>{w}}}" for w in widths)
    print("  " + line.format(*header))
    for r in rows:
        print("  " + line.format(*r))


def _alignment(check) -> str:
    if check is None or not check.align_tiles:
        return "-"
    return f"{check.align_median_px:.2f} / {check.align_p95_px:.2f} ({check.align_tiles})"


def _intrinsics_rows(report, ref_K):
    checks = {c.photo: c for c in report.renders}
    rows = []
    for pid, ph in report.result.photos.items():
        K = ph.K
        T = ref_K(pid)
        mad = checks[pid].mad_255 if pid in checks else None
        rows.append((
            pid,
            f"{T[0][0]:.2f}", f"{K[0, 0]:.2f}" + (f" ± {ph.std['fu']:.2f}" if ph.std.get("fu") else ""),
            f"{100 * (K[0, 0] - T[0][0]) / T[0][0]:+.3f} %",
            f"({T[0][2]:.1f}, {T[1][2]:.1f})", f"({K[0, 2]:.1f}, {K[1, 2]:.1f})",
            "-" if mad is None else f"{mad:.2f}", _alignment(checks.get(pid)),
        ))
    return rows


HEADER = ("photo", "f ref", "f solved (± 1 std)", "f error", "pp ref", "pp solved", "render MAD /255",
          "alignment px: median / 95 % (tiles)")


def main() -> int:

    from trapeze.cli.build import import_bpy

    if import_bpy() is None:
        print("make demo needs the bpy module: .venv/bin/pip install -e '.[dev]' (make venv does it)", file=sys.stderr)
        return 2
    from trapeze.addon import batch

    t0 = time.perf_counter()
    out = os.path.join(REPO, "out")
    renders = os.path.join(out, "demo")
    os.makedirs(renders, exist_ok=True)

    # 1. synthetic: the truth is known exactly
    project = os.path.join(HERE, "synthetic", "project.json")
    truth = json.load(open(os.path.join(HERE, "synthetic", "truth.json"), encoding="utf-8"))
    rep = batch.build_project(project, os.path.join(out, "demo.blend"), render_dir=renders, render_prefix="synthetic-")
    print(f"synthetic example ({os.path.relpath(project, REPO)}): {contents(rep.result)}, "
          f"RMS {rep.result.rms_px:.2g} px; ref = the truth the photos were rendered with")
    _table(_intrinsics_rows(rep, lambda pid: truth["photos"][pid]["K"]), HEADER)
    rows = []
    for sid, sh in rep.result.shapes.items():
        true_len = truth["shapes"][sid]["params"]["lengths"]
        rows.append((sid, *(f"{true_len[k]:.4f} / {sh.lengths[k]:.4f}" for k in "abc")))
    _table(rows, ("box", "a true / solved (m)", "b", "c"))

    # 2. chessboard: real photos, OpenCV's calibration as the reference
    project = os.path.join(HERE, "chessboard", "project.json")
    ref = json.load(open(os.path.join(HERE, "chessboard", "reference.json"), encoding="utf-8"))
    rep2 = batch.build_project(project, os.path.join(out, "demo-chessboard.blend"), render_dir=renders,
                               render_prefix="chessboard-")
    print(f"\nchessboard example ({os.path.relpath(project, REPO)}): {contents(rep2.result)} (the trapezia are "
          f"rectangles), RMS {rep2.result.rms_px:.2g} px; ref = OpenCV calibrateCamera "
          "(54 corners x 13 photos, with lens distortion)")
    _table(_intrinsics_rows(rep2, lambda pid: ref["K"]), HEADER)
    lens = next(iter(rep2.result.photos.values()))
    print(f"  lens (radial, one body): k1 {lens.distortion.k1:.4f} ± {lens.std['k1']:.4f}, "
          f"k2 {lens.distortion.k2:.3f} ± {lens.std['k2']:.3f}; OpenCV's k1 {ref['dist'][0]:.4f}, k2 {ref['dist'][1]:.3f} "
          f"(and k3 {ref['dist'][4]:.3f}, which Trapeze's k2 partly absorbs)")
    sources = "; ".join(f"{sid} from {', '.join(sorted(set(p for p in v if p)))}" for sid, v in rep2.face_photos.items())
    print(f"  marks: the raw corners on the raw photos; the build textures the meshes from undistorted copies\n"
          f"  ({sources}). Alignment: how far the textures from the other photos sit from each photo\n"
          "  (core.image.alignment, blind to exposure; '-': the photo shows its own texture almost everywhere).\n"
          "  The MAD stays high because the photos differ in exposure and in the light across the board, not in\n"
          "  geometry: photo 06's pixels warped exactly onto 03, 11 and 12 differ from them by 13-25/255 already\n"
          "  (the photometric floor, docs/bench/real.md).")
    house_warnings, house_renders = _house(out, renders)
    for w in dict.fromkeys(rep.warnings + rep2.warnings + house_warnings):
        print(f"warning: {w}")
    print(f"\nwrote {os.path.relpath(os.path.join(out, 'demo.blend'), REPO)}, "
          f"{os.path.relpath(os.path.join(out, 'demo-chessboard.blend'), REPO)}, "
          f"{os.path.relpath(os.path.join(out, 'demo-house.blend'), REPO)} and "
          f"{len(rep.renders) + len(rep2.renders) + house_renders} side-by-side PNGs in {os.path.relpath(renders, REPO)}/ "
          f"in {time.perf_counter() - t0:.1f} s")
    return 0


def _house(out: str, renders: str) -> tuple[list[str], int]:
    """3. the house: every point against the truth, then built and each photo rendered from its solved camera."""
    import bpy

    from trapeze import core
    from trapeze.addon import batch, scene_builder, scene_io
    from trapeze.addon.scene_render import quiet_stdout
    from trapeze.core import scene as tx

    project_path = os.path.join(HERE, "house", "project.json")
    truth = json.load(open(os.path.join(HERE, "house", "truth.json"), encoding="utf-8"))
    project = core.load_project(project_path)
    result = core.solve(project)
    print(f"\nhouse example ({os.path.relpath(project_path, REPO)}): {contents(result)}, RMS {result.rms_px:.2g} px")
    rows = []
    for pid, X in truth["points"].items():
        sh = result.shapes[pid]
        std = " ".join("fixed" if s == 0 else f"{s:.3f}" for s in sh.position_std)
        rows.append((pid, "(" + ", ".join(f"{v:.3f}" for v in X) + ")",
                     "(" + ", ".join(f"{v:.3f}" for v in sh.position) + ")", std,
                     f"{1000 * max(abs(a - b) for a, b in zip(sh.position, X)):.1f}"))
    _table(rows, ("point", "true (m)", "solved (m)", "std x y z (m)", "max error (mm)"))
    # The scene holds the whole project (photos, the box, its points and faces), as Import Project loads it.
    with quiet_stdout():
        bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene_io.load_project_into_scene(scene, project)
    report = scene_builder.build_scene(scene, result)
    batch.save_blend_atomic(os.path.join(out, "demo-house.blend"))
    # the alignment over what each photo sees textured from the others (as batch.build_project measures it)
    meshes = tx.meshes_from_result(result)
    views = {v.id: v for v in tx.views_from_result(result, project)}
    assignment = tx.assign_faces(meshes, list(views.values()))
    checks = [batch.render_side_by_side(scene, p, os.path.join(renders, f"house-{p.name}.png"),
                                        compare_only=batch.textured_by_others(views[p.name], meshes, assignment))
              for p in scene.trapeze.photos]
    print("  built with its roof (4 faces) and window; render vs photo, MAD /255 (alignment px, median / 95 %): "
          + ", ".join(f"{c.photo} {c.mad_255:.2f} ({_alignment(c)})" for c in checks if c.mad_255 is not None))
    return list(report.warnings), len(checks)


if __name__ == "__main__":
    sys.exit(main())
