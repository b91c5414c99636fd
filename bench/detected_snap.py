"""Section 8b (beside snapping): a hand line drawn over a detected one (the Lines tool), on York's focal lengths.

Run from the repository root: ``.venv/bin/python -m bench --section detected_snap`` (``--quick``: every 6th photo).
``python -m bench.detected_snap [PHOTOS] [SEED]`` prints one line a photo and the same table.

Each York photo of the subset and the training split (54 photos, 640 x 480, the principal point known) is detected
(``core.detect_lines``); a user then redraws by hand the 3 longest detected lines of each axis set, each end
N(0, 1 px) off across the line. The focal error of each way the hand lines can enter the project, per photo:

- ``detected only``: the detected sets alone, no hand line: what the Lines tool does now with a hand line drawn
  over a detected one (within 2 px and 2 degrees), by construction: it keeps the detected line and adds nothing (a
  line drawn off any detected one is snapped and added as in ``today``);
- ``today``: the hand lines snapped onto the image's edge (``core.image.snap_lines``, as the tool snaps a segment
  drawn where no detected segment lies), the detected lines kept: the edge counted twice;
- ``replaced`` (the branch's second version): a hand line within 2 px and 2 degrees of a detected one replaces
  it: each end snapped onto the image's edge, an end the image snap cannot place taken across onto the detected
  line's fit (with the detected end's covariance); the detected line leaves its set (the edge counted once);
- ``detected fit, removed`` (the branch's first version): the hand line's ends moved onto the detected fit, the
  detected line removed; ``image snap, removed``: as ``replaced`` but a hand line the image snap cannot place
  stays as drawn (no covariance) instead of taking the detected fit; ``image snap, else detected kept``: the
  detected line replaced only where the image snap places the hand line, else the detected line kept as it is
  (all its points) and the hand line not added.

The table is why the tool keeps the detected line: every way that removes it for the hand line makes photos'
answers worse than the detected lines alone (its worse column), none with a lower median. The same edge moved
from a detected set into a hand set is weighed differently by the solve (the two kinds of set are modelled
differently), whatever its position.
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
from .common import Config, Report, markdown_table
from .detect import project, york_image, york_photos

WAYS = ("detected only", "today", "replaced", "detected fit, removed", "image snap, removed",
        "image snap, else detected kept")
#: The ways the table compares each one with (worse / better by more than MARGIN_PT points of focal error).
AGAINST = ("detected only", "today")
MARGIN_PT = 0.5
HAND_LINES_AN_AXIS = 3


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


def replaced_ends(snaps, fitted_ends, fitted_covs):
    """The replacing hand line's ends and covariances (the ``replaced`` way): each end's image snap where it found
    the edge, else the end taken across onto the detected fit with the detected end's covariance."""
    ends = [r.uv.tolist() if r.ok else list(f) for r, f in zip(snaps, fitted_ends)]
    covs = [_cov3(r) if r.ok else c for r, c in zip(snaps, fitted_covs)]
    return ends, covs


def _hand_lines(st, pid, simg, size, rng, counts):
    """For one axis set: {way: (hand lines, their covariances, detected lines to remove)}; ``counts`` ("on": hand
    lines on a detected one, "placed": those of them the image snap places) counted up."""
    lines, covs = st["marks"][pid], st.get("mark_cov_px2", {}).get(pid, {})
    W, H = size
    longest = sorted(range(len(lines)), key=lambda i: -np.hypot(*np.subtract(lines[i][-1], lines[i][0])))
    out = {w: ([], {}, []) for w in WAYS[1:]}
    for i in longest[:HAND_LINES_AN_AXIS]:
        pts = np.asarray(lines[i], float)
        fit = sg.fitted_line(pts)
        nrm = np.array([-fit[1][1], fit[1][0]])
        p = np.clip(pts[0] + rng.normal(0, 1.0) * nrm, 0, [W, H])
        q = np.clip(pts[-1] + rng.normal(0, 1.0) * nrm, 0, [W, H])
        rs = snap_line_points(simg, [p, q])
        image = ([(r.uv if r.ok else e).tolist() for r, e in zip(rs, (p, q))],
                 [_cov3(r) if r.ok else None for r in rs])
        on = sg.lies_on(p, q, pts) is not None
        fitted = (np.clip(sg.project_across([p, q], fit), 0, [W, H]).tolist(),
                  [covs.get(f"{i + 1}.1"), covs.get(f"{i + 1}.{len(lines[i])}")])
        placed = all(r.ok for r in rs)
        counts["on"] += on
        counts["placed"] += on and placed
        for way, (line, cov), drop in (("today", image, False),
                                       ("image snap, else detected kept", image if placed or not on else (None, None),
                                        on and placed),
                                       ("replaced", replaced_ends(rs, *fitted) if on else image, on),
                                       ("detected fit, removed", fitted if on else image, on),
                                       ("image snap, removed", image, on)):
            hand, hcov, dropped = out[way]
            if line is None:  # no hand line: the detected one stands for it
                continue
            hand.append(line)
            hcov.update({f"{len(hand)}.{j}": c for j, c in enumerate(cov, start=1) if c is not None})
            if drop:
                dropped.append(i)
    return out


