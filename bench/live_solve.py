"""Time per live-solve update while one mark of a one-photo, one-box project is dragged.

    .venv/bin/python bench/live_solve.py [--steps 60] [--no-blender]

Two rows: the core alone (validate the project, ``solve(warm_start=previous,
uncertainty=False)``), and the whole update inside bpy as the marking tool does
it on each mouse move (move the mark, gather the scene into a project, solve,
set the camera). Target: under 16 ms per update (60 updates a second).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "tests", "blender"))

TARGET_MS = 16.0


def one_box_project():
    from devkit import synthetic as syn

    sc = syn.Scene()
    sc.add_body("cam", syn.K_matrix(1100.0, u0=512.0, v0=384.0), (1024, 768), principal_point="center")
    R, t = syn.look_at((-2.5, -5.5, 3.0), (1.0, 0.75, 0.5))
    sc.add_photo("photo", "cam", R, t)
    sc.add_box("box", (2.0, 1.5, 1.0), known={"angles_deg": {"ab": 90, "bc": 90, "ca": 90}})
    return sc.project(noise_px=0.0)[0]


def drag_path(steps):
    """Mouse offsets (image px) of a drag: out and back, 0.5 px a step."""
    k = np.arange(steps)
    return np.stack([0.5 * np.minimum(k, steps - k), 0.3 * np.minimum(k, steps - k)], axis=1)


def stats(ms):
    ms = sorted(ms)
    return statistics.median(ms), ms[int(0.9 * (len(ms) - 1))], ms[-1]


def bench_core(steps):
    from trapeze import core

    project = one_box_project()
    doc = core.project_to_dict(project)
    base = np.array(doc["shapes"][0]["marks"]["photo"]["111"])
    prev = core.solve(core.parse_project(doc), uncertainty=False)
    times = []
    for d in drag_path(steps):
        doc["shapes"][0]["marks"]["photo"]["111"] = list(base + d)
        t0 = time.perf_counter()
        prev = core.solve(core.parse_project(doc), refine=True, uncertainty=False, warm_start=prev)
        times.append(1e3 * (time.perf_counter() - t0))
    return times


def bench_blender(steps):
    from types import SimpleNamespace

    import blender_env

    blender_env.prepare()
    import bpy

    blender_env.enable()
    from trapeze import core

    tool = sys.modules[blender_env.MODULE + ".addon.mark_tool"]
    edits = sys.modules[blender_env.MODULE + ".addon.mark_edits"]
    folder = tempfile.mkdtemp(prefix="trapeze-bench-")
    path = os.path.join(folder, "p.json")
    core.save_project(one_box_project(), path)
    bpy.ops.trapeze.import_project(filepath=path)
    scene = bpy.context.scene
    bpy.ops.trapeze.solve()
    scene.trapeze.live_solve = True
    ctx = SimpleNamespace(
        area=None, region=SimpleNamespace(width=1300, height=900),
        space_data=SimpleNamespace(region_3d=SimpleNamespace(view_perspective="CAMERA", view_camera_zoom=10.0,
                                                             view_camera_offset=(0.0, 0.0))),
        scene=scene, window_manager=None, preferences=bpy.context.preferences,
    )
    session = tool.Session(scene, "photo", "EDIT")
    shape = scene.trapeze.shapes["box"]
    index = next(i for i, m in enumerate(shape.marks) if m.label == "111")
    m = edits.region_map(ctx, session)
    xy0 = m.image_to_region(np.array(shape.marks[index].co))
    edits.drag_start(ctx, session, ("box", index), tuple(xy0))
    times = []
    sx, sy = m.scale
    for d in drag_path(steps)[1:]:
        xy = (xy0[0] + d[0] * sx, xy0[1] - d[1] * sy)
        t0 = time.perf_counter()
        edits.drag_move(ctx, session, xy, False)
        times.append(1e3 * (time.perf_counter() - t0))
        if session.live_error:
            raise SystemExit(f"live solve failed: {session.live_error}")
    return times


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--no-blender", action="store_true", help="time the core only")
    args = ap.parse_args(argv)
    rows = [("core: validate + solve(warm_start)", bench_core(args.steps))]
    if not args.no_blender:
        rows.append(("bpy: move mark + gather + solve + set camera", bench_blender(args.steps)))
    print(f"live solve, one photo, one box, {args.steps} drag steps (ms per update; target < {TARGET_MS:g})")
    print(f"{'path':48s} {'median':>8s} {'p90':>8s} {'max':>8s}  ok")
    for name, ms in rows:
        med, p90, mx = stats(ms)
        print(f"{name:48s} {med:8.2f} {p90:8.2f} {mx:8.2f}  {'yes' if p90 < TARGET_MS else 'NO'}")


if __name__ == "__main__":
    main()
