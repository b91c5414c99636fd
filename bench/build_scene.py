"""Time to build the scene (Build Scene / ``trapeze build``) for 20 photos and 10 boxes.

    .venv/bin/python bench/build_scene.py [--repeat 5] [--sizes 10x5,20x10,40x20]

``devkit.synthetic.street_scene`` (boxes in a row, each photo seeing two of
them; rows of 10 photos x 5 boxes, 20 x 10 - the target's - and 40 x 20),
solved once; the photos are flat 1024 x 768 PNGs. Image loading is
excluded: the images are read into memory before the clock starts (Blender
loads an image's pixels the first time its size is asked for, which the build
does). Timed: ``scene_builder.plan_build`` + ``apply_build`` as the operator
runs them, i.e. which photo textures each face (``core.scene``), the
collection, cameras, one projection material per photo, the meshes. The
first build creates everything; a rebuild updates it in place. Target: under
2 s for 20 photos and 10 boxes. Reported per stage and per photo.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "tests", "blender"))
sys.path.insert(0, ROOT)  # devkit/ (the synthetic scenes) sits at the root, not in the installed package

TARGET_S = 2.0
STAGES = ("images", "visibility", "cameras", "materials", "meshes", "cleanup")


def write_project(folder, n_photos, n_boxes):
    from PIL import Image

    from trapeze import core
    from devkit import synthetic as syn

    for seed in range(20):  # the first seed whose marks the project reader accepts (some put a face edge-on)
        project, _ = syn.street_scene(seed, n_photos=n_photos, n_boxes=n_boxes).project(noise_px=0.0)
        try:
            core.parse_project(core.project_to_dict(project))
            break
        except core.TrapezeError:
            continue
    os.makedirs(os.path.join(folder, "images"), exist_ok=True)
    for i, p in enumerate(project.photos):
        p.image = f"images/{p.id}.png"
        Image.new("RGB", p.size, (100 + 5 * i, 120, 140)).save(os.path.join(folder, p.image))
    path = os.path.join(folder, f"street-{n_photos}.json")
    core.save_project(project, path)
    return path


def bench(n_photos, n_boxes, repeat, folder):
    import bpy

    import blender_env

    sb = sys.modules[blender_env.MODULE + ".addon.scene_builder"]
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.trapeze.import_project(filepath=write_project(folder, n_photos, n_boxes))
    scene = bpy.context.scene
    bpy.ops.trapeze.solve()
    t0 = time.perf_counter()
    for p in scene.trapeze.photos:  # image loading, excluded from the build time
        img = p.object.data.background_images[0].image
        assert img.size[0] > 0 and img.has_data
    load = time.perf_counter() - t0
    runs = []
    for r in range(repeat + 1):  # run 0 creates everything; the rest update in place
        t0 = time.perf_counter()
        plan = sb.plan_build(scene)
        report = sb.apply_build(scene, plan)
        total = time.perf_counter() - t0
        runs.append((total, report.timings))
        if r == 0:
            counts = (len(report.objects), len(report.cameras), len(bpy.data.materials))
    first = runs[0]
    again = sorted(runs[1:], key=lambda x: x[0])[len(runs[1:]) // 2]  # the median rebuild
    return {"photos": n_photos, "boxes": n_boxes, "load": load, "first": first, "again": again,
            "counts": counts, "all": [t for t, _ in runs[1:]]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="rebuilds timed (median reported)")
    ap.add_argument("--sizes", default="10x5,20x10,40x20", help="photos x boxes of each row")
    args = ap.parse_args(argv)
    import blender_env

    blender_env.prepare()
    import bpy  # noqa: F401

    blender_env.enable()
    folder = tempfile.mkdtemp(prefix="trapeze-bench-build-")
    sizes = [tuple(int(x) for x in s.split("x")) for s in args.sizes.split(",")]
    rows = [bench(n, b, args.repeat, folder) for n, b in sizes]
    print("build scene, devkit.synthetic.street_scene, flat 1024 x 768 photos; image loading excluded "
          f"(reading them took {rows[-1]['load']:.2f} s for {rows[-1]['photos']} photos); seconds")
    head = f"{'photos':>6} {'boxes':>5} {'build':>6} {'per photo':>9} {'rebuild':>7} {'per photo':>9}  " + " ".join(
        f"{s:>10}" for s in STAGES) + "   ok"
    print(head)
    for r in rows:
        t1, tim1 = r["first"]
        t2, tim2 = r["again"]
        n = r["photos"]
        stages = " ".join(f"{tim1.get(s, 0):10.3f}" for s in STAGES)
        print(f"{n:6d} {r['boxes']:5d} {t1:6.3f} {t1 / n:9.4f} {t2:7.3f} {t2 / n:9.4f}  {stages}   {'yes' if t1 < TARGET_S else 'NO'}")
    last = next(r for r in rows if (r["photos"], r["boxes"]) == (20, 10)) if (20, 10) in sizes else rows[-1]
    print(f"(stages of the first build; {last['counts'][0]} meshes, {last['counts'][1]} cameras, "
          f"{last['counts'][2]} materials; rebuilds: {', '.join(f'{t:.3f}' for t in last['all'])}; target < {TARGET_S:g} s)")


if __name__ == "__main__":
    main()