def photo_errors(pid, K, rng, counts=None):
    """{way: |focal error| in %} of one photo, or None when detection finds nothing; ``counts`` as
    :func:`_hand_lines`' (when given)."""
    counts = {"on": 0, "placed": 0} if counts is None else counts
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
        for way, (hand, hcov, drop) in _hand_lines(st, pid, simg, (W, H), rng, counts).items():
            docs[way]["shapes"][k] = _without(st, pid, drop)
            if hand:
                docs[way]["shapes"].append({"id": f"hand_{st['direction']}", "kind": "lines",
                                            "direction": st["direction"], "marks": {pid: hand},
                                            **({"mark_cov_px2": {pid: hcov}} if hcov else {})})
    out = {}
    for way, doc in docs.items():
        try:
            r = core.solve(core.parse_project(doc), uncertainty=False)
            out[way] = abs(r.photos[pid].K[0, 0] / K[0, 0] - 1) * 100
        except core.TrapezeError:
            out[way] = np.nan
    return out


def measure(ids, seed: int = 0, verbose: bool = False):
    """(|focal error| % (photos x WAYS) of the photos ``ids`` detection finds lines in, the hand lines' counts as
    :func:`_hand_lines`')."""
    rng = np.random.default_rng(seed)
    K = datasets.york_reference()
    rows, counts = [], {"on": 0, "placed": 0}
    for pid in ids:
        e = photo_errors(pid, K, rng, counts)
        if e is None:
            continue
        rows.append([e[w] for w in WAYS])
        if verbose:
            print(pid, "  ".join(f"{w} {e[w]:5.2f}" for w in WAYS), flush=True)
    return np.array(rows).reshape(-1, len(WAYS)), counts


def table_rows(a: np.ndarray) -> list:
    """One row a way: median, mean, photos within 5 %, and worse / better than each of ``AGAINST``."""
    rows = []
    for k, w in enumerate(WAYS):
        row = [w, f"{np.nanmedian(a[:, k]):.2f} %", f"{np.nanmean(a[:, k]):.2f} %", int((a[:, k] <= 5).sum())]
        for ref in AGAINST:
            j = WAYS.index(ref)
            worse, better = int((a[:, k] > a[:, j] + MARGIN_PT).sum()), int((a[:, k] < a[:, j] - MARGIN_PT).sum())
            row.append("" if j == k else f"{worse} worse, {better} better")
        rows.append(row)
    return rows


HEAD = ["way", "median focal error", "mean", "within 5 %"] + [f"vs {ref} (> {MARGIN_PT} pt)" for ref in AGAINST]


def run(cfg: Config) -> Report:
    ids = york_photos(cfg)
    rep = Report("detected_snap", "8b. A hand line over a detected one")
    rep.text(__doc__.split("\n", 1)[1].split("\n\n", 1)[1])  # from "Each York photo" on
    a, counts = measure(ids)
    rep.table(HEAD, table_rows(a), caption=f"York Urban, {len(a)} photos, {HAND_LINES_AN_AXIS} hand lines an axis "
                                           "(seed 0)")
    k, d, t, i = (WAYS.index(w) for w in ("replaced", "detected only", "today", "image snap, removed"))
    rows = {row[0]: row for row in table_rows(a)}
    removing = [w for w in WAYS if w not in ("detected only", "today")]
    worse_all = (", and no way that removes the detected line keeps every photo's answer"
                 if all((a[:, WAYS.index(w)] > a[:, d] + MARGIN_PT).any() for w in removing) else "")
    rep.text(f"Of the {counts['on']} hand lines drawn on a detected one, the image snap placed {counts['placed']}; "
             f"the others took the detected fit. Against the detected lines alone the replacement makes "
             f"{rows['replaced'][4]} by more than {MARGIN_PT} pt (against today: {rows['replaced'][5]}): one edge's "
             f"many detected points swapped for a hand line's two moves a photo's answer either way{worse_all}. "
             f"Where the image snap finds no edge, the fallback onto the detected fit (median "
             f"{np.nanmedian(a[:, k]):.2f} %) does "
             f"{'worse' if np.nanmedian(a[:, k]) > np.nanmedian(a[:, i]) else 'better'} here than leaving the hand "
             f"line as drawn ({np.nanmedian(a[:, i]):.2f} %). So the Lines tool keeps the detected line under a hand "
             f"line (the detected only row).")
    best = min(removing, key=lambda w: np.nanmedian(a[:, WAYS.index(w)]))
    rep.point(f"A hand line over a detected one keeps the detected line: York median focal error "
              f"{np.nanmedian(a[:, d]):.2f} % (replacing it: {np.nanmedian(a[:, k]):.2f} %, the best replacement "
              f"{np.nanmedian(a[:, WAYS.index(best)]):.2f} %; image snap with the detected line kept "
              f"{np.nanmedian(a[:, t]):.2f} %)")
    return rep


def main(argv):
    n = int(argv[0]) if argv else None
    a, counts = measure(datasets.york_ids((datasets.YORK, datasets.YORK_TRAIN))[:n],
                        int(argv[1]) if len(argv) > 1 else 0, verbose=True)
    print(f"{len(a)} photos, hand lines {counts}\n" + markdown_table(HEAD, table_rows(a)))


if __name__ == "__main__":
    main(sys.argv[1:])
