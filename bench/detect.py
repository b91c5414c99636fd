"""Automatic lines (issue 24): York Urban from the photos alone, the detector's recall, speed and memory.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m bench.detect [--every N] [--no-joint] [--no-memory]

Per York photo (54: the subset and the training split), the principal point known: core.detect_lines, then
core.solve (its robust mode); the focal error against the database's calibration, the reported std.
"joint": every photo's detected sets in one project, one camera, principal point free. Recall: a labelled
segment counts as found when detected segments lie within 1.5 px and 2 degrees of it along at least 80 % of
its length. Times are CPU seconds of this process (OPENBLAS_NUM_THREADS=1: one thread); 12 MP: a York photo
upscaled to 4000 x 3000; memory: the peak RSS of a fresh process detecting and solving 6000 x 4000 (24 MP).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    __package__ = "bench"

from trapeze import core  # noqa: E402

from . import datasets  # noqa: E402


def covered_fraction(lab_p0, lab_p1, det_p0, det_p1, *, dist_px=1.5, angle_deg=2.0, spacing=0.5):
    """(L,) fraction of each labelled segment's length that detected segments cover: a sample every
    `spacing` px is covered when a detected segment within `angle_deg` passes within `dist_px` across it
    and reaches it (its foot between the detected segment's ends)."""
    det_p0, det_p1 = np.asarray(det_p0, float).reshape(-1, 2), np.asarray(det_p1, float).reshape(-1, 2)
    out = np.zeros(len(lab_p0))
    if len(det_p0) == 0:
        return out
    dt = det_p1 - det_p0
    dlen = np.maximum(np.hypot(*dt.T), 1e-12)
    dt /= dlen[:, None]
    cos_tol = np.cos(np.radians(angle_deg))
    for i, (a, b) in enumerate(zip(np.asarray(lab_p0, float), np.asarray(lab_p1, float))):
        v = b - a
        L = float(np.hypot(*v))
        near = np.abs(dt @ (v / max(L, 1e-12))) >= cos_tol
        if L < 1e-9 or not near.any():
            continue
        k = max(int(np.ceil(L / spacing)), 1)
        pts = a + ((np.arange(k) + 0.5) / k)[:, None] * v
        q0, qt, ql = det_p0[near], dt[near], dlen[near]
        rel = pts[:, None, :] - q0[None]
        along = (rel * qt[None]).sum(-1)
        across = np.abs(rel[..., 0] * qt[None, :, 1] - rel[..., 1] * qt[None, :, 0])
        out[i] = ((across <= dist_px) & (along >= -1e-9) & (along <= ql[None])).any(1).mean()
    return out


def york_image(pid: str, size=None) -> np.ndarray:
    from PIL import Image  # the benchmark reads files; core takes arrays
    im = Image.open(datasets.york_image_path(pid)).convert("RGB")
    return np.asarray(im if size is None else im.resize(size, Image.BICUBIC))


def project(detections, sizes, principal_point, shared: bool) -> dict:
    """A project of detected sets: one camera per photo (or one for all), principal point as given."""
    cams, photos, shapes = [], [], []
    for d in detections:
        body = "cam" if shared else f"cam_{d.photo_id}"
        if not shared or not cams:
            cams.append({"id": body, "skew": 0, "aspect": 1.0, "principal_point": principal_point, "focal_px": None})
        photos.append({"id": d.photo_id, "size": list(sizes[d.photo_id]), "camera": body})
        shapes += d.sets
    return {"format": "trapeze.project", "version": 1, "units": "m", "photos": photos, "cameras": cams,
            "shapes": shapes}


def timed(fn, *a, **k):
    c = time.process_time()
    out = fn(*a, **k)
    return out, time.process_time() - c


def detect_and_solve(image, pid, principal_point):
    H, W = image.shape[:2]
    d = core.detect_lines(image, pid, principal_point=principal_point)
    pp = None if principal_point is None else [float(x) for x in principal_point]
    r = core.solve(core.parse_project(project([d], {pid: (W, H)}, pp if pp is not None else "center", False)))
    return d, r


def memory_24mp(pid: str) -> float:
    code = (f"import sys, resource; sys.path.insert(0, {os.path.dirname(os.path.dirname(os.path.abspath(__file__)))!r})\n"
            "from bench import detect as b\n"
            f"im = b.york_image({pid!r}, (6000, 4000))\n"
            "b.detect_and_solve(im, 'p', None)\n"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)\n")
    return float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--every", type=int, default=1, help="every N-th York photo (1: all 54)")
    ap.add_argument("--no-joint", action="store_true")
    ap.add_argument("--no-memory", action="store_true")
    args = ap.parse_args()
    for name in (datasets.YORK, datasets.YORK_TRAIN):
        ok, why = datasets.available(name)
        if not ok:
            raise SystemExit(why)
    ids = datasets.york_ids((datasets.YORK, datasets.YORK_TRAIN))[:: args.every]
    K = datasets.york_reference()
    f0, pp0 = K[0, 0], K[:2, 2]
    cover, errs, z, t_det, t_all, dets, refused = [], [], [], [], [], [], []
    for pid in ids:
        im = york_image(pid)
        try:
            d, c1 = timed(core.detect_lines, im, pid, principal_point=pp0)
        except core.NoStructure:
            refused.append(pid)
            continue
        doc = project([d], {pid: datasets.YORK_SIZE}, pp0.tolist(), False)
        try:
            r, c2 = timed(lambda: core.solve(core.parse_project(doc)))
        except core.TrapezeError as e:
            refused.append(f"{pid} ({e})")
            continue
        a, b, _ = datasets.york_labelled(pid)
        cover.append(covered_fraction(a, b, d.segments.p0, d.segments.p1))
        t_det.append(c1)
        t_all.append(c1 + c2)
        f, s = r.photos[pid].K[0, 0], r.photos[pid].std.get("fu") or np.nan
        errs.append(f / f0 - 1)
        z.append((f - f0) / s)
        dets.append(d)
        print(f"{pid}: f {100 * (f / f0 - 1):+.2f} % +- {100 * s / f0:.2f} %, {r.robust.text()}", flush=True)
    e = np.abs(errs)
    rows = {"photos": len(ids), "recall": 100 * float((np.concatenate(cover) >= 0.8).mean()),
            "detect 640x480 (CPU s, median)": float(np.median(t_det)),
            "detect+solve 640x480 (CPU s, median)": float(np.median(t_all)),
            "median |focal error| %": 100 * float(np.median(e)), "within 5 %": 100 * float(np.mean(e <= 0.05)),
            "refused": len(refused), "RMS(err/std)": float(np.sqrt(np.mean(np.square(z))))}
    if not args.no_joint:
        doc = project(dets, {d.photo_id: datasets.YORK_SIZE for d in dets}, None, True)
        r, c = timed(lambda: core.solve(core.parse_project(doc)))
        ph = r.photos[dets[0].photo_id]
        rows["joint f %"] = 100 * float(ph.K[0, 0] / f0 - 1)
        rows["joint pp off (px)"] = float(np.hypot(*(ph.K[:2, 2] - pp0)))
        rows["joint solve (CPU s)"] = c
    im12 = york_image(ids[0], (4000, 3000))
    _, rows["detect+solve 12 MP (CPU s)"] = timed(detect_and_solve, im12, "p12", None)
    if not args.no_memory:
        rows["peak RSS 24 MP (MB)"] = memory_24mp(ids[0])
    print(f"\nrefused: {refused}")
    for k, v in rows.items():
        print(f"{k}: {v:.3f}" if isinstance(v, float) else f"{k}: {v}")


if __name__ == "__main__":
    main()
