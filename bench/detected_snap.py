"""Does the Lines tool's snap of a hand segment onto the detected segment under it help or hurt York's focal lengths?

Run from the repository root: ``python -m bench.detected_snap [PHOTOS] [SEED]`` (default: the 54 York photos of
the subset and the training split, seed 0). Not a section of ``python -m bench`` yet: it prints one line a photo
and a summary.

Each photo (640 x 480, the principal point known) is detected (``core.detect_lines``); a user then draws by hand
the 3 longest detected lines of each axis set, each end N(0, 1 px) off across the line. The focal error of each
way the hand lines can enter the project, per photo:

- ``detected``: the detected sets alone;
- ``today``: the hand lines snapped onto the image's edge (``core.image.snap_lines``, as the tool snaps a segment
  where no detected segment is near), the detected lines kept (the edge counted twice);
- ``on fit``: this tool's snap: a hand line within 2 px and 2 degrees of a detected one takes its fit (ends moved
  across onto it, the detected ends' covariances) and the detected line leaves its set; a hand line not on one is
  image-snapped as today;
- controls: ``on fit, kept`` (the detected line stays) and ``image, removed`` (image-snapped, the detected line
  under it removed).
"""

from __future__ import annotations

import copy
import sys

import numpy as np

from trapeze import core
from trapeze.core.image.snap_base import as_image
from trapeze.core.image.snap_lines import snap_line_points
from trapeze.core.tool import segments as sg

from . import datasets
from .detect import project, york_image

WAYS = ("detected", "today", "on fit", "on fit, kept", "image, removed")


def _cov3(r):
    return [float(r.cov[0][0]), float(r.cov[0][1]), float(r.cov[1][1])]


def _without(st, pid, drop):
    """Set dict ``st`` without its lines ``drop`` (0-based) in photo pid, numbering and covariances closed up."""
    lines = st["marks"][pid]
    keep = [i for i in range(len(lines)) if i not in drop]
    old = st.get("mark_cov_px2", {}).get(pid, {})
    new = {f"{ni}.{j}": old[f"{i + 1}.{j}"] for ni, i in enumerate(keep, start=1)
           for j in range(1, len(lines[i]) + 1) if f"{i + 1}.{j}" in old}
    out = dict(st, marks={pid: [lines[i] for i in keep]})
    if "mark_cov_px2" in st:
        out["mark_cov_px2"] = {pid: new}
    return out


def _hand_lines(st, pid, simg, size, rng):
    """For one axis set: {way: (hand lines, their covariances, detected lines to remove)}."""
    lines, covs = st["marks"][pid], st.get("mark_cov_px2", {}).get(pid, {})
    W, H = size
    longest = sorted(range(len(lines)), key=lambda i: -np.hypot(*np.subtract(lines[i][-1], lines[i][0])))[:3]
    out = {w: ([], {}, []) for w in WAYS[1:]}
    for i in longest:
        pts = np.asarray(lines[i], float)
        fit = sg.fitted_line(pts)
        nrm = np.array([-fit[1][1], fit[1][0]])
        p = np.clip(pts[0] + rng.normal(0, 1.0) * nrm, 0, [W, H])
        q = np.clip(pts[-1] + rng.normal(0, 1.0) * nrm, 0, [W, H])
        rs = snap_line_points(simg, [p, q])
        image = ([(r.uv if r.ok else e).tolist() for r, e in zip(rs, (p, q))],
                 [_cov3(r) if r.ok else None for r in rs])
        on = sg.lies_on(p, q, pts) is not None
        ends = [covs.get(f"{i + 1}.1"), covs.get(f"{i + 1}.{len(lines[i])}")]
        fitted = (np.clip(sg.project_across([p, q], fit), 0, [W, H]).tolist(), ends)
        for way, (line, cov), drop in (("today", image, False), ("on fit", fitted if on else image, on),
                                       ("on fit, kept", fitted if on else image, False),
                                       ("image, removed", image, on)):
            hand, hcov, dropped = out[way]
            hand.append(line)
            hcov.update({f"{len(hand)}.{j}": c for j, c in enumerate(cov, start=1) if c is not None})
            if drop:
                dropped.append(i)
    return out


def photo_errors(pid, K, rng):
    """{way: |focal error| in %} of one photo, or None when detection finds nothing."""
    im = york_image(pid)
    H, W = im.shape[:2]
    pp = [float(K[0, 2]), float(K[1, 2])]
    try:
        d = core.detect_lines(im, pid, principal_point=pp)
    except core.TrapezeError:
        return None
    base = project([d], {pid: (W, H)}, pp, False)
    docs = {w: copy.deepcopy(base) for w in WAYS}
    simg = as_image(im.astype(np.float32))
    for k, st in enumerate(base["shapes"]):
        if st["direction"] not in ("x", "y", "z"):
            continue
        for way, (hand, hcov, drop) in _hand_lines(st, pid, simg, (W, H), rng).items():
            docs[way]["shapes"][k] = _without(st, pid, drop)
            docs[way]["shapes"].append({"id": f"hand_{st['direction']}", "kind": "lines", "direction": st["direction"],
                                        "marks": {pid: hand}, **({"mark_cov_px2": {pid: hcov}} if hcov else {})})
    out = {}
    for way, doc in docs.items():
        try:
            r = core.solve(core.parse_project(doc), uncertainty=False)
            out[way] = abs(r.photos[pid].K[0, 0] / K[0, 0] - 1) * 100
        except core.TrapezeError:
            out[way] = np.nan
    return out


def main(argv):
    n = int(argv[0]) if argv else None
    rng = np.random.default_rng(int(argv[1]) if len(argv) > 1 else 0)
    K = datasets.york_reference()
    rows = []
    for pid in datasets.york_ids((datasets.YORK, datasets.YORK_TRAIN))[:n]:
        e = photo_errors(pid, K, rng)
        if e is None:
            print(pid, "no detection")
            continue
        rows.append([e[w] for w in WAYS])
        print(pid, "  ".join(f"{w} {e[w]:5.2f}" for w in WAYS), flush=True)
    a = np.array(rows)
    print(f"{len(a)} photos, |focal error| %:")
    for k, w in enumerate(WAYS):
        worse = int((a[:, k] > a[:, 1] + 0.5).sum())
        better = int((a[:, k] < a[:, 1] - 0.5).sum())
        print(f"  {w:15s} median {np.nanmedian(a[:, k]):.2f}  mean {np.nanmean(a[:, k]):.2f}  within 5 % "
              f"{int((a[:, k] <= 5).sum())}" + (f"  vs today: {worse} worse, {better} better by > 0.5 pt" if k > 1 else ""))


if __name__ == "__main__":
    main(sys.argv[1:])
